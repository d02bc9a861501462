//! Synthesized interactions on top of the real locomotion library (skipped with a message when the CMU
//! capture in ../shared is absent): the quality the corpus needs, measured over a set.
//!
//! By default a small set (1 + 1 minutes); `HOSIG_INTERACTION_MINUTES=6` measures the full 6 + 6 set.

use std::time::Instant;

use bevy::math::Vec2;
use bevy_hosig::corpus::interaction::{InteractionSetSpec, synthesize_interactions};
use bevy_hosig::corpus::locomotion::LocomotionLibrary;
use bevy_hosig::corpus::quality::{check_clip, hand_contact_points};
use bevy_hosig::corpus::real::{default_cmu_root, load_real_clips};
use bevy_hosig::corpus::{ClipSource, CorpusClip};
use bevy_hosig::motion::ActionLabel;
use bevy_hosig::skeleton::limits::limit_violations;
use bevy_hosig::skeleton::{JOINT_NAMES, Skeleton};

fn library() -> Option<LocomotionLibrary> {
    let root = default_cmu_root();
    if !root.is_dir() {
        eprintln!("skipping: {} is absent (only developers' machines have it)", root.display());
        return None;
    }
    let clips = load_real_clips(&root).expect("the real clips load");
    Some(LocomotionLibrary::from_clips(&clips).expect("a locomotion library from the real clips"))
}

/// Lowest height of a grasping hand's points above the surface the object rests on, over the frames
/// where the object rests (before the grasp, after the release) and the hand is within 7 cm of the
/// object's centre horizontally (objects stand at least 8 cm inside their surface's edge).
fn lowest_hand_over_surface(clip: &CorpusClip, sk: &Skeleton) -> f32 {
    let (Some(object), Some(g)) = (&clip.object, clip.grasps.first()) else { return f32::INFINITY };
    let n = clip.clip.frame_count();
    let mut lowest = f32::INFINITY;
    let _release_jump = 0.0f32;
    for f in (0..=g.grasp_frame).chain(g.release_frame..n) {
        let rest = object.positions[f];
        let w = sk.forward_kinematics(&clip.clip.pose(f));
        for p in hand_contact_points(sk, &w.positions, &w.rotations, g.hand) {
            if Vec2::new(p.x - rest.x, p.z - rest.z).length() < 0.07 {
                lowest = lowest.min(p.y - rest.y);
            }
        }
    }
    lowest
}

/// Largest distance a joint moves between two frames outside the walking frames (walk, turn, carry).
fn max_step_outside_walks(clip: &CorpusClip, sk: &Skeleton) -> f32 {
    let c = &clip.clip;
    let mut prev = sk.forward_kinematics(&c.pose(0)).positions;
    let mut worst = 0.0f32;
    for f in 1..c.frame_count() {
        let now = sk.forward_kinematics(&c.pose(f)).positions;
        if !matches!(c.labels[f], ActionLabel::Walk | ActionLabel::Turn | ActionLabel::Carry) {
            worst = now.iter().zip(&prev).map(|(a, b)| a.distance(*b)).fold(worst, f32::max);
        }
        prev = now;
    }
    worst
}

#[test]
fn interaction_set_on_real_locomotion_passes_the_checks() {
    let Some(lib) = library() else { return };
    let minutes: f32 = std::env::var("HOSIG_INTERACTION_MINUTES").ok().and_then(|m| m.parse().ok()).unwrap_or(1.0);
    let spec = InteractionSetSpec { pick_place_minutes: minutes, sit_minutes: minutes, seed: 1 };
    let started = Instant::now();
    let clips = synthesize_interactions(&lib, &spec);
    let elapsed = started.elapsed().as_secs_f32();
    let sk = Skeleton::canonical();

    let frames: usize = clips.iter().map(|c| c.clip.frame_count()).sum();
    let pick: Vec<&CorpusClip> = clips.iter().filter(|c| c.object.is_some()).collect();
    let sit: Vec<&CorpusClip> = clips.iter().filter(|c| c.seat_height.is_some()).collect();
    let minutes_of = |cs: &[&CorpusClip]| cs.iter().map(|c| c.clip.frame_count()).sum::<usize>() as f32 / 30.0 / 60.0;
    println!(
        "{} clips, {:.2} min ({:.2} pick-place in {} clips, {:.2} sit in {} clips) in {elapsed:.1} s",
        clips.len(),
        frames as f32 / 1800.0,
        minutes_of(&pick),
        pick.len(),
        minutes_of(&sit),
        sit.len()
    );
    assert!(minutes_of(&pick) >= minutes && minutes_of(&sit) >= minutes);

    let mut skating = 0.0f64;
    let mut max_step = (0.0f32, String::new());
    let mut max_interaction_step = (0.0f32, String::new());
    let mut max_grasp = 0.0f32;
    let mut violation_frames = 0usize;
    let mut worst_violation = (0.0f32, 0usize);
    let mut lowest = f32::INFINITY;
    let mut release_jump = 0.0f32;
    for c in &clips {
        assert_eq!(c.source, ClipSource::Synthetic);
        let q = check_clip(c, &sk, None);
        assert!(q.finite, "{} is not finite", c.clip.name);
        skating += q.foot_skating_ratio as f64 * q.frames as f64;
        if q.max_joint_step > max_step.0 {
            max_step = (q.max_joint_step, c.clip.name.clone());
        }
        let step = max_step_outside_walks(c, &sk);
        if step > max_interaction_step.0 {
            max_interaction_step = (step, c.clip.name.clone());
        }
        max_grasp = max_grasp.max(q.max_grasp_distance);
        for f in 0..c.clip.frame_count() {
            let v = limit_violations(&c.clip.pose(f));
            violation_frames += (!v.is_empty()) as usize;
            for (j, e) in v {
                if e > worst_violation.0 {
                    worst_violation = (e, j);
                }
            }
        }
        lowest = lowest.min(lowest_hand_over_surface(c, &sk));
        if let Some(o) = &c.object {
            // The object rests on its first surface until the grasp and on the second after release.
            let g = c.grasps[0];
            assert!(o.positions[..g.grasp_frame].iter().all(|p| *p == o.positions[0]));
            let n = o.positions.len();
            assert!(o.positions[g.release_frame..].iter().all(|p| *p == o.positions[n - 1]));
            assert!((0.4..=1.3).contains(&o.positions[0].y) && (0.4..=1.3).contains(&o.positions[n - 1].y));
            assert_eq!(c.clip.labels[g.grasp_frame], ActionLabel::Grasp);
            // Put down where the hand let go of it.
            release_jump = release_jump.max(o.positions[g.release_frame].distance(o.positions[g.release_frame - 1]));
        }
        if let Some(seat) = c.seat_height {
            assert!((0.38..=0.5).contains(&seat));
            assert!(c.clip.labels.contains(&ActionLabel::Sit) && c.clip.labels.contains(&ActionLabel::StandUp));
        }
    }
    let skating = (skating / frames as f64) as f32;
    println!("max joint step outside walking frames {:.3} m ({})", max_interaction_step.0, max_interaction_step.1);
    println!(
        "skating {skating:.4}, max joint step {:.3} m ({}), max grasp distance {:.4} m, frames over a limit {violation_frames} \
         (worst {} by {:.4} rad), lowest hand point over a surface {lowest:.4} m",
        max_step.0, max_step.1, max_grasp, JOINT_NAMES[worst_violation.1], worst_violation.0,
    );
    println!("largest object jump at release {release_jump:.4} m");
    assert!(release_jump < 0.01, "the object jumps {release_jump} m at release");
    assert!(skating <= 0.08, "skating {skating}");
    assert!(max_grasp < 0.01, "grasp distance {max_grasp}");
    assert_eq!(violation_frames, 0);
    assert!(lowest >= 0.0, "a hand point {lowest} m below a surface");
    // Swing feet and swinging hands of real walking move faster than 0.1 m per frame (the capture's
    // own do too); the interaction phases stay under it and nothing jumps.
    assert!(max_interaction_step.0 < 0.1, "joint step {} in {}", max_interaction_step.0, max_interaction_step.1);
    assert!(max_step.0 < 0.25, "joint step {} in {}", max_step.0, max_step.1);
}

#[test]
fn interaction_sets_are_deterministic() {
    let Some(lib) = library() else { return };
    let spec = InteractionSetSpec { pick_place_minutes: 0.2, sit_minutes: 0.2, seed: 4 };
    assert_eq!(synthesize_interactions(&lib, &spec), synthesize_interactions(&lib, &spec));
}

#[test]
#[ignore = "writes contact sheets to /tmp/interaction_sheets for a look by eye"]
fn interaction_contact_sheets() {
    let Some(lib) = library() else { return };
    let spec = InteractionSetSpec { pick_place_minutes: 0.5, sit_minutes: 0.5, seed: 1 };
    let clips = synthesize_interactions(&lib, &spec);
    let out = std::path::Path::new("/tmp/interaction_sheets");
    std::fs::create_dir_all(out).unwrap();
    let written = bevy_hosig::corpus::preview::write_contact_sheets(&clips, out, 8).unwrap();
    println!("{written:?}");
    // Close-ups of the grasp and the release.
    let slice = |c: &CorpusClip, from: usize, to: usize| {
        let mut s = c.clone();
        s.clip = c.clip.slice(from..to);
        if let Some(o) = &mut s.object {
            o.positions = o.positions[from..to].to_vec();
            o.rotations = o.rotations[from..to].to_vec();
        }
        for g in &mut s.grasps {
            g.grasp_frame = g.grasp_frame.saturating_sub(from);
            g.release_frame = g.release_frame.saturating_sub(from);
        }
        s
    };
    let opts = bevy_hosig::corpus::preview::SheetOptions { poses: 10, ..Default::default() };
    for (i, c) in clips.iter().enumerate() {
        let n = c.clip.frame_count();
        let parts: Vec<(usize, usize)> = if let Some(g) = c.grasps.first() {
            vec![
                (g.grasp_frame.saturating_sub(50), (g.grasp_frame + 40).min(n)),
                (g.release_frame.saturating_sub(45), (g.release_frame + 50).min(n)),
            ]
        } else {
            let first = c.clip.labels.iter().position(|l| *l == ActionLabel::SitDown).unwrap_or(0);
            let last = c.clip.labels.iter().rposition(|l| *l == ActionLabel::StandUp).unwrap_or(n - 1);
            vec![(first.saturating_sub(10), (last + 10).min(n))]
        };
        for (k, (a, b)) in parts.into_iter().enumerate() {
            let img = bevy_hosig::corpus::preview::render_contact_sheet(&slice(c, a, b), &opts);
            img.save(out.join(format!("close_{i}_{k}.png"))).unwrap();
        }
    }
}
