//! Recording, replay and export, one binary: `play --record` / `serve --record` and
//! `replay` through the real binary, read back by the `mcap` Python package
//! (`tests/record/record_check.py`) (`recording`), hostile recordings (`hostile`), and
//! what the fuzz targets found (`fuzz_regressions`). The shared helpers are
//! `tests/common/` (see its docs).

#[path = "../common/mod.rs"]
mod common;
#[path = "../common/server.rs"]
mod support;

// The counting allocator (per thread: a test counts only its own thread), for
// `fuzz_regressions`.
#[global_allocator]
static GLOBAL: common::Counting = common::Counting;

mod fuzz_regressions;
mod hostile;
mod recording;
