//! The real part of the corpus: every usable CMU clip of both conversions, cleaned, at 30 fps, with a
//! mirrored copy of each, and per-frame labels derived from the motion.
//!
//! Cleaning on top of the importer's (T-pose frame dropped, frozen runs and root jumps removed):
//! - the Daz conversion blends from its T-pose into the motion over the first source rows, so the
//!   first output frame is half a T-pose; leading frames that jump more than [`BLEND_IN_JUMP`] are cut;
//! - clips whose root jitters (Daz 07_12: the root jumps back and forth by 20 cm every few frames) or
//!   whose floor is not flat (the uneven-terrain takes 03_01..03_04: the lowest foot is 12-20 cm above
//!   the detected floor half the time, so flat-floor contact labels would be wrong) are skipped, with
//!   the reason in [`RealCorpus::skipped`].
//!
//! Labels: walk / turn / idle from [`label_locomotion`], refined with reach (a hand above its shoulder
//! or stretched away from the body while the feet stay) everywhere except 02_06, the one pick-up take,
//! which is labelled by hand from its wrist height ([`PICKUP_02_06`]).
//!
//! Both conversions of the 29 takes they share are kept: after retargeting they are two skeletons'
//! readings of one capture (different feet, spine and shoulder placement), which the model sees as
//! variation. Reports that count unique motion should count them once.

use std::path::{Path, PathBuf};

use bevy::math::Vec3;

use crate::bvh::{BvhImportError, BvhImportOptions, import_bvh_file, label_locomotion};
use crate::corpus::CorpusClip;
use crate::motion::clip::{ActionLabel, MotionClip};
use crate::motion::runs::{close_gaps, drop_short_runs};
use crate::skeleton::{
    Hand, JOINT_COUNT, LEFT_ANKLE, LEFT_FOOT, LEFT_SHOULDER, RIGHT_ANKLE, RIGHT_FOOT, RIGHT_SHOULDER, Skeleton,
};

/// The two CMU conversions under the CMU root, in the order clips are returned.
pub const CONVERSIONS: [&str; 2] = ["mb-hahne-2010", "daz-hahne"];

/// Environment variable overriding [`default_cmu_root`].
pub const CMU_DIR_ENV: &str = "HOSIG_CMU_DIR";

/// A leading frame whose joints move more than this to the next frame is converter blend-in (m).
pub const BLEND_IN_JUMP: f32 = 0.3;
/// Largest root second difference of a usable clip (m/frame^2); walking stays under 0.05.
pub const MAX_ROOT_JERK: f32 = 0.08;
/// Largest median height of the lowest foot joint above its rest height for a flat floor (m).
pub const MAX_MEDIAN_FOOT_HEIGHT: f32 = 0.08;

/// Why the real corpus could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum RealCorpusError {
    /// The CMU root, or one of its [`CONVERSIONS`] folders, is not a directory.
    #[error("the CMU mocap folder {0} does not exist (set {CMU_DIR_ENV} to point at it)")]
    Missing(PathBuf),
    /// A conversion folder could not be listed.
    #[error("cannot list {path}: {source}")]
    Io {
        /// The conversion folder.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A BVH file could not be imported.
    #[error("{path}: {source}")]
    Import {
        /// The BVH file.
        path: String,
        /// Why the importer failed.
        source: BvhImportError,
    },
    /// Every file was skipped as unusable (or there were no BVH files).
    #[error("no usable clip under {0}")]
    Empty(PathBuf),
}

/// The loaded real clips and what was left out.
#[derive(Clone, Debug, Default)]
pub struct RealCorpus {
    /// Clips in file order per conversion, each followed by its mirrored copy.
    pub clips: Vec<CorpusClip>,
    /// `(clip name, reason)` for every file that was not usable.
    pub skipped: Vec<(String, String)>,
}

/// `../shared/data/cmu-mocap` next to this crate, or `$HOSIG_CMU_DIR` when set.
pub fn default_cmu_root() -> PathBuf {
    match std::env::var_os(CMU_DIR_ENV) {
        Some(dir) if !dir.is_empty() => PathBuf::from(dir),
        _ => Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/cmu-mocap"),
    }
}

/// Every usable clip of both conversions plus a mirrored copy of each (name suffix `_mirror`), 30 fps,
/// labelled per frame. Clip names are `conversion/take`, e.g. `mb-hahne-2010/07_01`.
pub fn load_real_clips(cmu_root: &Path) -> Result<Vec<CorpusClip>, RealCorpusError> {
    Ok(load_real_corpus(cmu_root)?.clips)
}

/// [`load_real_clips`] with the list of skipped files.
pub fn load_real_corpus(cmu_root: &Path) -> Result<RealCorpus, RealCorpusError> {
    if !cmu_root.is_dir() {
        return Err(RealCorpusError::Missing(cmu_root.to_path_buf()));
    }
    let skeleton = Skeleton::canonical();
    let mut corpus = RealCorpus::default();
    for folder in CONVERSIONS {
        let dir = cmu_root.join(folder);
        if !dir.is_dir() {
            return Err(RealCorpusError::Missing(dir));
        }
        let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
            .map_err(|source| RealCorpusError::Io { path: dir.display().to_string(), source })?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("bvh")))
            .collect();
        files.sort();
        for file in files {
            let (clip, _) = import_bvh_file(&file, &BvhImportOptions::default())
                .map_err(|source| RealCorpusError::Import { path: file.display().to_string(), source })?;
            let take = file.file_stem().unwrap_or_default().to_string_lossy().into_owned();
            let name = format!("{folder}/{take}");
            match clean_and_label(clip, &take, &skeleton) {
                Ok(mut clip) => {
                    clip.name = name.clone();
                    let mut mirror = clip.mirrored();
                    mirror.name = format!("{name}_mirror");
                    corpus.clips.push(CorpusClip::real(clip));
                    corpus.clips.push(CorpusClip::real(mirror));
                }
                Err(reason) => corpus.skipped.push((name, reason)),
            }
        }
    }
    if corpus.clips.is_empty() {
        return Err(RealCorpusError::Empty(cmu_root.to_path_buf()));
    }
    Ok(corpus)
}

/// Trims converter blend-in, rejects unusable motion (the reason as the error) and labels the frames.
fn clean_and_label(clip: MotionClip, take: &str, skeleton: &Skeleton) -> Result<MotionClip, String> {
    let positions = world_positions(&clip, skeleton);
    let n = clip.frame_count();
    let jump = |f: usize| {
        (0..JOINT_COUNT)
            .map(|j| positions[(f + 1) * JOINT_COUNT + j].distance(positions[f * JOINT_COUNT + j]))
            .fold(0.0f32, f32::max)
    };
    let mut first = 0;
    while first < 4 && first + 1 < n && jump(first) > BLEND_IN_JUMP {
        first += 1;
    }
    let mut clip = if first > 0 { clip.slice(first..n) } else { clip };
    let n = clip.frame_count();
    if n < 30 {
        return Err(format!("only {n} frames after cleaning"));
    }
    let positions = &positions[first * JOINT_COUNT..];
    let root_jerk = (1..n - 1)
        .map(|f| {
            let r = &clip.root_translations;
            (r[f + 1] - 2.0 * r[f] + r[f - 1]).length()
        })
        .fold(0.0f32, f32::max);
    if root_jerk > MAX_ROOT_JERK {
        return Err(format!("root jitters ({root_jerk:.3} m/frame^2 second difference)"));
    }
    let rest = skeleton.rest_positions();
    let mut lows: Vec<f32> = (0..n)
        .map(|f| {
            [LEFT_ANKLE, RIGHT_ANKLE, LEFT_FOOT, RIGHT_FOOT]
                .iter()
                .map(|&j| positions[f * JOINT_COUNT + j].y - rest[j].y)
                .fold(f32::INFINITY, f32::min)
        })
        .collect();
    lows.sort_by(f32::total_cmp);
    let median = lows[n / 2];
    if median > MAX_MEDIAN_FOOT_HEIGHT {
        return Err(format!("floor not flat (lowest foot {median:.3} m above its rest height at the median frame)"));
    }
    label_locomotion(&mut clip);
    if take == "02_06" {
        apply_label_table(&mut clip, PICKUP_02_06);
    } else {
        label_reaches(&mut clip, positions);
    }
    Ok(clip)
}

fn world_positions(clip: &MotionClip, skeleton: &Skeleton) -> Vec<Vec3> {
    let mut positions = vec![Vec3::ZERO; clip.frame_count() * JOINT_COUNT];
    let mut rotations = vec![bevy::math::Quat::IDENTITY; JOINT_COUNT];
    for f in 0..clip.frame_count() {
        skeleton.forward_kinematics_into(
            &clip.pose(f),
            &mut positions[f * JOINT_COUNT..(f + 1) * JOINT_COUNT],
            &mut rotations,
        );
    }
    positions
}

/// Hand labels of the pick-up take 02_06 (mb-hahne-2010 only), in 30 fps frames of the imported clip:
/// `(first, end exclusive, label)`. The take repeats six times "bend over, scoop up, rise, lift arm":
/// the right wrist goes down to 0.18-0.22 m at frames 35, 117, 199, 280, 362 and 444 (the grasp
/// frames, pelvis at 0.52-0.58 m), the body is upright again when the hand passes the shoulder at
/// frames 57, 141, 221, 303, 386, 466, and the arm is up at 1.8 m until it comes down into the next
/// bend. Bending down is reach, the bottom (+-4 frames) grasp, rising with the scooped object carry,
/// the lifted arm and its way down into the next bend reach again (the hand is above the shoulder, as
/// in the reach takes); before the first bend and after the last lift the subject stands idle.
pub const PICKUP_02_06: &[(usize, usize, ActionLabel)] = &[
    (0, 14, ActionLabel::Idle),
    (14, 31, ActionLabel::Reach),
    (31, 40, ActionLabel::Grasp),
    (40, 57, ActionLabel::Carry),
    (57, 113, ActionLabel::Reach),
    (113, 122, ActionLabel::Grasp),
    (122, 141, ActionLabel::Carry),
    (141, 195, ActionLabel::Reach),
    (195, 204, ActionLabel::Grasp),
    (204, 221, ActionLabel::Carry),
    (221, 276, ActionLabel::Reach),
    (276, 285, ActionLabel::Grasp),
    (285, 303, ActionLabel::Carry),
    (303, 358, ActionLabel::Reach),
    (358, 367, ActionLabel::Grasp),
    (367, 386, ActionLabel::Carry),
    (386, 440, ActionLabel::Reach),
    (440, 449, ActionLabel::Grasp),
    (449, 466, ActionLabel::Carry),
    (466, 502, ActionLabel::Reach),
    (502, usize::MAX, ActionLabel::Idle),
];

fn apply_label_table(clip: &mut MotionClip, table: &[(usize, usize, ActionLabel)]) {
    let n = clip.frame_count();
    for &(a, b, label) in table {
        for l in &mut clip.labels[a.min(n)..b.min(n)] {
            *l = label;
        }
    }
}

/// A wrist this far above its shoulder joint counts as raised (m).
const REACH_ABOVE_SHOULDER: f32 = 0.0;
/// ... or this far from its shoulder horizontally as stretched out (m); a walking arm swings to 0.3.
const REACH_OUT: f32 = 0.38;
/// The feet stay when the faster ankle, averaged over +-5 frames, moves slower than this (m/s).
const FEET_STAY_SPEED: f32 = 0.5;
/// Reach runs shorter than this are dropped, gaps shorter than this closed (frames).
const REACH_MIN_RUN: usize = 8;
/// A reach starts when its hand starts to rise: runs extend backwards at most this far (frames).
const REACH_LEAD_IN: usize = 15;

/// Relabels frames as reach where a hand is raised or stretched out while the feet stay.
fn label_reaches(clip: &mut MotionClip, positions: &[Vec3]) {
    let n = clip.frame_count();
    let at = |f: usize, j: usize| positions[f * JOINT_COUNT + j];
    let planar = |v: Vec3| Vec3::new(v.x, 0.0, v.z).length();
    let ankle_speed: Vec<f32> = (0..n)
        .map(|f| {
            let (a, b) = (f.saturating_sub(1), (f + 1).min(n - 1));
            let dt = (b - a).max(1) as f32 / clip.fps;
            [LEFT_ANKLE, RIGHT_ANKLE].iter().map(|&j| planar(at(b, j) - at(a, j)) / dt).fold(0.0, f32::max)
        })
        .collect();
    let hands = [(Hand::Left, LEFT_SHOULDER), (Hand::Right, RIGHT_SHOULDER)];
    let reaching = |f: usize| {
        hands.iter().any(|&(hand, shoulder)| {
            let (w, s) = (at(f, hand.wrist()), at(f, shoulder));
            w.y > s.y + REACH_ABOVE_SHOULDER || planar(w - s) > REACH_OUT
        })
    };
    let mut reach: Vec<bool> = (0..n)
        .map(|f| {
            let (a, b) = (f.saturating_sub(5), (f + 5).min(n - 1));
            let feet = ankle_speed[a..=b].iter().sum::<f32>() / (b - a + 1) as f32;
            feet < FEET_STAY_SPEED && clip.labels[f] != ActionLabel::Walk && reaching(f)
        })
        .collect();
    close_gaps(&mut reach, REACH_MIN_RUN - 1);
    drop_short_runs(&mut reach, REACH_MIN_RUN);
    // Lead-in: the frames before a run in which a wrist rises towards the raised position.
    let starts: Vec<usize> = (1..n).filter(|&f| reach[f] && !reach[f - 1]).collect();
    for start in starts {
        let mut f = start;
        while f > 0 && start - f < REACH_LEAD_IN && !reach[f - 1] && clip.labels[f - 1] != ActionLabel::Walk {
            let rising = hands.iter().any(|&(hand, _)| at(f, hand.wrist()).y - at(f - 1, hand.wrist()).y > 0.005);
            if !rising {
                break;
            }
            f -= 1;
        }
        reach[f..start].iter_mut().for_each(|r| *r = true);
    }
    for (label, r) in clip.labels.iter_mut().zip(reach) {
        if r {
            *label = ActionLabel::Reach;
        }
    }
}

/// Minutes per label over a set of clips, in [`ActionLabel::ALL`] order.
pub fn minutes_per_label(clips: &[CorpusClip]) -> [f32; ActionLabel::COUNT] {
    let mut minutes = [0.0; ActionLabel::COUNT];
    for c in clips {
        for l in &c.clip.labels {
            minutes[l.index()] += 1.0 / (c.clip.fps * 60.0);
        }
    }
    minutes
}

#[cfg(test)]
mod tests {
    use super::*;

    fn corpus() -> Option<RealCorpus> {
        let root = default_cmu_root();
        if !root.is_dir() {
            eprintln!("skipping: {} is absent (only developers' machines have the CMU data)", root.display());
            return None;
        }
        Some(load_real_corpus(&root).expect("the CMU data loads"))
    }

    #[test]
    fn missing_root_is_an_error() {
        let err = load_real_clips(Path::new("/definitely/not/here")).unwrap_err();
        assert!(matches!(err, RealCorpusError::Missing(_)), "{err}");
    }

    #[test]
    fn real_clips_load_clean_labelled_and_mirrored() {
        let Some(corpus) = corpus() else { return };
        let clips = &corpus.clips;
        for (name, why) in &corpus.skipped {
            eprintln!("skipped {name}: {why}");
        }
        // 65 files; the four uneven-terrain takes of MB, the two of Daz and the jittery Daz 07_12 out.
        let skipped: Vec<&str> = corpus.skipped.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(skipped.len(), 7, "{skipped:?}");
        assert!(skipped.contains(&"daz-hahne/07_12") && skipped.contains(&"mb-hahne-2010/03_03"));
        assert_eq!(clips.len(), 2 * (65 - 7));
        let sk = Skeleton::canonical();
        for pair in clips.chunks(2) {
            let (c, m) = (&pair[0].clip, &pair[1].clip);
            assert_eq!(m.name, format!("{}_mirror", c.name));
            assert_eq!(c.labels, m.labels);
            c.validate().unwrap();
            m.validate().unwrap();
            assert!(c.fps == 30.0 && c.frame_count() >= 30);
            // No converter blend-in or capture glitch left: no joint jumps 30 cm between frames.
            let p = world_positions(c, &sk);
            for f in 0..c.frame_count() - 1 {
                for j in 0..JOINT_COUNT {
                    let d = p[(f + 1) * JOINT_COUNT + j].distance(p[f * JOINT_COUNT + j]);
                    assert!(d < 0.25, "{} frame {f} joint {j} jumps {d}", c.name);
                }
            }
        }
        let minutes = minutes_per_label(clips);
        let total: f32 = minutes.iter().sum();
        for l in ActionLabel::ALL {
            eprintln!("{:>8}: {:.2} min", l.name(), minutes[l.index()]);
        }
        eprintln!("   total: {total:.2} min ({} clips)", clips.len());
        assert!(total > 6.0 && total < 9.0, "{total}");
        assert!(minutes[ActionLabel::Walk.index()] > 3.0);
        assert!(minutes[ActionLabel::Reach.index()] > 1.0, "{minutes:?}");
        assert!(minutes[ActionLabel::Grasp.index()] > 0.0 && minutes[ActionLabel::Carry.index()] > 0.0);
        assert!(minutes[ActionLabel::Idle.index()] > 0.3);
        // Walk takes are walks; the reach takes are mostly reach.
        let by_name = |n: &str| &clips.iter().find(|c| c.clip.name == n).unwrap().clip;
        let share = |c: &MotionClip, l: ActionLabel| {
            c.labels.iter().filter(|x| **x == l).count() as f32 / c.labels.len() as f32
        };
        assert!(share(by_name("mb-hahne-2010/07_01"), ActionLabel::Walk) > 0.95);
        assert!(share(by_name("daz-hahne/08_02"), ActionLabel::Reach) == 0.0);
        assert!(share(by_name("daz-hahne/13_10"), ActionLabel::Reach) > 0.5);
        assert!(share(by_name("daz-hahne/14_07"), ActionLabel::Reach) > 0.3);
    }

    #[test]
    fn pickup_grasps_are_where_the_hand_is_lowest() {
        let Some(corpus) = corpus() else { return };
        let clip = &corpus.clips.iter().find(|c| c.clip.name == "mb-hahne-2010/02_06").unwrap().clip;
        let sk = Skeleton::canonical();
        let p = world_positions(clip, &sk);
        let wrist = |f: usize| p[f * JOINT_COUNT + crate::skeleton::RIGHT_WRIST].y;
        let grasps: Vec<(usize, usize)> =
            PICKUP_02_06.iter().filter(|(_, _, l)| *l == ActionLabel::Grasp).map(|(a, b, _)| (*a, *b)).collect();
        assert_eq!(grasps.len(), 6);
        for (a, b) in grasps {
            // The lowest wrist frame within +-40 frames lies inside the grasp range, near the floor.
            let lo = a.saturating_sub(40);
            let hi = (b + 40).min(clip.frame_count());
            let lowest = (lo..hi).min_by(|x, y| wrist(*x).total_cmp(&wrist(*y))).unwrap();
            assert!((a..b).contains(&lowest), "grasp {a}..{b}: lowest wrist at {lowest}");
            assert!(wrist(lowest) < 0.3);
        }
        assert_eq!(clip.labels[0], ActionLabel::Idle);
        assert_eq!(*clip.labels.last().unwrap(), ActionLabel::Idle);
    }
}
