//! `hosig rig-check`: which canonical joints a skinned glTF rig's joints drive, and which it lacks.

use std::path::PathBuf;

use bevy::math::{Quat, Vec2, Vec3};
use bevy_hosig::raster::{Canvas, Color, Rect};
use bevy_hosig::rig::gltf_rig::rig_from_gltf;
use bevy_hosig::rig::{Retargeter, RigMap};
use bevy_hosig::skeleton::JOINT_NAMES;
use bevy_hosig::skeleton::{
    LEFT_ELBOW, LEFT_HIP, LEFT_KNEE, LEFT_SHOULDER, PARENTS, RIGHT_ELBOW, RIGHT_HIP, RIGHT_KNEE, RIGHT_SHOULDER,
    Skeleton, standing_pose,
};
use clap::Args;
use image::RgbImage;

/// `hosig rig-check FILE.glb [--json]`
#[derive(Args)]
pub struct RigCheckArgs {
    /// A skinned glTF or GLB file (its first skin is checked).
    file: PathBuf,
    /// Print one JSON object: `{ "map", "matched": {canonical: rig joint}, "missing": [canonical] }`.
    #[arg(long)]
    json: bool,
    /// Also draw the rig retargeted into a walking stride (front and side views, beside our
    /// skeleton in the same pose) as a PNG.
    #[arg(long)]
    png: Option<PathBuf>,
}

/// Reads the rig, detects its joint map ([`RigMap::detect`]: a built-in map or one matched from the
/// joint names) and reports the canonical joints it resolves.
pub fn rig_check(args: RigCheckArgs) -> Result<(), String> {
    // RigError::Gltf already names the file.
    let rig = rig_from_gltf(&args.file).map_err(|e| e.to_string())?;
    let map = RigMap::detect(&rig);
    if let Some(png) = &args.png {
        let retargeter =
            Retargeter::new(rig.clone(), &map).map_err(|e| format!("{}: {e}", args.file.display()))?.face_forward();
        let title = format!("{} ({}, map {})", file_name(&args.file), rig.names.len(), map.name);
        draw_stride(&retargeter, &title).save(png).map_err(|e| format!("{}: {e}", png.display()))?;
    }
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

fn file_name(path: &std::path::Path) -> String {
    path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned())
}

/// A walking stride: left leg forward, right leg back, knees bent, arms swinging against the legs.
fn stride() -> bevy_hosig::skeleton::Pose {
    let mut pose = standing_pose(&Skeleton::canonical());
    // Legs point down (-Y) and the body faces +Z: a rotation about +X swings a leg forward (-Z
    // goes to +Z under -X rotation), so forward is negative.
    pose.local_rotations[LEFT_HIP] = Quat::from_rotation_x(-0.45);
    pose.local_rotations[LEFT_KNEE] = Quat::from_rotation_x(0.35);
    pose.local_rotations[RIGHT_HIP] = Quat::from_rotation_x(0.3);
    pose.local_rotations[RIGHT_KNEE] = Quat::from_rotation_x(0.5);
    pose.local_rotations[LEFT_SHOULDER] = Quat::from_rotation_x(0.35) * pose.local_rotations[LEFT_SHOULDER];
    pose.local_rotations[RIGHT_SHOULDER] = Quat::from_rotation_x(-0.35) * pose.local_rotations[RIGHT_SHOULDER];
    pose.local_rotations[LEFT_ELBOW] = Quat::from_rotation_y(-0.5);
    pose.local_rotations[RIGHT_ELBOW] = Quat::from_rotation_y(0.5);
    pose
}

const INK: Color = [30, 30, 30];
const LEFT: Color = [40, 90, 200];
const RIGHT: Color = [200, 60, 40];
const UNMAPPED: Color = [170, 170, 170];

/// Bones as (parent position, child position, colour), in model space.
type Bones = Vec<(Vec3, Vec3, Color)>;

/// Blue for a canonical joint of the left side, red for the right, ink for the middle.
fn side_colour(canonical: usize) -> Color {
    let name = bevy_hosig::skeleton::JOINT_NAMES[canonical];
    if name.starts_with("left") {
        LEFT
    } else if name.starts_with("right") {
        RIGHT
    } else {
        INK
    }
}

/// Our skeleton's bones in `pose` (left blue, right red).
fn canonical_bones(pose: &bevy_hosig::skeleton::Pose) -> Bones {
    let sk = Skeleton::canonical();
    let w = sk.forward_kinematics(pose);
    (0..PARENTS.len()).filter_map(|j| PARENTS[j].map(|p| (w.positions[p], w.positions[j], side_colour(j)))).collect()
}

/// The rig's bones in the retargeted `pose`: mapped joints coloured by side, the rest grey.
fn rig_bones(retargeter: &Retargeter, pose: &bevy_hosig::skeleton::Pose) -> Bones {
    let rig = retargeter.rig();
    let out = retargeter.retarget(pose);
    let at: Vec<Vec3> =
        (0..rig.names.len()).map(|k| Vec3::from(retargeter.joint_model_transform(&out, k).translation)).collect();
    // The canonical joint each rig joint drives, for its colour.
    let mut drives = vec![None; rig.names.len()];
    for j in 0..PARENTS.len() {
        if let Some(k) = retargeter.rig_joint(j) {
            drives[k] = Some(j);
        }
    }
    (0..rig.names.len())
        .filter_map(|k| Some((at[rig.parents[k]?], at[k], drives[k].map_or(UNMAPPED, side_colour))))
        .collect()
}

/// One figure in a panel: front view (x, y) on the left half, side view (z, y) on the right,
/// scaled to fit, feet at the bottom.
fn draw_figure(canvas: &mut Canvas, panel: Rect, bones: &Bones, label: &str) {
    let points = bones.iter().flat_map(|b| [b.0, b.1]);
    let (lo, hi) =
        points.fold((Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)), |(lo, hi), p| (lo.min(p), hi.max(p)));
    let half = panel.w as f32 / 2.0;
    let across = (hi.x - lo.x).max(hi.z - lo.z).max(1e-6);
    let scale = ((panel.h as f32 - 60.0) / (hi.y - lo.y).max(1e-6)).min((half - 20.0) / across);
    canvas.text(panel.x + 8, panel.y + 8, label, INK, 2);
    for (view, axis) in [(0.0, 0usize), (1.0, 2usize)] {
        let origin = Vec2::new(panel.x as f32 + half * (view + 0.5), (panel.y + panel.h) as f32 - 12.0);
        let centre = (lo + hi) * 0.5;
        let to_px = |p: Vec3| {
            let a = if axis == 0 { p.x - centre.x } else { p.z - centre.z };
            // Seen from the front (from +Z) the figure's left (+X) is on the picture's right; from
            // its right side, its forward (+Z) is on the picture's right.
            origin + Vec2::new(a, -(p.y - lo.y)) * scale
        };
        for (a, b, c) in bones {
            canvas.line(to_px(*a), to_px(*b), *c, 3.0);
        }
    }
}

/// Our skeleton and the rig in the same stride, each in front and side view.
fn draw_stride(retargeter: &Retargeter, title: &str) -> RgbImage {
    let (w, h) = (960u32, 560u32);
    let mut img = RgbImage::from_pixel(w, h, image::Rgb([248, 248, 244]));
    let mut canvas = Canvas::new(&mut img);
    canvas.text(12, 10, title, INK, 2);
    let pose = stride();
    let top = 40i64;
    let panel = |i: i64| Rect { x: i * (w as i64 / 2), y: top, w: w as i64 / 2, h: h as i64 - top };
    draw_figure(&mut canvas, panel(0), &canonical_bones(&pose), "ours: front, side");
    draw_figure(&mut canvas, panel(1), &rig_bones(retargeter, &pose), "the rig: front, side");
    img
}
