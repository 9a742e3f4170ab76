//! The MCAP reader of `replay` and `export` (`record::replay::read_bytes`) on arbitrary
//! bytes: a foreign or damaged file is an error or a recording cut short, never a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tendon_teleop::record::replay::read_bytes;

fuzz_target!(|data: &[u8]| {
    if let Ok(rec) = read_bytes(data) {
        assert!(rec.messages > 0, "a recording read has messages");
    }
});
