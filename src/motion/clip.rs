//! Motion clips: a sequence of canonical poses at a fixed frame rate, with an action label per frame.
//! Stored as JSON (readable, what the CLI writes) or as a compact little-endian binary (`.hclip`).

use bevy::math::{Quat, Vec3};
use serde::{Deserialize, Serialize};

use crate::skeleton::{JOINT_COUNT, Pose};

/// The frame rate of every clip, feature and model in bevy_hosig.
pub const FPS: f32 = 30.0;

/// What the character is doing in a frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum ActionLabel {
    /// Walking: the pelvis moves over the floor.
    Walk = 0,
    /// Turning on the spot: the heading changes while the pelvis stays roughly in place.
    Turn = 1,
    /// A hand moving towards an object.
    Reach = 2,
    /// The fingers closing on an object and holding it, before it is lifted.
    Grasp = 3,
    /// Moving with an object held in the hand.
    Carry = 4,
    /// Putting a held object down onto a surface, releasing it and withdrawing the hand.
    Place = 5,
    /// Lowering from standing onto a seat.
    SitDown = 6,
    /// Seated.
    Sit = 7,
    /// Rising from a seat to standing.
    StandUp = 8,
    /// Standing without locomotion or interaction; the default label.
    #[default]
    Idle = 9,
}

impl ActionLabel {
    /// Every label, in index order.
    pub const ALL: [ActionLabel; 10] = [
        ActionLabel::Walk,
        ActionLabel::Turn,
        ActionLabel::Reach,
        ActionLabel::Grasp,
        ActionLabel::Carry,
        ActionLabel::Place,
        ActionLabel::SitDown,
        ActionLabel::Sit,
        ActionLabel::StandUp,
        ActionLabel::Idle,
    ];
    /// Number of labels, `ALL.len()`.
    pub const COUNT: usize = 10;

    /// The label's number, 0 to 9 (its byte in `.hclip` files).
    pub fn index(self) -> usize {
        self as usize
    }

    /// The label numbered `i` (see [`ActionLabel::index`]); `None` for `i >= COUNT`.
    pub fn from_index(i: usize) -> Option<Self> {
        Self::ALL.get(i).copied()
    }

    /// The snake_case name used in JSON.
    pub fn name(self) -> &'static str {
        match self {
            ActionLabel::Walk => "walk",
            ActionLabel::Turn => "turn",
            ActionLabel::Reach => "reach",
            ActionLabel::Grasp => "grasp",
            ActionLabel::Carry => "carry",
            ActionLabel::Place => "place",
            ActionLabel::SitDown => "sit_down",
            ActionLabel::Sit => "sit",
            ActionLabel::StandUp => "stand_up",
            ActionLabel::Idle => "idle",
        }
    }

    /// The label with this snake_case name (see [`ActionLabel::name`]); `None` for an unknown name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.iter().copied().find(|l| l.name() == name)
    }
}

/// Errors reading or writing clips.
#[derive(Debug, thiserror::Error)]
pub enum ClipError {
    /// Reading or writing the file failed.
    #[error("i/o error: {0}")]
    Io(#[from] std::io::Error),
    /// The text is not JSON of a clip.
    #[error("invalid clip JSON: {0}")]
    Json(#[from] serde_json::Error),
    /// Binary data that does not start with the `HCLP` magic and format version 1.
    #[error("not a bevy_hosig binary clip (bad magic or version)")]
    BadHeader,
    /// Binary data that ends before the name or the frames its header declares.
    #[error("binary clip is truncated")]
    Truncated,
    /// The data was read but is not a consistent clip (see [`MotionClip::validate`]); the message says
    /// what is wrong.
    #[error("invalid clip: {0}")]
    Invalid(String),
}

/// A motion clip of the canonical skeleton.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MotionClip {
    /// Where the clip came from (file name, generator), for humans.
    #[serde(default)]
    pub name: String,
    /// Frames per second; always [`FPS`] for clips made by bevy_hosig.
    pub fps: f32,
    /// Pelvis position in the world per frame (metres, Y up).
    pub root_translations: Vec<Vec3>,
    /// `frames x JOINT_COUNT` local rotations, frame-major.
    pub local_rotations: Vec<Quat>,
    /// Action label per frame.
    pub labels: Vec<ActionLabel>,
}

impl MotionClip {
    /// Builds a clip from poses, all labelled `label`.
    pub fn from_poses(name: impl Into<String>, poses: &[Pose], label: ActionLabel) -> Self {
        let mut clip = Self {
            name: name.into(),
            fps: FPS,
            root_translations: Vec::with_capacity(poses.len()),
            local_rotations: Vec::with_capacity(poses.len() * JOINT_COUNT),
            labels: vec![label; poses.len()],
        };
        for p in poses {
            clip.root_translations.push(p.root_translation);
            clip.local_rotations.extend_from_slice(&p.local_rotations);
        }
        clip
    }

    /// Number of frames.
    pub fn frame_count(&self) -> usize {
        self.root_translations.len()
    }

    /// Seconds from the first frame to the last, `(frames - 1) / fps`; 0 for an empty clip.
    pub fn duration_s(&self) -> f32 {
        if self.frame_count() == 0 { 0.0 } else { (self.frame_count() - 1) as f32 / self.fps }
    }

    /// The local rotations of frame `f`.
    pub fn rotations(&self, f: usize) -> &[Quat] {
        &self.local_rotations[f * JOINT_COUNT..(f + 1) * JOINT_COUNT]
    }

    /// The pose of frame `f` (root translation and local rotations); panics if `f` is out of range.
    pub fn pose(&self, f: usize) -> Pose {
        Pose { root_translation: self.root_translations[f], local_rotations: self.rotations(f).to_vec() }
    }

    /// The pose at time `t` seconds, interpolated (slerp) between frames and clamped to the clip.
    pub fn sample(&self, t: f32) -> Pose {
        let n = self.frame_count();
        let x = (t * self.fps).clamp(0.0, (n - 1) as f32);
        let i = (x.floor() as usize).min(n - 1);
        let j = (i + 1).min(n - 1);
        self.pose(i).interpolate(&self.pose(j), x - i as f32)
    }

    /// Mean horizontal pelvis speed in m/s.
    pub fn mean_root_speed(&self) -> f32 {
        let n = self.frame_count();
        if n < 2 {
            return 0.0;
        }
        let path: f32 = self
            .root_translations
            .windows(2)
            .map(|w| {
                let d = w[1] - w[0];
                (d.x * d.x + d.z * d.z).sqrt()
            })
            .sum();
        path / self.duration_s()
    }

    /// The clip mirrored left/right (for augmentation).
    pub fn mirrored(&self) -> Self {
        let poses: Vec<Pose> = (0..self.frame_count()).map(|f| self.pose(f).mirrored()).collect();
        let mut out = Self::from_poses(format!("{} (mirrored)", self.name), &poses, ActionLabel::Idle);
        out.fps = self.fps;
        out.labels = self.labels.clone();
        out
    }

    /// A sub-range of frames.
    pub fn slice(&self, range: std::ops::Range<usize>) -> Self {
        Self {
            name: self.name.clone(),
            fps: self.fps,
            root_translations: self.root_translations[range.clone()].to_vec(),
            local_rotations: self.local_rotations[range.start * JOINT_COUNT..range.end * JOINT_COUNT].to_vec(),
            labels: self.labels[range].to_vec(),
        }
    }

    /// Checks internal consistency (lengths, finite values, unit quaternions, a positive frame rate).
    pub fn validate(&self) -> Result<(), ClipError> {
        let n = self.frame_count();
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return Err(ClipError::Invalid(format!("frame rate {} is not positive", self.fps)));
        }
        if self.local_rotations.len() != n * JOINT_COUNT {
            return Err(ClipError::Invalid(format!(
                "{} rotations for {n} frames of {JOINT_COUNT} joints",
                self.local_rotations.len()
            )));
        }
        if self.labels.len() != n {
            return Err(ClipError::Invalid(format!("{} labels for {n} frames", self.labels.len())));
        }
        if let Some(f) = self.root_translations.iter().position(|t| !t.is_finite()) {
            return Err(ClipError::Invalid(format!("non-finite root translation at frame {f}")));
        }
        if let Some(i) = self.local_rotations.iter().position(|q| !q.is_finite() || (q.length() - 1.0).abs() > 1e-3) {
            return Err(ClipError::Invalid(format!(
                "rotation of joint {} at frame {} is not a unit quaternion",
                i % JOINT_COUNT,
                i / JOINT_COUNT
            )));
        }
        Ok(())
    }

    /// The clip as compact JSON, as [`MotionClip::from_json`] reads it.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("clips always serialize")
    }

    /// Parses a JSON clip and [validates](MotionClip::validate) it.
    pub fn from_json(s: &str) -> Result<Self, ClipError> {
        let clip: Self = serde_json::from_str(s)?;
        clip.validate()?;
        Ok(clip)
    }

    const MAGIC: &'static [u8; 4] = b"HCLP";
    const VERSION: u32 = 1;

    /// Compact binary: magic, version, fps, frame count, joint count, name, then per frame the root
    /// translation (3 x f32), the rotations (JOINT_COUNT x 4 x f32, xyzw) and the label (u8).
    pub fn to_bytes(&self) -> Vec<u8> {
        let n = self.frame_count();
        let mut out = Vec::with_capacity(24 + self.name.len() + n * (12 + JOINT_COUNT * 16 + 1));
        out.extend_from_slice(Self::MAGIC);
        out.extend_from_slice(&Self::VERSION.to_le_bytes());
        out.extend_from_slice(&self.fps.to_le_bytes());
        out.extend_from_slice(&(n as u32).to_le_bytes());
        out.extend_from_slice(&(JOINT_COUNT as u32).to_le_bytes());
        out.extend_from_slice(&(self.name.len() as u32).to_le_bytes());
        out.extend_from_slice(self.name.as_bytes());
        for f in 0..n {
            for v in self.root_translations[f].to_array() {
                out.extend_from_slice(&v.to_le_bytes());
            }
            for q in self.rotations(f) {
                for v in q.to_array() {
                    out.extend_from_slice(&v.to_le_bytes());
                }
            }
            out.push(self.labels[f] as u8);
        }
        out
    }

    /// Reads the binary format of [`MotionClip::to_bytes`] and [validates](MotionClip::validate) the
    /// clip; corrupt or truncated input is an error, never a panic or a huge allocation.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, ClipError> {
        let mut r = ByteReader { bytes, at: 0 };
        if r.take(4)? != Self::MAGIC || r.u32()? != Self::VERSION {
            return Err(ClipError::BadHeader);
        }
        let fps = r.f32()?;
        let n = r.u32()? as usize;
        let joints = r.u32()? as usize;
        if joints != JOINT_COUNT {
            return Err(ClipError::Invalid(format!("clip has {joints} joints, expected {JOINT_COUNT}")));
        }
        let name_len = r.u32()? as usize;
        let name = String::from_utf8(r.take(name_len)?.to_vec())
            .map_err(|_| ClipError::Invalid("clip name is not UTF-8".into()))?;
        let frame_bytes = 12 + JOINT_COUNT * 16 + 1;
        if bytes.len().saturating_sub(r.at) < n.saturating_mul(frame_bytes) {
            return Err(ClipError::Truncated);
        }
        let mut clip = Self {
            name,
            fps,
            root_translations: Vec::with_capacity(n),
            local_rotations: Vec::with_capacity(n * JOINT_COUNT),
            labels: Vec::with_capacity(n),
        };
        for _ in 0..n {
            clip.root_translations.push(Vec3::new(r.f32()?, r.f32()?, r.f32()?));
            for _ in 0..JOINT_COUNT {
                clip.local_rotations.push(Quat::from_xyzw(r.f32()?, r.f32()?, r.f32()?, r.f32()?));
            }
            let l = r.take(1)?[0] as usize;
            clip.labels
                .push(ActionLabel::from_index(l).ok_or_else(|| ClipError::Invalid(format!("unknown label {l}")))?);
        }
        clip.validate()?;
        Ok(clip)
    }

    /// Reads a clip from `.json` or binary (`.hclip`, or anything starting with the binary magic).
    pub fn load(path: &std::path::Path) -> Result<Self, ClipError> {
        let bytes = std::fs::read(path)?;
        if bytes.starts_with(Self::MAGIC) {
            Self::from_bytes(&bytes)
        } else {
            Self::from_json(std::str::from_utf8(&bytes).map_err(|_| ClipError::Invalid("not UTF-8 JSON".into()))?)
        }
    }

    /// Writes JSON, or binary when the extension is `.hclip`.
    pub fn save(&self, path: &std::path::Path) -> Result<(), ClipError> {
        if path.extension().is_some_and(|e| e == "hclip") {
            std::fs::write(path, self.to_bytes())?;
        } else {
            std::fs::write(path, self.to_json())?;
        }
        Ok(())
    }
}

struct ByteReader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl ByteReader<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], ClipError> {
        let end = self.at.checked_add(n).ok_or(ClipError::Truncated)?;
        let s = self.bytes.get(self.at..end).ok_or(ClipError::Truncated)?;
        self.at = end;
        Ok(s)
    }
    fn u32(&mut self) -> Result<u32, ClipError> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
    fn f32(&mut self) -> Result<f32, ClipError> {
        Ok(f32::from_le_bytes(self.take(4)?.try_into().unwrap()))
    }
}

/// The trajectory of a handled object, one entry per clip frame: the centre of its base (the point
/// resting on a surface) and its rotation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObjectTrack {
    /// bottle, cup, mouse, book, bowl, can (see `scene::objects::OBJECT_KINDS`).
    pub kind: String,
    /// Bounding size in its own frame (x, y, z), metres.
    pub size: Vec3,
    /// World position of the base centre per frame (metres).
    pub positions: Vec<Vec3>,
    /// World rotation of the object per frame, about its base centre.
    pub rotations: Vec<Quat>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::Skeleton;

    fn clip() -> MotionClip {
        let sk = Skeleton::canonical();
        let poses: Vec<Pose> = (0..20)
            .map(|f| {
                let mut p = Pose::rest(&sk);
                p.root_translation.z = f as f32 * 0.04;
                p.local_rotations[4] = Quat::from_rotation_x(f as f32 * 0.05);
                p
            })
            .collect();
        let mut c = MotionClip::from_poses("test", &poses, ActionLabel::Walk);
        c.labels[19] = ActionLabel::Idle;
        c
    }

    #[test]
    fn json_and_binary_round_trip() {
        let c = clip();
        assert_eq!(MotionClip::from_json(&c.to_json()).unwrap(), c);
        assert_eq!(MotionClip::from_bytes(&c.to_bytes()).unwrap(), c);
        assert!(c.to_bytes().len() < c.to_json().len());
    }

    #[test]
    fn binary_rejects_bad_input_without_panicking() {
        let bytes = clip().to_bytes();
        for cut in [0, 3, 8, 20, 30, bytes.len() - 1] {
            assert!(MotionClip::from_bytes(&bytes[..cut]).is_err());
        }
        let mut bad = bytes.clone();
        bad[0] = b'X';
        assert!(matches!(MotionClip::from_bytes(&bad), Err(ClipError::BadHeader)));
        let mut huge = bytes.clone();
        huge[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(MotionClip::from_bytes(&huge).is_err());
    }

    #[test]
    fn speed_sampling_and_labels() {
        let c = clip();
        assert!((c.mean_root_speed() - 1.2).abs() < 1e-4);
        let p = c.sample(0.5 / 30.0);
        assert!((p.root_translation.z - 0.02).abs() < 1e-6);
        for l in ActionLabel::ALL {
            assert_eq!(ActionLabel::from_name(l.name()), Some(l));
            assert_eq!(ActionLabel::from_index(l.index()), Some(l));
        }
        assert_eq!(serde_json::to_string(&ActionLabel::SitDown).unwrap(), "\"sit_down\"");
    }
}
