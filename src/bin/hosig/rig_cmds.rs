//! `hosig rig-check`: which canonical joints a skinned glTF rig's joints drive, and which it lacks.

use std::path::PathBuf;

use bevy_hosig::rig::RigMap;
use bevy_hosig::rig::gltf_rig::rig_from_gltf;
use bevy_hosig::skeleton::JOINT_NAMES;
use clap::Args;

/// `hosig rig-check FILE.glb [--json]`
#[derive(Args)]
pub struct RigCheckArgs {
    /// A skinned glTF or GLB file (its first skin is checked).
    file: PathBuf,
    /// Print one JSON object: `{ "map", "matched": {canonical: rig joint}, "missing": [canonical] }`.
    #[arg(long)]
    json: bool,
}

/// Reads the rig, detects its joint map ([`RigMap::detect`]: a built-in map or one matched from the
/// joint names) and reports the canonical joints it resolves.
pub fn rig_check(args: RigCheckArgs) -> Result<(), String> {
    // RigError::Gltf already names the file.
    let rig = rig_from_gltf(&args.file).map_err(|e| e.to_string())?;
    let map = RigMap::detect(&rig);
    let resolved = map.resolve(&rig);
    let matched: Vec<(&str, &str)> =
        resolved.iter().enumerate().filter_map(|(j, k)| Some((JOINT_NAMES[j], rig.names[(*k)?].as_str()))).collect();
    let missing: Vec<&str> = (0..resolved.len()).filter(|&j| resolved[j].is_none()).map(|j| JOINT_NAMES[j]).collect();
    if args.json {
        let matched: serde_json::Map<String, serde_json::Value> =
            matched.iter().map(|(c, r)| (c.to_string(), serde_json::json!(r))).collect();
        println!("{}", serde_json::json!({ "map": map.name, "matched": matched, "missing": missing }));
    } else {
        print_report(&args.file, &map.name, &matched, &missing, rig.names.len());
    }
    Ok(())
}

/// The text report, written at once; a closed pipe (`| head`) just ends it.
fn print_report(file: &std::path::Path, map: &str, matched: &[(&str, &str)], missing: &[&str], joints: usize) {
    use std::fmt::Write as _;
    let mut text = format!(
        "{}: {joints} rig joints, map {map:?}: {} of {} canonical joints matched\n",
        file.display(),
        matched.len(),
        JOINT_NAMES.len()
    );
    for (canonical, rig) in matched {
        let _ = writeln!(text, "  {canonical:<16} -> {rig}");
    }
    let missing = if missing.is_empty() { "none".to_string() } else { missing.join(", ") };
    let _ = writeln!(text, "missing: {missing}");
    let _ = std::io::Write::write_all(&mut std::io::stdout().lock(), text.as_bytes());
}
