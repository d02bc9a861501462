//! `hosig`: the command-line front end of bevy_hosig. Every subcommand that reports something takes
//! `--json` and then prints exactly one JSON object on stdout.

mod coords;
mod corpus_cmds;
mod corpus_preview;
mod diffusion_cmds;
mod eval_cmds;
mod grasp_cmds;
mod models;
mod motion_cmds;
mod rig_cmds;
mod scene_cmds;

use clap::{Parser, Subcommand};

/// `hosig train ...`: one subcommand per model.
#[derive(Subcommand)]
enum TrainCommand {
    /// Train SCoMoGen, the motion diffusion model (stage `main`, then stage `control`).
    Scomogen(diffusion_cmds::TrainScomogenArgs),
    /// Train SGAP, the scene-aware grasp pose cVAE.
    Sgap(grasp_cmds::TrainSgapArgs),
}

/// `hosig corpus ...`: the motion corpus.
#[derive(Subcommand)]
enum CorpusCommand {
    /// Build the training corpus: real capture plus synthesized locomotion and interactions.
    Build(corpus_cmds::CorpusBuildArgs),
    /// Render contact sheets (PNG: poses from the side and the top) of corpus clips.
    Preview(corpus_preview::CorpusPreviewArgs),
}

#[derive(Parser)]
#[command(name = "hosig", version, about = "Human-object-scene interaction motion tools (bevy_hosig)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Import BVH motion capture onto the canonical skeleton (a file, or every .bvh in a folder).
    ImportBvh(motion_cmds::ImportBvhArgs),
    /// Print facts about a motion clip.
    Info(motion_cmds::InfoArgs),
    /// Write our skinned humanoid character as a GLB file.
    MakeHumanoid(motion_cmds::MakeHumanoidArgs),
    /// Check which canonical joints a skinned glTF rig's joints drive (built-in or name-matched map).
    RigCheck(rig_cmds::RigCheckArgs),
    /// Generate a seeded apartment-like indoor scene (GLB with its metadata).
    MakeScene(scene_cmds::MakeSceneArgs),
    /// Plan a collision-free root path through a scene (heuristic A* on the obstacle map).
    Nav(scene_cmds::NavArgs),
    /// Build the SGAP grasp training set with the grasp synthesis optimizer.
    GraspDataset(grasp_cmds::GraspDatasetArgs),
    /// A scene-aware grasp pose for an object: anchors for pick-up or placement.
    Grasp(grasp_cmds::GraspArgs),
    /// Evaluate grasp poses on held-out evaluation-seed scenes (penetration, contact).
    GraspEval(grasp_cmds::GraspEvalArgs),
    /// Generate a walk along waypoints with SCoMoGen and write it as an animated GLB.
    Motion(diffusion_cmds::MotionArgs),
    /// Measure SCoMoGen: walks in evaluation scenes, hand anchors on held-out corpus windows.
    MotionEval(diffusion_cmds::MotionEvalArgs),
    /// The whole pipeline on one task: an object moved in a scene, as an animated GLB plus metrics.
    Generate(eval_cmds::GenerateArgs),
    /// The paper's evaluation on evaluation-seed scenes (cases in parallel, tables in JSON/Markdown).
    Eval(eval_cmds::EvalArgs),
    /// Rewrite model weights files with f16 tensors (how models are shipped; older files are f32).
    ModelF16(models::ModelF16Args),
    /// Train a model.
    #[command(subcommand)]
    Train(TrainCommand),
    /// Work with the motion corpus.
    #[command(subcommand)]
    Corpus(CorpusCommand),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::ImportBvh(a) => motion_cmds::import_bvh(a),
        Command::Info(a) => motion_cmds::info(a),
        Command::MakeHumanoid(a) => motion_cmds::make_humanoid(a),
        Command::RigCheck(a) => rig_cmds::rig_check(a),
        Command::MakeScene(a) => scene_cmds::make_scene(a),
        Command::Nav(a) => scene_cmds::nav(a),
        Command::GraspDataset(a) => grasp_cmds::grasp_dataset(a),
        Command::Grasp(a) => grasp_cmds::grasp(a),
        Command::GraspEval(a) => grasp_cmds::grasp_eval(a),
        Command::Motion(a) => diffusion_cmds::motion(a),
        Command::MotionEval(a) => diffusion_cmds::motion_eval(a),
        Command::Generate(a) => eval_cmds::generate(a),
        Command::Eval(a) => eval_cmds::eval(a),
        Command::ModelF16(a) => models::model_f16(a),
        Command::Train(TrainCommand::Scomogen(a)) => diffusion_cmds::train_scomogen(a),
        Command::Train(TrainCommand::Sgap(a)) => grasp_cmds::train_sgap(a),
        Command::Corpus(CorpusCommand::Build(a)) => corpus_cmds::build(a),
        Command::Corpus(CorpusCommand::Preview(a)) => corpus_preview::corpus_preview(a),
    };
    if let Err(message) = result {
        eprintln!("hosig: {message}");
        std::process::exit(1);
    }
}

/// Candle single-threaded ([`bevy_hosig::single_threaded_candle`]): commands parallelize across
/// samplers or cases instead.
fn single_threaded_candle() {
    // SAFETY: called first thing in a command, before any thread is spawned.
    unsafe { bevy_hosig::single_threaded_candle() }
}
