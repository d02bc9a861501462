//! A deterministic mutation fuzzer for the BVH parser: real files from `shared/data/cmu-mocap`
//! (cut to their header and first rows) and a small mixed-channel file are mutated at random, and
//! `parse_bvh` must return `Ok` or `Err` without panicking, with errors that point at a line of the
//! input. Skips (with a message) where the data folder is absent.
//!
//! Every case is seeded on its own (`BASE_SEED ^ case`), so a failure is reproducible from the case
//! number alone; failing inputs are also written to `CARGO_TARGET_TMPDIR`. Set `BVH_FUZZ_CASES` to
//! run more (or fewer) cases than the default.

use std::collections::BTreeMap;
use std::fs;
use std::panic::{self, AssertUnwindSafe};
use std::path::Path;
use std::time::Instant;

use bevy_hosig::bvh::{BvhError, parse_bvh};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const DATA_DIR: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/cmu-mocap");

/// Real files used as seeds: both conversions, several subjects (so several skeletons).
const SEED_FILES: &[&str] =
    &["mb-hahne-2010/02_01.bvh", "mb-hahne-2010/09_12.bvh", "daz-hahne/07_01.bvh", "daz-hahne/14_08.bvh"];

/// Frame rows kept per seed: enough to exercise the motion parser, few enough to stay fast.
const ROWS_PER_SEED: usize = 40;

/// Cases in a default test run.
const DEFAULT_CASES: usize = 25_000;

const BASE_SEED: u64 = 0xB0B5_1DE5_F022_0001;

/// Channel orders of all kinds, positions on a non-root joint, a channel-less joint and an End
/// Site: what the real files do not cover.
const MIXED_SEED: &str = "HIERARCHY
ROOT root
{
\tOFFSET 0 0 0
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
\tJOINT a
\t{
\t\tOFFSET 1 0 0
\t\tCHANNELS 3 Xrotation Yrotation Zrotation
\t\tJOINT b
\t\t{
\t\t\tOFFSET 0 2 0
\t\t\tCHANNELS 4 Yrotation Xposition Zrotation Xrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 0 1
\t\t\t}
\t\t}
\t}
\tJOINT c
\t{
\t\tOFFSET -1 0 0
\t\tCHANNELS 0
\t}
}
MOTION
Frames: 3
Frame Time: .0083333
0 0 0 0 0 0 0 0 0 0 0 0 0
1 2 3 90 0 0 0 0 0 0 0.5 0 0
-1.5e1 2E-3 3 -90 45 30 10 20 30 40 -0.5 7 8
";

/// Replacements for numbers: overflow, NaN, malformed, empty, huge integers, near-f32-limit values.
const GARBAGE_NUMBERS: &[&str] = &[
    "1e999",
    "-1e999",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "infinity",
    "-",
    "+",
    "1.2.3",
    "",
    "1e",
    ".",
    "e5",
    "1,5",
    "0x10",
    "99999999999999999999999",
    "18446744073709551616",
    "4294967296",
    "-0",
    "3.4e38",
    "3.5e38",
    "1e-50",
    "{",
    "}",
    "Xrotation",
    "\u{0}",
    "\u{e9}",
    "0.0.0",
    "--1",
    "1e+",
    "٣",
];

const FRAME_COUNTS: &[&str] = &[
    "0",
    "-1",
    "4294967296",
    "99999999999",
    "18446744073709551615",
    "18446744073709551616",
    "1",
    "39",
    "41",
    "1e3",
    "abc",
    "",
    " ",
    "+40",
];

const CHANNEL_COUNTS: &[&str] = &["0", "1", "2", "3", "4", "5", "6", "7", "8", "-1", "99999999999999999999", "x", ""];

/// Tokens a rename may substitute: keywords, channel names, punctuation.
const TOKENS: &[&str] = &[
    "HIERARCHY",
    "ROOT",
    "JOINT",
    "End",
    "Site",
    "OFFSET",
    "CHANNELS",
    "MOTION",
    "Frames:",
    "Frame",
    "Time:",
    "Xposition",
    "Yposition",
    "Zposition",
    "Xrotation",
    "Yrotation",
    "Zrotation",
    "Wrotation",
    "{",
    "}",
    ":",
    "Hips",
    "hip",
    "LeftUpLeg",
    "abdomen",
    "0",
    "1",
    "joint",
    "End Site",
];

fn seeds() -> Option<Vec<(String, String)>> {
    if !Path::new(DATA_DIR).is_dir() {
        return None;
    }
    let mut seeds = Vec::new();
    for file in SEED_FILES {
        let path = Path::new(DATA_DIR).join(file);
        let text = fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        seeds.push((file.to_string(), cut_to_rows(&text, ROWS_PER_SEED)));
    }
    seeds.push(("<mixed channel orders>".to_string(), MIXED_SEED.to_string()));
    Some(seeds)
}

/// The header plus the first `rows` frame rows, with `Frames:` rewritten to match.
fn cut_to_rows(text: &str, rows: usize) -> String {
    let mut out = String::new();
    let mut rows_left = None;
    for line in text.lines() {
        match rows_left {
            Some(0) => break,
            Some(ref mut left) => {
                out.push_str(line);
                *left -= 1;
            }
            None if line.trim_start().starts_with("Frames:") => out.push_str(&format!("Frames: {rows}")),
            None => {
                out.push_str(line);
                if line.trim_start().starts_with("Frame Time:") {
                    rows_left = Some(rows);
                }
            }
        }
        out.push('\n');
    }
    out
}

fn pick<'a, T>(rng: &mut ChaCha8Rng, items: &'a [T]) -> &'a T {
    &items[rng.random_range(0..items.len())]
}

/// Byte ranges of the whitespace-separated words of `text`.
fn word_spans(text: &str) -> Vec<(usize, usize)> {
    let mut spans = Vec::new();
    let mut start = None;
    for (i, c) in text.char_indices() {
        match (c.is_whitespace(), start) {
            (true, Some(s)) => {
                spans.push((s, i));
                start = None;
            }
            (false, None) => start = Some(i),
            _ => {}
        }
    }
    if let Some(s) = start {
        spans.push((s, text.len()));
    }
    spans
}

fn replace_range(text: &str, (start, end): (usize, usize), with: &str) -> String {
    let mut out = String::with_capacity(text.len() + with.len());
    out.push_str(&text[..start]);
    out.push_str(with);
    out.push_str(&text[end..]);
    out
}

fn floor_char_boundary(text: &str, mut index: usize) -> usize {
    index = index.min(text.len());
    while !text.is_char_boundary(index) {
        index -= 1;
    }
    index
}

/// Replaces one random word that satisfies `wanted` (or any word if none does).
fn replace_word(rng: &mut ChaCha8Rng, text: &str, wanted: impl Fn(&str) -> bool, with: &str) -> String {
    let spans = word_spans(text);
    if spans.is_empty() {
        return with.to_string();
    }
    let matching: Vec<(usize, usize)> = spans.iter().copied().filter(|&(s, e)| wanted(&text[s..e])).collect();
    let span = if matching.is_empty() { *pick(rng, &spans) } else { *pick(rng, &matching) };
    replace_range(text, span, with)
}

/// The value word after a `label` word (`CHANNELS`, `Frames:`), chosen at random among all.
fn replace_value_after(rng: &mut ChaCha8Rng, text: &str, label: &str, with: &str) -> String {
    let spans = word_spans(text);
    let values: Vec<(usize, usize)> =
        spans.windows(2).filter(|pair| &text[pair[0].0..pair[0].1] == label).map(|pair| pair[1]).collect();
    if values.is_empty() {
        return text.to_string();
    }
    replace_range(text, *pick(rng, &values), with)
}

fn looks_numeric(word: &str) -> bool {
    word.starts_with(|c: char| c.is_ascii_digit() || c == '-' || c == '.')
}

/// Applies one random mutation, returning the new text and the mutation's name.
fn mutate(rng: &mut ChaCha8Rng, text: &str, seeds: &[(String, String)]) -> (String, &'static str) {
    let mut lines: Vec<&str> = text.split('\n').collect();
    let line_index = rng.random_range(0..lines.len());
    match rng.random_range(0..17) {
        0 => {
            let cut = floor_char_boundary(text, rng.random_range(0..=text.len()));
            (text[..cut].to_string(), "truncate")
        }
        1 => {
            lines.remove(line_index);
            (lines.join("\n"), "delete line")
        }
        2 => {
            let line = lines[line_index];
            lines.insert(line_index, line);
            (lines.join("\n"), "duplicate line")
        }
        3 => {
            let other = rng.random_range(0..lines.len());
            lines.swap(line_index, other);
            (lines.join("\n"), "swap lines")
        }
        4 | 5 => {
            let garbage = *pick(rng, GARBAGE_NUMBERS);
            (replace_word(rng, text, looks_numeric, garbage), "garbage number")
        }
        6 => {
            let count = *pick(rng, CHANNEL_COUNTS);
            (replace_value_after(rng, text, "CHANNELS", count), "channel count")
        }
        7 => {
            let at = floor_char_boundary(text, rng.random_range(0..=text.len()));
            let brace = *pick(rng, &["{", "}", " { ", " } ", "\n{\n", "\n}\n", "{}"]);
            (replace_range(text, (at, at), brace), "insert brace")
        }
        8 => {
            let braces: Vec<usize> = text.match_indices(['{', '}']).map(|(i, _)| i).collect();
            if braces.is_empty() {
                return (text.to_string(), "delete brace (none)");
            }
            let at = *pick(rng, &braces);
            (replace_range(text, (at, at + 1), ""), "delete brace")
        }
        9 => {
            let token = *pick(rng, TOKENS);
            (replace_word(rng, text, |_| true, token), "rename token")
        }
        10 => {
            let mut bytes = text.as_bytes().to_vec();
            if bytes.is_empty() {
                return (String::new(), "flip bytes (empty)");
            }
            for _ in 0..rng.random_range(1..=8) {
                let at = rng.random_range(0..bytes.len());
                bytes[at] ^= rng.random_range(1..=255u8);
            }
            (String::from_utf8_lossy(&bytes).into_owned(), "flip bytes")
        }
        11 => {
            let count = *pick(rng, FRAME_COUNTS);
            (replace_value_after(rng, text, "Frames:", count), "frame count")
        }
        12 => {
            let variant = rng.random_range(0..4);
            let name = ["CRLF", "tabs to spaces", "merge words", "strip newlines"][variant];
            let out = match variant {
                0 => text.replace('\n', "\r\n"),
                1 => text.replace('\t', "   "),
                2 => {
                    // Glue two neighbouring words together.
                    let spans = word_spans(text);
                    if spans.len() < 2 {
                        text.to_string()
                    } else {
                        let i = rng.random_range(0..spans.len() - 1);
                        replace_range(text, (spans[i].1, spans[i + 1].0), "")
                    }
                }
                _ => lines[..line_index].join(" ") + "\n" + &lines[line_index..].join("\n"),
            };
            (out, name)
        }
        13 => {
            // Deep nesting, possibly past the parser's cap.
            let depth = rng.random_range(1..=400);
            let mut chunk = String::new();
            for level in 0..depth {
                chunk.push_str(&format!("JOINT deep{level}\n{{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n"));
            }
            if rng.random_bool(0.5) {
                chunk.push_str(&"}\n".repeat(depth));
            }
            lines.insert(line_index, &chunk);
            (lines.join("\n"), "deep nesting")
        }
        14 => {
            // A line from another seed: right shape, wrong place or wrong length.
            let (_, donor) = pick(rng, seeds);
            let donor_lines: Vec<&str> = donor.lines().collect();
            let line = *pick(rng, &donor_lines);
            lines[line_index] = line;
            (lines.join("\n"), "foreign line")
        }
        15 => {
            let line = lines[line_index];
            let cut = floor_char_boundary(line, rng.random_range(0..=line.len()));
            lines[line_index] = &line[..cut];
            (lines.join("\n"), "cut line")
        }
        _ => {
            let at = floor_char_boundary(text, rng.random_range(0..=text.len()));
            let junk = *pick(rng, &[" ", "\t", "\r", "\n", "\u{feff}", "\u{a0}", "\0", "é", " 0 ", ":", "\n\n\n"]);
            (replace_range(text, (at, at), junk), "insert junk")
        }
    }
}

/// Parses and checks the result's invariants; panics (caught by the caller) on a violation.
fn check(text: &str) -> Result<(), BvhError> {
    let bvh = parse_bvh(text)?;
    assert_eq!(bvh.motion.len(), bvh.frames * bvh.channels_per_frame, "motion size");
    let mut next_channel = 0;
    for (index, joint) in bvh.joints.iter().enumerate() {
        assert!(joint.parent.is_none_or(|parent| parent < index), "parent after child");
        assert_eq!(joint.channel_offset, next_channel, "channel offsets not contiguous");
        assert!(joint.channels.len() <= 6, "more than 6 channels");
        next_channel += joint.channels.len();
        assert!(joint.offset.is_finite(), "non-finite offset");
    }
    assert_eq!(next_channel, bvh.channels_per_frame, "channels per frame");
    assert!(bvh.frame_time.is_finite() && bvh.frame_time > 0.0, "frame time");
    assert!(bvh.motion.iter().all(|v| v.is_finite()), "non-finite motion value");
    if bvh.frames > 0 && bvh.channels_per_frame > 0 {
        let _ = bvh.world_positions(0);
        let _ = bvh.world_positions(bvh.frames - 1);
    }
    Ok(())
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(message) = payload.downcast_ref::<&str>() {
        message.to_string()
    } else if let Some(message) = payload.downcast_ref::<String>() {
        message.clone()
    } else {
        "non-string panic".to_string()
    }
}

fn variant_name(error: &BvhError) -> String {
    let debug = format!("{error:?}");
    debug.split([' ', '{', '(']).next().unwrap_or("").to_string()
}

#[test]
fn mutated_files_never_panic() {
    let Some(seeds) = seeds() else {
        eprintln!("skipping: {DATA_DIR} is absent");
        return;
    };
    for (name, seed) in &seeds {
        if let Err(error) = parse_bvh(seed) {
            panic!("seed {name} does not parse before mutation: {error}");
        }
    }
    let cases: usize = std::env::var("BVH_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(DEFAULT_CASES);

    let started = Instant::now();
    let mut ok = 0usize;
    let mut errors: BTreeMap<String, usize> = BTreeMap::new();
    let mut failures: Vec<String> = Vec::new();
    for case in 0..cases {
        let mut rng = ChaCha8Rng::seed_from_u64(BASE_SEED ^ case as u64);
        let (seed_name, seed) = pick(&mut rng, &seeds);
        let mut text = seed.clone();
        let mut applied = Vec::new();
        for _ in 0..rng.random_range(1..=3) {
            let (mutated, mutation) = mutate(&mut rng, &text, &seeds);
            text = mutated;
            applied.push(mutation);
        }

        let outcome = panic::catch_unwind(AssertUnwindSafe(|| check(&text)));
        let problem = match outcome {
            Ok(Ok(())) => {
                ok += 1;
                None
            }
            Ok(Err(error)) => {
                *errors.entry(variant_name(&error)).or_default() += 1;
                let line_count = text.lines().count();
                let message = error.to_string();
                if error.line() == 0 || error.line() > line_count + 1 {
                    Some(format!("error line {} outside 1..={}: {message}", error.line(), line_count + 1))
                } else if message.contains('\n') || message.contains('\r') {
                    Some(format!("multi-line message: {message:?}"))
                } else {
                    None
                }
            }
            Err(payload) => Some(format!("panicked: {}", panic_message(payload.as_ref()))),
        };
        if let Some(problem) = problem {
            let dump = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("bvh_fuzz_case_{case}.bvh"));
            let _ = fs::write(&dump, &text);
            failures.push(format!(
                "case {case} (seed {seed_name}, mutations {applied:?}): {problem}; input written to {}",
                dump.display()
            ));
        }
    }

    let elapsed = started.elapsed();
    let error_count: usize = errors.values().sum();
    eprintln!(
        "bvh fuzz: {cases} mutated inputs from {} seeds in {:.2} s: {ok} Ok, {error_count} Err",
        seeds.len(),
        elapsed.as_secs_f64()
    );
    for (variant, count) in &errors {
        eprintln!("  {variant}: {count}");
    }
    assert!(failures.is_empty(), "{} failing cases:\n{}", failures.len(), failures.join("\n"));
}
