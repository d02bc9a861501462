//! Subcommands for motion data: BVH import, clip info, the humanoid asset.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use bevy_hosig::bvh::{BvhImportOptions, import_bvh_file};
use bevy_hosig::motion::MotionClip;
use bevy_hosig::skeleton::JOINT_COUNT;
use clap::Args;

#[derive(Args)]
pub struct ImportBvhArgs {
    /// A .bvh file, or a folder searched recursively for .bvh files.
    input: PathBuf,
    /// Output clip (.json, or .hclip for the binary format); a folder when the input is a folder.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Mirror left and right.
    #[arg(long)]
    mirror: bool,
    /// Keep the first frame (the CMU converters' T-pose is dropped by default).
    #[arg(long)]
    keep_first_frame: bool,
    /// Print a JSON report.
    #[arg(long)]
    json: bool,
}

fn find_bvh(dir: &Path, out: &mut Vec<PathBuf>) -> std::io::Result<()> {
    let mut entries: Vec<_> = std::fs::read_dir(dir)?.collect::<Result<_, _>>()?;
    entries.sort_by_key(|e| e.path());
    for e in entries {
        let p = e.path();
        if p.is_dir() {
            find_bvh(&p, out)?;
        } else if p.extension().is_some_and(|x| x.eq_ignore_ascii_case("bvh")) {
            out.push(p);
        }
    }
    Ok(())
}

pub fn import_bvh(args: ImportBvhArgs) -> Result<(), String> {
    let options =
        BvhImportOptions { mirror: args.mirror, drop_first_frame: !args.keep_first_frame, ..Default::default() };
    if args.input.is_dir() {
        return import_folder(&args, &options);
    }
    let (clip, report) =
        import_bvh_file(&args.input, &options).map_err(|e| format!("{}: {e}", args.input.display()))?;
    if let Some(out) = &args.out {
        clip.save(out).map_err(|e| format!("{}: {e}", out.display()))?;
    }
    if args.json {
        let mut v = serde_json::to_value(&report).expect("reports serialize");
        v["mean_root_speed"] = serde_json::json!(clip.mean_root_speed());
        println!("{v}");
    } else {
        println!(
            "{}: {} frames ({:.1} s) from {} source frames [{}], mean speed {:.2} m/s{}",
            args.input.display(),
            report.frames,
            report.duration_s,
            report.source_frames,
            report.skeleton,
            clip.mean_root_speed(),
            if report.glitches.is_empty() { String::new() } else { format!("; {}", report.glitches.join("; ")) }
        );
    }
    Ok(())
}

fn import_folder(args: &ImportBvhArgs, options: &BvhImportOptions) -> Result<(), String> {
    let mut files = Vec::new();
    find_bvh(&args.input, &mut files).map_err(|e| format!("{}: {e}", args.input.display()))?;
    if let Some(out) = &args.out {
        std::fs::create_dir_all(out).map_err(|e| format!("{}: {e}", out.display()))?;
    }
    let mut minutes: BTreeMap<String, f64> = BTreeMap::new();
    let mut errors = Vec::new();
    let mut clips = Vec::new();
    for f in &files {
        let folder =
            f.parent().and_then(|p| p.file_name()).map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        match import_bvh_file(f, options) {
            Ok((clip, report)) => {
                *minutes.entry(folder.clone()).or_default() += report.duration_s as f64 / 60.0;
                if let Some(out) = &args.out {
                    let stem = f.file_stem().unwrap_or_default().to_string_lossy();
                    let path = out.join(format!("{folder}_{stem}.json"));
                    clip.save(&path).map_err(|e| format!("{}: {e}", path.display()))?;
                }
                clips.push(serde_json::json!({
                    "file": f.display().to_string(),
                    "frames": report.frames,
                    "duration_s": report.duration_s,
                    "mean_root_speed": clip.mean_root_speed(),
                    "glitches": report.glitches,
                }));
            }
            Err(e) => errors.push(format!("{}: {e}", f.display())),
        }
    }
    let summary = serde_json::json!({
        "files": files.len(),
        "imported": clips.len(),
        "failed": errors,
        "minutes_per_folder": minutes,
        "clips": clips,
    });
    if args.json {
        println!("{summary}");
    } else {
        for (folder, m) in &minutes {
            println!("{folder}: {m:.2} min");
        }
        println!("{} of {} files imported", clips.len(), files.len());
        for e in &errors {
            eprintln!("{e}");
        }
    }
    if errors.is_empty() { Ok(()) } else { Err(format!("{} files failed", errors.len())) }
}

#[derive(Args)]
pub struct InfoArgs {
    /// A clip (.json or .hclip).
    clip: PathBuf,
    #[arg(long)]
    json: bool,
}

pub fn info(args: InfoArgs) -> Result<(), String> {
    let clip = MotionClip::load(&args.clip).map_err(|e| format!("{}: {e}", args.clip.display()))?;
    let v = serde_json::json!({
        "frames": clip.frame_count(),
        "fps": clip.fps,
        "duration_s": clip.duration_s(),
        "mean_root_speed": clip.mean_root_speed(),
        "joints": JOINT_COUNT,
    });
    if args.json {
        println!("{v}");
    } else {
        println!(
            "{}: {} frames at {} fps ({:.2} s), mean root speed {:.2} m/s, {} joints",
            args.clip.display(),
            clip.frame_count(),
            clip.fps,
            clip.duration_s(),
            clip.mean_root_speed(),
            JOINT_COUNT
        );
    }
    Ok(())
}

#[derive(Args)]
pub struct MakeHumanoidArgs {
    /// Output GLB path.
    #[arg(long, default_value = "assets/models/humanoid.glb")]
    out: PathBuf,
}

pub fn make_humanoid(args: MakeHumanoidArgs) -> Result<(), String> {
    if let Some(dir) = args.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    }
    bevy_hosig::humanoid::write_humanoid_glb(&args.out).map_err(|e| format!("{}: {e}", args.out.display()))?;
    println!("wrote {}", args.out.display());
    Ok(())
}
