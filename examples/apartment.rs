//! The main demo: a procedural apartment (seed 1), one character that takes a bottle from the
//! kitchen counter to the dining table, then a cup from the table to a shelf, then sits on a chair.
//! The motion is sampled on the CPU by the shipped SCoMoGen model while the character plays it.
//! F3 opens the debug view (tasks, phases, segments, route, grasp anchors, click-to-command).
//!
//! ```sh
//! cargo run --release --features viewer --example apartment
//! xvfb-run -s "-screen 0 1280x720x24" cargo run --release --features viewer --example apartment -- \
//!     --screenshot-at carrying=docs/images/apartment_carry.png \
//!     --screenshot-at done=docs/images/apartment_sit.png --frames 4000
//! ```
//!
//! Options: `--seed N`, `--debug` (open the debug panel), `--rig PATH` (another skinned humanoid),
//! `--screenshot PATH --frames N`, `--screenshot-at PHASE=PATH` (PHASE: approaching, grasping,
//! carrying, placing, sitting, done), `--size WxH`.

mod common;

fn main() {
    let options = common::options_or_exit("apartment", common::defaults(1, 1));
    let mut app = common::base_app("bevy_hosig apartment", &options);
    let rig = common::rig_asset(options.rig.as_ref());
    common::add_kitchen_scenario(&mut app, &options, rig, "apartment");
    app.run();
}
