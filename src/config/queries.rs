//! What a configuration says about the design it describes: planar or spatial, its
//! sections and tendons, each tendon's drive, its buses and their load, and which changes
//! between two configurations need a restart.

use super::schema::{Config, DriveConfig, Position};

impl Config {
    /// True when tendon positions are given as [x, y] (a spatial design).
    pub fn is_spatial(&self) -> bool {
        matches!(self.manipulator.tendons.first().map(|t| t.position), Some(Position::Spatial(_)))
    }

    /// Number of sections k.
    pub fn n_sections(&self) -> usize {
        self.manipulator.n_sections()
    }

    /// The shape of a command and of q: spatial or planar, the number of sections, and
    /// the section each tendon ends in. A running controller keeps it.
    pub fn shape(&self) -> (bool, Vec<usize>) {
        let mc = &self.manipulator;
        let mut v = vec![mc.n_sections()];
        v.extend((0..mc.tendons.len()).map(|i| mc.section_of(i)));
        (self.is_spatial(), v)
    }

    /// Number of tendons n.
    pub fn n_tendons(&self) -> usize {
        self.manipulator.tendons.len()
    }

    /// Tendon `i`'s drive: `[drive]` with the tendon's overrides applied.
    pub fn drive_params(&self, i: usize) -> DriveConfig {
        self.drive.merge(&self.manipulator.tendons[i])
    }

    /// The keys whose value in `self` differs from `running` and that cannot apply while the
    /// server runs (the listening socket, the client limit, the bus, the simulated drives'
    /// limits): a change of any of them needs a restart with the new file.
    pub fn restart_only_changes(&self, running: &Config) -> Vec<&'static str> {
        let (a, b) = (self, running);
        let mut keys = Vec::new();
        let mut differs = |key: &'static str, changed: bool| {
            if changed {
                keys.push(key);
            }
        };
        differs("server.bind", a.server.bind != b.server.bind);
        differs("server.max_clients", a.server.max_clients != b.server.max_clients);
        differs("server.recordings_dir", a.server.recordings_dir != b.server.recordings_dir);
        differs("can.backend", a.can.backend != b.can.backend);
        differs("can.interface", a.can.interface != b.can.interface);
        differs("can.interfaces", a.can.interfaces != b.can.interfaces);
        differs(
            "manipulator.tendons[].bus",
            (0..a.n_tendons()).map(|i| a.bus_of(i)).ne((0..b.n_tendons()).map(|i| b.bus_of(i))),
        );
        differs("can.bitrate", a.can.bitrate != b.can.bitrate);
        differs("drive.max_velocity", a.drive.max_velocity.to_bits() != b.drive.max_velocity.to_bits());
        differs("drive.max_acceleration", a.drive.max_acceleration.to_bits() != b.drive.max_acceleration.to_bits());
        let (da, db) = (&a.drive, &b.drive);
        differs("drive.sdo_timeout_ms", da.sdo_timeout_ms != db.sdo_timeout_ms);
        differs("drive.boot_timeout_ms", da.boot_timeout_ms != db.boot_timeout_ms);
        differs("drive.vendor_id", da.vendor_id != db.vendor_id);
        differs("drive.product_code", da.product_code != db.product_code);
        differs("drive.homing", da.homing != db.homing);
        differs("drive.homing_method", da.homing_method != db.homing_method);
        differs("drive.homing_timeout_ms", da.homing_timeout_ms != db.homing_timeout_ms);
        differs("drive.eds", da.eds != db.eds);
        let (ta, tb) = (&a.manipulator.tendons, &b.manipulator.tendons);
        differs("manipulator.tendons[].vendor_id", ta.iter().map(|t| t.vendor_id).ne(tb.iter().map(|t| t.vendor_id)));
        differs(
            "manipulator.tendons[].product_code",
            ta.iter().map(|t| t.product_code).ne(tb.iter().map(|t| t.product_code)),
        );
        differs("manipulator.tendons[].homing", ta.iter().map(|t| t.homing).ne(tb.iter().map(|t| t.homing)));
        differs(
            "manipulator.tendons[].homing_method",
            ta.iter().map(|t| t.homing_method).ne(tb.iter().map(|t| t.homing_method)),
        );
        differs("manipulator.tendons[].eds", ta.iter().map(|t| &t.eds).ne(tb.iter().map(|t| &t.eds)));
        differs("can.master_node_id", a.can.master_node_id != b.can.master_node_id);
        differs("simulation", a.simulation != b.simulation);
        keys
    }

    /// The 0-based bus of tendon `i`'s drive (its `bus`, default 0).
    pub fn bus_of(&self, i: usize) -> usize {
        self.manipulator.tendons.get(i).and_then(|t| t.bus).map_or(0, usize::from)
    }

    /// Drives on each bus, bus 0 first.
    pub fn drives_per_bus(&self) -> Vec<usize> {
        let mut v = vec![0; self.can.n_buses()];
        for i in 0..self.n_tendons() {
            if let Some(c) = v.get_mut(self.bus_of(i)) {
                *c += 1;
            }
        }
        v
    }

    /// CAN load of each bus at `controller.rate_hz` on `can.bitrate` \[fraction\], bus 0
    /// first, see [`crate::can::timing::bus_load`].
    pub fn bus_loads(&self) -> Vec<f64> {
        self.drives_per_bus()
            .into_iter()
            .map(|n| crate::can::timing::bus_load(n, self.controller.rate_hz, self.can.bitrate))
            .collect()
    }

    /// The highest load of any bus \[fraction\].
    pub fn bus_load(&self) -> f64 {
        self.bus_loads().into_iter().fold(0.0, f64::max)
    }

    /// `(node id, bus)` of every tendon's drive, in tendon order.
    pub fn node_buses(&self) -> Vec<(u8, usize)> {
        self.manipulator.tendons.iter().enumerate().map(|(i, t)| (t.node_id, self.bus_of(i))).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::keys::RESTART_ONLY;

    /// Every key a running server refuses to change is marked `restart` in the table of
    /// keys (and so in the reference's "applies" column).
    #[test]
    fn the_keys_refused_while_running_are_the_tables_restart_keys() {
        let running = Config::default_config();
        let mut c = running.clone();
        c.server.bind = "127.0.0.1:1".into();
        c.server.max_clients += 1;
        c.server.recordings_dir = "elsewhere".into();
        c.can.backend = crate::config::CanBackend::Socketcan;
        c.can.interface = Some("can9".into());
        c.can.interfaces = Some(vec!["can8".into()]);
        c.can.bitrate /= 2;
        c.drive.max_velocity *= 2.0;
        c.drive.max_acceleration *= 2.0;
        c.simulation.friction += 1.0;
        c.manipulator.tendons[0].bus = Some(1);
        let changed = c.restart_only_changes(&running);
        assert_eq!(changed.len(), 11, "{changed:?}");
        for k in changed {
            assert!(RESTART_ONLY.contains(&k) || k == "simulation", "{k} is refused but not in RESTART_ONLY");
        }
        assert!(
            crate::config::keys::KEYS.iter().filter(|k| k.path.starts_with("simulation.")).all(|k| !k.applies_live())
        );
    }
}
