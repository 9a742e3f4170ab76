//! The pure controller step: no clock, no bus, no allocation. Given the latest command (or
//! none) and the step state, it resolves the command through the model ([`Model::solve`]:
//! filter (35), resolver, displacements (28)) and moves the tendon targets toward the
//! result at no more than `max_tendon_speed` [m/s] x dt per cycle, in displacement, then
//! converts them to motor counts. On a resolver error, or a motor target that does not fit
//! the drive's i32, it holds the targets where they are and reports the error.

use crate::model::{Model, N_MAX, Q, ResolveError, Solution, TendonVec};
use crate::wire::Goal;

pub use crate::wire::Command;

/// What the step carries from one cycle to the next.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepState {
    /// Rate-limited displacement targets y \[m\].
    pub y_cmd: TendonVec,
    /// Where the targets are heading: the last solution's displacements \[m\].
    pub goal: TendonVec,
    /// Motor targets of `y_cmd` \[counts\].
    pub counts: [i32; N_MAX],
    /// The last successful solution, if any.
    pub solution: Option<Solution>,
}

/// One step's result.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepOutput {
    /// Motor targets to send \[counts\] (first n used).
    pub counts: [i32; N_MAX],
    /// The targets reached the goal this cycle.
    pub settled: bool,
    /// The command could not be resolved: the targets hold.
    pub error: Option<ResolveError>,
}

impl StepState {
    /// Targets at drive positions `counts` \[counts\], holding there.
    pub fn at_counts(model: &Model, counts: &[i32]) -> StepState {
        let mut s = StepState {
            y_cmd: TendonVec::zeros(model.man.n),
            goal: TendonVec::zeros(model.man.n),
            counts: [0; N_MAX],
            solution: None,
        };
        s.rebase(model, counts);
        s
    }

    /// Re-anchor the targets at `counts` \[counts\] under `model` (after enabling, a fault,
    /// or a configuration swap): the counts stay exactly where they are, and hold.
    pub fn rebase(&mut self, model: &Model, counts: &[i32]) {
        let n = model.man.n;
        self.y_cmd = TendonVec::zeros(n);
        for i in 0..n {
            self.y_cmd[i] = model.man.displacement_of_count(i, counts[i]);
            self.counts[i] = counts[i];
        }
        self.goal = self.y_cmd;
    }

    /// Stop moving: the goal becomes the current target.
    pub fn hold(&mut self) {
        self.goal = self.y_cmd;
    }
}

/// The configuration q_des of a command under `model` (eps defaulted).
pub fn q_des(model: &Model, c: &Command) -> Q {
    c.q_des(model)
}

/// One controller step: resolve `command` if given (a new command, or the current one
/// after a configuration swap), then move the targets at most `max_step` \[m\] toward the
/// goal. With no command the targets keep heading to the last goal. A non-finite command
/// or a resolver error holds the targets and is reported.
pub fn step(model: &mut Model, state: &mut StepState, command: Option<&Command>, max_step: f64) -> StepOutput {
    let mut error = None;
    if let Some(c) = command {
        let finite = c.is_finite();
        let solved = match &c.goal {
            _ if !finite => Err(ResolveError::NotFinite),
            // A task-space command reaches the step only as the configuration the inverse
            // kinematics found for it; one that did not is refused, never taken as straight.
            Goal::Tip(_) | Goal::TipDelta(_) => Err(ResolveError::Design("a tip command needs the inverse kinematics")),
            Goal::Tendons(y) => model.solve_displacements(y),
            Goal::Sections(_) => model.solve(&q_des(model, c)),
        };
        match solved {
            Ok(s) => {
                state.goal = s.displacements;
                state.solution = Some(s);
            }
            Err(e) => {
                state.hold();
                error = Some(e);
            }
        }
    }
    let n = model.man.n;
    let mut settled = true;
    let mut y = state.y_cmd;
    for i in 0..n {
        let d = state.goal[i] - y[i];
        if d.abs() <= max_step {
            y[i] = state.goal[i];
        } else {
            y[i] += max_step.copysign(d);
            settled = false;
        }
    }
    // A target that cannot be represented holds every target where it is (no saturation).
    match model.man.counts(&y, &mut state.counts[..n]) {
        Ok(()) => state.y_cmd = y,
        Err(i) => {
            state.hold();
            return StepOutput {
                counts: state.counts,
                settled: true,
                error: Some(ResolveError::TargetOverflow(i as u8)),
            };
        }
    }
    StepOutput { counts: state.counts, settled, error }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    #[test]
    fn targets_ramp_at_the_rate_limit_then_equal_the_solution() {
        let cfg = Config::default_config();
        let mut model = Model::from_config(&cfg, None).unwrap();
        let mut st = StepState::at_counts(&model, &[0, 0, 0]);
        let c = Command::new([40.0, 0.0], Some(0.1), 1);
        let want = model.solve(&q_des(&model, &c)).unwrap();
        let max_step = cfg.controller.max_tendon_speed / f64::from(cfg.controller.rate_hz);
        let limit = (max_step * cfg.drive_params(0).counts_per_metre()).ceil() as i32 + 1;
        let mut out = step(&mut model, &mut st, Some(&c), max_step);
        let mut prev = [0i32; 3];
        let mut cycles = 1;
        while !out.settled {
            for i in 0..3 {
                assert!((out.counts[i] - prev[i]).abs() <= limit);
                prev[i] = out.counts[i];
            }
            out = step(&mut model, &mut st, None, max_step);
            cycles += 1;
            assert!(cycles < 10_000);
        }
        assert_eq!(&out.counts[..3], want.counts());
        // A bad command holds and reports.
        let bad = Command::new([f64::NAN, 0.0], None, 2);
        let out2 = step(&mut model, &mut st, Some(&bad), max_step);
        assert!(out2.error.is_some());
        assert_eq!(out2.counts, out.counts);
    }
}
