//! An EDS file a user may be handed (`drive.eds`): arbitrary bytes through `Eds::parse` and,
//! when they parse, the check of every object the master uses (`eds::problems`), with and
//! without CiA 402 homing. Neither may panic; a parse error names the file.
#![no_main]

use libfuzzer_sys::fuzz_target;
use std::path::Path;
use tendon_teleop::can::eds::{Eds, problems};

fuzz_target!(|data: &[u8]| {
    let file = Path::new("fuzz.eds");
    match Eds::parse(data, file) {
        Ok(eds) => {
            for homing in [false, true] {
                for p in problems(&eds, file, homing) {
                    assert!(p.to_string().starts_with("fuzz.eds: object 0x"), "{p}");
                }
            }
            let _ = eds.identity();
        }
        Err(e) => assert!(e.to_string().contains("fuzz.eds"), "{e}"),
    }
});
