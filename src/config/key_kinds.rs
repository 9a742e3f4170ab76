//! The shape of one configuration key ([`Key`]): its path, unit, the values it takes
//! ([`Kind`]), what it is when left out ([`Absent`]), its default ([`Value`]). The table of
//! every key is [`super::keys`]; the constructors of a key are here too, so the files of
//! its sections (`keys/simulation.rs`) take them from here, not from the table.

/// One key of the configuration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Key {
    /// Its path: `controller.max_tip_step`, `manipulator.tendons[].stiffness`,
    /// `controller.feedback_limit[0]`.
    pub path: &'static str,
    /// Its unit (`-`: none).
    pub unit: &'static str,
    /// The values it takes.
    pub kind: Kind,
    /// Whether it may be left out of a file, and what it is then.
    pub absent: Absent,
    /// What it is, in one line.
    pub doc: &'static str,
}

/// The values a key takes. Every range includes both ends unless it says otherwise, and
/// NaN and the infinities are in none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    /// A number in [lo, hi] ([lo, hi) when `open`), or the word `word` when it has one.
    Float {
        /// The least value.
        lo: f64,
        /// The greatest value (excluded when `open`).
        hi: f64,
        /// Whether `hi` is excluded.
        open: bool,
        /// A word the key takes besides a number (`"auto"`, `"none"`).
        word: Option<&'static str>,
    },
    /// A whole number in [lo, hi].
    Int {
        /// The least value.
        lo: i64,
        /// The greatest value.
        hi: i64,
    },
    /// Any whole number from 0 up (a seed).
    Natural,
    /// +1 or -1.
    Sign,
    /// One of these words.
    Choice(&'static [&'static str]),
    /// `true` or `false`.
    Bool,
    /// A text that is not empty, of at most `max_bytes` bytes when set.
    Text {
        /// The longest text \[bytes\], if any.
        max_bytes: Option<usize>,
    },
    /// A list of `min` to `max` texts, each of at most `max_bytes` bytes when set.
    Texts {
        /// The fewest entries.
        min: usize,
        /// The most entries, if limited.
        max: Option<usize>,
        /// The longest entry \[bytes\], if limited.
        max_bytes: Option<usize>,
    },
    /// A list of `min` to `max` tables, whose keys are listed with `[]`.
    Tables {
        /// The fewest tables.
        min: usize,
        /// The most tables.
        max: usize,
    },
}

/// What a key is when a file leaves it out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Absent {
    /// It may not be left out.
    Required,
    /// It takes this value.
    Default(Value),
    /// It depends on the design, as said here (another key's value, or another form).
    PerDesign(&'static str),
}

/// A default value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// A number.
    Float(f64),
    /// A whole number.
    Int(i64),
    /// A word or a text.
    Str(&'static str),
    /// `true` or `false`.
    Bool(bool),
}

pub(super) const fn float(lo: f64, hi: f64) -> Kind {
    Kind::Float { lo, hi, open: false, word: None }
}

pub(super) const fn int(lo: i64, hi: i64) -> Kind {
    Kind::Int { lo, hi }
}

pub(super) const fn required(path: &'static str, unit: &'static str, kind: Kind, doc: &'static str) -> Key {
    Key { path, unit, kind, absent: Absent::Required, doc }
}

pub(super) const fn optional(
    path: &'static str,
    unit: &'static str,
    kind: Kind,
    default: Value,
    doc: &'static str,
) -> Key {
    Key { path, unit, kind, absent: Absent::Default(default), doc }
}

pub(super) const fn per_design(
    path: &'static str,
    unit: &'static str,
    kind: Kind,
    what: &'static str,
    doc: &'static str,
) -> Key {
    Key { path, unit, kind, absent: Absent::PerDesign(what), doc }
}

/// `key` under another path, left out meaning `what` (a tendon's override of `[drive]`, a
/// section's copy of the one-section scalar).
pub(super) const fn same_as(key: Key, path: &'static str, absent: Absent, doc: &'static str) -> Key {
    Key { path, unit: key.unit, kind: key.kind, absent, doc }
}
