//! Pure mechanics of one section (placeholder until the model lands).
pub mod lp;
