//! `hosig corpus preview`: contact sheets (PNG) of corpus clips, to check motions by eye.

use std::path::PathBuf;

use bevy_hosig::corpus::CorpusClip;
use bevy_hosig::corpus::preview::{SheetOptions, write_contact_sheets_with};
use bevy_hosig::corpus::windows::load_clips;
use bevy_hosig::motion::MotionClip;
use clap::Args;

#[derive(Args)]
pub struct CorpusPreviewArgs {
    /// Corpus folder written by `hosig corpus build` (manifest.json and clips/)
    #[arg(long)]
    pub corpus: Option<PathBuf>,
    /// A single clip file (.hclip or .json) to preview as well (repeatable)
    #[arg(long)]
    pub clip: Vec<PathBuf>,
    /// Folder to write the PNG sheets into (created if needed)
    #[arg(long)]
    pub out: PathBuf,
    /// At most this many sheets
    #[arg(long, default_value_t = 20)]
    pub max: usize,
    /// Only clips whose name contains this text
    #[arg(long)]
    pub filter: Option<String>,
    /// Poses per row
    #[arg(long, default_value_t = 8)]
    pub poses: usize,
    /// Scale of the pose panels in pixels per metre
    #[arg(long, default_value_t = 100.0)]
    pub scale: f32,
    /// Print {"clips": n, "sheets": [paths]} as JSON
    #[arg(long)]
    pub json: bool,
}

pub fn corpus_preview(args: CorpusPreviewArgs) -> Result<(), String> {
    if args.corpus.is_none() && args.clip.is_empty() {
        return Err("corpus preview: give --corpus DIR or --clip FILE".into());
    }
    let mut clips: Vec<CorpusClip> = Vec::new();
    if let Some(dir) = &args.corpus {
        clips.extend(load_clips(dir).map_err(|e| format!("corpus preview: {e}"))?);
    }
    for path in &args.clip {
        let clip = MotionClip::load(path).map_err(|e| format!("corpus preview: {}: {e}", path.display()))?;
        // A bare clip file has no source, object track or grasp events; show it as real capture
        // unless its name says the synthesizer made it.
        let synthetic = clip.name.contains("synth");
        clips.push(if synthetic { CorpusClip::synthetic(clip) } else { CorpusClip::real(clip) });
    }
    if let Some(f) = &args.filter {
        clips.retain(|c| c.clip.name.contains(f.as_str()));
    }
    let opts = SheetOptions { poses: args.poses, pixels_per_metre: args.scale, ..Default::default() };
    let sheets =
        write_contact_sheets_with(&clips, &args.out, args.max, &opts).map_err(|e| format!("corpus preview: {e}"))?;
    if args.json {
        let paths: Vec<String> = sheets.iter().map(|p| p.display().to_string()).collect();
        println!("{}", serde_json::json!({ "clips": clips.len(), "sheets": paths }));
    } else {
        for p in &sheets {
            println!("{}", p.display());
        }
    }
    Ok(())
}
