//! The main demo's tasks (bottle to the table, cup to a shelf, sit down) on a character with another
//! skeleton and other joint names: `../shared/assets/rigs/male_base_mesh.glb` (Rigify names) by
//! default. Its joints are matched by the built-in joint-name maps and the canonical motion is
//! retargeted onto them ([`bevy_hosig::rig::Retargeter`]); nothing else changes.
//!
//! ```sh
//! cargo run --release --features viewer --example custom_rig
//! cargo run --release --features viewer --example custom_rig -- --rig path/to/any_humanoid.glb
//! xvfb-run -s "-screen 0 1280x720x24" cargo run --release --features viewer --example custom_rig -- \
//!     --screenshot-at carrying=docs/images/custom_rig.png --frames 4000
//! ```
//!
//! When the rig file is absent it says so and exits with status 0 (the file is not shipped with the
//! crate). Options as in the `apartment` example.

use std::path::PathBuf;

mod common;

fn main() {
    let options = common::options_or_exit("custom_rig", common::defaults(1, 1));
    let rig = options
        .rig
        .clone()
        .unwrap_or_else(|| PathBuf::from(common::MANIFEST).join("../shared/assets/rigs/male_base_mesh.glb"));
    if !rig.is_file() {
        println!(
            "custom_rig: {} not found, nothing to show (pass --rig PATH to a skinned humanoid .glb)",
            rig.display()
        );
        return;
    }
    let mut app = common::base_app("bevy_hosig custom rig", &options);
    let rig = common::rig_asset(Some(&rig));
    common::add_kitchen_scenario(&mut app, &options, rig, "custom_rig");
    app.run();
}
