//! Task-space kinematics of the tip: forward kinematics, its Jacobian, the inverse
//! kinematics the control thread runs, and a sampled workspace.
//!
//! # Conventions
//!
//! The base frame has z along the straight manipulator; x and y are the axes in which the
//! tendon positions `[x, y]` are given. Section j (base first) is a circular arc (the
//! paper's constant curvature, Section II-A) of length s_j = lb_j (1 - eps_j), eps
//! compression positive (eq. 25's strain), whose curvature vector k_j = (kappa_x, kappa_y)_j
//! is given in its own base frame. The frames chain base to tip without twist: section j's
//! base frame is section j-1's tip frame. A section bends toward the tendons that carry its
//! moment, i.e. toward u = -k / |k| in its cross-section (a positive kappa_x moves the tip
//! toward -x; [`Manipulator::d_max_towards`](super::Manipulator::d_max_towards) uses the same rule). Planar designs
//! (q = [kappa, eps] per section) bend in the x-z plane with the same sign rule.
//!
//! For one section, with kappa = |k| and theta = kappa s:
//!
//! ```text
//!   p = u (1 - cos theta) / kappa + z sin theta / kappa                      (T1)
//!   R = exp([w]x),  w = s (kappa_y, -kappa_x, 0) = theta (z x u)             (T2)
//! ```
//!
//! i.e. the tip frame is the base frame rotated about z x u by theta (Rodrigues:
//! R = I + A \[w\]x + B \[w\]x^2 with A = sin theta / theta and B = (1 - cos theta) / theta^2),
//! and p = s (B w_y, -B w_x, A). A and B and their derivatives are evaluated as functions
//! of t = theta^2, by Taylor series below t = 1/4, so nothing divides by kappa and every
//! derivative is continuous through the straight pose. The whole chain is
//! p = p_1 + R_1 (p_2 + R_2 (p_3 + ...)) (T3), and its Jacobian (T4) is
//! dp/dq_j = R_1 ... R_(j-1) (dp_j/dq_j + dR_j/dq_j r_j), r_j the tip in section j's tip frame.
//!
//! # Inverse kinematics
//!
//! [`ik`] takes, among the feasible configurations (those the input filter (35) leaves
//! unchanged, [`Model::filter_q`](super::Model::filter_q)), the one whose tip is nearest the target and, where
//! several reach it, the one nearest the current configuration. It is a trust-region
//! Levenberg-Marquardt iteration on the tip error e, warm-started from the current
//! configuration, with the filter as the projection after every trial step. In the
//! weighted coordinates x = W q of [`ik_metric`] (a unit of each row moves the tip about a
//! metre), with G = J W^-1 and P the projector onto the free rows less the normals of the
//! bounds the step would push past, a step solves
//!
//! ```text
//!   (P (G^T G - S_w) P + mu P + (I - P)) dx = P G^T e + mu x0                 (T5)
//! ```
//!
//! With S = 0 this is damped least squares, dx = x0 + G^T (G G^T + mu)^-1 (e - G x0) on the
//! free rows: the least-norm step, plus x0, the pull toward the reference (the current
//! curvatures, the default strains) in the null space of G, so a reached target converges
//! to the reaching configuration nearest the current one (to first order; the pull is
//! capped at the tip error, so it never drives a step). A step is kept only when it brings
//! the tip nearer (mu shrinks, the trust radius grows), else retried with more damping and
//! a quarter of the radius; the radius starts at four times the tip error.
//!
//! Bounds: at each point the iteration asks which are active and takes each one's exact
//! outward normal: a section's curvature at its limit (radial), a strain at the least or
//! largest of its range (with several sections that range moves with both sections'
//! curvatures and the next section's strain: [`super::coupled`]'s step 3), and the tension
//! ceiling (the gradient of the resolver's largest tension: the optimal dual vertex of
//! exact minimax in closed form, else forward differences). The strain range and the
//! minimax optimum are piecewise linear in q, so forward differences give the gradient of
//! the piece. A bound met by a rejected trial is respected by the retry when it holds near
//! the current point too (within 1e-5, as one cut by the step just kept: a step may end a
//! hair inside a bound whose normal changes across it), else the retry stops short of it.
//!
//! Out of reach the iteration slides along the boundary toward the nearest reachable tip,
//! with the boundary's shape in the step: a section's curvature limit is a circle, whose
//! curvature enters the matrix as the Lagrangian's lambda d^2 g (lambda the gradient's push
//! against the bound), so a tangent step that the filter scales back onto the circle lands
//! where it aimed. A bound met twice in a row from the same point joins the working set
//! (first if its linearisation puts it within the step's reach, then at any distance: the
//! filter may fold a step onto a bound) and stays while the steps are cut by it; a bound of
//! the working set met on another piece (past a kink of the ceiling or a strain range) adds
//! that piece's normal, which stays after a kept step it cut while its bound holds (the
//! kink is near: without it the next step crosses the kink again, to be refused). A
//! working set that leaves no step is the optimum when a step within the tolerance met its
//! bounds; else the retry goes back to the bounds before, at a tenth of the step. It stops
//! once its step or its gain is below 1e-3 of the tolerance (10 nm), or the Newton model
//! (below) expects the whole step to gain under 1e-2 of it.
//!
//! Far out of reach (the error above 100 tolerances and Gauss-Newton gaining under 20 % a
//! step), S_w is the residual's curvature, S = sum_i e_i d^2 p_i / dq^2 (forward differences
//! of the analytic Jacobian, no filter calls), which Gauss-Newton leaves out: Newton's
//! step; at a saddle (no gradient: a target on the axis of the straight pose) the step
//! follows the most negative curvature.
//!
//! Strains are kept as the filter makes of the default strain while the curvatures alone
//! can reach (phase A, two or more sections: they reach a volume); only when they cannot
//! does the iteration free the strains too (phase B; always for one section, whose tip at
//! a fixed strain lies on a thin shell). Phase B starts from the better of phase A's end
//! and the current configuration, so a held target never moves the tip away. A target
//! more than 5 % of the length away (a cold start) is also tried from the arc through it.
//! Everything is fixed-size: no allocation, at most [`IkOptions::max_iter`] filter calls.
//!
//! # Anytime
//!
//! The control thread cannot wait for a solve that takes longer than its period, so a
//! solve runs in pieces: [`IkSolve`] keeps the whole iterate between them (the best
//! point, the stage, the phase's trust radius, damping, working set of bounds and
//! linearisation, the filter calls made), and each [`IkSolve::resume`] goes on from there
//! within a budget ([`IkBudget`]: a time by a monotonic clock, checked before each filter
//! call but the first of the resume, at the pace of the longest iteration so far; or a
//! number of filter calls). A resume stopped by its budget leaves the best feasible
//! configuration found so far; the pieces together make exactly the iterations of one
//! whole solve ([`ik_with`], an unbounded resume), and so the same answer, bit for bit.
//! [`IkOptions::max_iter`] is the cap of the whole solve, over all its resumes.
//!
//! It is a local method. From a cold start, a target behind the base (a long curl away)
//! takes several solves, each warm-started from the last (a held target, as the control
//! thread does), and one deep inside the workspace that needs an S of several sections may
//! end in a local optimum; along a path, where the control thread works, it follows.
//!
//! # Where each part is
//!
//! `kinematics.rs`: the chain of arcs (T1-T4) and [`tip`], [`tip_frame`],
//! [`tip_jacobian`]. `context.rs`: the fixed data of one solve and the strain box.
//! `bounds.rs`: the bounds' outward normals and ids, the strain range.
//! `ik.rs`: [`IkOptions`], [`IkResult`], [`IkSolve`] and [`ik_with`].
//! `step.rs`: one trust-region step (T5). `phase.rs`: the iteration of one phase and
//! [`IkBudget`].
//! `workspace.rs`: [`workspace`]. The small dense algebra is the model's `dense` module.

mod bounds;
mod context;
mod ik;
mod kinematics;
mod phase;
mod shape;
mod step;
mod workspace;

pub use super::dense::{Mat3, Vec3};
pub use context::{EPS_BOX, ik_metric};
pub use ik::{IkOptions, IkResult, IkSolve, ik, ik_with};
pub use kinematics::{tip, tip_frame, tip_jacobian};
pub use phase::IkBudget;
pub use shape::{backbone, section_frames};
pub use workspace::workspace;

use super::M_MAX;

/// The tip Jacobian dp/dq [m per unit of q]: 3 rows (x, y, z), the first m columns used,
/// one per row of q (kappa [1/m] and eps [-] columns, section by section, base first).
pub type TipJacobian = [[f64; M_MAX]; 3];
