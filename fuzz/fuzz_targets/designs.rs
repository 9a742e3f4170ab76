//! The shipped designs the targets run on: planar one section (the compiled-in default,
//! the paper's Fig. 11), spatial one section (config/catheter.toml) and two spatial
//! sections (config/two-section.toml). Shared by the targets through `#[path]`.

use std::sync::OnceLock;
use tendon_teleop::config::Config;
use tendon_teleop::model::Model;

/// The designs' TOML, in the order a selector byte picks them.
const TOML: [&str; 3] = [
    include_str!("../../config/default.toml"),
    include_str!("../../config/catheter.toml"),
    include_str!("../../config/two-section.toml"),
];

/// The designs, parsed once per process.
pub fn configs() -> &'static [Config; 3] {
    static CONFIGS: OnceLock<[Config; 3]> = OnceLock::new();
    CONFIGS.get_or_init(|| TOML.map(|t| Config::from_toml_str(t).expect("a shipped design loads")))
}

/// Design `selector % 3` and a fresh model of it (a fresh one per input, so that no state
/// carries over from one input to the next and every crash reproduces alone).
pub fn pick(selector: u8) -> (&'static Config, Model) {
    let cfg = &configs()[usize::from(selector % 3)];
    (cfg, Model::from_config(cfg, None).expect("a shipped design builds a model"))
}
