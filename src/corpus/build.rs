//! `hosig corpus build`: the whole corpus from the CMU capture, deterministic for a seed.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use crate::corpus::quality::{ClipQuality, QualitySummary, check_clip};
use crate::corpus::real::{RealCorpusError, load_real_clips};
use crate::corpus::windows::{CorpusError, WindowSpec, save_corpus};
use crate::corpus::{ClipSource, CorpusClip};
use crate::motion::ActionLabel;
use crate::skeleton::Skeleton;

/// How much of each part to make.
#[derive(Clone, Debug, PartialEq)]
pub struct CorpusBuildOptions {
    /// Folder holding the CMU conversions (see [`crate::corpus::real::default_cmu_root`]).
    pub cmu_root: PathBuf,
    /// Seed of every random choice in synthesis; the same seed gives the same corpus.
    pub seed: u64,
    /// Minutes of locomotion along random curved paths.
    pub locomotion_minutes: f32,
    /// Minutes of pick-and-place episodes and of sit episodes.
    pub pick_place_minutes: f32,
    /// Minutes of sit episodes.
    pub sit_minutes: f32,
    /// How clips are cut into training windows.
    pub spec: WindowSpec,
}

impl CorpusBuildOptions {
    /// Defaults for a full build: seed 1, 30 min of locomotion, 20 min each of pick-and-place and sitting.
    pub fn new(cmu_root: PathBuf) -> Self {
        Self {
            cmu_root,
            seed: 1,
            locomotion_minutes: 30.0,
            pick_place_minutes: 20.0,
            sit_minutes: 20.0,
            spec: WindowSpec::default(),
        }
    }
}

/// Why the corpus could not be built.
#[derive(Debug, thiserror::Error)]
pub enum CorpusBuildError {
    /// Loading the CMU clips failed.
    #[error(transparent)]
    Real(#[from] RealCorpusError),
    /// Cutting or saving the windows failed.
    #[error(transparent)]
    Corpus(#[from] CorpusError),
    /// The locomotion library could not be built from the real clips (the message says why).
    #[error("locomotion synthesis failed: {0}")]
    Locomotion(String),
}

/// What `hosig corpus build --json` prints.
#[derive(Clone, Debug, Serialize)]
pub struct CorpusSummary {
    /// Minutes of frames per action label name, over all clips.
    pub minutes: BTreeMap<String, f32>,
    /// Number of training windows saved.
    pub windows: usize,
    /// Minutes of motion-capture clips (mirrored copies included).
    pub real_minutes: f32,
    /// Minutes of synthesized clips.
    pub synthetic_minutes: f32,
    /// Number of clips, real and synthetic.
    pub clips: usize,
    /// Quality checks over the real clips.
    pub quality_real: QualitySummary,
    /// Quality checks over the synthetic clips.
    pub quality_synthetic: QualitySummary,
    /// Wall-clock time of the build (s).
    pub build_seconds: f64,
}

/// Minutes per label over clips.
pub fn label_minutes(clips: &[CorpusClip]) -> BTreeMap<String, f32> {
    let mut frames = [0usize; ActionLabel::COUNT];
    for c in clips {
        for l in &c.clip.labels {
            frames[l.index()] += 1;
        }
    }
    ActionLabel::ALL.iter().map(|l| (l.name().to_string(), frames[l.index()] as f32 / 30.0 / 60.0)).collect()
}

fn minutes_of(clips: &[CorpusClip], source: ClipSource) -> f32 {
    clips.iter().filter(|c| c.source == source).map(|c| c.clip.frame_count()).sum::<usize>() as f32 / 30.0 / 60.0
}

/// Every clip of the corpus, in a fixed order: real, locomotion, interactions.
pub fn corpus_clips(opts: &CorpusBuildOptions) -> Result<Vec<CorpusClip>, CorpusBuildError> {
    let real = load_real_clips(&opts.cmu_root)?;
    let mut clips = real;
    clips.extend(synthetic_clips(&clips, opts)?);
    Ok(clips)
}

fn synthetic_clips(real: &[CorpusClip], opts: &CorpusBuildOptions) -> Result<Vec<CorpusClip>, CorpusBuildError> {
    use crate::corpus::interaction::{InteractionSetSpec, synthesize_interactions_with};
    use crate::corpus::locomotion::{LocomotionLibrary, synthesize_locomotion_set};
    let lib = LocomotionLibrary::from_clips(real).map_err(|e| CorpusBuildError::Locomotion(e.to_string()))?;
    let mut out = synthesize_locomotion_set(&lib, opts.locomotion_minutes, opts.seed);
    out.extend(synthesize_interactions_with(
        &lib,
        &InteractionSetSpec {
            pick_place_minutes: opts.pick_place_minutes,
            sit_minutes: opts.sit_minutes,
            seed: opts.seed.wrapping_add(1),
        },
    ));
    Ok(out)
}

/// Builds the corpus into `out` and reports it.
pub fn build_corpus(opts: &CorpusBuildOptions, out: &Path) -> Result<CorpusSummary, CorpusBuildError> {
    let started = Instant::now();
    let skeleton = Skeleton::canonical();
    let clips = corpus_clips(opts)?;
    let limits = |p: &crate::skeleton::Pose| {
        crate::skeleton::limits::limit_violations(p).iter().map(|(_, over)| *over).fold(0.0f32, f32::max)
    };
    let quality: Vec<ClipQuality> = clips.iter().map(|c| check_clip(c, &skeleton, Some(&limits))).collect();
    let (quality_real, quality_synthetic) = QualitySummary::by_source(&clips, &quality);
    let (_, manifest) = save_corpus(out, &clips, &opts.spec, opts.seed, &skeleton)?;
    Ok(CorpusSummary {
        minutes: label_minutes(&clips),
        windows: manifest.windows.len(),
        real_minutes: minutes_of(&clips, ClipSource::Real),
        synthetic_minutes: minutes_of(&clips, ClipSource::Synthetic),
        clips: clips.len(),
        quality_real,
        quality_synthetic,
        build_seconds: started.elapsed().as_secs_f64(),
    })
}
