//! The offline command line through the real binary, one binary: `solve`, `forward`,
//! `check-config` and `sweep` (`offline`), and `identify` (checked against numpy by
//! `tests/cli/identify_check.py`). The shared helpers are `tests/common/` (see its docs).

#[path = "../common/mod.rs"]
mod common;

mod identify;
mod offline;
