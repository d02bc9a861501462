//! Automatic humanoid joint matching from joint names and the hierarchy (engine-free), so rigs and
//! captures from other tools (Unreal, VRM, Character Creator, Mixamo, Rigify, 3ds Max Biped, studio
//! BVH) drive the canonical skeleton without a hand-written map.
//!
//! Each name is cut into lower-case words: namespaces (`mixamorig:`, `Armature|`) and tool prefixes
//! (`CC_Base_`, `J_Bip_`, `DEF-`, `ORG-`, `Bip01 `) are dropped, then the rest is split at
//! `_ . - : space`, camelCase and letter/digit boundaries. The side comes from `l`/`r`/`left`/
//! `right` words, which covers `thigh.L`, `L_Thigh`, `lThigh`, `UpperArmL`, `J_Bip_L_UpperArm` and
//! `LeftUpLeg`. The other words say what a joint may be (synonyms per role: `upleg`, `upperleg`,
//! `thigh` for the hip, ...); words like `twist` or `roll` make a joint a weaker candidate, words
//! like `end`, `ik` or `metacarpal` rule it out.
//!
//! Candidates are then checked against the hierarchy: a leg is a chain (a knee below the same-side
//! hip, an ankle below that knee, a toe below the ankle), likewise an arm, fingers hang below the
//! wrist (or the elbow when the rig has no wrist bone); the pelvis is the common ancestor of the legs
//! and arms, the neck and head lie above the arms' branch point, and the spine is the chain between
//! the pelvis and the neck, spread onto `spine1..3`. Where two joints fit equally well the canonical
//! joint is left unmatched (and listed in [`JointMatch::ambiguous`]) rather than guessed; a side is
//! only ever taken from a name, so left and right are never swapped.

use super::RigMap;
use crate::skeleton::{
    BODY_JOINTS, FINGER_NAMES, HEAD, Hand, JOINT_COUNT, JOINT_NAMES, JointId, LEFT_ANKLE, LEFT_COLLAR, LEFT_ELBOW,
    LEFT_FOOT, LEFT_HIP, LEFT_KNEE, LEFT_SHOULDER, LEFT_WRIST, NECK, PELVIS, RIGHT_ANKLE, RIGHT_COLLAR, RIGHT_ELBOW,
    RIGHT_FOOT, RIGHT_HIP, RIGHT_KNEE, RIGHT_SHOULDER, RIGHT_WRIST, SPINE1, SPINE2, SPINE3,
};

/// The canonical joints a skeleton needs to be imported or driven as a humanoid: without them the
/// body cannot be placed (root and legs) or posed (spine, neck, head, arms). Collars, wrists, toes,
/// `spine2`/`spine3` and fingers may be missing.
pub const REQUIRED_JOINTS: [JointId; 14] = [
    PELVIS,
    LEFT_HIP,
    RIGHT_HIP,
    LEFT_KNEE,
    RIGHT_KNEE,
    LEFT_ANKLE,
    RIGHT_ANKLE,
    SPINE1,
    NECK,
    HEAD,
    LEFT_SHOULDER,
    RIGHT_SHOULDER,
    LEFT_ELBOW,
    RIGHT_ELBOW,
];

/// Which rig joint each canonical joint is, as found by [`match_joints`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct JointMatch {
    /// Per canonical joint ([`JOINT_COUNT`] entries, canonical order): the index of its rig joint.
    pub joints: Vec<Option<usize>>,
    /// Canonical joints left unmatched because several rig joints fitted equally well.
    pub ambiguous: Vec<JointId>,
}

impl JointMatch {
    /// Canonical joints without a rig joint, in canonical order.
    pub fn missing(&self) -> Vec<JointId> {
        (0..JOINT_COUNT).filter(|&j| self.joints[j].is_none()).collect()
    }

    /// The [`REQUIRED_JOINTS`] without a rig joint.
    pub fn missing_required(&self) -> Vec<JointId> {
        REQUIRED_JOINTS.iter().copied().filter(|&j| self.joints[j].is_none()).collect()
    }

    /// How many of the body joints (the first [`BODY_JOINTS`]) have a rig joint.
    pub fn body_joints_matched(&self) -> usize {
        self.joints[..BODY_JOINTS].iter().filter(|k| k.is_some()).count()
    }

    /// The match as a [`RigMap`] named `"auto"`: (canonical name, rig joint name) for every matched
    /// joint. `names` must be the list the match was made from.
    pub fn to_rig_map(&self, names: &[String]) -> RigMap {
        let joints = self
            .joints
            .iter()
            .enumerate()
            .filter_map(|(j, k)| Some((JOINT_NAMES[j].to_string(), names.get((*k)?)?.clone())))
            .collect();
        RigMap { name: "auto".into(), joints }
    }
}

/// Matches a skeleton's joints to the canonical ones from their names (`names[k]`) and hierarchy
/// (`parents[k]`: the index of joint `k`'s parent, `None` for a root; any order). See the module
/// docs for the conventions. Never panics: a malformed hierarchy (a cycle, an index out of range)
/// just matches less.
pub fn match_joints(names: &[String], parents: &[Option<usize>]) -> JointMatch {
    let mut m = Matcher::new(names, parents);
    for side in [Side::Left, Side::Right] {
        m.match_leg(side);
        m.match_arm(side);
    }
    m.match_torso();
    m.drop_duplicates();
    m.ambiguous.sort_unstable();
    m.ambiguous.dedup();
    JointMatch { joints: m.joints, ambiguous: m.ambiguous }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Side {
    Left,
    Right,
}

/// What a joint's name says it may be.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Role {
    Pelvis,
    Thigh,
    Knee,
    Ankle,
    /// `foot`: the ankle, or the toe below an `ankle`.
    FootWord,
    Toe,
    Spine,
    Neck,
    Head,
    Collar,
    /// `shoulder`: the collar above an upper arm, or the upper arm above an elbow.
    ShoulderWord,
    UpperArm,
    Elbow,
    Wrist,
    /// A finger (index into [`FINGER_NAMES`]).
    Finger(usize),
}

/// What was read from one joint name.
#[derive(Clone, Debug, Default, PartialEq)]
struct Label {
    role: Option<Role>,
    side: Option<Side>,
    /// The name's last number (a finger segment, `spine.001`'s 1).
    number: Option<u32>,
    /// How many weakening words (`twist`, `roll`, an `ORG-` prefix) the name has.
    penalty: u8,
}

/// Tool prefixes (lower case) dropped before splitting, with the penalty they carry: Rigify's
/// `ORG-` bones are the originals, not the deforming `DEF-` ones.
const PREFIXES: [(&str, u8); 7] =
    [("cc_base_", 0), ("j_bip_", 0), ("def-", 0), ("org-", 1), ("bip01 ", 0), ("bip001 ", 0), ("mixamorig_", 0)];
/// Words that carry no meaning (leftovers of prefixes, VRM's `C_` for centre, Rigify's `f_`).
const IGNORED: [&str; 11] = ["j", "bip", "cc", "base", "def", "mixamorig", "jnt", "joint", "bone", "c", "f"];
/// Words marking helper bones that may still be the joint when nothing better exists (CC's neck is
/// `NeckTwist01`).
const WEAK: [&str; 8] = ["twist", "roll", "share", "helper", "aux", "bend", "adjust", "corrective"];
/// Words marking joints that are never a body joint (end bones, IK controls, metacarpals).
const EXCLUDED: [&str; 14] = [
    "end",
    "nub",
    "tip",
    "ik",
    "fk",
    "pole",
    "target",
    "ctrl",
    "control",
    "mch",
    "socket",
    "metacarpal",
    "carpal",
    "site",
];
/// Substrings that make a name a spine segment (`spine01`, `upperchest`, `lowerback`, `waist`).
const SPINE_WORDS: [&str; 6] = ["spine", "chest", "abdomen", "waist", "torso", "back"];
/// Finger words, with their index into [`FINGER_NAMES`].
const FINGER_WORDS: [(&str, usize); 8] =
    [("thumb", 0), ("index", 1), ("middle", 2), ("mid", 2), ("ring", 3), ("pinky", 4), ("pinkie", 4), ("little", 4)];

/// Reads a joint name: see the module docs.
fn label(name: &str) -> Label {
    let (rest, mut penalty) = strip_prefixes(name);
    let mut side = None;
    let mut sides_seen = 0;
    let mut digits: Option<String> = None;
    let mut words = Vec::new();
    for word in split_words(rest).into_iter().flat_map(split_side_prefix) {
        if let Some(s) = side_word(&word) {
            sides_seen += 1;
            side = Some(s);
        } else if word.chars().all(|c| c.is_ascii_digit()) {
            digits = Some(word);
        } else if EXCLUDED.contains(&word.as_str()) {
            return Label::default();
        } else if WEAK.contains(&word.as_str()) {
            penalty += 1;
        } else if !IGNORED.contains(&word.as_str()) {
            words.push(word);
        }
    }
    // Both sides in one name (`LeftRightBlend`) say nothing about the side.
    let side = side.filter(|_| sides_seen == 1);
    let (role, number) = match biped_finger(&words, digits.as_deref()) {
        Some((finger, segment)) => (Some(Role::Finger(finger)), Some(segment)),
        None => (role_of(&words, side), digits.and_then(|d| d.parse().ok())),
    };
    Label { role, side, number, penalty }
}

/// The name less its namespace (after the last `:` or `|`) and tool prefixes, and their penalty.
fn strip_prefixes(name: &str) -> (&str, u8) {
    let mut rest = name.rsplit([':', '|']).next().unwrap_or(name);
    let mut penalty = 0;
    loop {
        let lower = rest.to_ascii_lowercase();
        let Some((prefix, p)) = PREFIXES.iter().find(|(prefix, _)| lower.starts_with(prefix)) else { break };
        // ASCII lower-casing keeps byte lengths, so the prefix's length cuts `rest` at a boundary.
        rest = &rest[prefix.len()..];
        penalty += p;
    }
    (rest, penalty)
}

/// Splits at non-alphanumerics, lower-to-upper case changes (`UpLeg`), the last capital of a capital
/// run followed by a lower-case letter (`LThigh`), and letter/digit boundaries; lower-cases.
fn split_words(s: &str) -> Vec<String> {
    let chars: Vec<char> = s.chars().collect();
    let mut words = Vec::new();
    let mut word = String::new();
    for (i, &c) in chars.iter().enumerate() {
        if !c.is_alphanumeric() {
            flush(&mut word, &mut words);
            continue;
        }
        if let Some(&p) = i.checked_sub(1).and_then(|i| chars.get(i)).filter(|p| p.is_alphanumeric()) {
            let next_lower = chars.get(i + 1).is_some_and(|n| n.is_lowercase());
            let boundary = (p.is_lowercase() && c.is_uppercase())
                || (p.is_uppercase() && c.is_uppercase() && next_lower)
                || (p.is_alphabetic() != c.is_alphabetic());
            if boundary {
                flush(&mut word, &mut words);
            }
        }
        word.extend(c.to_lowercase());
    }
    flush(&mut word, &mut words);
    words
}

fn flush(word: &mut String, words: &mut Vec<String>) {
    if !word.is_empty() {
        words.push(std::mem::take(word));
    }
}

/// `leftupleg` (a name in one case) as `left`, `upleg`; OptiTrack's `LUArm`/`LFArm` (cut as `lu`,
/// `arm`) as `l`, `upper`/`fore`, `arm`.
fn split_side_prefix(word: String) -> Vec<String> {
    if let [side @ ('l' | 'r'), part @ ('u' | 'f')] = word.chars().collect::<Vec<_>>()[..] {
        return vec![side.to_string(), if part == 'u' { "upper" } else { "fore" }.to_string()];
    }
    for prefix in ["left", "right"] {
        if let Some(rest) = word.strip_prefix(prefix).filter(|r| r.len() >= 2 && r.chars().all(char::is_alphabetic)) {
            return vec![prefix.to_string(), rest.to_string()];
        }
    }
    vec![word]
}

fn side_word(word: &str) -> Option<Side> {
    match word {
        "l" | "left" => Some(Side::Left),
        "r" | "right" => Some(Side::Right),
        _ => None,
    }
}

/// 3ds Max Biped fingers: `Finger0` is the thumb's first segment, `Finger01` its second, `Finger12`
/// the index's third. Returns (finger, segment counted from 1).
fn biped_finger(words: &[String], digits: Option<&str>) -> Option<(usize, u32)> {
    if words != ["finger"] {
        return None;
    }
    let digits = digits?.as_bytes();
    let finger = usize::from(*digits.first()? - b'0');
    let segment = match digits.get(1) {
        None => 1,
        Some(d) => u32::from(d - b'0') + 1,
    };
    (finger < FINGER_NAMES.len() && digits.len() <= 2).then_some((finger, segment))
}

/// The role a name's words give, from the synonyms of each canonical joint.
fn role_of(words: &[String], side: Option<Side>) -> Option<Role> {
    if let Some(f) = finger_of(words) {
        return Some(Role::Finger(f));
    }
    let core = words.concat();
    Some(match core.as_str() {
        "hips" | "pelvis" | "root" => Role::Pelvis,
        "hip" if side.is_none() => Role::Pelvis,
        "hip" | "upleg" | "upperleg" | "thigh" | "legupper" => Role::Thigh,
        "leg" | "lowerleg" | "loleg" | "calf" | "shin" | "knee" | "leglower" => Role::Knee,
        "ankle" => Role::Ankle,
        "foot" => Role::FootWord,
        "toe" | "toes" | "toebase" | "ball" => Role::Toe,
        "head" => Role::Head,
        "clavicle" | "collar" | "clav" | "collarbone" => Role::Collar,
        "shoulder" => Role::ShoulderWord,
        "arm" | "upperarm" | "uparm" | "shldr" | "armupper" => Role::UpperArm,
        "forearm" | "lowerarm" | "loarm" | "elbow" | "armlower" => Role::Elbow,
        "hand" | "wrist" => Role::Wrist,
        "ab" => Role::Spine,
        c if c.starts_with("neck") => Role::Neck,
        c if SPINE_WORDS.iter().any(|w| c.contains(w)) => Role::Spine,
        _ => return None,
    })
}

/// A finger name: one finger word, besides `hand` or `finger` (`LeftHandIndex1`, `IndexFinger1`), so
/// `MidSpine` stays a spine joint.
fn finger_of(words: &[String]) -> Option<usize> {
    let rest: Vec<&str> = words.iter().map(String::as_str).filter(|w| !matches!(*w, "hand" | "finger")).collect();
    let [word] = rest[..] else { return None };
    FINGER_WORDS.iter().find(|(n, _)| *n == word).map(|(_, f)| *f)
}

/// The outcome of choosing among candidates.
enum Pick {
    One(usize),
    /// Several candidates fitted equally well.
    Tie,
    Nothing,
}

/// Matching state: the labelled skeleton and the canonical joints found so far.
struct Matcher {
    labels: Vec<Label>,
    parents: Vec<Option<usize>>,
    depth: Vec<usize>,
    joints: Vec<Option<usize>>,
    ambiguous: Vec<JointId>,
}

impl Matcher {
    fn new(names: &[String], parents: &[Option<usize>]) -> Self {
        let n = names.len();
        let labels: Vec<Label> = names.iter().map(|s| label(s)).collect();
        // Parents out of range become roots; a cycle is cut where the walk exceeds n steps.
        let parents: Vec<Option<usize>> =
            (0..n).map(|k| parents.get(k).copied().flatten().filter(|&p| p < n)).collect();
        let depth = (0..n).map(|k| ancestors(&parents, k).count()).collect();
        Self { labels, parents, depth, joints: vec![None; JOINT_COUNT], ambiguous: Vec::new() }
    }

    /// Whether `a` is a strict ancestor of `b`.
    fn is_above(&self, a: usize, b: usize) -> bool {
        ancestors(&self.parents, b).any(|x| x == a)
    }

    /// Joints with this role on this side (`None`: centre joints, or fingers without a side word).
    fn candidates(&self, role: Role, side: Option<Side>) -> Vec<usize> {
        (0..self.labels.len()).filter(|&k| self.labels[k].role == Some(role) && self.labels[k].side == side).collect()
    }

    /// `candidates` strictly below `root`.
    fn below(&self, root: usize, role: Role, side: Option<Side>) -> Vec<usize> {
        self.candidates(role, side).into_iter().filter(|&k| self.is_above(root, k)).collect()
    }

    /// The candidate with the fewest weakening words, then the highest in the hierarchy; a tie when
    /// two share both.
    fn best(&self, candidates: &[usize]) -> Pick {
        let key = |k: usize| (self.labels[k].penalty, self.depth[k]);
        let Some(&first) = candidates.iter().min_by_key(|&&k| key(k)) else { return Pick::Nothing };
        if candidates.iter().filter(|&&k| key(k) == key(first)).count() > 1 { Pick::Tie } else { Pick::One(first) }
    }

    /// Records `pick` for canonical joint `j` and returns the rig joint.
    fn set(&mut self, j: JointId, pick: Pick) -> Option<usize> {
        match pick {
            Pick::One(k) => {
                self.joints[j] = Some(k);
                Some(k)
            }
            Pick::Tie => {
                self.ambiguous.push(j);
                None
            }
            Pick::Nothing => None,
        }
    }

    /// Hip (a thigh with a same-side knee below), knee, ankle and toe of one side.
    fn match_leg(&mut self, side: Side) {
        let [hip, knee, ankle, toe] = match side {
            Side::Left => [LEFT_HIP, LEFT_KNEE, LEFT_ANKLE, LEFT_FOOT],
            Side::Right => [RIGHT_HIP, RIGHT_KNEE, RIGHT_ANKLE, RIGHT_FOOT],
        };
        let s = Some(side);
        let thighs: Vec<usize> =
            self.candidates(Role::Thigh, s).into_iter().filter(|&t| !self.below(t, Role::Knee, s).is_empty()).collect();
        let Some(thigh) = self.set(hip, self.best(&thighs)) else { return };
        let Some(k) = self.set(knee, self.best(&self.below(thigh, Role::Knee, s))) else { return };
        // `ankle` names the ankle outright; `foot` is the ankle unless an `ankle` sits above it.
        let ankles = self.below(k, Role::Ankle, s);
        let named_ankle = !ankles.is_empty();
        let ankles = if named_ankle { ankles } else { self.below(k, Role::FootWord, s) };
        let Some(a) = self.set(ankle, self.best(&ankles)) else { return };
        let toes = self.below(a, Role::Toe, s);
        let toes = if toes.is_empty() && named_ankle { self.below(a, Role::FootWord, s) } else { toes };
        self.set(toe, self.best(&toes));
    }

    /// Upper arm (with a same-side elbow below), collar, elbow, wrist and fingers of one side.
    fn match_arm(&mut self, side: Side) {
        let [collar, shoulder, elbow, wrist] = match side {
            Side::Left => [LEFT_COLLAR, LEFT_SHOULDER, LEFT_ELBOW, LEFT_WRIST],
            Side::Right => [RIGHT_COLLAR, RIGHT_SHOULDER, RIGHT_ELBOW, RIGHT_WRIST],
        };
        let s = Some(side);
        let with_elbow = |m: &Self, role| -> Vec<usize> {
            m.candidates(role, s).into_iter().filter(|&u| !m.below(u, Role::Elbow, s).is_empty()).collect()
        };
        // `shoulder` is the upper arm only where no `upperarm`/`arm` has an elbow below it (SMPL style).
        let uppers = with_elbow(self, Role::UpperArm);
        let uppers = if uppers.is_empty() { with_elbow(self, Role::ShoulderWord) } else { uppers };
        let Some(upper) = self.set(shoulder, self.best(&uppers)) else { return };
        let collar_joint = self.collar_above(upper, side);
        self.joints[collar] = collar_joint;
        let Some(e) = self.set(elbow, self.best(&self.below(upper, Role::Elbow, s))) else { return };
        let w = self.set(wrist, self.best(&self.below(e, Role::Wrist, s)));
        let hand = match side {
            Side::Left => Hand::Left,
            Side::Right => Hand::Right,
        };
        self.match_fingers(hand, side, w.unwrap_or(e));
    }

    /// The nearest `clavicle`/`collar`/`shoulder` above the upper arm, among its same-side ancestors.
    fn collar_above(&self, upper: usize, side: Side) -> Option<usize> {
        ancestors(&self.parents, upper)
            .take_while(|&a| self.labels[a].side == Some(side))
            .find(|&a| matches!(self.labels[a].role, Some(Role::Collar | Role::ShoulderWord)))
    }

    /// Three segments of each finger below `root` (the wrist, or the elbow of a rig without wrists).
    fn match_fingers(&mut self, hand: Hand, side: Side, root: usize) {
        for finger in 0..FINGER_NAMES.len() {
            let mut found: Vec<usize> = self.below(root, Role::Finger(finger), Some(side));
            // Finger names without a side word count when they hang below this hand.
            found.extend(self.below(root, Role::Finger(finger), None));
            let segments = self.finger_segments(&found);
            let first = hand.fingers().start + 3 * finger;
            let mut parent = None;
            for (i, pick) in segments.into_iter().enumerate() {
                // Each segment must hang below the previous one.
                let pick = match (pick, parent) {
                    (Pick::One(k), Some(p)) if !self.is_above(p, k) => Pick::Nothing,
                    (pick, _) => pick,
                };
                parent = self.set(first + i, pick);
                if parent.is_none() {
                    break;
                }
            }
        }
    }

    /// Segments 1..=3 of one finger's joints: by their numbers (1-3, 0-2 or 01-03) when all have
    /// one, else in hierarchy order.
    fn finger_segments(&self, found: &[usize]) -> Vec<Pick> {
        let numbers: Option<Vec<u32>> = found.iter().map(|&k| self.labels[k].number).collect();
        match numbers {
            Some(numbers) if !numbers.is_empty() => {
                let base = numbers.iter().copied().min().unwrap_or(1).min(1);
                (0..3)
                    .map(|s| {
                        let at: Vec<usize> =
                            found.iter().zip(&numbers).filter(|(_, n)| **n == base + s).map(|(k, _)| *k).collect();
                        self.best(&at)
                    })
                    .collect()
            }
            _ => {
                let mut by_depth = found.to_vec();
                by_depth.sort_by_key(|&k| self.depth[k]);
                by_depth.dedup_by_key(|k| self.depth[*k]);
                let at = |d: usize| found.iter().filter(|&&k| self.depth[k] == d).count();
                by_depth.iter().take(3).map(|&k| if at(self.depth[k]) > 1 { Pick::Tie } else { Pick::One(k) }).collect()
            }
        }
    }

    /// Pelvis, spine, neck and head, once the limbs are known.
    fn match_torso(&mut self) {
        let arm_roots: Vec<usize> = [(LEFT_COLLAR, LEFT_SHOULDER), (RIGHT_COLLAR, RIGHT_SHOULDER)]
            .iter()
            .filter_map(|&(c, s)| self.joints[c].or(self.joints[s]))
            .collect();
        let Some(pelvis) = self.pelvis(&arm_roots) else { return };
        self.joints[PELVIS] = Some(pelvis);
        // Where the arms branch off: the chest (Rigify's `spine.003`, Biped's neck).
        let chest = match arm_roots[..] {
            [a, b] => lowest_common_ancestor(&self.parents, &[a, b]),
            [a] => self.parents[a],
            _ => None,
        };
        let not_in_arms = |m: &Self, k: usize| arm_roots.iter().all(|&r| r != k && !m.is_above(r, k));
        let necks: Vec<usize> =
            self.below(pelvis, Role::Neck, None).into_iter().filter(|&k| not_in_arms(self, k)).collect();
        let mut neck = self.set(NECK, self.best(&necks));
        let heads: Vec<usize> = self
            .below(neck.unwrap_or(pelvis), Role::Head, None)
            .into_iter()
            .filter(|&k| not_in_arms(self, k))
            .collect();
        let mut head = self.set(HEAD, self.best(&heads));
        if neck.is_none()
            && let Some(chest) = chest.filter(|&c| c == pelvis || self.is_above(pelvis, c))
        {
            (neck, head) = self.neck_and_head_from_chain(chest, head);
            self.joints[NECK] = neck;
            self.joints[HEAD] = head;
        }
        self.match_spine(pelvis, neck, chest);
    }

    /// The common ancestor of the thighs and the arms (so CC's `CC_Base_Hip`, not its `Pelvis`
    /// child that carries only the legs), unless its name makes it a limb.
    fn pelvis(&self, arm_roots: &[usize]) -> Option<usize> {
        let thighs: Vec<usize> = [LEFT_HIP, RIGHT_HIP].iter().filter_map(|&j| self.joints[j]).collect();
        if thighs.is_empty() {
            return None;
        }
        let anchors: Vec<usize> = thighs.iter().chain(arm_roots).copied().collect();
        let lca = if anchors.len() == 1 {
            self.parents[anchors[0]]
        } else {
            lowest_common_ancestor(&self.parents, &anchors)
        }?;
        let label = &self.labels[lca];
        let centre_role = matches!(label.role, None | Some(Role::Pelvis | Role::Spine));
        (centre_role && label.side.is_none()).then_some(lca)
    }

    /// Neck and head without `neck` names (Rigify's `spine.004`..): the spine segments going on above
    /// the chest, the first being the neck and the last the head, or, with a named head, the first
    /// joint between the chest and the head.
    fn neck_and_head_from_chain(&self, chest: usize, head: Option<usize>) -> (Option<usize>, Option<usize>) {
        if let Some(h) = head {
            let path = path_between(&self.parents, chest, h);
            return (path.first().copied().filter(|&k| k != h), head);
        }
        let mut chain = Vec::new();
        let mut at = chest;
        loop {
            let next: Vec<usize> = (0..self.labels.len())
                .filter(|&k| self.parents[k] == Some(at) && self.labels[k].role == Some(Role::Spine))
                .collect();
            let [k] = next[..] else { break };
            if chain.len() > self.labels.len() {
                break;
            }
            chain.push(k);
            at = k;
        }
        match chain[..] {
            [first, .., last] => (Some(first), Some(last)),
            _ => (None, None),
        }
    }

    /// `spine1..3` from the joints between the pelvis and the neck (or up to the chest, when there
    /// is no neck), in hierarchy order: fewer than three leave the upper ones unmatched, more are
    /// spread (first, middle, last).
    fn match_spine(&mut self, pelvis: usize, neck: Option<usize>, chest: Option<usize>) {
        let mut chain = match (neck, chest) {
            (Some(n), _) => path_between(&self.parents, pelvis, n),
            (None, Some(c)) if self.is_above(pelvis, c) => {
                let mut p = path_between(&self.parents, pelvis, c);
                p.push(c);
                p
            }
            _ => return,
        };
        chain.retain(|&k| Some(k) != neck);
        let named: Vec<usize> = chain.iter().copied().filter(|&k| self.labels[k].role == Some(Role::Spine)).collect();
        let chain = if named.is_empty() { chain } else { named };
        for (j, k) in [SPINE1, SPINE2, SPINE3].into_iter().zip(spread(&chain)) {
            self.joints[j] = Some(k);
        }
    }

    /// A rig joint given to two canonical joints is a wrong guess for at least one: drop both.
    fn drop_duplicates(&mut self) {
        for j in 0..JOINT_COUNT {
            let Some(k) = self.joints[j] else { continue };
            let twins: Vec<JointId> = (0..JOINT_COUNT).filter(|&i| self.joints[i] == Some(k)).collect();
            if twins.len() > 1 {
                for i in twins {
                    self.joints[i] = None;
                    self.ambiguous.push(i);
                }
            }
        }
    }
}

/// Joint `k`'s ancestors, nearest first; stops after `parents.len()` steps (a cycle).
fn ancestors(parents: &[Option<usize>], k: usize) -> impl Iterator<Item = usize> + '_ {
    std::iter::successors(parents.get(k).copied().flatten(), |&p| parents.get(p).copied().flatten()).take(parents.len())
}

/// The deepest joint that is an ancestor of (or equal to) every joint in `joints`.
fn lowest_common_ancestor(parents: &[Option<usize>], joints: &[usize]) -> Option<usize> {
    let (&first, rest) = joints.split_first()?;
    let chain: Vec<usize> = std::iter::once(first).chain(ancestors(parents, first)).collect();
    chain.into_iter().find(|&a| rest.iter().all(|&k| k == a || ancestors(parents, k).any(|x| x == a)))
}

/// The joints strictly between `top` and `bottom`, top-down (empty unless `top` is above `bottom`).
fn path_between(parents: &[Option<usize>], top: usize, bottom: usize) -> Vec<usize> {
    let mut path: Vec<usize> = ancestors(parents, bottom).take_while(|&a| a != top).collect();
    if !ancestors(parents, bottom).any(|a| a == top) {
        return Vec::new();
    }
    path.reverse();
    path
}

/// Up to three joints of `chain` for `spine1..3`: all of a short chain, else first, middle, last.
fn spread(chain: &[usize]) -> Vec<usize> {
    let n = chain.len();
    if n <= 3 { chain.to_vec() } else { vec![chain[0], chain[n / 2], chain[n - 1]] }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skeleton::{LEFT_HAND_FIRST, PARENTS};

    /// A skeleton from (name, parent name) pairs, parents listed first.
    fn skeleton(joints: &[(&str, &str)]) -> (Vec<String>, Vec<Option<usize>>) {
        let names: Vec<String> = joints.iter().map(|(n, _)| n.to_string()).collect();
        let parents = joints.iter().map(|(_, p)| names.iter().position(|n| n == p)).collect();
        (names, parents)
    }

    /// Both sides of a one-sided description: `{s}` becomes `l`/`L`/`Left` per `sides`.
    fn mirrored(joints: &[(&str, &str)], sides: [&str; 2]) -> Vec<(String, String)> {
        let mut out = Vec::new();
        for (n, p) in joints {
            if n.contains("{s}") {
                for s in sides {
                    out.push((n.replace("{s}", s), p.replace("{s}", s)));
                }
            } else {
                out.push((n.to_string(), p.to_string()));
            }
        }
        out
    }

    fn run(joints: &[(String, String)]) -> (JointMatch, Vec<String>) {
        let pairs: Vec<(&str, &str)> = joints.iter().map(|(a, b)| (a.as_str(), b.as_str())).collect();
        let (names, parents) = skeleton(&pairs);
        (match_joints(&names, &parents), names)
    }

    /// The rig joint name matched to each canonical name.
    fn matched(m: &JointMatch, names: &[String], canonical: &str) -> Option<String> {
        let j = crate::skeleton::joint_by_name(canonical).unwrap();
        m.joints[j].map(|k| names[k].clone())
    }

    fn expect(m: &JointMatch, names: &[String], pairs: &[(&str, &str)]) {
        for (c, r) in pairs {
            assert_eq!(matched(m, names, c).as_deref(), Some(*r), "{c}");
        }
    }

    #[test]
    fn names_split_into_words_with_a_side() {
        let cases: [(&str, Option<Role>, Option<Side>); 18] = [
            ("mixamorig:LeftUpLeg", Some(Role::Thigh), Some(Side::Left)),
            ("Armature|RightForeArm", Some(Role::Elbow), Some(Side::Right)),
            ("CC_Base_L_Upperarm", Some(Role::UpperArm), Some(Side::Left)),
            ("J_Bip_R_LowerLeg", Some(Role::Knee), Some(Side::Right)),
            ("DEF-thigh.L", Some(Role::Thigh), Some(Side::Left)),
            ("Bip01 R Calf", Some(Role::Knee), Some(Side::Right)),
            ("lThigh", Some(Role::Thigh), Some(Side::Left)),
            ("UpperArmL", Some(Role::UpperArm), Some(Side::Left)),
            ("LowerLegR", Some(Role::Knee), Some(Side::Right)),
            ("L_Hip", Some(Role::Thigh), Some(Side::Left)),
            ("hip", Some(Role::Pelvis), None),
            ("spine.001", Some(Role::Spine), None),
            ("MidSpine", Some(Role::Spine), None),
            ("LUArm", Some(Role::UpperArm), Some(Side::Left)),
            ("RFArm", Some(Role::Elbow), Some(Side::Right)),
            ("Ab", Some(Role::Spine), None),
            ("HeadTop_End", None, None),
            ("ik_foot_l", None, None),
        ];
        for (name, role, side) in cases {
            let l = label(name);
            assert_eq!((l.role, l.side), (role, side), "{name}");
        }
        assert_eq!(split_words("LThighTwist01.L"), ["l", "thigh", "twist", "01", "l"]);
        assert_eq!(label("f_index.01.L").number, Some(1));
        assert_eq!(label("Bip01 L Finger12").role, Some(Role::Finger(1)));
        assert_eq!(label("Bip01 L Finger12").number, Some(3));
        assert_eq!(label("CC_Base_NeckTwist01").penalty, 1);
    }

    #[test]
    fn the_canonical_skeleton_matches_itself() {
        let names: Vec<String> = JOINT_NAMES.iter().map(|s| s.to_string()).collect();
        let m = match_joints(&names, &PARENTS);
        let identity: Vec<Option<usize>> = (0..JOINT_COUNT).map(Some).collect();
        assert_eq!(m.joints, identity, "ambiguous: {:?}", m.ambiguous);
    }

    #[test]
    fn unreal_mannequin() {
        let one_side = [
            ("root", ""),
            ("pelvis", "root"),
            ("spine_01", "pelvis"),
            ("spine_02", "spine_01"),
            ("spine_03", "spine_02"),
            ("neck_01", "spine_03"),
            ("head", "neck_01"),
            ("clavicle_{s}", "spine_03"),
            ("upperarm_{s}", "clavicle_{s}"),
            ("upperarm_twist_01_{s}", "upperarm_{s}"),
            ("lowerarm_{s}", "upperarm_{s}"),
            ("hand_{s}", "lowerarm_{s}"),
            ("index_metacarpal_{s}", "hand_{s}"),
            ("index_01_{s}", "index_metacarpal_{s}"),
            ("index_02_{s}", "index_01_{s}"),
            ("index_03_{s}", "index_02_{s}"),
            ("thigh_{s}", "pelvis"),
            ("calf_{s}", "thigh_{s}"),
            ("foot_{s}", "calf_{s}"),
            ("ball_{s}", "foot_{s}"),
            ("ik_foot_root", "root"),
            ("ik_foot_{s}", "ik_foot_root"),
        ];
        let (m, names) = run(&mirrored(&one_side, ["l", "r"]));
        expect(
            &m,
            &names,
            &[
                ("pelvis", "pelvis"),
                ("spine1", "spine_01"),
                ("spine2", "spine_02"),
                ("spine3", "spine_03"),
                ("neck", "neck_01"),
                ("head", "head"),
                ("left_collar", "clavicle_l"),
                ("left_shoulder", "upperarm_l"),
                ("left_elbow", "lowerarm_l"),
                ("left_wrist", "hand_l"),
                ("left_index1", "index_01_l"),
                ("left_index3", "index_03_l"),
                ("right_index2", "index_02_r"),
                ("left_hip", "thigh_l"),
                ("left_knee", "calf_l"),
                ("left_ankle", "foot_l"),
                ("left_foot", "ball_l"),
                ("right_foot", "ball_r"),
            ],
        );
        assert!(m.missing_required().is_empty());
        assert_eq!(m.body_joints_matched(), BODY_JOINTS);
    }

    #[test]
    fn vrm_humanoid() {
        let one_side = [
            ("J_Bip_C_Hips", ""),
            ("J_Bip_C_Spine", "J_Bip_C_Hips"),
            ("J_Bip_C_Chest", "J_Bip_C_Spine"),
            ("J_Bip_C_UpperChest", "J_Bip_C_Chest"),
            ("J_Bip_C_Neck", "J_Bip_C_UpperChest"),
            ("J_Bip_C_Head", "J_Bip_C_Neck"),
            ("J_Bip_{s}_Shoulder", "J_Bip_C_UpperChest"),
            ("J_Bip_{s}_UpperArm", "J_Bip_{s}_Shoulder"),
            ("J_Bip_{s}_LowerArm", "J_Bip_{s}_UpperArm"),
            ("J_Bip_{s}_Hand", "J_Bip_{s}_LowerArm"),
            ("J_Bip_{s}_Index1", "J_Bip_{s}_Hand"),
            ("J_Bip_{s}_Index2", "J_Bip_{s}_Index1"),
            ("J_Bip_{s}_Index3", "J_Bip_{s}_Index2"),
            ("J_Bip_{s}_Little1", "J_Bip_{s}_Hand"),
            ("J_Bip_{s}_UpperLeg", "J_Bip_C_Hips"),
            ("J_Bip_{s}_LowerLeg", "J_Bip_{s}_UpperLeg"),
            ("J_Bip_{s}_Foot", "J_Bip_{s}_LowerLeg"),
            ("J_Bip_{s}_ToeBase", "J_Bip_{s}_Foot"),
        ];
        let (m, names) = run(&mirrored(&one_side, ["L", "R"]));
        expect(
            &m,
            &names,
            &[
                ("pelvis", "J_Bip_C_Hips"),
                ("spine1", "J_Bip_C_Spine"),
                ("spine2", "J_Bip_C_Chest"),
                ("spine3", "J_Bip_C_UpperChest"),
                ("neck", "J_Bip_C_Neck"),
                ("head", "J_Bip_C_Head"),
                ("left_collar", "J_Bip_L_Shoulder"),
                ("right_shoulder", "J_Bip_R_UpperArm"),
                ("left_elbow", "J_Bip_L_LowerArm"),
                ("left_wrist", "J_Bip_L_Hand"),
                ("left_index1", "J_Bip_L_Index1"),
                ("left_index3", "J_Bip_L_Index3"),
                ("right_pinky1", "J_Bip_R_Little1"),
                ("right_hip", "J_Bip_R_UpperLeg"),
                ("right_knee", "J_Bip_R_LowerLeg"),
                ("right_ankle", "J_Bip_R_Foot"),
                ("right_foot", "J_Bip_R_ToeBase"),
            ],
        );
        assert_eq!(m.body_joints_matched(), BODY_JOINTS);
    }

    #[test]
    fn character_creator() {
        let one_side = [
            ("CC_Base_BoneRoot", ""),
            ("CC_Base_Hip", "CC_Base_BoneRoot"),
            ("CC_Base_Pelvis", "CC_Base_Hip"),
            ("CC_Base_{s}_Thigh", "CC_Base_Pelvis"),
            ("CC_Base_{s}_ThighTwist01", "CC_Base_{s}_Thigh"),
            ("CC_Base_{s}_Calf", "CC_Base_{s}_Thigh"),
            ("CC_Base_{s}_Foot", "CC_Base_{s}_Calf"),
            ("CC_Base_{s}_ToeBase", "CC_Base_{s}_Foot"),
            ("CC_Base_Waist", "CC_Base_Hip"),
            ("CC_Base_Spine01", "CC_Base_Waist"),
            ("CC_Base_Spine02", "CC_Base_Spine01"),
            ("CC_Base_NeckTwist01", "CC_Base_Spine02"),
            ("CC_Base_Head", "CC_Base_NeckTwist01"),
            ("CC_Base_{s}_Clavicle", "CC_Base_Spine02"),
            ("CC_Base_{s}_Upperarm", "CC_Base_{s}_Clavicle"),
            ("CC_Base_{s}_UpperarmTwist01", "CC_Base_{s}_Upperarm"),
            ("CC_Base_{s}_Forearm", "CC_Base_{s}_Upperarm"),
            ("CC_Base_{s}_ForearmTwist01", "CC_Base_{s}_Forearm"),
            ("CC_Base_{s}_Hand", "CC_Base_{s}_Forearm"),
        ];
        let (m, names) = run(&mirrored(&one_side, ["L", "R"]));
        expect(
            &m,
            &names,
            &[
                ("pelvis", "CC_Base_Hip"),
                ("left_hip", "CC_Base_L_Thigh"),
                ("left_knee", "CC_Base_L_Calf"),
                ("left_ankle", "CC_Base_L_Foot"),
                ("left_foot", "CC_Base_L_ToeBase"),
                ("spine1", "CC_Base_Waist"),
                ("spine2", "CC_Base_Spine01"),
                ("spine3", "CC_Base_Spine02"),
                ("neck", "CC_Base_NeckTwist01"),
                ("head", "CC_Base_Head"),
                ("right_collar", "CC_Base_R_Clavicle"),
                ("right_shoulder", "CC_Base_R_Upperarm"),
                ("right_elbow", "CC_Base_R_Forearm"),
                ("right_wrist", "CC_Base_R_Hand"),
            ],
        );
        assert_eq!(m.body_joints_matched(), BODY_JOINTS);
    }

    #[test]
    fn suffix_sides_and_fingers_on_the_forearm() {
        let one_side = [
            ("Hips", ""),
            ("UpperLeg{s}", "Hips"),
            ("LowerLeg{s}", "UpperLeg{s}"),
            ("Foot{s}", "LowerLeg{s}"),
            ("Spine", "Hips"),
            ("Chest", "Spine"),
            ("Neck", "Chest"),
            ("Head", "Neck"),
            ("UpperArm{s}", "Chest"),
            ("LowerArm{s}", "UpperArm{s}"),
            ("Thumb1{s}", "LowerArm{s}"),
            ("Thumb2{s}", "Thumb1{s}"),
            ("Index1{s}", "LowerArm{s}"),
            ("Index2{s}", "Index1{s}"),
            ("Index3{s}", "Index2{s}"),
        ];
        let (m, names) = run(&mirrored(&one_side, ["L", "R"]));
        expect(
            &m,
            &names,
            &[
                ("pelvis", "Hips"),
                ("spine1", "Spine"),
                ("spine2", "Chest"),
                ("left_hip", "UpperLegL"),
                ("right_knee", "LowerLegR"),
                ("left_ankle", "FootL"),
                ("left_shoulder", "UpperArmL"),
                ("right_elbow", "LowerArmR"),
                ("left_thumb2", "Thumb2L"),
                ("right_index3", "Index3R"),
            ],
        );
        for j in [SPINE3, LEFT_WRIST, RIGHT_WRIST, LEFT_COLLAR, LEFT_FOOT, LEFT_HAND_FIRST + 2] {
            assert_eq!(m.joints[j], None, "{}", JOINT_NAMES[j]);
        }
        assert!(m.missing_required().is_empty());
    }

    #[test]
    fn mixamo_with_prefix_and_smpl_style_shoulders() {
        let one_side = [
            ("mixamorig:Hips", ""),
            ("mixamorig:{s}UpLeg", "mixamorig:Hips"),
            ("mixamorig:{s}Leg", "mixamorig:{s}UpLeg"),
            ("mixamorig:{s}Foot", "mixamorig:{s}Leg"),
            ("mixamorig:{s}ToeBase", "mixamorig:{s}Foot"),
            ("mixamorig:{s}Toe_End", "mixamorig:{s}ToeBase"),
            ("mixamorig:Spine", "mixamorig:Hips"),
            ("mixamorig:Spine1", "mixamorig:Spine"),
            ("mixamorig:Spine2", "mixamorig:Spine1"),
            ("mixamorig:Neck", "mixamorig:Spine2"),
            ("mixamorig:Head", "mixamorig:Neck"),
            ("mixamorig:HeadTop_End", "mixamorig:Head"),
            ("mixamorig:{s}Shoulder", "mixamorig:Spine2"),
            ("mixamorig:{s}Arm", "mixamorig:{s}Shoulder"),
            ("mixamorig:{s}ForeArm", "mixamorig:{s}Arm"),
            ("mixamorig:{s}Hand", "mixamorig:{s}ForeArm"),
            ("mixamorig:{s}HandMiddle1", "mixamorig:{s}Hand"),
            ("mixamorig:{s}HandMiddle2", "mixamorig:{s}HandMiddle1"),
            ("mixamorig:{s}HandMiddle3", "mixamorig:{s}HandMiddle2"),
            ("mixamorig:{s}HandMiddle4", "mixamorig:{s}HandMiddle3"),
        ];
        let (m, names) = run(&mirrored(&one_side, ["Left", "Right"]));
        expect(
            &m,
            &names,
            &[
                ("pelvis", "mixamorig:Hips"),
                ("spine3", "mixamorig:Spine2"),
                ("left_collar", "mixamorig:LeftShoulder"),
                ("left_shoulder", "mixamorig:LeftArm"),
                ("left_knee", "mixamorig:LeftLeg"),
                ("right_foot", "mixamorig:RightToeBase"),
                ("left_middle1", "mixamorig:LeftHandMiddle1"),
                ("left_middle3", "mixamorig:LeftHandMiddle3"),
            ],
        );
        // Joints named for the joint, not the bone: `shoulder` above an elbow is the upper arm.
        let smpl = [
            ("Pelvis", ""),
            ("L_Hip", "Pelvis"),
            ("L_Knee", "L_Hip"),
            ("L_Ankle", "L_Knee"),
            ("L_Foot", "L_Ankle"),
            ("Spine1", "Pelvis"),
            ("Neck", "Spine1"),
            ("Head", "Neck"),
            ("L_Collar", "Spine1"),
            ("L_Shoulder", "L_Collar"),
            ("L_Elbow", "L_Shoulder"),
            ("L_Wrist", "L_Elbow"),
        ];
        let (m, names) = run(&smpl.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect::<Vec<_>>());
        expect(
            &m,
            &names,
            &[
                ("left_ankle", "L_Ankle"),
                ("left_foot", "L_Foot"),
                ("left_collar", "L_Collar"),
                ("left_shoulder", "L_Shoulder"),
                ("left_elbow", "L_Elbow"),
            ],
        );
    }

    #[test]
    fn rigify_without_neck_names() {
        let one_side = [
            ("DEF-spine", ""),
            ("DEF-spine.001", "DEF-spine"),
            ("DEF-spine.002", "DEF-spine.001"),
            ("DEF-spine.003", "DEF-spine.002"),
            ("DEF-spine.004", "DEF-spine.003"),
            ("DEF-spine.005", "DEF-spine.004"),
            ("DEF-spine.006", "DEF-spine.005"),
            ("DEF-shoulder.{s}", "DEF-spine.003"),
            ("DEF-upper_arm.{s}", "DEF-shoulder.{s}"),
            ("DEF-forearm.{s}", "DEF-upper_arm.{s}"),
            ("DEF-hand.{s}", "DEF-forearm.{s}"),
            ("DEF-thumb.01.{s}", "DEF-hand.{s}"),
            ("DEF-thumb.02.{s}", "DEF-thumb.01.{s}"),
            ("DEF-thumb.03.{s}", "DEF-thumb.02.{s}"),
            ("DEF-palm.01.{s}", "DEF-hand.{s}"),
            ("DEF-f_index.01.{s}", "DEF-palm.01.{s}"),
            ("DEF-thigh.{s}", "DEF-spine"),
            ("DEF-shin.{s}", "DEF-thigh.{s}"),
            ("DEF-foot.{s}", "DEF-shin.{s}"),
            ("DEF-toe.{s}", "DEF-foot.{s}"),
        ];
        let (m, names) = run(&mirrored(&one_side, ["L", "R"]));
        expect(
            &m,
            &names,
            &[
                ("pelvis", "DEF-spine"),
                ("spine1", "DEF-spine.001"),
                ("spine3", "DEF-spine.003"),
                ("neck", "DEF-spine.004"),
                ("head", "DEF-spine.006"),
                ("left_collar", "DEF-shoulder.L"),
                ("left_shoulder", "DEF-upper_arm.L"),
                ("right_thumb3", "DEF-thumb.03.R"),
                ("left_index1", "DEF-f_index.01.L"),
                ("right_knee", "DEF-shin.R"),
                ("right_foot", "DEF-toe.R"),
            ],
        );
        assert_eq!(m.body_joints_matched(), BODY_JOINTS);
        // The match drives the retargeter like a built-in map.
        assert_eq!(m.to_rig_map(&names).name, "auto");
        assert_eq!(m.to_rig_map(&names).joints.len(), m.joints.iter().flatten().count());
    }

    #[test]
    fn capture_studio_names() {
        // OptiTrack Motive's abbreviations.
        let optitrack = [
            ("Hips", ""),
            ("Ab", "Hips"),
            ("Chest", "Ab"),
            ("Neck", "Chest"),
            ("Head", "Neck"),
            ("{s}Shoulder", "Chest"),
            ("{s}UArm", "{s}Shoulder"),
            ("{s}FArm", "{s}UArm"),
            ("{s}Hand", "{s}FArm"),
            ("{s}Thigh", "Hips"),
            ("{s}Shin", "{s}Thigh"),
            ("{s}Foot", "{s}Shin"),
            ("{s}Toe", "{s}Foot"),
        ];
        let (m, names) = run(&mirrored(&optitrack, ["L", "R"]));
        expect(
            &m,
            &names,
            &[
                ("spine1", "Ab"),
                ("spine2", "Chest"),
                ("left_collar", "LShoulder"),
                ("left_shoulder", "LUArm"),
                ("right_elbow", "RFArm"),
                ("right_wrist", "RHand"),
                ("left_knee", "LShin"),
                ("right_foot", "RToe"),
            ],
        );
        // Xsens MVN names joints, not bones, and has four chest segments.
        let xsens = [
            ("Hips", ""),
            ("Chest", "Hips"),
            ("Chest2", "Chest"),
            ("Chest3", "Chest2"),
            ("Chest4", "Chest3"),
            ("Neck", "Chest4"),
            ("Head", "Neck"),
            ("{s}Collar", "Chest4"),
            ("{s}Shoulder", "{s}Collar"),
            ("{s}Elbow", "{s}Shoulder"),
            ("{s}Wrist", "{s}Elbow"),
            ("{s}Hip", "Hips"),
            ("{s}Knee", "{s}Hip"),
            ("{s}Ankle", "{s}Knee"),
            ("{s}Toe", "{s}Ankle"),
        ];
        let (m, names) = run(&mirrored(&xsens, ["Left", "Right"]));
        expect(
            &m,
            &names,
            &[
                ("spine1", "Chest"),
                ("spine2", "Chest3"),
                ("spine3", "Chest4"),
                ("left_collar", "LeftCollar"),
                ("left_shoulder", "LeftShoulder"),
                ("right_hip", "RightHip"),
                ("right_ankle", "RightAnkle"),
                ("right_foot", "RightToe"),
            ],
        );
        assert_eq!(m.body_joints_matched(), BODY_JOINTS);
    }

    #[test]
    fn a_non_humanoid_lists_what_it_lacks() {
        let chain: Vec<(String, String)> = (0..5)
            .map(|i| {
                let name = if i == 0 { "Bone".to_string() } else { format!("Bone.{i:03}") };
                let parent = match i {
                    0 => String::new(),
                    1 => "Bone".to_string(),
                    i => format!("Bone.{:03}", i - 1),
                };
                (name, parent)
            })
            .collect();
        let (m, _) = run(&chain);
        assert_eq!(m.missing_required(), REQUIRED_JOINTS.to_vec());
        assert!(m.joints.iter().all(Option::is_none));
    }

    #[test]
    fn sides_come_from_names_and_are_never_swapped() {
        // The right leg is listed first and the hips' children are out of order: sides still hold.
        let joints = [
            ("Hips", ""),
            ("Thigh_R", "Hips"),
            ("Shin_R", "Thigh_R"),
            ("Foot_R", "Shin_R"),
            ("Thigh_L", "Hips"),
            ("Shin_L", "Thigh_L"),
            ("Foot_L", "Shin_L"),
        ];
        let (m, names) = run(&joints.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect::<Vec<_>>());
        for j in [LEFT_HIP, LEFT_KNEE, LEFT_ANKLE] {
            assert!(names[m.joints[j].unwrap()].ends_with("_L"), "{}", JOINT_NAMES[j]);
            assert!(names[m.joints[crate::skeleton::mirror_joint(j)].unwrap()].ends_with("_R"));
        }
        // A knee whose name says the other side is not taken for this leg.
        let crossed = [("Hips", ""), ("Thigh_L", "Hips"), ("Shin_R", "Thigh_L"), ("Foot_L", "Shin_R")];
        let (m, _) = run(&crossed.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect::<Vec<_>>());
        assert!(m.joints[LEFT_KNEE].is_none() && m.joints[RIGHT_KNEE].is_none());
    }

    #[test]
    fn equal_candidates_are_left_unmatched() {
        let joints = [
            ("Hips", ""),
            ("Spine", "Hips"),
            ("Neck", "Spine"),
            ("Head", "Neck"),
            ("Head", "Neck"),
            ("Thigh_L", "Hips"),
            ("Knee_L", "Thigh_L"),
        ];
        let (m, _) = run(&joints.iter().map(|(a, b)| (a.to_string(), b.to_string())).collect::<Vec<_>>());
        assert_eq!(m.joints[HEAD], None);
        assert!(m.ambiguous.contains(&HEAD));
        assert_eq!(m.joints[NECK].map(|k| k == 2), Some(true));
    }

    #[test]
    fn malformed_hierarchies_do_not_panic() {
        let names: Vec<String> = ["Hips", "Thigh_L", "Shin_L"].iter().map(|s| s.to_string()).collect();
        let m = match_joints(&names, &[Some(2), Some(0), Some(1)]);
        assert_eq!(m.joints.len(), JOINT_COUNT);
        let m = match_joints(&names, &[Some(7)]);
        assert!(m.joints[LEFT_KNEE].is_none());
    }

    #[test]
    fn detect_falls_back_to_the_matched_map_and_it_drives_a_retargeter() {
        use crate::rig::{Retargeter, RigSkeleton};
        // The canonical rig renamed the Unreal way: no built-in map resolves its body.
        let unreal = |canonical: &str| -> String {
            let (side, rest) = match canonical.split_once('_') {
                Some((s @ ("left" | "right"), rest)) => (Some(&s[..1]), rest),
                _ => (None, canonical),
            };
            let bone = match rest {
                "hip" => "thigh".to_string(),
                "knee" => "calf".into(),
                "foot" => "ball".into(),
                "ankle" => "foot".into(),
                "collar" => "clavicle".into(),
                "shoulder" => "upperarm".into(),
                "elbow" => "lowerarm".into(),
                "wrist" => "hand".into(),
                "spine1" | "spine2" | "spine3" => format!("spine_0{}", &rest[5..]),
                "neck" => "neck_01".into(),
                "pelvis" | "head" => rest.into(),
                finger => {
                    let (name, seg) = finger.split_at(finger.len() - 1);
                    format!("{name}_0{seg}")
                }
            };
            match side {
                Some(s) => format!("{bone}_{s}"),
                None => bone,
            }
        };
        let mut rig = RigSkeleton::canonical();
        rig.names = JOINT_NAMES.iter().map(|n| unreal(n)).collect();
        assert_eq!(rig.names[LEFT_KNEE], "calf_l");
        assert_eq!(rig.names[LEFT_HAND_FIRST + 1], "thumb_02_l");
        let map = RigMap::detect(&rig);
        assert_eq!(map.name, "auto");
        let resolved = map.resolve(&rig);
        assert_eq!(resolved, (0..JOINT_COUNT).map(Some).collect::<Vec<_>>());
        assert!(Retargeter::new(rig.clone(), &map).is_ok());
        // An IK bone listed first whose name ends like the hand's: the hand is left out of the map
        // rather than the IK bone driven.
        let mut ik = rig;
        ik.names.insert(0, "ik_hand_l".into());
        ik.parents = std::iter::once(None).chain(ik.parents.iter().map(|p| p.map(|p| p + 1))).collect();
        ik.rest_local.insert(0, ik.rest_local[0]);
        let map = RigMap::detect(&ik);
        assert_eq!(map.name, "auto");
        let resolved = map.resolve(&ik);
        assert_eq!(resolved[LEFT_WRIST], None);
        assert_eq!(resolved[RIGHT_WRIST], Some(RIGHT_WRIST + 1));
        assert_eq!(resolved[LEFT_HAND_FIRST + 3], Some(LEFT_HAND_FIRST + 4), "the fingers stay");
        // Rigs the built-in maps fit keep them.
        assert_eq!(RigMap::detect(&RigSkeleton::canonical()).name, "humanoid");
    }
}
