//! Training windows and the corpus on disk.
//!
//! A window is `prefix + frames` consecutive frames of one clip. The first `prefix` frames come from
//! the "previous segment" and are held fixed (in-painted) by the sampler; the model generates the rest.
//! Each window carries the control hints the control branch learns to follow, in the layout of
//! [`crate::diffusion::layout`]
//! and a mask per frame with one bit per group (`MASK_PELVIS`, `MASK_LEFT`, `MASK_RIGHT`):
//! pelvis waypoints every `interval` frames (drawn per window, so the model meets every walking
//! speed), wrist anchors at grasp and release frames. Fingers are not hinted: the sampler holds them at
//! the grasp anchor around contact instead (see docs/DEVIATIONS.md).
//!
//! On disk (`DIR/`): `manifest.json` (clips with their annotations, windows, the spec), `clips/*.hclip`,
//! `features.f32` (every clip's raw features, little-endian, clip after clip), `controls.f32` (every
//! clip's world-frame controls), `stats.json` (feature normalization statistics).

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::corpus::{ClipSource, CorpusClip, GraspEvent};
use crate::diffusion::layout::{
    CONTROL_DIM, MASK_PELVIS, clip_controls, controls_to_window_frame, hand_mask, root_state_at,
};
use crate::motion::ObjectTrack;
use crate::motion::{FEATURE_DIM, FeatureStats, MotionClip, MotionFeatures, RootState, encode_clip};
use crate::skeleton::Skeleton;

/// How clips are cut into windows.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct WindowSpec {
    /// Frames taken from the previous segment and held fixed.
    pub prefix: usize,
    /// Frames the model generates.
    pub frames: usize,
    /// Frames between successive window starts.
    pub stride: usize,
    /// Range of frames between pelvis waypoints (drawn per window).
    pub min_interval: usize,
    /// Upper end of that range (inclusive).
    pub max_interval: usize,
}

impl Default for WindowSpec {
    fn default() -> Self {
        Self { prefix: 20, frames: 160, stride: 30, min_interval: 10, max_interval: 40 }
    }
}

impl WindowSpec {
    /// Frames in a window: the prefix and the frames after it.
    pub fn len(&self) -> usize {
        self.prefix + self.frames
    }

    /// Whether a window has no frames.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// One training window.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Window {
    /// Index of the clip in [`Manifest::clips`].
    pub clip: u32,
    /// First frame (of the prefix) in the clip.
    pub start: u32,
    /// Frames between pelvis waypoints.
    pub interval: u32,
    /// Where the window frame is.
    pub root: RootState,
}

/// Errors reading or writing a corpus.
#[derive(Debug, thiserror::Error)]
pub enum CorpusError {
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// `manifest.json` could not be written or parsed.
    #[error("{path}: {source}")]
    Json {
        /// The manifest file.
        path: PathBuf,
        /// The JSON error.
        source: serde_json::Error,
    },
    /// A `.hclip` clip file could not be saved or loaded.
    #[error("{path}: {source}")]
    Clip {
        /// The clip file.
        path: PathBuf,
        /// Why the clip could not be read or written.
        source: crate::motion::ClipError,
    },
    /// The files disagree with each other or with this build (wrong manifest version, data sizes that do
    /// not match the frame count); the message says what.
    #[error("corpus is inconsistent: {0}")]
    Invalid(String),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> CorpusError + '_ {
    move |source| CorpusError::Io { path: path.to_path_buf(), source }
}

/// The hint mask of a window: pelvis every `interval` generated frames (and at the last frame), each
/// grasp's wrist at its grasp and release frames.
pub fn window_mask(spec: &WindowSpec, window: &Window, grasps: &[GraspEvent]) -> Vec<u8> {
    let len = spec.len();
    let mut mask = vec![0u8; len];
    let interval = window.interval.max(1) as usize;
    let mut f = spec.prefix - 1 + interval;
    while f < len {
        mask[f] |= MASK_PELVIS;
        f += interval;
    }
    mask[len - 1] |= MASK_PELVIS;
    let start = window.start as usize;
    for g in grasps {
        for frame in [g.grasp_frame, g.release_frame] {
            if frame >= start + spec.prefix && frame < start + len {
                mask[frame - start] |= hand_mask(g.hand);
            }
        }
    }
    mask
}

/// An entry of the manifest: one clip and where its data lives.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ClipEntry {
    /// The clip file, relative to the corpus folder (`clips/00042.hclip`).
    pub file: String,
    /// The clip's name (e.g. `mb-hahne-2010/07_01`).
    pub name: String,
    /// Whether the clip is captured or synthesized.
    pub source: ClipSource,
    /// Number of frames in the clip (30 fps).
    pub frames: usize,
    /// Offset of the clip's first frame in `features.f32` / `controls.f32`, in frames.
    pub frame_offset: usize,
    /// The handled object's per-frame track; `None` for clips without an object.
    #[serde(default)]
    pub object: Option<ObjectTrack>,
    /// Every grasp of the object in the clip; empty when nothing is held.
    #[serde(default)]
    pub grasps: Vec<GraspEvent>,
    /// Sit target height when the clip sits (m); `None` otherwise.
    #[serde(default)]
    pub seat_height: Option<f32>,
}

/// `manifest.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Manifest {
    /// Format version; [`load_manifest`] rejects anything but [`MANIFEST_VERSION`].
    pub version: u32,
    /// How the windows were cut.
    pub spec: WindowSpec,
    /// Seed the windows' waypoint intervals were drawn with.
    pub seed: u64,
    /// Every clip, in the order of `features.f32` / `controls.f32`.
    pub clips: Vec<ClipEntry>,
    /// Every training window.
    pub windows: Vec<Window>,
}

/// Version of the manifest format this build writes and reads; older corpora must be rebuilt.
pub const MANIFEST_VERSION: u32 = 1;

/// Cuts windows from clips (deterministic for a seed).
pub fn cut_windows(clips: &[CorpusClip], spec: &WindowSpec, seed: u64) -> Vec<Window> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    for (i, c) in clips.iter().enumerate() {
        let n = c.clip.frame_count();
        if n < spec.len() {
            continue;
        }
        let mut starts: Vec<usize> = (0..=n - spec.len()).step_by(spec.stride.max(1)).collect();
        // The clip's end is always covered, so short clips and final motions are not lost.
        if *starts.last().unwrap() != n - spec.len() {
            starts.push(n - spec.len());
        }
        for s in starts {
            out.push(Window {
                clip: i as u32,
                start: s as u32,
                interval: rng.random_range(spec.min_interval..=spec.max_interval) as u32,
                root: root_state_at(&c.clip, s),
            });
        }
    }
    out
}

/// Writes a corpus: clips, features, controls, windows, statistics. Returns the statistics.
pub fn save_corpus(
    dir: &Path,
    clips: &[CorpusClip],
    spec: &WindowSpec,
    seed: u64,
    skeleton: &Skeleton,
) -> Result<(FeatureStats, Manifest), CorpusError> {
    std::fs::create_dir_all(dir.join("clips")).map_err(io_err(dir))?;
    // Features and controls per clip, in parallel over the two cores (encoding dominates the build).
    let encoded: Vec<(MotionFeatures, Vec<f32>)> =
        parallel_map(clips, |c| (encode_clip(&c.clip, skeleton), clip_controls(&c.clip, skeleton)));
    let mut features = Vec::new();
    let mut controls = Vec::new();
    let mut entries = Vec::with_capacity(clips.len());
    let mut offset = 0;
    for (i, (c, (feat, ctrl))) in clips.iter().zip(&encoded).enumerate() {
        let file = format!("clips/{i:05}.hclip");
        let path = dir.join(&file);
        c.clip.save(&path).map_err(|source| CorpusError::Clip { path: path.clone(), source })?;
        entries.push(ClipEntry {
            file,
            name: c.clip.name.clone(),
            source: c.source,
            frames: c.clip.frame_count(),
            frame_offset: offset,
            object: c.object.clone(),
            grasps: c.grasps.clone(),
            seat_height: c.seat_height,
        });
        offset += c.clip.frame_count();
        features.extend(feat.data.iter().flat_map(|v| v.to_le_bytes()));
        controls.extend(ctrl.iter().flat_map(|v| v.to_le_bytes()));
    }
    let stats = FeatureStats::compute(encoded.iter().map(|(f, _)| f));
    let write = |name: &str, bytes: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, bytes).map_err(io_err(&p))
    };
    write("features.f32", &features)?;
    write("controls.f32", &controls)?;
    let stats_path = dir.join("stats.json");
    stats.save(&stats_path).map_err(io_err(&stats_path))?;
    let manifest = Manifest {
        version: MANIFEST_VERSION,
        spec: *spec,
        seed,
        clips: entries,
        windows: cut_windows(clips, spec, seed),
    };
    let manifest_path = dir.join("manifest.json");
    let json =
        serde_json::to_vec(&manifest).map_err(|source| CorpusError::Json { path: manifest_path.clone(), source })?;
    write("manifest.json", &json)?;
    Ok((stats, manifest))
}

/// Maps `f` over `items` on up to two threads (this machine's cores), keeping the order.
fn parallel_map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get()).clamp(1, 8);
    let chunk = items.len().div_ceil(threads).max(1);
    std::thread::scope(|s| {
        let handles: Vec<_> =
            items.chunks(chunk).map(|part| s.spawn(|| part.iter().map(&f).collect::<Vec<R>>())).collect();
        handles.into_iter().flat_map(|h| h.join().expect("corpus worker panicked")).collect()
    })
}

/// Reads `manifest.json`.
pub fn load_manifest(dir: &Path) -> Result<Manifest, CorpusError> {
    let path = dir.join("manifest.json");
    let bytes = std::fs::read(&path).map_err(io_err(&path))?;
    let m: Manifest =
        serde_json::from_slice(&bytes).map_err(|source| CorpusError::Json { path: path.clone(), source })?;
    if m.version != MANIFEST_VERSION {
        return Err(CorpusError::Invalid(format!(
            "{}: version {} (expected {MANIFEST_VERSION}); rebuild the corpus",
            path.display(),
            m.version
        )));
    }
    Ok(m)
}

/// Reads every clip of a corpus with its annotations.
pub fn load_clips(dir: &Path) -> Result<Vec<CorpusClip>, CorpusError> {
    let m = load_manifest(dir)?;
    m.clips
        .iter()
        .map(|e| {
            let path = dir.join(&e.file);
            let clip = MotionClip::load(&path).map_err(|source| CorpusError::Clip { path, source })?;
            Ok(CorpusClip {
                clip,
                source: e.source,
                object: e.object.clone(),
                grasps: e.grasps.clone(),
                seat_height: e.seat_height,
            })
        })
        .collect()
}

/// A corpus in memory, as the trainer uses it: raw features and world controls of every frame.
pub struct CorpusData {
    /// The corpus' `manifest.json`.
    pub manifest: Manifest,
    /// Feature normalization statistics (`stats.json`).
    pub stats: FeatureStats,
    /// Raw features of every frame (`FEATURE_DIM` per frame), clip after clip.
    pub features: Vec<f32>,
    /// World-frame controls of every frame (`CONTROL_DIM` per frame), clip after clip.
    pub controls: Vec<f32>,
    /// Action label index of every frame.
    pub labels: Vec<u8>,
}

fn read_f32(path: &Path) -> Result<Vec<f32>, CorpusError> {
    let bytes = std::fs::read(path).map_err(io_err(path))?;
    if bytes.len() % 4 != 0 {
        return Err(CorpusError::Invalid(format!("{}: size is not a multiple of 4", path.display())));
    }
    Ok(bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect())
}

impl CorpusData {
    /// Reads a corpus folder written by [`save_corpus`], checking that the data sizes match the manifest.
    pub fn load(dir: &Path) -> Result<Self, CorpusError> {
        let manifest = load_manifest(dir)?;
        let stats_path = dir.join("stats.json");
        let stats = FeatureStats::load(&stats_path).map_err(io_err(&stats_path))?;
        let features = read_f32(&dir.join("features.f32"))?;
        let controls = read_f32(&dir.join("controls.f32"))?;
        let frames: usize = manifest.clips.iter().map(|c| c.frames).sum();
        if features.len() != frames * FEATURE_DIM || controls.len() != frames * CONTROL_DIM {
            return Err(CorpusError::Invalid(format!(
                "{}: {} feature and {} control values for {frames} frames",
                dir.display(),
                features.len(),
                controls.len()
            )));
        }
        let mut labels = Vec::with_capacity(frames);
        for e in &manifest.clips {
            let path = dir.join(&e.file);
            let clip = MotionClip::load(&path).map_err(|source| CorpusError::Clip { path, source })?;
            labels.extend(clip.labels.iter().map(|l| l.index() as u8));
        }
        Ok(Self { manifest, stats, features, controls, labels })
    }

    /// A window's raw features (`len x FEATURE_DIM`).
    pub fn window_features(&self, w: &Window) -> &[f32] {
        let first = self.manifest.clips[w.clip as usize].frame_offset + w.start as usize;
        &self.features[first * FEATURE_DIM..(first + self.manifest.spec.len()) * FEATURE_DIM]
    }

    /// A window's labels.
    pub fn window_labels(&self, w: &Window) -> &[u8] {
        let first = self.manifest.clips[w.clip as usize].frame_offset + w.start as usize;
        &self.labels[first..first + self.manifest.spec.len()]
    }

    /// A window's dense controls in the window frame, and its default hint mask.
    pub fn window_controls(&self, w: &Window) -> (Vec<f32>, Vec<u8>) {
        let entry = &self.manifest.clips[w.clip as usize];
        let first = entry.frame_offset + w.start as usize;
        let mut c = self.controls[first * CONTROL_DIM..(first + self.manifest.spec.len()) * CONTROL_DIM].to_vec();
        controls_to_window_frame(&mut c, w.root);
        (c, window_mask(&self.manifest.spec, w, &entry.grasps))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diffusion::layout::{CONTROL_LEFT_WRIST, MASK_LEFT, MASK_RIGHT};
    use crate::motion::ActionLabel;
    use crate::skeleton::Pose;
    use crate::skeleton::{Hand, PELVIS};
    use bevy::math::{Quat, Vec3};

    fn walking_clip(frames: usize, heading: f32) -> MotionClip {
        let sk = Skeleton::canonical();
        let poses: Vec<Pose> = (0..frames)
            .map(|f| {
                let mut p = Pose::rest(&sk);
                p.local_rotations[PELVIS] = Quat::from_rotation_y(heading);
                p.root_translation += Quat::from_rotation_y(heading) * Vec3::Z * (f as f32 * 0.04);
                p
            })
            .collect();
        MotionClip::from_poses("walk", &poses, ActionLabel::Walk)
    }

    #[test]
    fn window_frame_controls_put_the_pelvis_on_the_forward_axis() {
        let sk = Skeleton::canonical();
        let clip = walking_clip(60, 1.1);
        let mut c = clip_controls(&clip, &sk);
        let root = root_state_at(&clip, 10);
        controls_to_window_frame(&mut c, root);
        let pelvis = |f: usize| Vec3::from_slice(&c[f * CONTROL_DIM..f * CONTROL_DIM + 3]);
        // Frame 10 is the origin; later frames lie straight ahead (+Z) whatever the world heading.
        assert!(pelvis(10).x.abs() < 1e-4 && pelvis(10).z.abs() < 1e-4);
        assert!((pelvis(30).z - 0.8).abs() < 1e-3 && pelvis(30).x.abs() < 1e-3);
        assert!((pelvis(30).y - 0.93).abs() < 1e-4);
        // The left wrist of a rest pose is on the character's left (+X in the window frame).
        assert!(c[30 * CONTROL_DIM + CONTROL_LEFT_WRIST.start] > 0.5);
    }

    #[test]
    fn corpus_round_trips_through_disk_and_masks_mark_waypoints_and_grasps() {
        let sk = Skeleton::canonical();
        let dir = std::env::temp_dir().join(format!("hosig_corpus_test_{}", std::process::id()));
        let mut a = CorpusClip::synthetic(walking_clip(250, 0.3));
        a.grasps.push(GraspEvent { hand: Hand::Right, grasp_frame: 100, release_frame: 190 });
        let clips = vec![a, CorpusClip::real(walking_clip(100, -2.0)), CorpusClip::real(walking_clip(200, 2.0))];
        let spec = WindowSpec::default();
        let (stats, manifest) = save_corpus(&dir, &clips, &spec, 7, &sk).unwrap();
        assert_eq!(stats.frames, 550);
        // 250 frames: starts 0, 30, 60 (+ the end at 70); 100 frames: too short; 200: 0 and 20.
        assert_eq!(manifest.windows.len(), 6);
        let loaded = load_clips(&dir).unwrap();
        assert_eq!(loaded[0].grasps, clips[0].grasps);
        assert_eq!(loaded[2].clip.frame_count(), 200);
        let data = CorpusData::load(&dir).unwrap();
        let w = data.manifest.windows[1]; // starts at 30: frames 100 and 190 fall inside
        assert_eq!(data.window_features(&w).len(), spec.len() * FEATURE_DIM);
        let (controls, mask) = data.window_controls(&w);
        assert_eq!(controls.len(), spec.len() * CONTROL_DIM);
        assert_eq!(mask[100 - 30] & MASK_RIGHT, MASK_RIGHT);
        assert_eq!(mask[190 - 30] & MASK_RIGHT, MASK_RIGHT);
        assert_eq!(mask.iter().filter(|m| **m & MASK_LEFT != 0).count(), 0);
        let waypoints = mask.iter().filter(|m| **m & MASK_PELVIS != 0).count();
        assert!(waypoints >= spec.frames / w.interval as usize, "{waypoints} waypoints at interval {}", w.interval);
        assert!(mask[..spec.prefix].iter().all(|m| *m == 0), "no hints inside the fixed prefix");
        // The window frame starts at the window's first pelvis position.
        assert!(controls[0].abs() < 1e-4 && controls[2].abs() < 1e-4);
        std::fs::remove_dir_all(&dir).ok();
        assert!(matches!(load_manifest(&dir), Err(CorpusError::Io { .. })));
    }
}
