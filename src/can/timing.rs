//! CAN bus timing: the worst-case length of a frame and the bus
//! load of the cyclic traffic, as pure arithmetic on plain numbers (no configuration, no
//! bus, no clock). The configuration check refuses a load above [`MAX_BUS_LOAD`].

/// Bus load above which a configuration is refused [fraction of the bitrate].
pub const MAX_BUS_LOAD: f64 = 0.80;

/// Data bytes of a SYNC frame \[bytes\].
pub const SYNC_BYTES: u32 = 0;

/// Data bytes of an RPDO1 (controlword, target position) and of a TPDO1 (statusword,
/// position actual), see [`super::cia402::rpdo1`] and [`super::cia402::tpdo1`] \[bytes\].
pub const PDO1_BYTES: u32 = 6;

/// Worst-case bits of a standard CAN frame with `n` data bytes, bit stuffing included
/// (Davis et al. 2007): 8n + 44 + floor((34 + 8n - 1) / 4) \[bit\].
pub const fn frame_bits(n: u32) -> u32 {
    8 * n + 44 + (34 + 8 * n - 1) / 4
}

/// Bus load of one SYNC plus one RPDO1 and one TPDO1 per tendon, `rate_hz` times a
/// second, on a `bitrate` bit/s bus \[fraction\]: bits per cycle x rate / bitrate.
pub fn bus_load(n_tendons: usize, rate_hz: u32, bitrate: u32) -> f64 {
    let n = n_tendons as f64;
    let bits = f64::from(frame_bits(SYNC_BYTES)) + 2.0 * n * f64::from(frame_bits(PDO1_BYTES));
    bits * f64::from(rate_hz) / f64::from(bitrate.max(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_lengths_and_loads() {
        assert_eq!(frame_bits(0), 52);
        assert_eq!(frame_bits(6), 112);
        assert_eq!(frame_bits(8), 132);
        // Four drives at 1 kHz on 1 Mbit/s: (52 + 8 x 112) x 1000 / 1e6.
        assert_eq!(bus_load(4, 1000, 1_000_000), 0.948);
        // A zero bitrate divides by 1, never by 0.
        assert!(bus_load(3, 1000, 0).is_finite());
    }
}
