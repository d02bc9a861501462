//! The layer rule of docs/ARCHITECTURE.md, checked on the source: runtime modules (everything a game
//! compiles: skeleton, motion, rig, scene, nav, grasp inference, diffusion inference, task, plugin,
//! ...) never import training modules (corpus, learn, eval, export, diffusion training and
//! evaluation, the grasp dataset, training and evaluation, the command line). The `training` feature
//! enforces the same rule at compile time for code that builds without it; this test also covers
//! comments' links and code under other `cfg`s, and says which file and line broke the rule.

use std::path::{Path, PathBuf};

/// Training files and folders, relative to `src/`.
const TRAINING: &[&str] = &[
    "bin/",
    "corpus/",
    "learn/",
    "eval/",
    "export.rs",
    "diffusion/train.rs",
    "diffusion/evaluate.rs",
    "grasp/dataset.rs",
    "grasp/eval.rs",
    "grasp/train.rs",
];

fn is_training(rel: &str) -> bool {
    TRAINING.iter().any(|t| if t.ends_with('/') { rel.starts_with(t) } else { rel == *t })
}

/// The paths by which `rel` (a runtime file) could name a training module.
fn forbidden(rel: &str) -> Vec<String> {
    let mut out: Vec<String> =
        ["crate::corpus", "crate::learn", "crate::eval", "crate::export", "bevy_hosig::corpus", "bevy_hosig::learn"]
            .iter()
            .map(|s| s.to_string())
            .collect();
    for m in ["train", "evaluate"] {
        out.push(format!("diffusion::{m}"));
        if rel.starts_with("diffusion/") {
            out.push(format!("super::{m}"));
        }
    }
    for m in ["dataset", "eval", "train"] {
        out.push(format!("grasp::{m}"));
        if rel.starts_with("grasp/") {
            out.push(format!("super::{m}"));
        }
    }
    out
}

/// `(line number, path named)` of every mention of a training module in a runtime file's text.
fn violations(rel: &str, text: &str) -> Vec<(usize, String)> {
    let paths = forbidden(rel);
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        for p in &paths {
            // A whole path segment: `crate::eval` must not match `crate::evaluation_seed`.
            let mut rest = line;
            while let Some(at) = rest.find(p.as_str()) {
                let after = rest[at + p.len()..].chars().next();
                if !after.is_some_and(|c| c.is_alphanumeric() || c == '_') {
                    out.push((i + 1, p.clone()));
                }
                rest = &rest[at + p.len()..];
            }
        }
    }
    out
}

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("src/ is readable") {
        let path = entry.expect("a directory entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn runtime_modules_never_import_training_modules() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    files.sort();
    let mut runtime = 0;
    let mut broken = Vec::new();
    for path in &files {
        let rel = path.strip_prefix(&src).unwrap().to_string_lossy().replace('\\', "/");
        if is_training(&rel) {
            continue;
        }
        runtime += 1;
        let text = std::fs::read_to_string(path).unwrap();
        for (line, p) in violations(&rel, &text) {
            broken.push(format!("src/{rel}:{line} names {p}"));
        }
    }
    assert!(runtime > 50, "only {runtime} runtime files found under {}", src.display());
    assert!(broken.is_empty(), "runtime files import training modules:\n{}", broken.join("\n"));
}

#[test]
fn the_check_sees_a_violation() {
    // The scanner itself: each way a runtime file could reach training code is caught, and look-alike
    // names are not.
    assert_eq!(violations("task/runner.rs", "use crate::corpus::ObjectTrack;").len(), 1);
    assert_eq!(violations("diffusion/sampler.rs", "use super::train::hint_input;").len(), 1);
    assert_eq!(violations("grasp/select.rs", "use super::{dataset, train};").len(), 0, "grouped: see below");
    assert_eq!(violations("grasp/select.rs", "use crate::grasp::train::SgapTrainer;").len(), 1);
    assert_eq!(violations("plugin/assets.rs", "/// See [`crate::learn::Progress`].").len(), 1);
    assert!(violations("scene/mod.rs", "crate::evaluation_seed(3)").is_empty());
    assert!(is_training("grasp/train.rs") && is_training("corpus/windows.rs") && !is_training("grasp/select.rs"));
}

#[test]
fn no_grouped_imports_hide_a_training_module() {
    // `use super::{dataset, ...}` names a sibling without its path; forbid the grouped form in
    // runtime files of the folders that hold training files, so the path check above stays complete.
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut broken = Vec::new();
    for dir in ["grasp", "diffusion"] {
        let mut files = Vec::new();
        rust_files(&src.join(dir), &mut files);
        for path in files {
            let rel = path.strip_prefix(&src).unwrap().to_string_lossy().replace('\\', "/");
            if is_training(&rel) {
                continue;
            }
            let text = std::fs::read_to_string(&path).unwrap();
            for (i, line) in text.lines().enumerate() {
                let grouped = ["use super::{", "use crate::grasp::{", "use crate::diffusion::{"]
                    .iter()
                    .any(|g| line.trim_start().starts_with(g));
                let mut words = line.split(|c: char| !(c.is_alphanumeric() || c == '_'));
                if grouped && words.any(|w| ["dataset", "train", "eval", "evaluate"].contains(&w)) {
                    broken.push(format!("src/{rel}:{}: {}", i + 1, line.trim()));
                }
            }
        }
    }
    assert!(broken.is_empty(), "grouped imports of a training module:\n{}", broken.join("\n"));
}
