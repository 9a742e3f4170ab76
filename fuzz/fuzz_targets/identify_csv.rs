//! The `identify` CSV reader (`parse_csv`) on arbitrary text, then the fit (`fit`) on
//! every set of points it accepts: errors name the row, nothing panics.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tendon_teleop::lab::identify::{fit, parse_csv};

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(points) = parse_csv(text, "fuzz.csv") else { return };
    let _ = fit(&points);
});
