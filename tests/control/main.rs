//! The controller's integration tests, one binary: the safety state machine cycle by
//! cycle, homing at enable, the real-time thread on the virtual rig, the allocation-free
//! loop body, the imperfect plant and its feedback loop, and task space in the control loop. One module
//! per concern; the shared helpers are `tests/common/` (see its docs).
//!
//! The tests that run the real-time controller thread in this process take
//! [`common::real_time`] (one at a time: each runs two SCHED_FIFO threads where granted).

#[path = "../common/mod.rs"]
mod common;

// The counting allocator (per thread: a test counts only its own thread), for `alloc`.
#[global_allocator]
static GLOBAL: common::Counting = common::Counting;

mod alloc;
mod faults;
mod homing;
mod plant;
mod run;
mod task_space;
