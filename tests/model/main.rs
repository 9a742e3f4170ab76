//! The model's integration tests, one binary: the paper's numbers, the reference
//! implementation, coupled sections, the minimax LP, property tests over random designs,
//! task-space kinematics, and the allocation-free per-command path. One module per
//! concern; the shared helpers are `tests/common/` (see its docs).

#[path = "../common/mod.rs"]
mod common;

// The counting allocator (per thread: a test counts only its own thread), for
// `no_alloc` and `tip_kinematics`.
#[global_allocator]
static GLOBAL: common::Counting = common::Counting;

mod anytime_ik;
mod lp;
mod no_alloc;
mod paper;
mod properties;
mod reference;
mod sections;
mod tip_kinematics;
