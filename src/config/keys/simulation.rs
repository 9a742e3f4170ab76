//! `[simulation]`: the simulated plant's non-idealities (virtual bus only; restart to change).

use crate::config::key_kinds::{Key, Kind, Value, float, optional};

/// Conduit friction \[N\].
pub const FRICTION: Key = optional(
    "simulation.friction",
    "N",
    float(0.0, 1e3),
    Value::Float(0.0),
    "Coulomb friction of each tendon in its conduit",
);
/// Capstan friction coefficient [-].
pub const CAPSTAN_MU: Key = optional(
    "simulation.capstan_mu",
    "-",
    float(0.0, 2.0),
    Value::Float(0.0),
    "friction coefficient over the tendon's wrap angle (capstan law: e^(mu theta))",
);
/// Extra wrap angle of the shaft \[rad\].
pub const SHAFT_BEND: Key = optional(
    "simulation.shaft_bend",
    "rad",
    float(0.0, 8.0 * std::f64::consts::PI),
    Value::Float(0.0),
    "extra wrap angle of the proximal shaft, up to four full turns (8 pi)",
);
/// Stiffness error of the plant [-].
pub const STIFFNESS_ERROR: Key = optional(
    "simulation.stiffness_error",
    "-",
    float(0.0, 0.9),
    Value::Float(0.0),
    "the plant's Ka, Kb, Kt differ from the model's by up to this fraction (below 1: they stay positive)",
);
/// Shape sensor rate \[Hz\].
pub const SENSOR_HZ: Key = optional(
    "simulation.sensor_hz",
    "Hz",
    float(0.1, 1000.0),
    Value::Float(40.0),
    "rate of the simulated shape sensor",
);
/// Sensor noise on kappa [1/m].
pub const SENSOR_NOISE_KAPPA: Key = optional(
    "simulation.sensor_noise[0]",
    "1/m",
    float(0.0, 100.0),
    Value::Float(0.5),
    "1-sigma noise of the shape sensor on kappa",
);
/// Sensor noise on eps [-].
pub const SENSOR_NOISE_EPS: Key = optional(
    "simulation.sensor_noise[1]",
    "-",
    float(0.0, 0.1),
    Value::Float(0.0005),
    "1-sigma noise of the shape sensor on eps",
);
/// The seed.
pub const SEED: Key =
    optional("simulation.seed", "-", Kind::Natural, Value::Int(1), "seed of the stiffness error and the sensor noise");
