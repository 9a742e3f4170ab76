//! The `PUT /api/config` body: `Config::from_json_str` (the whole document, the one
//! validation) on arbitrary text. An accepted configuration must build a `Model`, and the
//! server's comparison with the running one (what needs a restart) must not panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;
use tendon_teleop::config::Config;
use tendon_teleop::model::Model;

fuzz_target!(|data: &[u8]| {
    static RUNNING: OnceLock<Config> = OnceLock::new();
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(cfg) = Config::from_json_str(text) else { return };
    let model = Model::from_config(&cfg, None);
    assert!(model.is_ok(), "an accepted configuration has no model: {:?}", model.err());
    let _ = cfg.restart_only_changes(RUNNING.get_or_init(Config::default_config));
    assert!(cfg.bus_load().is_finite());
});
