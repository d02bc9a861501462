//! A robust parser for Biovision Hierarchy (`.bvh`) motion capture files.
//!
//! The parser accepts what real exporters write: any channel order, 0 to 6 channels on any joint
//! (position channels on non-root joints too), `End Site` blocks, several `ROOT`s, tabs, spaces
//! and CRLF line endings, keywords in any letter case, a UTF-8 byte order mark, `Frame Time:` with
//! or without a leading zero and numbers in scientific notation. Line breaks only matter in the
//! MOTION section (one frame row per line): a whole hierarchy on one line parses.
//!
//! It is meant for untrusted input: it never panics, never recurses (nesting is tracked on an
//! explicit stack, capped at [`MAX_DEPTH`]), never preallocates from a count found in the file
//! beyond what the text itself could hold, and reports every problem as a [`BvhError`] carrying the
//! 1-based line number (lines end at `\n`, as in `str::lines` and text editors).
//!
//! # Translation convention
//!
//! For every joint, root included, the local translation is `OFFSET + position channels`: a
//! position channel adds its value to the offset along its axis, and absent position axes keep the
//! offset's value. Root OFFSETs are zero in practically every file, so for the root this is the
//! usual "translation = position channels"; for non-root joints it is the common reading of
//! position channels as a displacement from the rest offset.
//!
//! # Rotation convention
//!
//! Rotation channels are Euler angles in degrees, composed in the order they are listed, for column
//! vectors: `Zrotation Yrotation Xrotation` gives `Rz * Ry * Rx` (which equals
//! `Quat::from_euler(EulerRot::ZYX, z, y, x)`), so the last listed axis is applied to a vector first.

use std::collections::HashMap;
use std::fmt;

use bevy::math::{Quat, Vec3};

/// The deepest joint nesting the parser accepts; deeper files fail with [`BvhError::TooDeep`].
///
/// Real skeletons are a few dozen levels deep at most; the cap keeps forward kinematics and any
/// recursive consumer of the hierarchy far from a stack overflow.
pub const MAX_DEPTH: usize = 256;

/// The longest excerpt of offending text an error message quotes; longer tokens are cut.
const MAX_QUOTED_CHARS: usize = 48;

/// One animated degree of freedom of a joint, as named in a `CHANNELS` line.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Channel {
    /// Translation along X, in file units.
    Xposition,
    /// Translation along Y, in file units.
    Yposition,
    /// Translation along Z, in file units.
    Zposition,
    /// Rotation about X, in degrees.
    Xrotation,
    /// Rotation about Y, in degrees.
    Yrotation,
    /// Rotation about Z, in degrees.
    Zrotation,
}

impl Channel {
    /// All channels, positions first.
    pub const ALL: [Channel; 6] = [
        Channel::Xposition,
        Channel::Yposition,
        Channel::Zposition,
        Channel::Xrotation,
        Channel::Yrotation,
        Channel::Zrotation,
    ];

    /// Parses a channel name as written in BVH files, ignoring ASCII letter case
    /// (`Xrotation`, `XROTATION` and `xRotation` are all accepted).
    pub fn from_name(name: &str) -> Option<Channel> {
        Channel::ALL.into_iter().find(|channel| channel.name().eq_ignore_ascii_case(name))
    }

    /// The canonical BVH spelling, e.g. `"Zrotation"`.
    pub fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }

    /// Whether the channel is a translation along its axis.
    pub fn is_position(self) -> bool {
        matches!(self, Channel::Xposition | Channel::Yposition | Channel::Zposition)
    }

    /// Whether the channel is a rotation (in degrees) about its axis.
    pub fn is_rotation(self) -> bool {
        !self.is_position()
    }

    /// The unit axis the channel translates along or rotates about.
    pub fn axis(self) -> Vec3 {
        match self {
            Channel::Xposition | Channel::Xrotation => Vec3::X,
            Channel::Yposition | Channel::Yrotation => Vec3::Y,
            Channel::Zposition | Channel::Zrotation => Vec3::Z,
        }
    }
}

impl fmt::Display for Channel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// One `ROOT` or `JOINT` of the hierarchy.
#[derive(Clone, Debug, PartialEq)]
pub struct BvhJoint {
    /// The joint name; names of several words (`JOINT Left Hip`) are joined with single spaces.
    pub name: String,
    /// Index of the parent joint in [`BvhFile::joints`]; `None` for a root. Always smaller than the
    /// joint's own index, because joints are stored in file (depth-first) order.
    pub parent: Option<usize>,
    /// Rest offset from the parent joint, in file units.
    pub offset: Vec3,
    /// The joint's channels in the order listed (and the order of their values in a frame row).
    pub channels: Vec<Channel>,
    /// Index of the joint's first channel value in a frame row.
    pub channel_offset: usize,
    /// Offset of the joint's `End Site`, if it has one (the tip of a leaf bone).
    pub end_site: Option<Vec3>,
}

/// A parsed BVH file: the joint hierarchy and the motion table.
#[derive(Clone, Debug, PartialEq)]
pub struct BvhFile {
    /// Joints in file order (parents before children).
    pub joints: Vec<BvhJoint>,
    /// Seconds per frame, from `Frame Time:`; always finite and positive.
    pub frame_time: f64,
    /// Number of frames, from `Frames:`.
    pub frames: usize,
    /// Number of values in one frame row: the sum of all joints' channel counts.
    pub channels_per_frame: usize,
    /// The motion table, `frames x channels_per_frame` values, row-major.
    pub motion: Vec<f32>,
}

impl BvhFile {
    /// Index of the joint with this exact name.
    pub fn joint_by_name(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|joint| joint.name == name)
    }

    /// The channel values of frame `frame` (0-based), `channels_per_frame` of them.
    ///
    /// # Panics
    ///
    /// If `frame >= self.frames`, like slice indexing.
    pub fn frame(&self, frame: usize) -> &[f32] {
        assert!(frame < self.frames, "BVH frame {frame} out of range: the file has {} frames", self.frames);
        let start = frame * self.channels_per_frame;
        &self.motion[start..start + self.channels_per_frame]
    }

    /// The local transform of `joint` at `frame`, relative to its parent: translation and rotation.
    ///
    /// Translation is `offset + position channels` (see the module docs); rotation composes the
    /// rotation channels in listed order, for column vectors, from angles in degrees.
    ///
    /// # Panics
    ///
    /// If `joint` or `frame` is out of range.
    pub fn local_transform(&self, joint: usize, frame: usize) -> (Vec3, Quat) {
        let joint = &self.joints[joint];
        let row = self.frame(frame);
        let mut translation = joint.offset;
        let mut rotation = Quat::IDENTITY;
        for (k, &channel) in joint.channels.iter().enumerate() {
            // A hand-built BvhFile may have inconsistent offsets; a missing value reads as 0.
            let value = joint.channel_offset.checked_add(k).and_then(|i| row.get(i)).copied().unwrap_or(0.0);
            if channel.is_position() {
                translation += channel.axis() * value;
            } else {
                rotation *= Quat::from_axis_angle(channel.axis(), value.to_radians());
            }
        }
        (translation, rotation.normalize())
    }

    /// World transforms (position, rotation) of every joint at `frame`, by forward kinematics.
    ///
    /// # Panics
    ///
    /// If `frame` is out of range.
    pub fn world_transforms(&self, frame: usize) -> Vec<(Vec3, Quat)> {
        let mut world: Vec<(Vec3, Quat)> = Vec::with_capacity(self.joints.len());
        for (index, joint) in self.joints.iter().enumerate() {
            let (translation, rotation) = self.local_transform(index, frame);
            // Parents come first, so `world` already holds them; a hand-built file whose parent
            // index is not earlier is treated as a root instead of panicking.
            let parent = joint.parent.filter(|&p| p < index).and_then(|p| world.get(p)).copied();
            world.push(match parent {
                Some((parent_position, parent_rotation)) => {
                    (parent_position + parent_rotation * translation, parent_rotation * rotation)
                }
                None => (translation, rotation),
            });
        }
        world
    }

    /// World positions of every joint at `frame`, by forward kinematics.
    ///
    /// # Panics
    ///
    /// If `frame` is out of range.
    pub fn world_positions(&self, frame: usize) -> Vec<Vec3> {
        self.world_transforms(frame).into_iter().map(|(position, _)| position).collect()
    }
}

/// Why a BVH text could not be parsed. Every variant carries the 1-based line number.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BvhError {
    /// The text ended while more was required.
    #[error("line {line}: unexpected end of file, expected {expected}")]
    UnexpectedEof {
        /// 1-based line on which the text ended.
        line: usize,
        /// What the grammar needed next, e.g. `"OFFSET"`.
        expected: &'static str,
    },
    /// A token that does not fit the grammar at this point.
    #[error("line {line}: expected {expected}, found {found:?}")]
    UnexpectedToken {
        /// 1-based line of the token.
        line: usize,
        /// What the grammar allows here, e.g. `"ROOT or MOTION"`.
        expected: &'static str,
        /// The offending text, cut after 48 characters (then `...`).
        found: String,
    },
    /// A token that should be a number (of the stated kind) but is not one.
    #[error("line {line}: expected {expected}, found {found:?}")]
    BadNumber {
        /// 1-based line of the token.
        line: usize,
        /// The kind of number required, e.g. `"a positive frame time in seconds"`.
        expected: &'static str,
        /// The offending text, cut after 48 characters (then `...`).
        found: String,
    },
    /// A number that is NaN, infinite, or too large for a 32-bit float (`1e999`).
    #[error("line {line}: number {found:?} is not finite")]
    NonFiniteNumber {
        /// 1-based line of the number.
        line: usize,
        /// The offending text, cut after 48 characters (then `...`).
        found: String,
    },
    /// A `CHANNELS` entry that is not one of the six channel names.
    #[error(
        "line {line}: unknown channel {found:?}, expected one of Xposition Yposition Zposition Xrotation Yrotation Zrotation"
    )]
    UnknownChannel {
        /// 1-based line of the unrecognised word.
        line: usize,
        /// The unrecognised word, cut after 48 characters (then `...`).
        found: String,
    },
    /// `CHANNELS N` followed by a different number of channel names.
    #[error("line {line}: CHANNELS declares {declared} channels but lists {listed}")]
    ChannelCountMismatch {
        /// 1-based line of the channel count.
        line: usize,
        /// The count written after `CHANNELS`.
        declared: usize,
        /// How many channel names follow it.
        listed: usize,
    },
    /// The same channel listed twice for one joint.
    #[error("line {line}: channel {channel} listed twice for joint {joint:?}")]
    DuplicateChannel {
        /// 1-based line of the second occurrence.
        line: usize,
        /// The joint's name, cut after 48 characters (then `...`).
        joint: String,
        /// The channel listed twice.
        channel: Channel,
    },
    /// Two joints with the same name.
    #[error("line {line}: duplicate joint name {name:?}, first defined on line {first_line}")]
    DuplicateJoint {
        /// 1-based line of the second definition's `ROOT`/`JOINT` keyword.
        line: usize,
        /// The repeated name, cut after 48 characters (then `...`).
        name: String,
        /// 1-based line of the first definition.
        first_line: usize,
    },
    /// The `HIERARCHY` section holds no `ROOT`.
    #[error("line {line}: no ROOT joint in the HIERARCHY section")]
    NoRoot {
        /// 1-based line where `MOTION` or the end of the text was reached.
        line: usize,
    },
    /// Joints nested deeper than [`MAX_DEPTH`].
    #[error("line {line}: joints nested deeper than {max} levels")]
    TooDeep {
        /// 1-based line of the `JOINT` keyword that exceeds the limit.
        line: usize,
        /// The limit, [`MAX_DEPTH`].
        max: usize,
    },
    /// The hierarchy is not followed by a `MOTION` section.
    #[error("line {line}: missing MOTION section after the hierarchy")]
    MissingMotion {
        /// 1-based line on which the text ended.
        line: usize,
    },
    /// `Frames:` times the channel count does not fit in memory.
    #[error("line {line}: Frames: {frames} with {channels} channels per frame is too large")]
    FrameCountTooLarge {
        /// 1-based line of the `Frames:` value.
        line: usize,
        /// The declared frame count.
        frames: usize,
        /// Channel values per frame row, summed over all joints.
        channels: usize,
    },
    /// A frame row (1-based `row`) with the wrong number of values.
    #[error("line {line}: expected {expected} values in frame row {row}, found {found}")]
    WrongRowLength {
        /// 1-based line of the row.
        line: usize,
        /// 1-based frame row number (blank lines are not counted).
        row: usize,
        /// Values a row must hold: the total channel count.
        expected: usize,
        /// Values the row holds.
        found: usize,
    },
    /// The text ends before as many frame rows as `Frames:` declares.
    #[error("line {line}: Frames: declares {declared} frames but the file holds only {found} frame rows")]
    TooFewFrames {
        /// 1-based line on which the text ended.
        line: usize,
        /// The `Frames:` count.
        declared: usize,
        /// Frame rows read before the end.
        found: usize,
    },
}

impl BvhError {
    /// The 1-based line number the error refers to. Errors at the end of a text that ends with a
    /// newline name the (empty) line after it, so the number is at most `text.lines().count() + 1`.
    pub fn line(&self) -> usize {
        match *self {
            BvhError::UnexpectedEof { line, .. }
            | BvhError::UnexpectedToken { line, .. }
            | BvhError::BadNumber { line, .. }
            | BvhError::NonFiniteNumber { line, .. }
            | BvhError::UnknownChannel { line, .. }
            | BvhError::ChannelCountMismatch { line, .. }
            | BvhError::DuplicateChannel { line, .. }
            | BvhError::DuplicateJoint { line, .. }
            | BvhError::NoRoot { line }
            | BvhError::TooDeep { line, .. }
            | BvhError::MissingMotion { line }
            | BvhError::FrameCountTooLarge { line, .. }
            | BvhError::WrongRowLength { line, .. }
            | BvhError::TooFewFrames { line, .. } => line,
        }
    }
}

/// Parses the text of a BVH file.
///
/// Frame rows beyond the `Frames:` count are ignored (some exporters append stray lines), blank
/// lines between rows are skipped, and a file whose joints have no channels at all keeps its
/// `Frames:` count with an empty motion table. `Frame Time:` must be positive.
pub fn parse_bvh(text: &str) -> Result<BvhFile, BvhError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lexer = Lexer::new(text);

    let first = lexer.next_or_eof("HIERARCHY")?;
    if !first.is("HIERARCHY") {
        return Err(unexpected("HIERARCHY", first));
    }

    let mut hierarchy = Hierarchy::default();
    loop {
        let Some(token) = lexer.next() else {
            return Err(if hierarchy.joints.is_empty() {
                BvhError::NoRoot { line: lexer.line }
            } else {
                BvhError::MissingMotion { line: lexer.line }
            });
        };
        if token.is("ROOT") {
            hierarchy.parse_joint_tree(&mut lexer, token)?;
        } else if token.is("MOTION") {
            if hierarchy.joints.is_empty() {
                return Err(BvhError::NoRoot { line: token.line });
            }
            break;
        } else if hierarchy.joints.is_empty() {
            return Err(unexpected("ROOT", token));
        } else {
            return Err(unexpected("ROOT or MOTION", token));
        }
    }

    let frames_token = lexer.labelled_value(&["Frames"], "Frames:")?;
    let frames: usize = frames_token.text.parse().map_err(|_| BvhError::BadNumber {
        line: frames_token.line,
        expected: "a whole, non-negative number of frames",
        found: quote(frames_token.text),
    })?;
    let frame_time_token = lexer.labelled_value(&["Frame", "Time"], "Frame Time:")?;
    let frame_time = parse_frame_time(frame_time_token)?;

    let channels_per_frame = hierarchy.channel_count;
    let too_large = || BvhError::FrameCountTooLarge { line: frames_token.line, frames, channels: channels_per_frame };
    let value_count = frames.checked_mul(channels_per_frame).ok_or_else(too_large)?;
    if value_count > isize::MAX as usize / size_of::<f32>() {
        return Err(too_large());
    }

    let mut motion = Vec::new();
    if channels_per_frame > 0 {
        // `frames` comes from the file: reserve no more than the remaining text could hold (every
        // value takes at least one character plus a separator), so `Frames: 99999999999` cannot
        // allocate gigabytes before the rows run out.
        motion.reserve(value_count.min(lexer.remaining_len() / 2 + 1));
        let mut rows_read = 0;
        while rows_read < frames {
            let Some((line, row_text)) = lexer.next_line() else {
                return Err(BvhError::TooFewFrames { line: lexer.line, declared: frames, found: rows_read });
            };
            let mut found = 0;
            for value in row_text.split(is_space_char).filter(|value| !value.is_empty()) {
                if found < channels_per_frame {
                    motion.push(parse_f32(value, line, "a channel value")?);
                }
                found += 1;
            }
            if found == 0 {
                continue; // blank line between rows
            }
            if found != channels_per_frame {
                return Err(BvhError::WrongRowLength { line, row: rows_read + 1, expected: channels_per_frame, found });
            }
            rows_read += 1;
        }
    }

    Ok(BvhFile { joints: hierarchy.joints, frame_time, frames, channels_per_frame, motion })
}

fn parse_frame_time(token: Token<'_>) -> Result<f64, BvhError> {
    let frame_time: f64 = token.text.parse().map_err(|_| BvhError::BadNumber {
        line: token.line,
        expected: "a frame time in seconds",
        found: quote(token.text),
    })?;
    if !frame_time.is_finite() {
        return Err(BvhError::NonFiniteNumber { line: token.line, found: quote(token.text) });
    }
    if frame_time <= 0.0 {
        return Err(BvhError::BadNumber {
            line: token.line,
            expected: "a positive frame time in seconds",
            found: quote(token.text),
        });
    }
    Ok(frame_time)
}

/// The joints read so far and the bookkeeping that validates them.
#[derive(Default)]
struct Hierarchy {
    joints: Vec<BvhJoint>,
    /// Joint name -> line it was defined on, to report duplicates.
    name_lines: HashMap<String, usize>,
    /// Channels of all joints so far: the next joint's `channel_offset`.
    channel_count: usize,
}

/// A joint whose `{ ... }` block is still open.
struct OpenJoint {
    index: usize,
    has_offset: bool,
    has_channels: bool,
    /// OFFSET and CHANNELS must precede children: a frame row lists a joint's channels before its
    /// children's, and `channel_offset` is assigned in that order.
    has_children: bool,
}

impl OpenJoint {
    /// What may come next in the block, for error messages.
    fn expected_next(&self) -> &'static str {
        if !self.has_offset {
            "OFFSET"
        } else if self.has_channels || self.has_children {
            "JOINT, End Site or }"
        } else {
            "CHANNELS, JOINT, End Site or }"
        }
    }
}

impl Hierarchy {
    /// Parses one `ROOT name { ... }` tree, `root_keyword` already consumed. Iterative: nesting
    /// lives on `open`, not on the call stack.
    fn parse_joint_tree(&mut self, lexer: &mut Lexer<'_>, root_keyword: Token<'_>) -> Result<(), BvhError> {
        let root = self.open_joint(lexer, root_keyword, None)?;
        let mut open = vec![root];
        while let Some(top) = open.last_mut() {
            let token = lexer.next_or_eof("OFFSET, CHANNELS, JOINT, End Site or }")?;
            if token.is("OFFSET") {
                if top.has_offset {
                    return Err(unexpected(top.expected_next(), token));
                }
                let offset = lexer.vec3()?;
                self.joints[top.index].offset = offset;
                top.has_offset = true;
            } else if token.is("CHANNELS") {
                if !top.has_offset || top.has_channels || top.has_children {
                    return Err(unexpected(top.expected_next(), token));
                }
                self.parse_channels(lexer, top.index)?;
                top.has_channels = true;
            } else if token.is("JOINT") {
                if !top.has_offset {
                    return Err(unexpected("OFFSET", token));
                }
                top.has_children = true;
                let parent = top.index;
                if open.len() >= MAX_DEPTH {
                    return Err(BvhError::TooDeep { line: token.line, max: MAX_DEPTH });
                }
                let child = self.open_joint(lexer, token, Some(parent))?;
                open.push(child);
            } else if token.is("End") {
                if !top.has_offset {
                    return Err(unexpected("OFFSET", token));
                }
                if self.joints[top.index].end_site.is_some() {
                    return Err(unexpected("JOINT or }", token));
                }
                top.has_children = true;
                let end_site = parse_end_site(lexer)?;
                self.joints[top.index].end_site = Some(end_site);
            } else if token.is("}") {
                if !top.has_offset {
                    return Err(unexpected("OFFSET", token));
                }
                open.pop();
            } else {
                return Err(unexpected(top.expected_next(), token));
            }
        }
        Ok(())
    }

    /// Reads `name {` after a ROOT/JOINT keyword and appends the joint.
    fn open_joint(
        &mut self,
        lexer: &mut Lexer<'_>,
        keyword: Token<'_>,
        parent: Option<usize>,
    ) -> Result<OpenJoint, BvhError> {
        let name = lexer.joint_name(keyword.line)?;
        let brace = lexer.next_or_eof("{")?;
        if !brace.is("{") {
            return Err(unexpected("{", brace));
        }
        if let Some(&first_line) = self.name_lines.get(&name) {
            return Err(BvhError::DuplicateJoint { line: keyword.line, name: quote(&name), first_line });
        }
        self.name_lines.insert(name.clone(), keyword.line);
        let index = self.joints.len();
        self.joints.push(BvhJoint {
            name,
            parent,
            offset: Vec3::ZERO,
            channels: Vec::new(),
            channel_offset: self.channel_count,
            end_site: None,
        });
        Ok(OpenJoint { index, has_offset: false, has_channels: false, has_children: false })
    }

    /// Reads `N name...` after CHANNELS. Line breaks do not matter (`CHANNELS 3 Xrotation
    /// Yrotation Zrotation End Site { ... }` on one line is valid, and so is a list wrapped over
    /// lines), so the names are the channel names that follow, up to N of them; further channel
    /// names on the count's line are counted too, to report the mismatch. A word that is neither a
    /// channel name nor a keyword, on the count's line before N names were read, is reported as an
    /// unknown channel.
    fn parse_channels(&mut self, lexer: &mut Lexer<'_>, joint: usize) -> Result<(), BvhError> {
        let count_token = lexer.next_or_eof("a channel count")?;
        let declared: usize = count_token.text.parse().map_err(|_| BvhError::BadNumber {
            line: count_token.line,
            expected: "a channel count",
            found: quote(count_token.text),
        })?;
        let mut channels: Vec<Channel> = Vec::new();
        let mut listed = 0usize;
        while let Some(token) = lexer.peek() {
            let on_count_line = token.line == count_token.line;
            let channel = match Channel::from_name(token.text) {
                Some(channel) if listed < declared || on_count_line => channel,
                Some(_) => break,
                None if listed < declared && on_count_line && !is_keyword(token) => {
                    return Err(BvhError::UnknownChannel { line: token.line, found: quote(token.text) });
                }
                None => break,
            };
            lexer.next();
            if channels.contains(&channel) {
                return Err(BvhError::DuplicateChannel {
                    line: token.line,
                    joint: quote(&self.joints[joint].name),
                    channel,
                });
            }
            channels.push(channel);
            listed += 1;
        }
        if listed != declared {
            return Err(BvhError::ChannelCountMismatch { line: count_token.line, declared, listed });
        }
        // At most six distinct channels, so this cannot overflow.
        self.channel_count += channels.len();
        self.joints[joint].channels = channels;
        Ok(())
    }
}

/// Reads `[Site] { OFFSET x y z }` after the `End` keyword.
fn parse_end_site(lexer: &mut Lexer<'_>) -> Result<Vec3, BvhError> {
    if lexer.peek().is_some_and(|token| token.is("Site")) {
        lexer.next();
    }
    let brace = lexer.next_or_eof("{")?;
    if !brace.is("{") {
        return Err(unexpected("{", brace));
    }
    let keyword = lexer.next_or_eof("OFFSET")?;
    if !keyword.is("OFFSET") {
        return Err(unexpected("OFFSET", keyword));
    }
    let offset = lexer.vec3()?;
    let close = lexer.next_or_eof("}")?;
    if !close.is("}") {
        return Err(unexpected("}", close));
    }
    Ok(offset)
}

/// Words that end a channel list early rather than being misspelt channel names.
fn is_keyword(token: Token<'_>) -> bool {
    ["{", "}", "JOINT", "End", "OFFSET", "CHANNELS", "ROOT", "MOTION"].iter().any(|keyword| token.is(keyword))
}

fn unexpected(expected: &'static str, token: Token<'_>) -> BvhError {
    BvhError::UnexpectedToken { line: token.line, expected, found: quote(token.text) }
}

fn parse_f32(text: &str, line: usize, expected: &'static str) -> Result<f32, BvhError> {
    let value: f32 = text.parse().map_err(|_| BvhError::BadNumber { line, expected, found: quote(text) })?;
    // `str::parse` accepts "nan", "inf" and overflowing exponents; none is usable motion data.
    if value.is_finite() { Ok(value) } else { Err(BvhError::NonFiniteNumber { line, found: quote(text) }) }
}

/// Copies user text into an error, cut to a readable length (a corrupt file can hold megabyte
/// "tokens").
fn quote(text: &str) -> String {
    match text.char_indices().nth(MAX_QUOTED_CHARS) {
        Some((cut, _)) => format!("{}...", &text[..cut]),
        None => text.to_owned(),
    }
}

/// ASCII whitespace including vertical tab; `\r` counts, so CRLF needs no special case.
fn is_space(byte: u8) -> bool {
    matches!(byte, b' ' | b'\t' | b'\r' | b'\n' | 0x0b | 0x0c)
}

fn is_space_char(c: char) -> bool {
    c.is_ascii() && is_space(c as u8)
}

/// A whitespace-separated word, or a lone `{` / `}`.
#[derive(Clone, Copy, Debug)]
struct Token<'a> {
    text: &'a str,
    /// 1-based line number.
    line: usize,
    /// Byte position in the text, to rewind a peeked token.
    start: usize,
}

impl Token<'_> {
    /// Keyword comparison, ignoring ASCII case.
    fn is(&self, keyword: &str) -> bool {
        self.text.eq_ignore_ascii_case(keyword)
    }
}

/// Splits the text into tokens with line numbers, and into raw lines for the motion rows.
struct Lexer<'a> {
    text: &'a str,
    pos: usize,
    /// Line number at `pos`.
    line: usize,
    peeked: Option<Token<'a>>,
}

impl<'a> Lexer<'a> {
    fn new(text: &'a str) -> Self {
        Lexer { text, pos: 0, line: 1, peeked: None }
    }

    fn peek(&mut self) -> Option<Token<'a>> {
        if self.peeked.is_none() {
            self.peeked = self.scan();
        }
        self.peeked
    }

    fn next(&mut self) -> Option<Token<'a>> {
        self.peeked.take().or_else(|| self.scan())
    }

    fn next_or_eof(&mut self, expected: &'static str) -> Result<Token<'a>, BvhError> {
        self.next().ok_or(BvhError::UnexpectedEof { line: self.line, expected })
    }

    fn scan(&mut self) -> Option<Token<'a>> {
        let bytes = self.text.as_bytes();
        while let Some(&byte) = bytes.get(self.pos) {
            if !is_space(byte) {
                break;
            }
            if byte == b'\n' {
                self.line += 1;
            }
            self.pos += 1;
        }
        let start = self.pos;
        let first = *bytes.get(start)?;
        if first == b'{' || first == b'}' {
            self.pos += 1;
        } else {
            while let Some(&byte) = bytes.get(self.pos) {
                if is_space(byte) || byte == b'{' || byte == b'}' {
                    break;
                }
                self.pos += 1;
            }
        }
        // Token bounds sit next to ASCII bytes or the ends, so they are char boundaries; `get`
        // keeps that an invariant rather than a panic.
        let text = self.text.get(start..self.pos)?;
        Some(Token { text, line: self.line, start })
    }

    /// The rest of the current line and its number, then each following line; `None` at the end.
    fn next_line(&mut self) -> Option<(usize, &'a str)> {
        if let Some(token) = self.peeked.take() {
            self.pos = token.start;
            self.line = token.line;
        }
        let rest = self.text.get(self.pos..)?;
        if rest.is_empty() {
            return None;
        }
        let line = self.line;
        match rest.find('\n') {
            Some(end) => {
                self.pos += end + 1;
                self.line += 1;
                Some((line, &rest[..end]))
            }
            None => {
                self.pos = self.text.len();
                Some((line, rest))
            }
        }
    }

    fn remaining_len(&self) -> usize {
        self.text.len().saturating_sub(self.pos)
    }

    fn vec3(&mut self) -> Result<Vec3, BvhError> {
        let mut xyz = [0.0f32; 3];
        for value in &mut xyz {
            let token = self.next_or_eof("a number")?;
            *value = parse_f32(token.text, token.line, "a number")?;
        }
        Ok(Vec3::from_array(xyz))
    }

    /// The name after ROOT/JOINT: the words on the keyword's line up to `{`, or else the next
    /// single word.
    fn joint_name(&mut self, keyword_line: usize) -> Result<String, BvhError> {
        let mut words: Vec<&str> = Vec::new();
        while let Some(token) = self.peek() {
            if token.line != keyword_line || token.is("{") || token.is("}") {
                break;
            }
            words.push(token.text);
            self.next();
        }
        if words.is_empty() {
            let token = self.next_or_eof("a joint name")?;
            if token.is("{") || token.is("}") {
                return Err(unexpected("a joint name", token));
            }
            words.push(token.text);
        }
        Ok(words.join(" "))
    }

    /// Reads a header label such as `Frames:` or `Frame Time:` and returns the value token. The
    /// colon may be attached, separate or missing, and the value may be attached (`Frames:40`).
    fn labelled_value(&mut self, words: &[&'static str], label: &'static str) -> Result<Token<'a>, BvhError> {
        for (i, word) in words.iter().enumerate() {
            let token = self.next_or_eof(label)?;
            let rest = token
                .text
                .get(..word.len())
                .filter(|prefix| prefix.eq_ignore_ascii_case(word))
                .and_then(|_| token.text.get(word.len()..))
                .ok_or_else(|| unexpected(label, token))?;
            if i + 1 < words.len() {
                if !rest.is_empty() {
                    return Err(unexpected(label, token));
                }
                continue;
            }
            let attached = if rest.is_empty() {
                match self.peek() {
                    Some(colon) if colon.text.starts_with(':') => {
                        self.next();
                        Token { text: &colon.text[1..], line: colon.line, start: colon.start + 1 }
                    }
                    _ => Token { text: "", ..token },
                }
            } else if let Some(value) = rest.strip_prefix(':') {
                Token { text: value, line: token.line, start: token.start + word.len() + 1 }
            } else {
                return Err(unexpected(label, token));
            };
            if !attached.text.is_empty() {
                return Ok(attached);
            }
            return self.next_or_eof("a value");
        }
        // `words` is never empty; answer sensibly anyway.
        self.next_or_eof("a value")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use bevy::math::EulerRot;

    /// Root with position channels, a child in XYZ order, a grandchild with a position channel and
    /// an End Site, and a channel-less leaf.
    const MIXED: &str = "HIERARCHY
ROOT root
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT a
  {
    OFFSET 1 0 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    JOINT b
    {
      OFFSET 0 2 0
      CHANNELS 4 Yrotation Xposition Zrotation Xrotation
      End Site
      {
        OFFSET 0 0 1
      }
    }
  }
  JOINT c
  {
    OFFSET -1 0 0
    CHANNELS 0
  }
}
MOTION
Frames: 2
Frame Time: .0083333
0 0 0 0 0 0 0 0 0 0 0 0 0
1 2 3 90 0 0 0 0 0 0 0.5 0 0
";

    fn assert_close(actual: Vec3, expected: Vec3) {
        assert!(actual.abs_diff_eq(expected, 1e-5), "{actual} != {expected}");
    }

    fn assert_same_rotation(actual: Quat, expected: Quat) {
        assert!(actual.dot(expected).abs() > 1.0 - 1e-6, "{actual} != {expected}");
    }

    #[test]
    fn parses_mixed_channel_orders() {
        let bvh = parse_bvh(MIXED).unwrap();
        assert_eq!(bvh.joints.len(), 4);
        assert_eq!(bvh.frames, 2);
        assert_eq!(bvh.channels_per_frame, 13);
        assert_eq!(bvh.motion.len(), 26);
        assert!((bvh.frame_time - 0.0083333).abs() < 1e-12);
        let names: Vec<&str> = bvh.joints.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ["root", "a", "b", "c"]);
        let parents: Vec<Option<usize>> = bvh.joints.iter().map(|j| j.parent).collect();
        assert_eq!(parents, [None, Some(0), Some(1), Some(0)]);
        let offsets: Vec<usize> = bvh.joints.iter().map(|j| j.channel_offset).collect();
        assert_eq!(offsets, [0, 6, 9, 13]);
        assert_eq!(bvh.joints[1].channels, [Channel::Xrotation, Channel::Yrotation, Channel::Zrotation]);
        assert_eq!(
            bvh.joints[2].channels,
            [Channel::Yrotation, Channel::Xposition, Channel::Zrotation, Channel::Xrotation]
        );
        assert!(bvh.joints[3].channels.is_empty());
        assert_eq!(bvh.joints[2].end_site, Some(Vec3::Z));
        assert_eq!(bvh.joints[1].end_site, None);
        assert_eq!(bvh.joint_by_name("b"), Some(2));
        assert_eq!(bvh.joint_by_name("B"), None);
        assert_eq!(bvh.frame(1)[..4], [1.0, 2.0, 3.0, 90.0]);
    }

    #[test]
    fn forward_kinematics_matches_hand_computation() {
        let bvh = parse_bvh(MIXED).unwrap();
        let rest = bvh.world_positions(0);
        assert_close(rest[0], Vec3::ZERO);
        assert_close(rest[1], Vec3::new(1.0, 0.0, 0.0));
        assert_close(rest[2], Vec3::new(1.0, 2.0, 0.0));
        assert_close(rest[3], Vec3::new(-1.0, 0.0, 0.0));

        // Frame 1: root at (1,2,3) turned 90 degrees about Z, which maps (x,y,z) to (-y,x,z).
        let (root_translation, root_rotation) = bvh.local_transform(0, 1);
        assert_close(root_translation, Vec3::new(1.0, 2.0, 3.0));
        assert_close(root_rotation * Vec3::X, Vec3::Y);
        // b's position channel moves it 0.5 along X from its offset (0,2,0).
        let (b_translation, b_rotation) = bvh.local_transform(2, 1);
        assert_close(b_translation, Vec3::new(0.5, 2.0, 0.0));
        assert_same_rotation(b_rotation, Quat::IDENTITY);

        let posed = bvh.world_positions(1);
        assert_close(posed[0], Vec3::new(1.0, 2.0, 3.0));
        assert_close(posed[1], Vec3::new(1.0, 3.0, 3.0)); // offset (1,0,0) -> (0,1,0)
        assert_close(posed[2], Vec3::new(-1.0, 3.5, 3.0)); // (0.5,2,0) -> (-2,0.5,0)
        assert_close(posed[3], Vec3::new(1.0, 1.0, 3.0)); // (-1,0,0) -> (0,-1,0)
    }

    fn single_joint(channels: &str, values: &str) -> BvhFile {
        let count = channels.split_whitespace().count();
        let text = format!(
            "HIERARCHY\nROOT j\n{{\nOFFSET 0 0 0\nCHANNELS {count} {channels}\n}}\nMOTION\nFrames: 1\nFrame Time: 0.1\n{values}\n"
        );
        parse_bvh(&text).unwrap()
    }

    #[test]
    fn rotation_channels_compose_in_listed_order() {
        let (z, y, x) = (30f32, 45f32, 60f32);
        let zyx = single_joint("Zrotation Yrotation Xrotation", "30 45 60");
        let (_, q) = zyx.local_transform(0, 0);
        let expected = Quat::from_euler(EulerRot::ZYX, z.to_radians(), y.to_radians(), x.to_radians());
        assert_same_rotation(q, expected);
        let product = Quat::from_rotation_z(z.to_radians())
            * Quat::from_rotation_y(y.to_radians())
            * Quat::from_rotation_x(x.to_radians());
        assert_same_rotation(q, product);

        // The Daz order.
        let zxy = single_joint("Zrotation Xrotation Yrotation", "30 60 45");
        let (_, q) = zxy.local_transform(0, 0);
        assert_same_rotation(q, Quat::from_euler(EulerRot::ZXY, z.to_radians(), x.to_radians(), y.to_radians()));

        // Column vectors: the last listed rotation acts on a vector first. `Zrotation Xrotation`:
        // Rx(90) takes Y to Z, then Rz(90) leaves Z alone.
        let zx = single_joint("Zrotation Xrotation", "90 90");
        let (_, q) = zx.local_transform(0, 0);
        assert_close(q * Vec3::Y, Vec3::Z);
        // `Xrotation Zrotation`: Rz(90) takes Y to -X, then Rx(90) leaves -X alone.
        let xz = single_joint("Xrotation Zrotation", "90 90");
        let (_, q) = xz.local_transform(0, 0);
        assert_close(q * Vec3::Y, Vec3::NEG_X);
    }

    #[test]
    fn position_channels_in_any_order_add_to_offset() {
        let text = "HIERARCHY\nROOT r\n{\nOFFSET 10 20 30\nCHANNELS 3 Zposition Xposition Yposition\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n3 1 2\n";
        let bvh = parse_bvh(text).unwrap();
        let (t, q) = bvh.local_transform(0, 0);
        assert_close(t, Vec3::new(11.0, 22.0, 33.0));
        assert_same_rotation(q, Quat::IDENTITY);
    }

    #[test]
    fn crlf_tabs_and_number_formats() {
        let crlf_tabs =
            MIXED.replace("  ", "\t").replace('\n', "\r\n").replace("Frame Time: .0083333", "Frame Time:\t8.3333e-3");
        let bvh = parse_bvh(&crlf_tabs).unwrap();
        let reference = parse_bvh(MIXED).unwrap();
        assert_eq!(bvh.joints, reference.joints);
        assert_eq!(bvh.motion, reference.motion);
        assert!((bvh.frame_time - 0.0083333).abs() < 1e-12);

        // Odd but valid spellings: BOM, lower-case keywords, `Frames:N`, detached colon, braces on
        // the name line, multi-word names, scientific notation, blank lines between rows.
        let odd = "\u{feff}hierarchy\n root  Hip Bone {\n offset 0 0 0\n channels 3 xposition YPOSITION Zposition\n end site { OFFSET 0 1e0 0 } }\nmotion\nFrames:2\nFrame Time : 0.5\n\n1E1 -2.5e-1 +3\n\n4 5 6\n\n";
        let bvh = parse_bvh(odd).unwrap();
        assert_eq!(bvh.joints[0].name, "Hip Bone");
        assert_eq!(bvh.joints[0].end_site, Some(Vec3::Y));
        assert_eq!(bvh.motion, [10.0, -0.25, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(bvh.frame_time, 0.5);
    }

    #[test]
    fn extra_rows_are_ignored_and_zero_frames_is_valid() {
        let extra = MIXED.to_owned() + "9 9 9 9 9 9 9 9 9 9 9 9\n";
        assert_eq!(parse_bvh(&extra).unwrap().motion.len(), 26);
        let empty = MIXED.replace("Frames: 2", "Frames: 0");
        let bvh = parse_bvh(&empty).unwrap();
        assert_eq!(bvh.frames, 0);
        assert!(bvh.motion.is_empty());
    }

    #[test]
    fn compact_one_line_syntax() {
        let compact = "HIERARCHY ROOT r { OFFSET 0 0 0 CHANNELS 3 Xposition Yposition Zposition JOINT a { OFFSET 1 0 0 CHANNELS 1 Zrotation End Site { OFFSET 0 1 0 } } JOINT b { OFFSET 0 0 1 CHANNELS 0 } } MOTION Frames: 1 Frame Time: 0.1\n1 2 3 90\n";
        let bvh = parse_bvh(compact).unwrap();
        assert_eq!(bvh.joints.len(), 3);
        assert_eq!(bvh.joints[1].channels, [Channel::Zrotation]);
        assert_eq!(bvh.joints[1].end_site, Some(Vec3::Y));
        assert_eq!(bvh.joints[2].parent, Some(0));
        assert_eq!(bvh.motion, [1.0, 2.0, 3.0, 90.0]);
        // Too few names before a keyword: a count mismatch, not an unknown channel "JOINT".
        let short = compact.replacen("CHANNELS 1 Zrotation", "CHANNELS 2 Zrotation", 1);
        assert_eq!(parse_bvh(&short).unwrap_err(), BvhError::ChannelCountMismatch { line: 1, declared: 2, listed: 1 });
    }

    #[test]
    fn several_roots() {
        let text = "HIERARCHY\nROOT a\n{\nOFFSET 0 0 0\nCHANNELS 1 Xposition\n}\nROOT b\n{\nOFFSET 1 0 0\nCHANNELS 1 Yposition\n}\nMOTION\nFrames: 1\nFrame Time: 1\n5 6\n";
        let bvh = parse_bvh(text).unwrap();
        assert_eq!(bvh.joints[1].parent, None);
        assert_eq!(bvh.joints[1].channel_offset, 1);
        assert_eq!(bvh.world_positions(0), [Vec3::new(5.0, 0.0, 0.0), Vec3::new(1.0, 6.0, 0.0)]);
    }

    /// Replaces the first occurrence of `from` in MIXED, parses, and returns the error.
    fn error_after(from: &str, to: &str) -> BvhError {
        assert!(MIXED.contains(from), "{from:?} not in MIXED");
        let text = MIXED.replacen(from, to, 1);
        match parse_bvh(&text) {
            Ok(_) => panic!("replacing {from:?} with {to:?} still parses"),
            Err(error) => error,
        }
    }

    #[test]
    fn unexpected_end_of_file() {
        let cut = &MIXED[..MIXED.find("    JOINT b").unwrap()];
        let error = parse_bvh(cut).unwrap_err();
        assert!(matches!(error, BvhError::UnexpectedEof { line: 10, .. }), "{error}");
        assert!(matches!(parse_bvh("").unwrap_err(), BvhError::UnexpectedEof { line: 1, .. }));
        let cut = &MIXED[..MIXED.find("Frame Time").unwrap()];
        assert!(matches!(parse_bvh(cut).unwrap_err(), BvhError::UnexpectedEof { line: 28, .. }));
    }

    #[test]
    fn unexpected_token() {
        let error = error_after("JOINT c", "BONE c");
        assert_eq!(
            error,
            BvhError::UnexpectedToken { line: 20, expected: "JOINT, End Site or }", found: "BONE".into() }
        );
        assert!(matches!(error_after("HIERARCHY", "HIERARCH"), BvhError::UnexpectedToken { line: 1, .. }));
        assert!(matches!(error_after("JOINT a\n  {", "JOINT a\n  ("), BvhError::UnexpectedToken { line: 7, .. }));
        assert!(matches!(error_after("Frames: 2", "Frame: 2"), BvhError::UnexpectedToken { line: 27, .. }));
        assert!(matches!(error_after("    OFFSET 1 0 0\n", ""), BvhError::UnexpectedToken { line: 8, .. }));
    }

    #[test]
    fn bad_numbers() {
        assert_eq!(
            error_after("OFFSET 0 2 0", "OFFSET 0 2.0.1 0"),
            BvhError::BadNumber { line: 12, expected: "a number", found: "2.0.1".into() }
        );
        assert!(matches!(error_after("Frames: 2", "Frames: -1"), BvhError::BadNumber { line: 27, .. }));
        assert!(matches!(error_after("Frames: 2", "Frames: 1.5"), BvhError::BadNumber { line: 27, .. }));
        assert!(matches!(error_after(".0083333", "0"), BvhError::BadNumber { line: 28, .. }));
        assert!(matches!(error_after("CHANNELS 0", "CHANNELS x"), BvhError::BadNumber { line: 23, .. }));
        assert!(matches!(error_after("0 0.5 0 0", "0 - 0 0"), BvhError::BadNumber { line: 30, .. }));
    }

    #[test]
    fn non_finite_numbers() {
        assert!(matches!(error_after("OFFSET -1 0 0", "OFFSET nan 0 0"), BvhError::NonFiniteNumber { line: 22, .. }));
        assert!(matches!(error_after("0 0.5 0 0", "0 1e999 0 0"), BvhError::NonFiniteNumber { line: 30, .. }));
        assert!(matches!(error_after("0 0.5 0 0", "0 1e39 0 0"), BvhError::NonFiniteNumber { line: 30, .. }));
        assert!(matches!(error_after(".0083333", "inf"), BvhError::NonFiniteNumber { line: 28, .. }));
    }

    #[test]
    fn unknown_channel() {
        assert_eq!(
            error_after("Yrotation Xposition", "Yrotation Wposition"),
            BvhError::UnknownChannel { line: 13, found: "Wposition".into() }
        );
    }

    #[test]
    fn channel_count_mismatch() {
        assert_eq!(
            error_after("CHANNELS 3 Xrotation", "CHANNELS 2 Xrotation"),
            BvhError::ChannelCountMismatch { line: 9, declared: 2, listed: 3 }
        );
        assert_eq!(
            error_after("CHANNELS 3 Xrotation Yrotation Zrotation", "CHANNELS 4 Xrotation Yrotation Zrotation"),
            BvhError::ChannelCountMismatch { line: 9, declared: 4, listed: 3 }
        );
        // Wrapped channel lists continue on the next line while the count is not reached.
        let wrapped = MIXED.replacen("Yrotation Zrotation\n", "Yrotation\n Zrotation\n", 1);
        assert!(parse_bvh(&wrapped).is_ok());
    }

    #[test]
    fn duplicate_channel() {
        assert_eq!(
            error_after("Xrotation Yrotation Zrotation", "Xrotation Yrotation Xrotation"),
            BvhError::DuplicateChannel { line: 9, joint: "a".into(), channel: Channel::Xrotation }
        );
    }

    #[test]
    fn duplicate_joint() {
        assert_eq!(
            error_after("JOINT c", "JOINT a"),
            BvhError::DuplicateJoint { line: 20, name: "a".into(), first_line: 6 }
        );
    }

    #[test]
    fn no_root() {
        assert_eq!(parse_bvh("HIERARCHY\n\nMOTION\nFrames: 0\n").unwrap_err(), BvhError::NoRoot { line: 3 });
        assert_eq!(parse_bvh("HIERARCHY\n").unwrap_err(), BvhError::NoRoot { line: 2 });
    }

    #[test]
    fn too_deep() {
        let mut text = String::from("HIERARCHY\nROOT j0\n{\nOFFSET 0 0 0\n");
        for depth in 1..=MAX_DEPTH {
            text.push_str(&format!("JOINT j{depth}\n{{\nOFFSET 0 0 0\n"));
        }
        // j256 is the 257th nested joint; its JOINT line is 4 + 3 * 255 + 1.
        let error = parse_bvh(&text).unwrap_err();
        assert_eq!(error, BvhError::TooDeep { line: 4 + 3 * (MAX_DEPTH - 1) + 1, max: MAX_DEPTH });
        // A hundred thousand levels: an error, not a stack overflow.
        let mut deep = String::from("HIERARCHY\nROOT r {\nOFFSET 0 0 0\n");
        for depth in 0..100_000 {
            deep.push_str(&format!("JOINT x{depth} {{ OFFSET 0 0 0\n"));
        }
        assert!(matches!(parse_bvh(&deep).unwrap_err(), BvhError::TooDeep { line: 259, .. }));
    }

    #[test]
    fn missing_motion() {
        let cut = &MIXED[..MIXED.find("MOTION").unwrap()];
        assert_eq!(parse_bvh(cut).unwrap_err(), BvhError::MissingMotion { line: 26 });
        assert!(matches!(error_after("MOTION", "MOTON"), BvhError::UnexpectedToken { line: 26, .. }));
    }

    #[test]
    fn frame_count_too_large() {
        let error = error_after("Frames: 2", "Frames: 18446744073709551615");
        assert!(matches!(error, BvhError::FrameCountTooLarge { line: 27, channels: 13, .. }), "{error}");
    }

    #[test]
    fn wrong_row_length() {
        let error = error_after("0 0.5 0 0\n", "0 0.5 0\n");
        assert_eq!(error, BvhError::WrongRowLength { line: 30, row: 2, expected: 13, found: 12 });
        assert_eq!(error.to_string(), "line 30: expected 13 values in frame row 2, found 12");
        let error = error_after("0 0.5 0 0\n", "0 0.5 0 0 7\n");
        assert_eq!(error, BvhError::WrongRowLength { line: 30, row: 2, expected: 13, found: 14 });
    }

    #[test]
    fn too_few_frames() {
        assert_eq!(
            error_after("Frames: 2", "Frames: 4294967296"),
            BvhError::TooFewFrames { line: 31, declared: 4294967296, found: 2 }
        );
        assert_eq!(error_after("Frames: 2", "Frames: 3"), BvhError::TooFewFrames { line: 31, declared: 3, found: 2 });
    }

    #[test]
    fn error_messages_are_one_line_and_quote_briefly() {
        let long = "x".repeat(10_000);
        let text = MIXED.replacen("JOINT c", &format!("{long}\u{2028}\u{0} c"), 1);
        let message = parse_bvh(&text).unwrap_err().to_string();
        assert!(message.len() < 200, "{message}");
        assert!(!message.contains('\n'));
        assert!(message.starts_with("line 20: "), "{message}");
    }
}
