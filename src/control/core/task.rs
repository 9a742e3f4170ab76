//! The loop body's part in task space: a tip command becomes a target, the target a solve
//! of the inverse kinematics ([`IkSolve`]) within the cycle's budget
//! (`controller.ik_budget_us`), and the solve's best feasible configuration so far the
//! sections command driven to. A solve the budget stopped goes on at the next cycle from
//! where it stopped; a new target replaces it, warm-started from the configuration it was
//! driving. Telemetry stays truthful meanwhile: `tip_target` is the target, `q` the best so
//! far, and `tip_unreachable` is said only once a solve has ended without reaching it.
//! Nothing here allocates.

use super::super::realtime::monotonic_ns;
use super::super::step::Command;
use super::ControlCore;
use crate::model::{IkBudget, IkOptions, IkResult, IkSolve, Q, S_MAX};
use crate::wire::{Goal, SectionCommand};

impl ControlCore {
    /// The configuration command for tip command `c`: the target (absolute, or the current
    /// target plus the scaled delta, clipped to `max_tip_step`), then the inverse
    /// kinematics from the configuration being driven to, within the cycle's budget. None
    /// for a delta while the clutch is out (nothing moves).
    pub(super) fn task_command(&mut self, c: &Command, clutch_out: bool) -> Option<Command> {
        // Before any command the drives are at home: straight and unstrained (what telemetry shows).
        let here = match self.step.solution {
            Some(s) => s.q,
            None => Q::zeros_sections(self.model.man.k, self.model.man.sec_m),
        };
        let target = match c.goal {
            Goal::Tip(p) => p,
            Goal::TipDelta(d) => {
                if clutch_out {
                    return None;
                }
                // Out of reach, the target is pulled back to the nearest reachable tip
                // before the delta adds: reversing a delta answers at once.
                let base =
                    self.tip_nearest.or(self.tip_target).unwrap_or_else(|| crate::model::tip(&self.model.man, &here));
                let mut step = d.map(|v| v * self.params.motion_scale);
                let norm = step.iter().map(|v| v * v).sum::<f64>().sqrt();
                if norm > self.params.max_tip_step {
                    step = step.map(|v| v * self.params.max_tip_step / norm);
                    self.tip_clipped += 1;
                }
                let target = [base[0] + step[0], base[1] + step[1], base[2] + step[2]];
                // While a solve is under way it is not known whether its target is within
                // reach: the new target stays within `max_tip_step` of the best tip so far,
                // so deltas faster than the solves never wind it up beyond the workspace.
                match &self.ik {
                    Some(solve) if !solve.finished() => within(target, solve.result().tip, self.params.max_tip_step),
                    _ => target,
                }
            }
            Goal::Sections(_) | Goal::Tendons(_) => return None,
        };
        if !target.iter().all(|v| v.is_finite()) {
            return Some(*c); // the step refuses it and reports
        }
        // The same target again (an absolute command re-sent) goes on with its solve, or,
        // that solve ended, keeps its answer: it is not solved anew (which the budget could
        // split, taking back a `tip_unreachable` it had said until the new solve ended).
        if self.ik.as_ref().is_none_or(|s| s.target() != target) {
            self.ik = Some(IkSolve::new(&self.model, target, &here, &IkOptions::default()));
        }
        self.ik_seq = c.seq;
        self.tip_target = Some(target);
        self.ik_resume(true)
    }

    /// With no new command: the solve under way, if any, goes on; the command of its best
    /// configuration when that moved.
    pub(super) fn ik_goes_on(&mut self) -> Option<Command> {
        if self.ik.as_ref().is_none_or(|s| s.finished()) {
            return None;
        }
        self.ik_resume(false)
    }

    /// The next cycle's solve makes at most `calls` filter calls (None: the whole solve)
    /// instead of what its time budget allows: replay makes as many as the recorded cycle
    /// did, and a run in simulated time ([`crate::lab::simrun::SimRun`]), where the wall
    /// clock means nothing, sets its own split.
    pub fn set_ik_split(&mut self, calls: Option<usize>) {
        self.ik_split = Some(calls);
    }

    /// After a configuration swap: a solve under way starts again under the new model, from
    /// its best configuration so far, toward the same target; an ended one's answer was the
    /// old model's, and is let go (the same target re-sent is solved anew).
    pub(super) fn ik_restart(&mut self) {
        if self.ik.as_ref().is_some_and(|s| s.finished()) {
            self.ik = None;
        }
        if let Some(solve) = &self.ik {
            let best = solve.result().q;
            self.ik = Some(IkSolve::new(&self.model, solve.target(), &best, &IkOptions::default()));
        }
    }

    /// Resume the solve under way within the cycle's budget (replay: the recorded split):
    /// the sections command of its best configuration so far, unless it did not move and
    /// `always` is false, or (unfinished) its tip is no nearer the target than the tip of
    /// the configuration being driven, which then stays. An ended solve is kept with its
    /// answer (whether the target is within reach) for the same target re-sent.
    fn ik_resume(&mut self, always: bool) -> Option<Command> {
        let here = self.step.solution.map(|s| s.q);
        let solve = self.ik.as_mut()?;
        let before = solve.result().q;
        let split = self.ik_split.take();
        let r = match split {
            Some(Some(n)) => solve.resume(&mut self.model, IkBudget::Calls(n)),
            Some(None) => solve.resume(&mut self.model, IkBudget::Unbounded),
            None => {
                let mut now = monotonic_ns;
                solve.resume(&mut self.model, IkBudget::Time { ns: self.params.ik_budget_ns, now: &mut now })
            }
        };
        self.ik_calls = self.ik_calls.saturating_add(u32::try_from(solve.last_calls()).unwrap_or(u32::MAX));
        let target = solve.target();
        self.tip_reasons = r.reasons();
        if r.finished {
            self.tip_nearest = (!r.reached).then_some(r.tip);
        } else {
            self.tip_nearest = None;
            // The driven configuration is feasible too: it stays while it is nearer.
            let d = |p: [f64; 3]| {
                ((p[0] - target[0]).powi(2) + (p[1] - target[1]).powi(2) + (p[2] - target[2]).powi(2)).sqrt()
            };
            if here.is_some_and(|q| d(crate::model::tip(&self.model.man, &q)) <= r.error) {
                return None;
            }
        }
        (always || r.q != before).then(|| self.sections_command(&r))
    }

    /// The sections command of the configuration `r` found, with the tip command's seq.
    fn sections_command(&self, r: &IkResult) -> Command {
        let (k, sm) = (self.model.man.k, self.model.man.sec_m);
        let mut parts = [SectionCommand::default(); S_MAX];
        for (j, part) in parts.iter_mut().enumerate().take(k) {
            let q = r.q.section(j, sm);
            *part = SectionCommand { kappa: q.kappa(), eps: Some(q.eps()) };
        }
        Command::of_sections(&parts[..k], self.ik_seq)
    }
}

/// `p` \[m\], moved toward `from` until it is within `reach` \[m\] of it.
fn within(p: [f64; 3], from: [f64; 3], reach: f64) -> [f64; 3] {
    let d = [p[0] - from[0], p[1] - from[1], p[2] - from[2]];
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    if n <= reach {
        return p;
    }
    let s = reach / n;
    [from[0] + s * d[0], from[1] + s * d[1], from[2] + s * d[2]]
}
