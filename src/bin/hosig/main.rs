//! `hosig`: the command-line front end of bevy_hosig. Every subcommand that reports something takes
//! `--json` and then prints exactly one JSON object on stdout.

mod diffusion_cmds;
mod grasp_cmds;
mod motion_cmds;
mod scene_cmds;

use clap::{Parser, Subcommand};

/// `hosig train ...`: one subcommand per model.
#[derive(Subcommand)]
enum TrainCommand {
    /// Train SCoMoGen, the motion diffusion model (stage `main`, then stage `control`).
    Scomogen(diffusion_cmds::TrainScomogenArgs),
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
    /// Generate a seeded apartment-like indoor scene (GLB with its metadata).
    MakeScene(scene_cmds::MakeSceneArgs),
    /// Plan a collision-free root path through a scene (heuristic A* on the obstacle map).
    Nav(scene_cmds::NavArgs),
    /// Build the SGAP grasp training set with the grasp synthesis optimizer.
    GraspDataset(grasp_cmds::GraspDatasetArgs),
    /// Train a model.
    #[command(subcommand)]
    Train(TrainCommand),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::ImportBvh(a) => motion_cmds::import_bvh(a),
        Command::Info(a) => motion_cmds::info(a),
        Command::MakeHumanoid(a) => motion_cmds::make_humanoid(a),
        Command::MakeScene(a) => scene_cmds::make_scene(a),
        Command::Nav(a) => scene_cmds::nav(a),
        Command::GraspDataset(a) => grasp_cmds::grasp_dataset(a),
        Command::Train(TrainCommand::Scomogen(a)) => diffusion_cmds::train_scomogen(a),
    };
    if let Err(message) = result {
        eprintln!("hosig: {message}");
        std::process::exit(1);
    }
}
