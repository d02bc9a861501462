//! Contact sheets: one PNG per clip, so a person can check synthesized motions by eye.
//!
//! A sheet shows a header (name, source, length, object, grasp events), a row of evenly spaced
//! poses seen from the side, the same poses seen from the top, and (by default) a top view of the
//! whole clip's pelvis and object paths; below them a timeline of the per-frame labels with the
//! sampled frames and the grasp/release frames marked, and a legend.
//!
//! - **Side view**: each pose in profile, facing right (the view axis follows the pelvis heading of
//!   that pose, so limbs are always readable; turning shows in the top views). The character's
//!   right side is near; bones on the far side are drawn paler. Floor line at y = 0, faint lines
//!   every 0.5 m of height.
//! - **Top view**: world-aligned, +X right, +Z down (a true view from above, not mirrored), centred
//!   on the pelvis, with a faint world grid every 0.5 m so that travel shows between panels.
//! - Bones are coloured by body part (left arm blue, right arm red, left leg teal, right leg orange,
//!   spine grey, fingers pale blue / pink); the head is a ring, the object track a box outline.
//! - Fingers are a few pixels at body scale, so each side panel has an inset at hand scale of the
//!   hand that matters (the grasping hand around a grasp, else the right hand), seen from its thumb
//!   side and a little from the back: a closing grasp curls the fingers downwards.
//! - Each pose's frame number and label are written above it (a built-in 5 x 7 bitmap font) on a
//!   strip of the label's colour.

use std::path::{Path, PathBuf};

use bevy::math::{Quat, Vec2, Vec3};
use image::{Rgb, RgbImage};

use crate::raster::{Canvas, Color, Rect, text_width};

use super::{ClipSource, CorpusClip, GraspEvent};
use crate::motion::ActionLabel;
use crate::motion::ObjectTrack;
use crate::skeleton::{FINGERTIP_LENGTHS, HEAD, Hand, JOINT_COUNT, PARENTS, PELVIS, Pose, Skeleton};

/// Why contact sheets could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PreviewError {
    /// The output folder could not be created.
    #[error("{path}: {source}")]
    Io {
        /// The output folder.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A sheet's PNG could not be written.
    #[error("{path}: {source}")]
    Image {
        /// The PNG file.
        path: PathBuf,
        /// The encoding or write error.
        source: image::ImageError,
    },
}

/// How a contact sheet looks.
#[derive(Clone, Debug, PartialEq)]
pub struct SheetOptions {
    /// Poses per row, evenly spaced over the clip, first and last frame included (1-32).
    pub poses: usize,
    /// Scale of the pose panels (20-400); a panel is 1.9 m wide, the side view 2.3 m tall.
    pub pixels_per_metre: f32,
    /// A magnified view of one hand in each side panel.
    pub hand_inset: bool,
    /// A top view of the whole clip's pelvis and object paths beside the rows.
    pub trajectory: bool,
}

impl Default for SheetOptions {
    fn default() -> Self {
        Self { poses: 8, pixels_per_metre: 100.0, hand_inset: true, trajectory: true }
    }
}

const BACKGROUND: Color = [246, 245, 241];
const PANEL: Color = [255, 255, 255];
const BORDER: Color = [190, 188, 180];
const INK: Color = [30, 30, 30];
const FAINT: Color = [228, 228, 226];
const FLOOR_LINE: Color = [120, 108, 90];
const FLOOR_FILL: Color = [236, 231, 222];
const OBJECT: Color = [200, 0, 160];
const SEAT: Color = [196, 160, 110];

/// Body parts and their colours.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Part {
    Spine,
    LeftArm,
    RightArm,
    LeftLeg,
    RightLeg,
    LeftFingers,
    RightFingers,
}

impl Part {
    const ALL: [Part; 7] = [
        Part::LeftArm,
        Part::RightArm,
        Part::LeftLeg,
        Part::RightLeg,
        Part::Spine,
        Part::LeftFingers,
        Part::RightFingers,
    ];

    fn of(joint: usize) -> Part {
        use crate::skeleton::*;
        match joint {
            LEFT_HIP | LEFT_KNEE | LEFT_ANKLE | LEFT_FOOT => Part::LeftLeg,
            RIGHT_HIP | RIGHT_KNEE | RIGHT_ANKLE | RIGHT_FOOT => Part::RightLeg,
            LEFT_COLLAR | LEFT_SHOULDER | LEFT_ELBOW | LEFT_WRIST => Part::LeftArm,
            RIGHT_COLLAR | RIGHT_SHOULDER | RIGHT_ELBOW | RIGHT_WRIST => Part::RightArm,
            j if Hand::Left.fingers().contains(&j) => Part::LeftFingers,
            j if Hand::Right.fingers().contains(&j) => Part::RightFingers,
            _ => Part::Spine,
        }
    }

    fn color(self) -> Color {
        match self {
            Part::Spine => [80, 80, 80],
            Part::LeftArm => [30, 90, 220],
            Part::RightArm => [215, 35, 35],
            Part::LeftLeg => [0, 150, 150],
            Part::RightLeg => [235, 130, 0],
            Part::LeftFingers => [95, 160, 255],
            Part::RightFingers => [250, 105, 140],
        }
    }

    fn name(self) -> &'static str {
        match self {
            Part::Spine => "SPINE, HEAD",
            Part::LeftArm => "LEFT ARM",
            Part::RightArm => "RIGHT ARM",
            Part::LeftLeg => "LEFT LEG",
            Part::RightLeg => "RIGHT LEG",
            Part::LeftFingers => "LEFT FINGERS",
            Part::RightFingers => "RIGHT FINGERS",
        }
    }
}

/// The colour of a label on strips, the timeline and the trajectory.
pub fn label_color(label: ActionLabel) -> [u8; 3] {
    match label {
        ActionLabel::Walk => [31, 119, 180],
        ActionLabel::Turn => [23, 190, 207],
        ActionLabel::Reach => [255, 127, 14],
        ActionLabel::Grasp => [214, 39, 40],
        ActionLabel::Carry => [148, 103, 189],
        ActionLabel::Place => [140, 86, 75],
        ActionLabel::SitDown => [227, 119, 194],
        ActionLabel::Sit => [188, 189, 34],
        ActionLabel::StandUp => [44, 160, 44],
        ActionLabel::Idle => [127, 127, 127],
    }
}

const UNLABELLED: Color = [0, 0, 0];

fn mix(a: Color, b: Color, t: f32) -> Color {
    let t = t.clamp(0.0, 1.0);
    [0, 1, 2].map(|i| (a[i] as f32 + (b[i] as f32 - a[i] as f32) * t).round() as u8)
}

/// Black or white, whichever reads better on `c`.
fn ink_on(c: Color) -> Color {
    let luma = 0.299 * c[0] as f32 + 0.587 * c[1] as f32 + 0.114 * c[2] as f32;
    if luma > 150.0 { INK } else { [255, 255, 255] }
}

// ---------------------------------------------------------------------------------------------
// Drawing

// ---------------------------------------------------------------------------------------------
// Poses

/// One sampled frame in world space.
struct Posed {
    frame: usize,
    label: Option<ActionLabel>,
    positions: Vec<Vec3>,
    rotations: Vec<Quat>,
    /// The tips of the ten fingers (left hand first), past their last joints.
    tips: Vec<(usize, Vec3)>,
    /// Centre of the head ring.
    head_centre: Vec3,
    /// Pelvis heading on the floor (unit, x z).
    heading: Vec3,
    object: Option<[Vec3; 8]>,
    /// The hand holding the object in this frame, if any.
    holding: Option<Hand>,
    /// The hand the inset shows.
    focus: Hand,
    /// The clip's seat height, drawn as a line in the side view.
    seat_height: Option<f32>,
}

/// How many frames a clip really has: roots and rotations must both be there.
fn usable_frames(clip: &CorpusClip) -> usize {
    clip.clip.root_translations.len().min(clip.clip.local_rotations.len() / JOINT_COUNT)
}

/// `count` evenly spaced frames of `n`, first and last included, without repeats.
fn sample_frames(n: usize, count: usize) -> Vec<usize> {
    if n == 0 {
        return Vec::new();
    }
    let count = count.clamp(1, 32).min(n);
    if count == 1 {
        return vec![0];
    }
    let mut out: Vec<usize> =
        (0..count).map(|i| ((i * (n - 1)) as f64 / (count - 1) as f64).round() as usize).collect();
    out.dedup();
    out
}

fn object_corners(track: &ObjectTrack, f: usize) -> Option<[Vec3; 8]> {
    let (p, r) = (*track.positions.get(f)?, *track.rotations.get(f)?);
    let s = track.size;
    if !(p.is_finite() && r.is_finite() && s.is_finite()) {
        return None;
    }
    let r = r.normalize();
    let h = Vec3::new(s.x * 0.5, s.y, s.z * 0.5);
    Some([0, 1, 2, 3, 4, 5, 6, 7].map(|k| {
        let local = Vec3::new(
            if k & 1 == 0 { -h.x } else { h.x },
            if k & 2 == 0 { 0.0 } else { h.y },
            if k & 4 == 0 { -h.z } else { h.z },
        );
        p + r * local
    }))
}

/// The 12 edges of a box from [`object_corners`].
const BOX_EDGES: [(usize, usize); 12] =
    [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7)];

fn holding_at(grasps: &[GraspEvent], f: usize) -> Option<Hand> {
    grasps.iter().find(|g| (g.grasp_frame..g.release_frame).contains(&f)).map(|g| g.hand)
}

/// The hand the inset shows at frame `f`: the hand of the nearest grasp event (within a second
/// before contact to half a second after release), else the first grasping hand, else the right.
fn focus_hand(grasps: &[GraspEvent], f: usize) -> Hand {
    grasps
        .iter()
        .find(|g| f + 30 >= g.grasp_frame && f < g.release_frame + 15)
        .or(grasps.first())
        .map_or(Hand::Right, |g| g.hand)
}

fn pose_at(clip: &CorpusClip, skeleton: &Skeleton, f: usize) -> Posed {
    let c = &clip.clip;
    let pose = Pose {
        root_translation: c.root_translations[f],
        local_rotations: c.local_rotations[f * JOINT_COUNT..(f + 1) * JOINT_COUNT].to_vec(),
    };
    let world = skeleton.forward_kinematics(&pose);
    let mut tips = Vec::with_capacity(10);
    for hand in Hand::BOTH {
        for finger in 0..5 {
            let j = hand.fingers().start + finger * 3 + 2;
            let dir = skeleton.offsets[j].normalize_or_zero();
            tips.push((j, world.positions[j] + world.rotations[j] * (dir * FINGERTIP_LENGTHS[finger])));
        }
    }
    let head_centre = world.positions[HEAD] + world.rotations[HEAD] * Vec3::new(0.0, 0.09, 0.0);
    let forward = world.rotations[PELVIS] * Vec3::Z;
    let heading = Vec3::new(forward.x, 0.0, forward.z).try_normalize().unwrap_or(Vec3::Z);
    Posed {
        frame: f,
        label: c.labels.get(f).copied(),
        positions: world.positions,
        rotations: world.rotations,
        tips,
        head_centre,
        heading,
        object: clip.object.as_ref().and_then(|t| object_corners(t, f)),
        holding: holding_at(&clip.grasps, f),
        focus: focus_hand(&clip.grasps, f),
        seat_height: clip.seat_height,
    }
}

/// A segment to draw: its ends on screen, a sort key (drawn in ascending order), colour and width.
struct Stroke {
    a: Vec2,
    b: Vec2,
    key: f32,
    color: Color,
    width: f32,
}

/// The body's bones (and fingertips) as 3D segments with their parts.
fn bones(p: &Posed) -> Vec<(Vec3, Vec3, Part)> {
    let mut out = Vec::with_capacity(JOINT_COUNT + 10);
    for (j, parent) in PARENTS.iter().enumerate() {
        if let Some(parent) = parent {
            out.push((p.positions[*parent], p.positions[j], Part::of(j)));
        }
    }
    for (j, tip) in &p.tips {
        out.push((p.positions[*j], *tip, Part::of(*j)));
    }
    out
}

fn draw_strokes(canvas: &mut Canvas, mut strokes: Vec<Stroke>) {
    strokes.sort_by(|a, b| a.key.total_cmp(&b.key));
    for s in strokes {
        canvas.line(s.a, s.b, s.color, s.width);
    }
}

/// Scale of the drawing (px per metre) and line widths that go with it.
#[derive(Clone, Copy)]
struct Scale {
    ppm: f32,
    body: f32,
    finger: f32,
}

/// Vertical extent of the side view: from below the floor to above a raised hand (metres).
const SIDE_BOTTOM: f32 = -0.15;
const SIDE_TOP: f32 = 2.15;
const PANEL_WIDTH_M: f32 = 1.9;

fn draw_side(canvas: &mut Canvas, rect: Rect, p: &Posed, scale: Scale, opts: &SheetOptions) {
    let s = scale.ppm;
    canvas.fill(rect, PANEL);
    let floor_y = rect.y as f32 + SIDE_TOP * s;
    let cx = rect.centre().x;
    // Height lines every 0.5 m, the floor below y = 0.
    for k in 1..=4 {
        let y = (floor_y - k as f32 * 0.5 * s).round() as i64;
        canvas.fill(Rect { x: rect.x, y, w: rect.w, h: 1 }, FAINT);
        if k % 2 == 0 {
            canvas.text(rect.x + 3, y + 2, &format!("{}M", k / 2), BORDER, 1);
        }
    }
    if let Some(seat) = p.seat_height.filter(|h| h.is_finite() && *h > 0.0 && *h < SIDE_TOP) {
        let y = (floor_y - seat * s).round() as i64;
        canvas.fill(Rect { x: rect.x, y, w: rect.w, h: 2 }, SEAT);
        canvas.text(rect.x + 3, y - 9, "SEAT", SEAT, 1);
    }
    let fy = floor_y.round() as i64;
    canvas.fill(Rect { x: rect.x, y: fy, w: rect.w, h: rect.y + rect.h - fy }, FLOOR_FILL);
    canvas.fill(Rect { x: rect.x, y: fy, w: rect.w, h: 2 }, FLOOR_LINE);
    let pelvis = p.positions[PELVIS];
    let (u, left) = (p.heading, Vec3::Y.cross(p.heading));
    let project = |q: Vec3| Vec2::new(cx + (q - pelvis).dot(u) * s, floor_y - q.y * s);
    // The camera is on the character's right: the left side is far (drawn first, paler).
    let depth = |q: Vec3| (q - pelvis).dot(left);
    let mut strokes: Vec<Stroke> = bones(p)
        .into_iter()
        .map(|(a, b, part)| {
            let d = depth((a + b) * 0.5);
            let pale = (d / 0.2).clamp(0.0, 1.0) * 0.55;
            let finger = matches!(part, Part::LeftFingers | Part::RightFingers);
            Stroke {
                a: project(a),
                b: project(b),
                key: -d,
                color: mix(part.color(), PANEL, pale),
                width: if finger { scale.finger } else { scale.body },
            }
        })
        .collect();
    if let Some(corners) = &p.object {
        for (i, j) in BOX_EDGES {
            let (a, b) = (corners[i], corners[j]);
            strokes.push(Stroke {
                a: project(a),
                b: project(b),
                key: -depth((a + b) * 0.5),
                color: OBJECT,
                width: 1.5,
            });
        }
    }
    draw_strokes(canvas, strokes);
    canvas.ring(project(p.head_centre), 0.1 * s, scale.body * 0.8, Part::Spine.color());
    if let Some(hand) = p.holding {
        let text = match hand {
            Hand::Left => "HOLD L",
            Hand::Right => "HOLD R",
        };
        canvas.text(rect.x + 3, fy + 5, text, OBJECT, 1);
    }
    if opts.hand_inset {
        let side = ((0.8 * s).round() as i64).clamp(40, 240);
        let inset = Rect { x: rect.x + rect.w - side - 3, y: rect.y + 3, w: side, h: side };
        draw_hand_inset(canvas, inset, p);
    }
}

/// The focus hand at hand scale, seen from its thumb side and a little from the back.
fn draw_hand_inset(canvas: &mut Canvas, rect: Rect, p: &Posed) {
    let mut c = canvas.within(rect);
    c.fill(rect, [250, 250, 250]);
    c.outline(rect, BORDER);
    let hand = p.focus;
    let wrist = hand.wrist();
    let joints: Vec<usize> = std::iter::once(wrist).chain(hand.fingers()).collect();
    let centre = joints.iter().map(|j| p.positions[*j]).sum::<Vec3>() / joints.len() as f32;
    let r = p.rotations[wrist].normalize();
    let toward_viewer = r * Vec3::new(0.0, 0.5, 1.0).normalize();
    let up = r * Vec3::new(0.0, 1.0, -0.5).normalize();
    let right = up.cross(toward_viewer);
    let s = rect.w as f32 / 0.24;
    let mid = rect.centre();
    let project = |q: Vec3| mid + Vec2::new((q - centre).dot(right), -(q - centre).dot(up)) * s;
    let base = Part::of(hand.fingers().start).color();
    let mut strokes = Vec::new();
    for finger in 0..5 {
        // Thumb darkest, pinky lightest, so the fingers can be told apart.
        let color = mix(base, INK, 0.45 - finger as f32 * 0.1);
        let first = hand.fingers().start + finger * 3;
        let mut chain = vec![p.positions[wrist]];
        chain.extend((first..first + 3).map(|j| p.positions[j]));
        chain.push(p.tips.iter().find(|(j, _)| *j == first + 2).map_or(p.positions[first + 2], |t| t.1));
        for pair in chain.windows(2) {
            let key = ((pair[0] + pair[1]) * 0.5 - centre).dot(toward_viewer);
            strokes.push(Stroke { a: project(pair[0]), b: project(pair[1]), key, color, width: 2.0 });
        }
    }
    // The forearm, for orientation.
    let elbow = crate::skeleton::PARENTS[wrist].unwrap_or(wrist);
    strokes.push(Stroke {
        a: project(p.positions[elbow]),
        b: project(p.positions[wrist]),
        key: -1.0,
        color: mix(Part::of(wrist).color(), PANEL, 0.3),
        width: 3.0,
    });
    if let Some(corners) = &p.object {
        for (i, j) in BOX_EDGES {
            let key = ((corners[i] + corners[j]) * 0.5 - centre).dot(toward_viewer);
            strokes.push(Stroke { a: project(corners[i]), b: project(corners[j]), key, color: OBJECT, width: 1.0 });
        }
    }
    draw_strokes(&mut c, strokes);
    let name = match hand {
        Hand::Left => "L HAND",
        Hand::Right => "R HAND",
    };
    c.text(rect.x + 3, rect.y + 3, name, INK, 1);
}

fn draw_top(canvas: &mut Canvas, rect: Rect, p: &Posed, scale: Scale) {
    let s = scale.ppm;
    canvas.fill(rect, PANEL);
    let pelvis = p.positions[PELVIS];
    let centre = rect.centre();
    let project = |q: Vec3| centre + Vec2::new(q.x - pelvis.x, q.z - pelvis.z) * s;
    // A world grid every 0.5 m, so that travel shows from panel to panel.
    let half = Vec2::new(rect.w as f32, rect.h as f32) * 0.5 / s;
    let (x0, x1) = (((pelvis.x - half.x) / 0.5).floor() as i64, ((pelvis.x + half.x) / 0.5).ceil() as i64);
    let (z0, z1) = (((pelvis.z - half.y) / 0.5).floor() as i64, ((pelvis.z + half.y) / 0.5).ceil() as i64);
    if x1 - x0 < 200 && z1 - z0 < 200 {
        for k in x0..=x1 {
            let x = project(Vec3::new(k as f32 * 0.5, 0.0, 0.0)).x.round() as i64;
            canvas.fill(Rect { x, y: rect.y, w: 1, h: rect.h }, FAINT);
        }
        for k in z0..=z1 {
            let y = project(Vec3::new(0.0, 0.0, k as f32 * 0.5)).y.round() as i64;
            canvas.fill(Rect { x: rect.x, y, w: rect.w, h: 1 }, FAINT);
        }
    }
    // Low things first, so the arms and head lie over the legs.
    let mut strokes: Vec<Stroke> = bones(p)
        .into_iter()
        .map(|(a, b, part)| {
            let finger = matches!(part, Part::LeftFingers | Part::RightFingers);
            Stroke {
                a: project(a),
                b: project(b),
                key: (a.y + b.y) * 0.5,
                color: part.color(),
                width: if finger { scale.finger } else { scale.body },
            }
        })
        .collect();
    if let Some(corners) = &p.object {
        for (i, j) in BOX_EDGES {
            strokes.push(Stroke {
                a: project(corners[i]),
                b: project(corners[j]),
                key: (corners[i].y + corners[j].y) * 0.5,
                color: OBJECT,
                width: 1.5,
            });
        }
    }
    draw_strokes(canvas, strokes);
    let head = project(p.head_centre);
    canvas.ring(head, 0.1 * s, scale.body * 0.8, Part::Spine.color());
    // A nose: which way the pelvis faces.
    canvas.line(head, head + Vec2::new(p.heading.x, p.heading.z) * 0.16 * s, Part::Spine.color(), scale.body * 0.8);
}

// ---------------------------------------------------------------------------------------------
// The sheet

struct Layout {
    width: i64,
    height: i64,
    header: Rect,
    strips: Vec<Rect>,
    sides: Vec<Rect>,
    tops: Vec<Rect>,
    overview: Option<Rect>,
    timeline: Rect,
    legend: Rect,
}

const MARGIN: i64 = 10;
const GAP: i64 = 6;
const HEADER_H: i64 = 34;
const STRIP_H: i64 = 18;
const TIMELINE_H: i64 = 34;
const LEGEND_H: i64 = 52;

fn layout(poses: usize, opts: &SheetOptions) -> Layout {
    let s = opts.pixels_per_metre;
    let pw = (PANEL_WIDTH_M * s).round() as i64;
    let sh = ((SIDE_TOP - SIDE_BOTTOM) * s).round() as i64;
    let th = pw;
    let n = poses.max(1) as i64;
    let strips_w = n * pw + (n - 1) * GAP;
    let block_y = MARGIN + HEADER_H;
    let block_h = STRIP_H + sh + GAP + th;
    let overview_w = if opts.trajectory { block_h.min(3 * pw) } else { 0 };
    let content_w = strips_w + if opts.trajectory { 2 * GAP + overview_w } else { 0 };
    let width = (2 * MARGIN + content_w).max(980);
    let mut strips = Vec::new();
    let mut sides = Vec::new();
    let mut tops = Vec::new();
    for i in 0..poses as i64 {
        let x = MARGIN + i * (pw + GAP);
        strips.push(Rect { x, y: block_y, w: pw, h: STRIP_H });
        sides.push(Rect { x, y: block_y + STRIP_H, w: pw, h: sh });
        tops.push(Rect { x, y: block_y + STRIP_H + sh + GAP, w: pw, h: th });
    }
    let overview =
        opts.trajectory.then(|| Rect { x: MARGIN + strips_w + 2 * GAP, y: block_y, w: overview_w, h: block_h });
    let timeline = Rect { x: MARGIN, y: block_y + block_h + GAP + 4, w: strips_w.max(400), h: TIMELINE_H };
    let legend = Rect { x: MARGIN, y: timeline.y + TIMELINE_H + GAP, w: width - 2 * MARGIN, h: LEGEND_H };
    let height = legend.y + LEGEND_H + MARGIN;
    Layout {
        width,
        height,
        header: Rect { x: MARGIN, y: MARGIN, w: width - 2 * MARGIN, h: HEADER_H - 6 },
        strips,
        sides,
        tops,
        overview,
        timeline,
        legend,
    }
}

/// Widest sheet (pixels): the scale shrinks to fit many poses.
const MAX_WIDTH: f32 = 12_000.0;

fn clamp_options(opts: &SheetOptions) -> SheetOptions {
    let poses = opts.poses.clamp(1, 32);
    let ppm = if opts.pixels_per_metre.is_finite() { opts.pixels_per_metre.clamp(20.0, 400.0) } else { 100.0 };
    let fit = MAX_WIDTH / (poses as f32 * (PANEL_WIDTH_M + 0.1) + 2.5);
    SheetOptions { poses, pixels_per_metre: ppm.min(fit.max(20.0)), ..opts.clone() }
}

fn source_name(s: ClipSource) -> &'static str {
    match s {
        ClipSource::Real => "REAL",
        ClipSource::Synthetic => "SYNTHETIC",
    }
}

/// Renders one clip's contact sheet (see the [module docs](self)). Never fails: a clip without
/// usable frames gets a sheet that says so; non-finite values are left out of the drawing.
pub fn render_contact_sheet(clip: &CorpusClip, opts: &SheetOptions) -> RgbImage {
    let opts = clamp_options(opts);
    let n = usable_frames(clip);
    let frames = sample_frames(n, opts.poses);
    let l = layout(frames.len(), &opts);
    let mut img = RgbImage::from_pixel(l.width as u32, l.height as u32, Rgb(BACKGROUND));
    let mut canvas = Canvas::new(&mut img);
    // Header.
    let mut header = clip.clip.name.clone();
    if header.is_empty() {
        header = "(UNNAMED CLIP)".into();
    }
    let x = l.header.x + canvas.text(l.header.x, l.header.y, &header, INK, 2) + 18;
    let mut facts = format!(
        "{}   {} FRAMES  {:.1} S AT {} FPS",
        source_name(clip.source),
        clip.clip.frame_count(),
        clip.clip.duration_s(),
        clip.clip.fps
    );
    if let Some(t) = &clip.object {
        facts +=
            &format!("   OBJECT {} {:.0}X{:.0}X{:.0} CM", t.kind, t.size.x * 100.0, t.size.y * 100.0, t.size.z * 100.0);
    }
    for g in &clip.grasps {
        let hand = if g.hand == Hand::Left { "L" } else { "R" };
        facts += &format!("   GRASP {hand} {}-{}", g.grasp_frame, g.release_frame);
    }
    if let Some(h) = clip.seat_height {
        facts += &format!("   SEAT {h:.2} M");
    }
    canvas.text(x, l.header.y + 4, &facts, INK, 1);
    if n != clip.clip.frame_count() || n == 0 {
        let note = format!("ONLY {n} USABLE FRAMES (ROOTS AND ROTATIONS DISAGREE OR ARE MISSING)");
        canvas.text(x, l.header.y + 15, &note, [200, 0, 0], 1);
    }
    let skeleton = Skeleton::canonical();
    let s = opts.pixels_per_metre;
    let scale = Scale { ppm: s, body: (s * 0.03).clamp(1.0, 8.0), finger: (s * 0.008).clamp(1.0, 3.0) };
    let posed: Vec<Posed> = frames.iter().map(|&f| pose_at(clip, &skeleton, f)).collect();
    for (k, p) in posed.iter().enumerate() {
        let strip = l.strips[k];
        let color = p.label.map_or(UNLABELLED, label_color);
        canvas.fill(strip, color);
        let name = p.label.map_or("NO LABEL", |l| l.name());
        let text = format!("{} F{} {}", k + 1, p.frame, name);
        // Scale 2 when it fits, else the small font.
        let big = text_width(&text, 2) <= strip.w - 6;
        let (scale_t, dy) = if big { (2, 2) } else { (1, 5) };
        canvas.within(strip).text(strip.x + 3, strip.y + dy, &text, ink_on(color), scale_t);
        let mut side = canvas.within(l.sides[k]);
        draw_side(&mut side, l.sides[k], p, scale, &opts);
        side.outline(l.sides[k], BORDER);
        let mut top = canvas.within(l.tops[k]);
        draw_top(&mut top, l.tops[k], p, scale);
        top.outline(l.tops[k], BORDER);
    }
    if let Some(rect) = l.overview {
        let mut c = canvas.within(rect);
        draw_overview(&mut c, rect, clip, n, &posed);
        c.outline(rect, BORDER);
    }
    draw_timeline(&mut canvas, l.timeline, clip, n, &frames);
    draw_legend(&mut canvas, l.legend, &opts);
    img
}

/// The whole clip from above: pelvis path coloured by label, the sampled poses numbered, the
/// object's path and its box where it is grasped and released.
fn draw_overview(canvas: &mut Canvas, rect: Rect, clip: &CorpusClip, n: usize, posed: &[Posed]) {
    canvas.fill(rect, PANEL);
    canvas.text(rect.x + 4, rect.y + 4, "WHOLE CLIP FROM ABOVE (+X RIGHT, +Z DOWN)", INK, 1);
    let roots: Vec<Vec3> = clip.clip.root_translations[..n].to_vec();
    let mut points: Vec<Vec2> = roots.iter().filter(|p| p.is_finite()).map(|p| Vec2::new(p.x, p.z)).collect();
    if let Some(t) = &clip.object {
        points.extend(t.positions.iter().filter(|p| p.is_finite()).map(|p| Vec2::new(p.x, p.z)));
    }
    if points.is_empty() {
        canvas.text(rect.x + 4, rect.y + 20, "NO FRAMES", [200, 0, 0], 2);
        return;
    }
    let (lo, hi) = points
        .iter()
        .fold((Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY)), |(lo, hi), p| (lo.min(*p), hi.max(*p)));
    let extent = (hi - lo).max(Vec2::splat(1.5)) + Vec2::splat(1.0);
    let inner = Vec2::new(rect.w as f32 - 16.0, rect.h as f32 - 40.0);
    let s = (inner.x / extent.x).min(inner.y / extent.y).clamp(1e-3, 400.0);
    let mid = (lo + hi) * 0.5;
    let centre = rect.centre() + Vec2::new(0.0, 8.0);
    let project = |x: f32, z: f32| centre + (Vec2::new(x, z) - mid) * s;
    // Metre grid.
    let (gx0, gx1) = ((mid.x - extent.x).floor() as i64, (mid.x + extent.x).ceil() as i64);
    let (gz0, gz1) = ((mid.y - extent.y).floor() as i64, (mid.y + extent.y).ceil() as i64);
    if gx1 - gx0 < 400 && gz1 - gz0 < 400 {
        for k in gx0..=gx1 {
            let x = project(k as f32, 0.0).x.round() as i64;
            canvas.fill(Rect { x, y: rect.y + 16, w: 1, h: rect.h - 16 }, FAINT);
        }
        for k in gz0..=gz1 {
            let y = project(0.0, k as f32).y.round() as i64;
            if y > rect.y + 16 {
                canvas.fill(Rect { x: rect.x, y, w: rect.w, h: 1 }, FAINT);
            }
        }
    }
    if let Some(t) = &clip.object {
        for pair in t.positions.windows(2) {
            canvas.line(project(pair[0].x, pair[0].z), project(pair[1].x, pair[1].z), OBJECT, 1.0);
        }
        let mut marks: Vec<usize> = vec![0];
        marks.extend(clip.grasps.iter().flat_map(|g| [g.grasp_frame, g.release_frame]));
        for f in marks {
            if let Some(c) = object_corners(t, f) {
                for (i, j) in [(0, 1), (1, 5), (5, 4), (4, 0)] {
                    canvas.line(project(c[i].x, c[i].z), project(c[j].x, c[j].z), OBJECT, 1.5);
                }
            }
        }
    }
    // Heading ticks under the path: they show where the pelvis faces away from the way it goes.
    for p in posed {
        let at = project(p.positions[PELVIS].x, p.positions[PELVIS].z);
        canvas.line(at, at + Vec2::new(p.heading.x, p.heading.z) * (0.25 * s).clamp(8.0, 16.0), INK, 1.5);
    }
    for f in 1..n {
        let (a, b) = (roots[f - 1], roots[f]);
        let color = clip.clip.labels.get(f).map_or(UNLABELLED, |l| label_color(*l));
        canvas.line(project(a.x, a.z), project(b.x, b.z), color, 2.5);
    }
    for (k, p) in posed.iter().enumerate() {
        let at = project(p.positions[PELVIS].x, p.positions[PELVIS].z);
        canvas.disc(at, 3.5, INK);
        canvas.text(at.x as i64 + 5, at.y as i64 + 4, &(k + 1).to_string(), INK, 1);
    }
    // Scale bar: one metre.
    let bar = Vec2::new(rect.x as f32 + 8.0, (rect.y + rect.h) as f32 - 10.0);
    canvas.line(bar, bar + Vec2::new(s, 0.0), INK, 2.0);
    canvas.text(bar.x as i64 + s as i64 + 5, bar.y as i64 - 3, "1 M", INK, 1);
}

/// The per-frame labels as a coloured bar, the sampled frames and grasp/release frames marked.
fn draw_timeline(canvas: &mut Canvas, rect: Rect, clip: &CorpusClip, n: usize, frames: &[usize]) {
    let title = "LABELS PER FRAME";
    canvas.text(rect.x, rect.y, title, INK, 1);
    let bar = Rect { x: rect.x, y: rect.y + 10, w: rect.w, h: 12 };
    canvas.fill(bar, FAINT);
    if n == 0 {
        return;
    }
    let x_of = |f: f32| bar.x as f32 + f / n as f32 * bar.w as f32;
    for f in 0..n {
        let color = clip.clip.labels.get(f).map_or(UNLABELLED, |l| label_color(*l));
        let (x0, x1) = (x_of(f as f32).floor() as i64, x_of(f as f32 + 1.0).ceil() as i64);
        canvas.fill(Rect { x: x0, y: bar.y, w: (x1 - x0).max(1), h: bar.h }, color);
    }
    for (k, &f) in frames.iter().enumerate() {
        let x = x_of(f as f32 + 0.5).round() as i64;
        canvas.fill(Rect { x, y: bar.y - 3, w: 1, h: bar.h + 6 }, INK);
        canvas.text(x - text_width(&(k + 1).to_string(), 1) / 2, bar.y + bar.h + 4, &(k + 1).to_string(), INK, 1);
    }
    for g in &clip.grasps {
        for (f, mark) in [(g.grasp_frame, "G"), (g.release_frame, "R")] {
            if f <= n {
                let x = x_of(f as f32).round() as i64;
                canvas.fill(Rect { x: x - 1, y: bar.y, w: 3, h: bar.h }, OBJECT);
                canvas.text(x + 3, bar.y - 9, mark, OBJECT, 1);
            }
        }
    }
    let end = format!("{n} FRAMES");
    canvas.text(bar.x + bar.w - text_width(&end, 1), rect.y, &end, INK, 1);
}

fn draw_legend(canvas: &mut Canvas, rect: Rect, opts: &SheetOptions) {
    let mut x = rect.x;
    let y = rect.y;
    for label in ActionLabel::ALL {
        canvas.fill(Rect { x, y, w: 10, h: 9 }, label_color(label));
        x += 14 + canvas.text(x + 14, y + 1, label.name(), INK, 1) + 12;
    }
    x += 10;
    canvas.fill(Rect { x, y, w: 10, h: 9 }, OBJECT);
    x += 14 + canvas.text(x + 14, y + 1, "OBJECT, G = GRASP, R = RELEASE", INK, 1) + 12;
    let _ = x;
    let mut x = rect.x;
    let y = rect.y + 16;
    for part in Part::ALL {
        canvas.fill(Rect { x, y: y + 3, w: 12, h: 3 }, part.color());
        x += 16 + canvas.text(x + 16, y + 1, part.name(), INK, 1) + 12;
    }
    let views = if opts.hand_inset {
        "SIDE: EACH POSE IN PROFILE FACING RIGHT, RIGHT SIDE NEAR, FAR SIDE PALE; INSET: HAND FROM THE THUMB SIDE, \
         THUMB DARKEST"
    } else {
        "SIDE: EACH POSE IN PROFILE FACING RIGHT, RIGHT SIDE NEAR, FAR SIDE PALE"
    };
    canvas.text(rect.x, rect.y + 32, views, INK, 1);
    canvas.text(rect.x, rect.y + 42, "TOP: WORLD +X RIGHT, +Z DOWN, GRID 0.5 M, NOSE = PELVIS HEADING", INK, 1);
}

/// A file name from a clip name: letters, digits, `-` and `_` only, at most 60 characters.
fn file_stem(name: &str) -> String {
    let stem: String = name
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' })
        .take(60)
        .collect();
    if stem.is_empty() { "clip".into() } else { stem }
}

/// Writes the contact sheets of the first `max` clips into `out_dir` (created if needed) as
/// `NNNN_NAME.png`, with the default [`SheetOptions`]. Returns the files written, in clip order.
pub fn write_contact_sheets(clips: &[CorpusClip], out_dir: &Path, max: usize) -> Result<Vec<PathBuf>, PreviewError> {
    write_contact_sheets_with(clips, out_dir, max, &SheetOptions::default())
}

/// [`write_contact_sheets`] with chosen options.
pub fn write_contact_sheets_with(
    clips: &[CorpusClip],
    out_dir: &Path,
    max: usize,
    opts: &SheetOptions,
) -> Result<Vec<PathBuf>, PreviewError> {
    std::fs::create_dir_all(out_dir).map_err(|source| PreviewError::Io { path: out_dir.to_path_buf(), source })?;
    let mut written = Vec::new();
    for (i, clip) in clips.iter().take(max).enumerate() {
        let path = out_dir.join(format!("{i:04}_{}.png", file_stem(&clip.clip.name)));
        render_contact_sheet(clip, opts)
            .save_with_format(&path, image::ImageFormat::Png)
            .map_err(|source| PreviewError::Image { path: path.clone(), source })?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::MotionClip;

    /// The rest pose walking forward (+Z) at 1 m/s for two seconds, labelled walk then reach, with
    /// a bottle-sized box carried at the right hand from frame 30 to 50.
    fn synthetic_clip(frames: usize) -> CorpusClip {
        let skeleton = Skeleton::canonical();
        let poses: Vec<Pose> = (0..frames)
            .map(|f| {
                let mut p = Pose::rest(&skeleton);
                p.root_translation += Vec3::new(0.0, 0.0, f as f32 / 30.0);
                p
            })
            .collect();
        let mut clip = MotionClip::from_poses("rest walk / test", &poses, ActionLabel::Walk);
        for l in clip.labels.iter_mut().skip(frames / 2) {
            *l = ActionLabel::Reach;
        }
        let mut c = CorpusClip::synthetic(clip);
        c.object = Some(ObjectTrack {
            kind: "bottle".into(),
            size: Vec3::new(0.07, 0.25, 0.07),
            positions: (0..frames).map(|f| Vec3::new(-0.3, 0.9, 0.4 + f as f32 / 30.0)).collect(),
            rotations: vec![Quat::IDENTITY; frames],
        });
        c.grasps = vec![GraspEvent { hand: Hand::Right, grasp_frame: 30, release_frame: 50 }];
        c
    }

    fn pixels(img: &RgbImage, r: Rect, color: Color) -> Vec<(i64, i64)> {
        let mut out = Vec::new();
        for y in r.y..r.y + r.h {
            for x in r.x..r.x + r.w {
                if img.get_pixel(x as u32, y as u32).0 == color {
                    out.push((x, y));
                }
            }
        }
        out
    }

    #[test]
    fn frames_are_sampled_evenly_with_both_ends() {
        assert_eq!(sample_frames(61, 5), vec![0, 15, 30, 45, 60]);
        assert_eq!(sample_frames(3, 8), vec![0, 1, 2]);
        assert_eq!(sample_frames(10, 1), vec![0]);
        assert!(sample_frames(0, 8).is_empty());
    }

    #[test]
    fn a_sheet_shows_every_sampled_pose_side_and_top_with_labels() {
        let mut clip = synthetic_clip(60);
        clip.seat_height = Some(0.45);
        let opts = SheetOptions::default();
        let img = render_contact_sheet(&clip, &opts);
        let frames = sample_frames(60, opts.poses);
        let l = layout(frames.len(), &opts);
        assert_eq!(img.dimensions(), (l.width as u32, l.height as u32));
        let s = opts.pixels_per_metre;
        for (k, &f) in frames.iter().enumerate() {
            // The label strip has the label's colour.
            let strip = l.strips[k];
            let expected = label_color(clip.clip.labels[f]);
            assert_eq!(img.get_pixel(strip.x as u32 + strip.w as u32 - 2, strip.y as u32 + 1).0, expected, "pose {k}");
            // Side view: the head (spine colour) is above the legs, the feet reach the floor line.
            let side = l.sides[k];
            let floor = side.y + (SIDE_TOP * s).round() as i64;
            let spine = pixels(&img, side, Part::Spine.color());
            let right_leg = pixels(&img, side, Part::RightLeg.color());
            assert!(!spine.is_empty() && !right_leg.is_empty(), "pose {k}");
            let head_top = spine.iter().map(|p| p.1).min().unwrap();
            assert!((floor - head_top) as f32 > 1.6 * s, "pose {k}: head at {head_top}, floor at {floor}");
            let foot = right_leg.iter().map(|p| p.1).max().unwrap();
            assert!((floor - foot).abs() <= 4, "pose {k}: foot at {foot}, floor at {floor}");
            assert_eq!(img.get_pixel(side.x as u32 + 5, floor as u32).0, FLOOR_LINE);
            let seat = floor - (0.45 * s).round() as i64;
            assert_eq!(img.get_pixel(side.x as u32 + 40, seat as u32).0, SEAT, "the seat height line");
            // The inset shows the right hand's fingers (the grasping hand).
            assert!(!pixels(&img, side, mix(Part::RightFingers.color(), INK, 0.45)).is_empty());
            // Top view: the T-pose's left arm (+X) lies right of the pelvis, the right arm left of it.
            let top = l.tops[k];
            let cx = top.centre().x as i64;
            let left = pixels(&img, top, Part::LeftArm.color());
            let right = pixels(&img, top, Part::RightArm.color());
            // (The collars start at the spine, a bone's half width from the centre.)
            assert!(left.iter().all(|p| p.0 > cx - 4) && right.iter().all(|p| p.0 < cx + 4), "pose {k}");
            let span = left.iter().map(|p| p.0).max().unwrap() - right.iter().map(|p| p.0).min().unwrap();
            assert!(span as f32 > 1.2 * s, "arm span {span} px");
            // The object is drawn near the right hand in both views.
            assert!(!pixels(&img, top, OBJECT).is_empty(), "pose {k}");
        }
        // The overview and the timeline carry the labels' colours.
        let overview = l.overview.unwrap();
        for label in [ActionLabel::Walk, ActionLabel::Reach] {
            assert!(!pixels(&img, overview, label_color(label)).is_empty());
            assert!(!pixels(&img, l.timeline, label_color(label)).is_empty());
        }
        assert!(!pixels(&img, l.timeline, OBJECT).is_empty(), "grasp and release marks");
    }

    #[test]
    fn side_views_follow_the_heading_and_keep_the_far_side_pale() {
        // The same clip turned to walk along +X: the side view looks the same (profile, facing right).
        let straight = synthetic_clip(30);
        let mut turned = straight.clone();
        let yaw = Quat::from_rotation_y(std::f32::consts::FRAC_PI_2);
        for f in 0..30 {
            turned.clip.local_rotations[f * JOINT_COUNT] = yaw;
            let t = turned.clip.root_translations[f];
            turned.clip.root_translations[f] = Vec3::new(t.z, t.y, 0.0);
        }
        turned.object = None;
        let mut straight = straight;
        straight.object = None;
        let opts = SheetOptions { poses: 3, hand_inset: false, trajectory: false, ..Default::default() };
        let (a, b) = (render_contact_sheet(&straight, &opts), render_contact_sheet(&turned, &opts));
        let l = layout(3, &opts);
        for side in &l.sides {
            for part in [Part::RightLeg, Part::Spine] {
                let (pa, pb) = (pixels(&a, *side, part.color()), pixels(&b, *side, part.color()));
                assert!(!pa.is_empty());
                let diff = pa.len().abs_diff(pb.len());
                assert!(diff * 10 <= pa.len(), "{part:?}: {} vs {} pixels", pa.len(), pb.len());
            }
            // The left leg is on the far side: drawn paler, never in its full colour.
            assert!(pixels(&a, *side, Part::LeftLeg.color()).is_empty());
        }
    }

    #[test]
    fn bad_clips_give_a_sheet_not_a_panic() {
        let mut empty = synthetic_clip(1);
        empty.clip.root_translations.clear();
        empty.clip.local_rotations.clear();
        empty.clip.labels.clear();
        let img = render_contact_sheet(&empty, &SheetOptions::default());
        assert!(img.width() >= 980);
        // Rotations missing for later frames, labels missing, NaN roots, a short object track.
        let mut broken = synthetic_clip(40);
        broken.clip.local_rotations.truncate(25 * JOINT_COUNT);
        broken.clip.labels.truncate(5);
        broken.clip.root_translations[3] = Vec3::NAN;
        broken.object.as_mut().unwrap().positions.truncate(2);
        for opts in [
            SheetOptions::default(),
            SheetOptions { poses: 0, pixels_per_metre: f32::NAN, ..Default::default() },
            SheetOptions { poses: 1000, pixels_per_metre: 100.0, ..Default::default() },
            SheetOptions { poses: 2, pixels_per_metre: 1e9, ..Default::default() },
        ] {
            let img = render_contact_sheet(&broken, &opts);
            assert!(img.width() > 0 && img.height() > 0);
        }
        // Far-away coordinates are clipped, not walked pixel by pixel.
        let mut far = synthetic_clip(10);
        for r in &mut far.clip.root_translations {
            *r += Vec3::new(1e7, 0.0, -1e7);
        }
        render_contact_sheet(&far, &SheetOptions::default());
    }

    #[test]
    fn sheets_are_written_one_per_clip_up_to_max() {
        let dir = std::env::temp_dir().join(format!("hosig-preview-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let clips = vec![synthetic_clip(20), synthetic_clip(12), synthetic_clip(8)];
        let written = write_contact_sheets(&clips, &dir, 2).unwrap();
        assert_eq!(written.len(), 2);
        assert_eq!(written[0].file_name().unwrap(), "0000_rest_walk___test.png");
        for p in &written {
            let img = image::open(p).unwrap();
            assert!(img.width() >= 980 && img.height() > 400);
        }
        assert!(write_contact_sheets(&clips, &dir, 0).unwrap().is_empty());
        // A file where the folder should be is an error, not a panic.
        let file = dir.join("not_a_dir");
        std::fs::write(&file, b"x").unwrap();
        assert!(matches!(write_contact_sheets(&clips, &file, 1), Err(PreviewError::Io { .. })));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
