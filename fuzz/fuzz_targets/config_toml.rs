//! The configuration file: `Config::from_toml_str` (parse and the one validation) on
//! arbitrary text. An accepted configuration must build a `Model` (validation promises
//! that), check its bus load, and round-trip as `GET -> PUT /api/config` does: its JSON
//! is accepted by `Config::from_json_str` as the same configuration.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tendon_teleop::config::Config;
use tendon_teleop::model::Model;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(cfg) = Config::from_toml_str(text) else { return };
    accepted(&cfg);
});

/// What every accepted configuration must allow.
fn accepted(cfg: &Config) {
    let model = Model::from_config(cfg, None);
    assert!(model.is_ok(), "an accepted configuration has no model: {:?}", model.err());
    assert!(cfg.bus_load().is_finite());
    let json = serde_json::to_string(cfg).expect("a configuration serialises");
    match Config::from_json_str(&json) {
        Ok(back) => assert_eq!(&back, cfg, "GET -> PUT changes the configuration"),
        Err(e) => panic!("GET -> PUT refuses an accepted configuration: {e}\n{json}"),
    }
}
