//! BVH motion capture: parsing ([`parse`]) and retargeting onto the canonical skeleton ([`import`]).

pub mod import;
pub mod parse;

pub use import::*;
pub use parse::*;
