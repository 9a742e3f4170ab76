//! The lab's experiments on the simulated catheter and their analysis: the paper's
//! stiffness identification ([`identify`], the fit of Fig. 6, and [`protocol`], its run on
//! the simulated plant), the tracking experiment of Fig. 13 ([`track`]), the controller on
//! the virtual rig in simulated time that both run on ([`simrun`]), and the SVG plots of the
//! figures ([`plot`]). Library calls with their own error ([`LabError`]); the command line
//! (`identify`, `track`, `sweep`) only turns flags into these calls.
//!
//! Imports run one way: `plot` and `simrun` are leaves of this room, `identify` uses
//! `plot`, `protocol` uses `identify` and `simrun`, `track` uses `plot` and `simrun`.

mod error;
pub mod identify;
pub mod plot;
pub mod protocol;
pub mod simrun;
pub mod track;

pub use error::LabError;
