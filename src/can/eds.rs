//! EDS files (CiA 306 Electronic Data Sheet: a drive's object dictionary described in INI
//! form): [`Eds::load`] reads one into its objects and entries, [`check`] says whether every
//! object of [`od::MASTER_OBJECTS`] is there with the data type, access and PDO mapping the
//! master needs, naming the object and the file when not.
//!
//! The text is INI as the `configparser` crate reads it (a port of Python's configparser,
//! which the Python `canopen` package uses for EDS files): `[section]` and `key=value` (or
//! `key: value`) lines, whole-line comments starting with `;` or `#`, and, as `canopen`
//! does, an inline comment from a `;` that follows whitespace. Values are taken as written
//! (no quotes, no escapes). Section and key names are case-insensitive (`[1018sub1]` is
//! `[1018Sub1]`, `DataType` is `datatype`). A pass over the lines before the parse gives
//! every error its line: a line that is neither a section, a key nor a comment, a key before
//! the first section, and a section or key written twice (which the parse would merge
//! silently) are refused by line number.
//!
//! Bounded: a file over [`MAX_EDS_BYTES`] is refused before it is read whole, and no byte
//! sequence panics (a file that is not UTF-8 is read as Latin-1, as many vendors write it).
//!
//! Start-up and `check-config` only: nothing here is on the real-time path.

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::io::Read;
use std::path::{Path, PathBuf};

use configparser::ini::{Ini, IniDefault};

pub use super::od::Access;
use super::od::{self, DataType, MASTER_OBJECTS, Use, When};

/// The largest EDS read \[bytes\] (4 MiB; vendors' files of whole drive families are under
/// 1 MiB): a larger file is refused before it is read whole.
pub const MAX_EDS_BYTES: u64 = 4 << 20;

/// An EDS that cannot be read or does not describe an object dictionary. Every message
/// names the file; a syntax error and a bad section or value also name the line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EdsError {
    /// The file could not be opened or read.
    #[error("{}: {message}", .file.display())]
    Io {
        /// The file as named.
        file: PathBuf,
        /// The operating system's words.
        message: String,
    },
    /// The file is over [`MAX_EDS_BYTES`].
    #[error("{}: over {} bytes (4 MiB), more than an EDS may have; not read", .file.display(), MAX_EDS_BYTES)]
    TooLarge {
        /// The file as named.
        file: PathBuf,
    },
    /// A line that is not INI: neither `[section]`, `key=value` nor a comment, a key before
    /// the first section, or a section or key written twice.
    #[error("{}:{line}: {message}", .file.display())]
    Syntax {
        /// The file as named.
        file: PathBuf,
        /// Line number, from 1.
        line: usize,
        /// What is wrong with it.
        message: String,
    },
    /// A section that does not describe an object as CiA 306 says: a key missing, a value
    /// that is not what the key takes, a sub-index without its object.
    #[error("{}:{line}: [{section}] {message}", .file.display())]
    Invalid {
        /// The file as named.
        file: PathBuf,
        /// Line of the key at fault, or of the section's header.
        line: usize,
        /// The section's name as written.
        section: String,
        /// What is wrong with it.
        message: String,
    },
    /// The INI parser refused text the line check let through (not expected: the line check
    /// admits only what it reads).
    #[error("{}: {message}", .file.display())]
    Ini {
        /// The file as named.
        file: PathBuf,
        /// The parser's words.
        message: String,
    },
}

/// An EDS `ObjectType` (CiA 301 object code).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ObjectKind {
    /// 0x0 NULL: no data.
    Null,
    /// 0x2 DOMAIN: a block of bytes, one entry at sub-index 0.
    Domain,
    /// 0x5 DEFTYPE: a type definition, one entry at sub-index 0.
    DefType,
    /// 0x6 DEFSTRUCT: a structure definition, entries in `[XXXXsubN]` sections.
    DefStruct,
    /// 0x7 VAR: one value, at sub-index 0.
    Var,
    /// 0x8 ARRAY: entries of one type, in `[XXXXsubN]` sections or by `CompactSubObj`.
    Array,
    /// 0x9 RECORD: entries of any types, in `[XXXXsubN]` sections.
    Record,
}

impl ObjectKind {
    /// The kind of an `ObjectType` code; `None` for a code CiA 306 does not define.
    pub fn from_code(code: u8) -> Option<ObjectKind> {
        Some(match code {
            0x0 => ObjectKind::Null,
            0x2 => ObjectKind::Domain,
            0x5 => ObjectKind::DefType,
            0x6 => ObjectKind::DefStruct,
            0x7 => ObjectKind::Var,
            0x8 => ObjectKind::Array,
            0x9 => ObjectKind::Record,
            _ => return None,
        })
    }

    /// The `ObjectType` code.
    pub fn code(self) -> u8 {
        match self {
            ObjectKind::Null => 0x0,
            ObjectKind::Domain => 0x2,
            ObjectKind::DefType => 0x5,
            ObjectKind::DefStruct => 0x6,
            ObjectKind::Var => 0x7,
            ObjectKind::Array => 0x8,
            ObjectKind::Record => 0x9,
        }
    }

    /// The CiA 301 name: `"VAR"`, `"ARRAY"`, `"RECORD"`, ...
    pub fn name(self) -> &'static str {
        match self {
            ObjectKind::Null => "NULL",
            ObjectKind::Domain => "DOMAIN",
            ObjectKind::DefType => "DEFTYPE",
            ObjectKind::DefStruct => "DEFSTRUCT",
            ObjectKind::Var => "VAR",
            ObjectKind::Array => "ARRAY",
            ObjectKind::Record => "RECORD",
        }
    }

    /// Its entries are sub-sections `[XXXXsubN]` (ARRAY, RECORD, DEFSTRUCT), not the
    /// object's own section.
    pub fn has_subs(self) -> bool {
        matches!(self, ObjectKind::Array | ObjectKind::Record | ObjectKind::DefStruct)
    }
}

/// One entry of the dictionary: an object's value (VAR, sub-index 0) or one sub-index of
/// an ARRAY or RECORD.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EdsEntry {
    /// `ParameterName`.
    pub name: String,
    /// `DataType`: the CiA 301 type number (0x0007 UNSIGNED32, ...; [`DataType::from_code`]).
    pub data_type: u16,
    /// `AccessType`.
    pub access: Access,
    /// `PDOMapping=1`: the entry may be mapped into a PDO.
    pub pdo_mapping: bool,
    /// `DefaultValue` as written (`"0x00020192"`, `"$NODEID+0x200"`, a string's text), if
    /// given; [`EdsEntry::default_value`] reads an integer one.
    pub default: Option<String>,
}

impl EdsEntry {
    /// The `DefaultValue` as an integer for the drive at `node_id` (`$NODEID+0x200` is
    /// 0x200 + `node_id`); `None` when there is no default.
    pub fn default_value(&self, node_id: u8) -> Option<Result<i128, EdsValueError>> {
        self.default.as_deref().map(|d| parse_value(d, node_id))
    }
}

/// One object: its name, kind and entries by sub-index.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EdsObject {
    /// `ParameterName`.
    pub name: String,
    /// `ObjectType`.
    pub kind: ObjectKind,
    subs: BTreeMap<u8, EdsEntry>,
}

impl EdsObject {
    /// The entry at `sub` (a VAR's value is sub 0).
    pub fn sub(&self, sub: u8) -> Option<&EdsEntry> {
        self.subs.get(&sub)
    }

    /// Every entry, by sub-index.
    pub fn subs(&self) -> impl Iterator<Item = (u8, &EdsEntry)> {
        self.subs.iter().map(|(s, e)| (*s, e))
    }
}

/// The device's identity from `[DeviceInfo]` (each `None` when the key is absent or empty).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Identity {
    /// `VendorNumber`: the CiA vendor id, as 0x1018:1 reports it.
    pub vendor_number: Option<u32>,
    /// `ProductNumber`: the product code, as 0x1018:2 reports it.
    pub product_number: Option<u32>,
    /// `RevisionNumber`: as 0x1018:3 reports it.
    pub revision_number: Option<u32>,
}

/// An EDS, read: its objects by index, and the identity of `[DeviceInfo]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Eds {
    objects: BTreeMap<u16, EdsObject>,
    identity: Identity,
}

impl Eds {
    /// Read and parse the EDS at `path` (at most [`MAX_EDS_BYTES`]).
    pub fn load(path: &Path) -> Result<Eds, EdsError> {
        let io = |e: std::io::Error| EdsError::Io { file: path.to_path_buf(), message: e.to_string() };
        let file = std::fs::File::open(path).map_err(io)?;
        let too_large = || EdsError::TooLarge { file: path.to_path_buf() };
        if file.metadata().map_err(io)?.len() > MAX_EDS_BYTES {
            return Err(too_large());
        }
        // The size said is not trusted (a file that grows, a device): read one byte past
        // the bound at most.
        let mut bytes = Vec::new();
        file.take(MAX_EDS_BYTES + 1).read_to_end(&mut bytes).map_err(io)?;
        if bytes.len() as u64 > MAX_EDS_BYTES {
            return Err(too_large());
        }
        Eds::parse(&bytes, path)
    }

    /// Parse an EDS's bytes; `file` names it in errors. Any bytes: UTF-8, else Latin-1.
    pub fn parse(bytes: &[u8], file: &Path) -> Result<Eds, EdsError> {
        if bytes.len() as u64 > MAX_EDS_BYTES {
            return Err(EdsError::TooLarge { file: file.to_path_buf() });
        }
        let text = decode(bytes);
        let mut lines = Lines::scan(&text, file)?;
        let mut defaults = IniDefault::default();
        // `canopen`'s inline comments (a `;` after whitespace) are cut by the line pass;
        // configparser's own would cut at any `;` or `#` ("Motor #1").
        defaults.enable_inline_comments = false;
        defaults.case_sensitive = false;
        defaults.multiline = false;
        let map = Ini::new_from_defaults(defaults)
            .read(std::mem::take(&mut lines.text))
            .map_err(|message| EdsError::Ini { file: file.to_path_buf(), message })?;
        Builder { file, lines: &lines, map: &map }.build()
    }

    /// The entry at `index`:`sub` (a VAR's value is sub 0; an ARRAY's or RECORD's subs
    /// are its `[XXXXsubN]` sections).
    pub fn entry(&self, index: u16, sub: u8) -> Option<&EdsEntry> {
        self.objects.get(&index).and_then(|o| o.sub(sub))
    }

    /// The object at `index`.
    pub fn object(&self, index: u16) -> Option<&EdsObject> {
        self.objects.get(&index)
    }

    /// Every object, by index.
    pub fn objects(&self) -> impl Iterator<Item = (u16, &EdsObject)> {
        self.objects.iter().map(|(i, o)| (*i, o))
    }

    /// Vendor, product and revision numbers of `[DeviceInfo]`.
    pub fn identity(&self) -> Identity {
        self.identity
    }
}

/// A value that is not an integer EDS value.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{0}` is not an integer (decimal, 0x hex or 0 octal, or $NODEID plus such)")]
pub struct EdsValueError(pub String);

/// A CiA 306 integer: decimal (`100`), hex (`0x64`) or octal with a leading 0 (`0144`),
/// with an optional `-`; `None` for anything else (and past i128).
pub fn parse_integer(text: &str) -> Option<i128> {
    let text = text.trim();
    let (negative, digits) = match text.strip_prefix('-') {
        Some(rest) => (true, rest),
        None => (false, text),
    };
    let (radix, digits) = if let Some(hex) = digits.strip_prefix("0x").or_else(|| digits.strip_prefix("0X")) {
        (16, hex)
    } else if digits.len() > 1 && digits.starts_with('0') {
        (8, &digits[1..])
    } else {
        (10, digits)
    };
    // from_str_radix alone would take a second sign.
    if digits.is_empty() || !digits.chars().all(|c| c.is_digit(radix)) {
        return None;
    }
    let magnitude = i128::from_str_radix(digits, radix).ok()?;
    Some(if negative { -magnitude } else { magnitude })
}

/// An integer EDS value for the drive at `node_id`: [`parse_integer`]'s forms, or a sum
/// of them and `$NODEID` (`$NODEID+0x200`, `0x180 + $nodeid`; blanks and case ignored).
pub fn parse_value(text: &str, node_id: u8) -> Result<i128, EdsValueError> {
    let bad = || EdsValueError(text.trim().to_string());
    let compact: String = text.chars().filter(|c| !c.is_whitespace()).collect();
    let mut sum: i128 = 0;
    for term in compact.split('+') {
        let v = if term.eq_ignore_ascii_case("$NODEID") {
            i128::from(node_id)
        } else {
            parse_integer(term).ok_or_else(bad)?
        };
        sum = sum.checked_add(v).ok_or_else(bad)?;
    }
    Ok(sum)
}

/// The CiA 301 name of a data type number (`"UNSIGNED32"`), or the number (`"0x0030"`).
pub fn type_name(code: u16) -> Cow<'static, str> {
    if let Some(ty) = DataType::from_code(code) {
        return Cow::Borrowed(ty.name());
    }
    Cow::Borrowed(match code {
        0x0008 => "REAL32",
        0x000A => "OCTET_STRING",
        0x000B => "UNICODE_STRING",
        0x000C => "TIME_OF_DAY",
        0x000D => "TIME_DIFFERENCE",
        0x000F => "DOMAIN",
        0x0010 => "INTEGER24",
        0x0011 => "REAL64",
        0x0012 => "INTEGER40",
        0x0013 => "INTEGER48",
        0x0014 => "INTEGER56",
        0x0015 => "INTEGER64",
        0x0016 => "UNSIGNED24",
        0x0018 => "UNSIGNED40",
        0x0019 => "UNSIGNED48",
        0x001A => "UNSIGNED56",
        0x001B => "UNSIGNED64",
        _ => return Cow::Owned(format!("0x{code:04X}")),
    })
}

/// The bytes as text: UTF-8 (a byte-order mark dropped), else Latin-1 (every byte a char).
fn decode(bytes: &[u8]) -> Cow<'_, str> {
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF".as_slice()).unwrap_or(bytes);
    match std::str::from_utf8(bytes) {
        Ok(text) => Cow::Borrowed(text),
        Err(_) => Cow::Owned(bytes.iter().map(|&b| char::from(b)).collect()),
    }
}

/// The line cut before an inline comment: a `;` after a blank, as `canopen` reads it.
fn cut_inline_comment(line: &str) -> &str {
    let b = line.as_bytes();
    match (1..b.len()).find(|&i| b[i] == b';' && matches!(b[i - 1], b' ' | b'\t')) {
        Some(at) => &line[..at],
        None => line,
    }
}

/// A line for a message: at most 40 characters, escaped.
fn shown(line: &str) -> String {
    let mut s: String = line.chars().take(40).collect();
    if s.len() < line.len() {
        s.push_str("...");
    }
    format!("{s:?}")
}

/// Where each section and key is, from one pass over the lines before the parse (the
/// parser's map has no line numbers and merges a section or key written twice).
struct Lines {
    /// The text the parser reads: comments cut, one line for each line.
    text: String,
    /// Lower-case section name -> (the name as written, line of its header).
    sections: HashMap<String, (String, usize)>,
    /// (lower-case section, lower-case key) -> line.
    keys: HashMap<(String, String), usize>,
}

impl Lines {
    fn scan(text: &str, file: &Path) -> Result<Lines, EdsError> {
        let syntax = |line: usize, message: String| EdsError::Syntax { file: file.to_path_buf(), line, message };
        let mut out = Lines { text: String::with_capacity(text.len()), sections: HashMap::new(), keys: HashMap::new() };
        let mut current: Option<(String, String)> = None; // (lower-case, as written)
        for (n, raw) in (1..).zip(text.lines()) {
            let line = cut_inline_comment(raw).trim();
            if line.is_empty() || line.starts_with([';', '#']) {
                out.text.push('\n');
                continue;
            }
            if let Some(rest) = line.strip_prefix('[') {
                let Some(name) = rest.strip_suffix(']').map(str::trim) else {
                    return Err(syntax(n, format!("a section header without its closing `]`: {}", shown(line))));
                };
                if name.is_empty() {
                    return Err(syntax(n, "an empty section name `[]`".to_string()));
                }
                let lower = name.to_lowercase();
                if let Some((_, first)) = out.sections.get(&lower) {
                    return Err(syntax(n, format!("section [{name}] again (first on line {first})")));
                }
                out.sections.insert(lower.clone(), (name.to_string(), n));
                current = Some((lower, name.to_string()));
            } else {
                let Some(at) = line.find(['=', ':']) else {
                    return Err(syntax(n, format!("expected `[section]` or `key=value`, found {}", shown(line))));
                };
                let key = line[..at].trim();
                if key.is_empty() {
                    return Err(syntax(n, format!("a value without a key: {}", shown(line))));
                }
                let Some((section, written)) = &current else {
                    return Err(syntax(n, format!("`{key}` before the first [section]")));
                };
                let id = (section.clone(), key.to_lowercase());
                if let Some(first) = out.keys.get(&id) {
                    return Err(syntax(n, format!("{key} again in [{written}] (first on line {first})")));
                }
                out.keys.insert(id, n);
            }
            out.text.push_str(line);
            out.text.push('\n');
        }
        Ok(out)
    }
}

/// What a section is, by its name.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Section {
    /// `[XXXX]`: an object.
    Object(u16),
    /// `[XXXXsubN]`: one sub-index of an ARRAY or RECORD.
    Sub(u16, u8),
    /// `[XXXXName]`: the names of a compact ARRAY's subs.
    Names(u16),
    /// `[DeviceInfo]`.
    DeviceInfo,
    /// Any other (`[FileInfo]`, `[DummyUsage]`, the object lists, `[Comments]`, ...).
    Other,
}

/// The section of a lower-case name; `Err` for a sub-index over 0xFF.
fn classify(lower: &str) -> Result<Section, String> {
    if lower == "deviceinfo" {
        return Ok(Section::DeviceInfo);
    }
    let b = lower.as_bytes();
    if b.len() < 4 || !b[..4].iter().all(u8::is_ascii_hexdigit) {
        return Ok(Section::Other);
    }
    // Four ASCII bytes: the split is on a char boundary.
    let (index, rest) = lower.split_at(4);
    let Ok(index) = u16::from_str_radix(index, 16) else { return Ok(Section::Other) };
    if rest.is_empty() {
        return Ok(Section::Object(index));
    }
    if rest == "name" {
        return Ok(Section::Names(index));
    }
    match rest.strip_prefix("sub") {
        Some(sub) if !sub.is_empty() && sub.bytes().all(|c| c.is_ascii_hexdigit()) => {
            // Leading zeros allowed (`sub01`); what is left is at most two hex digits.
            let digits = sub.trim_start_matches('0');
            match u8::from_str_radix(if digits.is_empty() { "0" } else { digits }, 16) {
                Ok(sub) => Ok(Section::Sub(index, sub)),
                Err(_) => Err(format!("sub-index 0x{} is over 0xFF", digits.to_uppercase())),
            }
        }
        _ => Ok(Section::Other),
    }
}

type Map = HashMap<String, HashMap<String, Option<String>>>;

/// Builds the objects from the parsed map, with the line of every section and key for
/// its errors.
struct Builder<'a> {
    file: &'a Path,
    lines: &'a Lines,
    map: &'a Map,
}

impl Builder<'_> {
    fn build(&self) -> Result<Eds, EdsError> {
        // Sections in the file's order, so the first fault in the file is the one named.
        let mut sections: Vec<(&str, usize)> = self.lines.sections.iter().map(|(l, (_, n))| (l.as_str(), *n)).collect();
        sections.sort_by_key(|&(_, n)| n);
        let mut kinds = Vec::with_capacity(sections.len());
        for &(sec, _) in &sections {
            kinds.push((sec, classify(sec).map_err(|m| self.invalid(sec, None, m))?));
        }
        let mut objects: BTreeMap<u16, EdsObject> = BTreeMap::new();
        // The section each object and entry came from, for a second description of it.
        let mut object_origin: HashMap<u16, &str> = HashMap::new();
        let mut origin: HashMap<(u16, u8), &str> = HashMap::new();
        let mut identity = Identity::default();
        for &(sec, kind) in &kinds {
            match kind {
                Section::Object(index) => {
                    if let Some(first) = object_origin.get(&index) {
                        return Err(self.again(sec, &format!("0x{index:04X}"), first));
                    }
                    let object = self.object(sec)?;
                    for &s in object.subs.keys() {
                        origin.insert((index, s), sec);
                    }
                    object_origin.insert(index, sec);
                    objects.insert(index, object);
                }
                Section::DeviceInfo => {
                    identity = Identity {
                        vendor_number: self.number(sec, "vendornumber", "VendorNumber")?,
                        product_number: self.number(sec, "productnumber", "ProductNumber")?,
                        revision_number: self.number(sec, "revisionnumber", "RevisionNumber")?,
                    };
                }
                Section::Sub(..) | Section::Names(_) | Section::Other => {}
            }
        }
        for &(sec, kind) in &kinds {
            match kind {
                Section::Sub(index, sub) => {
                    let Some(object) = objects.get_mut(&index) else {
                        let message = format!("is a sub-index of 0x{index:04X}, which has no section [{index:04X}]");
                        return Err(self.invalid(sec, None, message));
                    };
                    if !object.kind.has_subs() {
                        let message = format!(
                            "is a sub-index of 0x{index:04X}, a {} (only an ARRAY, RECORD or DEFSTRUCT has sub-index sections)",
                            object.kind.name()
                        );
                        return Err(self.invalid(sec, None, message));
                    }
                    if let Some(first) = origin.get(&(index, sub)) {
                        return Err(self.again(sec, &format!("0x{index:04X}:{sub}"), first));
                    }
                    object.subs.insert(sub, self.entry(sec)?);
                    origin.insert((index, sub), sec);
                }
                Section::Names(index) => {
                    if let Some(object) = objects.get_mut(&index) {
                        self.names(sec, object);
                    }
                }
                Section::Object(_) | Section::DeviceInfo | Section::Other => {}
            }
        }
        Ok(Eds { objects, identity })
    }

    /// Section `sec` describes `what` (an object or entry) that section `first` did.
    fn again(&self, sec: &str, what: &str, first: &str) -> EdsError {
        let message = match self.lines.sections.get(first) {
            Some((written, line)) => format!("describes {what} again (first in [{written}], line {line})"),
            None => format!("describes {what} again"),
        };
        self.invalid(sec, None, message)
    }

    /// An error in section `sec` (lower-case), at `key`'s line if given, else the header's.
    fn invalid(&self, sec: &str, key: Option<&str>, message: String) -> EdsError {
        let (written, header) = self.lines.sections.get(sec).cloned().unwrap_or_else(|| (sec.to_string(), 0));
        let line = key.and_then(|k| self.lines.keys.get(&(sec.to_string(), k.to_string()))).copied().unwrap_or(header);
        EdsError::Invalid { file: self.file.to_path_buf(), line, section: written, message }
    }

    /// The value of `key` (lower-case) in section `sec`, trimmed; `None` when absent.
    fn get(&self, sec: &str, key: &str) -> Option<&str> {
        self.map.get(sec).and_then(|keys| keys.get(key)).map(|v| v.as_deref().unwrap_or("").trim())
    }

    /// The value of `key`, which must be there (`shown` is its CiA 306 spelling).
    fn required(&self, sec: &str, key: &str, shown: &str) -> Result<&str, EdsError> {
        self.get(sec, key).ok_or_else(|| self.invalid(sec, None, format!("has no {shown}")))
    }

    /// The integer value of `key` in the range of `T`, if given.
    fn int<T: TryFrom<i128>>(&self, sec: &str, key: &str, shown: &str) -> Result<Option<T>, EdsError> {
        let Some(text) = self.get(sec, key) else { return Ok(None) };
        self.int_of(sec, key, shown, text).map(Some)
    }

    fn int_of<T: TryFrom<i128>>(&self, sec: &str, key: &str, shown: &str, text: &str) -> Result<T, EdsError> {
        let bad = |why: &str| self.invalid(sec, Some(key), format!("{shown}={text} {why}"));
        let v = parse_integer(text).ok_or_else(|| bad("is not an integer"))?;
        T::try_from(v).map_err(|_| bad("is out of range"))
    }

    /// A `[DeviceInfo]` number: absent or empty is `None`.
    fn number(&self, sec: &str, key: &str, shown: &str) -> Result<Option<u32>, EdsError> {
        match self.get(sec, key) {
            None | Some("") => Ok(None),
            Some(text) => self.int_of(sec, key, shown, text).map(Some),
        }
    }

    /// The object of section `[XXXX]`, with its value at sub 0 for a VAR, DOMAIN or
    /// DEFTYPE, and its subs for a compact ARRAY (`CompactSubObj`).
    fn object(&self, sec: &str) -> Result<EdsObject, EdsError> {
        let name = self.required(sec, "parametername", "ParameterName")?.to_string();
        // CiA 306: no ObjectType is a VAR.
        let code: u8 = self.int(sec, "objecttype", "ObjectType")?.unwrap_or(0x7);
        let kind = ObjectKind::from_code(code).ok_or_else(|| {
            let message = format!(
                "ObjectType=0x{code:X} is not a CiA 306 object type (0x0 NULL, 0x2 DOMAIN, 0x5 DEFTYPE, 0x6 DEFSTRUCT, \
                 0x7 VAR, 0x8 ARRAY, 0x9 RECORD)"
            );
            self.invalid(sec, Some("objecttype"), message)
        })?;
        let mut subs = BTreeMap::new();
        match kind {
            ObjectKind::Var | ObjectKind::Domain | ObjectKind::DefType => {
                subs.insert(0, self.entry(sec)?);
            }
            ObjectKind::Array => {
                let compact: u8 = self.int(sec, "compactsubobj", "CompactSubObj")?.unwrap_or(0);
                if compact > 0 {
                    // CiA 306: sub 0 is the count, subs 1..=N take the object's own keys.
                    let count = EdsEntry {
                        name: "Highest sub-index supported".to_string(),
                        data_type: DataType::U8.code(),
                        access: Access::Ro,
                        pdo_mapping: false,
                        default: Some(compact.to_string()),
                    };
                    subs.insert(0, count);
                    let each = self.entry(sec)?;
                    for s in 1..=compact {
                        subs.insert(s, EdsEntry { name: format!("{name}{s}"), ..each.clone() });
                    }
                }
            }
            ObjectKind::Null | ObjectKind::DefStruct | ObjectKind::Record => {}
        }
        Ok(EdsObject { name, kind, subs })
    }

    /// The entry described by section `sec`.
    fn entry(&self, sec: &str) -> Result<EdsEntry, EdsError> {
        let name = self.required(sec, "parametername", "ParameterName")?.to_string();
        let data_type: u16 = match self.int(sec, "datatype", "DataType")? {
            Some(t) => t,
            None => return Err(self.invalid(sec, None, "has no DataType".to_string())),
        };
        let text = self.required(sec, "accesstype", "AccessType")?;
        let access = Access::parse(text).ok_or_else(|| {
            self.invalid(
                sec,
                Some("accesstype"),
                format!("AccessType={text} is not one of ro, wo, rw, rwr, rww, const"),
            )
        })?;
        let pdo_mapping = match self.int::<i128>(sec, "pdomapping", "PDOMapping")? {
            None | Some(0) => false,
            Some(1) => true,
            Some(_) => {
                let text = self.get(sec, "pdomapping").unwrap_or("");
                return Err(self.invalid(sec, Some("pdomapping"), format!("PDOMapping={text} is not 0 or 1")));
            }
        };
        let default = self.get(sec, "defaultvalue").map(str::to_string);
        Ok(EdsEntry { name, data_type, access, pdo_mapping, default })
    }

    /// A compact ARRAY's sub names from its `[XXXXName]` section (`1=...`, `2=...`).
    fn names(&self, sec: &str, object: &mut EdsObject) {
        for (s, entry) in object.subs.iter_mut().filter(|(s, _)| **s > 0) {
            if let Some(name) = self.get(sec, &s.to_string()).filter(|n| !n.is_empty()) {
                entry.name = name.to_string();
            }
        }
    }
}

/// What is wrong with one object the master uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ProblemKind {
    /// The EDS has no such object or sub-index.
    #[error("is missing; the master {}", does(*.how))]
    Missing {
        /// How the master uses it.
        how: Use,
    },
    /// Its `DataType` is not the type the master reads, writes or maps.
    #[error("has data type {}, the master {}", type_name(*.found), does_with(*.how, *.expected))]
    WrongType {
        /// The EDS's `DataType` number.
        found: u16,
        /// The master's type.
        expected: DataType,
        /// How the master uses it.
        how: Use,
    },
    /// Its `AccessType` does not allow what the master does: read (or map into TPDO1) a
    /// write-only object, write (or map into RPDO1) a read-only or constant one.
    #[error("is {}; the master {}", .access.describe(), does(*.how))]
    WrongAccess {
        /// The EDS's `AccessType`.
        access: Access,
        /// How the master uses it.
        how: Use,
    },
    /// The master maps it into a PDO and it is not `PDOMapping=1`.
    #[error("is not PDO-mappable; the master {}", does(*.how))]
    NotMappable {
        /// How the master uses it.
        how: Use,
    },
}

/// What the master does with an object, after "the master": `"writes it"`.
fn does(how: Use) -> &'static str {
    match how {
        Use::Read => "reads it",
        Use::Write => "writes it",
        Use::MapRx => "maps it into RPDO1",
        Use::MapTx => "maps it into TPDO1",
    }
}

/// What the master does with an object of type `ty`: `"writes UNSIGNED16"`.
fn does_with(how: Use, ty: DataType) -> String {
    let ty = ty.name();
    match how {
        Use::Read => format!("reads {ty}"),
        Use::Write => format!("writes {ty}"),
        Use::MapRx => format!("maps {ty} into RPDO1"),
        Use::MapTx => format!("maps {ty} into TPDO1"),
    }
}

/// An object of [`od::MASTER_OBJECTS`] that an EDS lacks or describes so the master cannot
/// use it. Its message is one line naming the file and the object: `config/eds/x.eds:
/// object 0x6064:0 (position actual value) is not PDO-mappable; the master maps it into TPDO1`.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}: object 0x{index:04X}:{sub} ({}) {kind}", .file.display(), od::object_name(*.index))]
pub struct EdsProblem {
    /// The EDS, as named.
    pub file: PathBuf,
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// What is wrong.
    pub kind: ProblemKind,
}

/// Every object of [`od::MASTER_OBJECTS`] that `eds` lacks or describes so the master
/// cannot use it, in bring-up order (empty when the drive fits); `file` names the EDS in
/// the messages. The homing method (0x6098) counts only with `homing_cia402`
/// (`drive.homing = "cia402"`).
///
/// An object fits a use when it exists; has the same CiA 301 type number (a string must be
/// VISIBLE_STRING 0x0009); is readable where read or mapped into TPDO1 and writable where
/// written or mapped into RPDO1; and is `PDOMapping=1` where mapped. An object missing or of
/// the wrong type is named once, though the master uses it two ways.
pub fn problems(eds: &Eds, file: &Path, homing_cia402: bool) -> Vec<EdsProblem> {
    let mut out: Vec<EdsProblem> = Vec::new();
    for u in MASTER_OBJECTS {
        if u.when == When::HomingCia402 && !homing_cia402 {
            continue;
        }
        let named =
            |kind: fn(&ProblemKind) -> bool| out.iter().any(|p| p.index == u.index && p.sub == u.sub && kind(&p.kind));
        let kind = match eds.entry(u.index, u.sub) {
            None if named(|k| matches!(k, ProblemKind::Missing { .. })) => None,
            None => Some(ProblemKind::Missing { how: u.how }),
            Some(e) => {
                let writes = matches!(u.how, Use::Write | Use::MapRx);
                let mapped = matches!(u.how, Use::MapRx | Use::MapTx);
                if e.data_type != u.ty.code() {
                    if named(|k| matches!(k, ProblemKind::WrongType { .. })) {
                        None
                    } else {
                        Some(ProblemKind::WrongType { found: e.data_type, expected: u.ty, how: u.how })
                    }
                } else if (writes && !e.access.writable()) || (!writes && !e.access.readable()) {
                    Some(ProblemKind::WrongAccess { access: e.access, how: u.how })
                } else if mapped && !e.pdo_mapping {
                    Some(ProblemKind::NotMappable { how: u.how })
                } else {
                    None
                }
            }
        };
        if let Some(kind) = kind {
            out.push(EdsProblem { file: file.to_path_buf(), index: u.index, sub: u.sub, kind });
        }
    }
    out
}

/// `Ok` when every object the master uses fits `eds` ([`problems`] is empty), else the
/// first problem in bring-up order.
pub fn check(eds: &Eds, file: &Path, homing_cia402: bool) -> Result<(), EdsProblem> {
    match problems(eds, file, homing_cia402).into_iter().next() {
        Some(p) => Err(p),
        None => Ok(()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SHIPPED: &str = "config/eds/tendon-teleop-sim-drive.eds";

    fn root() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR"))
    }

    /// The file at `rel` (from the crate root), loaded.
    fn load(rel: &str) -> Eds {
        Eds::load(&root().join(rel)).unwrap_or_else(|e| panic!("{e}"))
    }

    /// `text` parsed as `t.eds`.
    fn parse(text: &str) -> Result<Eds, EdsError> {
        Eds::parse(text.as_bytes(), Path::new("t.eds"))
    }

    /// The one problem of the fixture `rel` (with homing or not: the fixtures break an
    /// object used either way), named as `rel`.
    fn only_problem(rel: &str) -> String {
        let eds = load(rel);
        let all = problems(&eds, Path::new(rel), true);
        assert_eq!(all.len(), 1, "{all:?}");
        assert_eq!(problems(&eds, Path::new(rel), false), all);
        let message = check(&eds, Path::new(rel), false).expect_err("a problem").to_string();
        assert!(!message.contains('\n'), "{message}");
        message
    }

    /// (index, sub, type, access, PDOMapping, DefaultValue): the simulated drive's object
    /// dictionary, entry by entry (the simulated drive has the same table; the canopen check
    /// below reads it too).
    #[rustfmt::skip]
    const TABLE: &[(u16, u8, DataType, Access, bool, &str)] = &[
        (0x1000, 0, DataType::U32, Access::Ro, false, "0x00020192"),
        (0x1001, 0, DataType::U8, Access::Ro, false, "0"),
        (0x1008, 0, DataType::VisibleString, Access::Const, false, "tendon-teleop simulated CiA 402 drive"),
        (0x1016, 0, DataType::U8, Access::Ro, false, "1"),
        (0x1016, 1, DataType::U32, Access::Rw, false, "0x00000000"),
        (0x1017, 0, DataType::U16, Access::Rw, false, "100"),
        (0x1018, 0, DataType::U8, Access::Ro, false, "4"),
        (0x1018, 1, DataType::U32, Access::Ro, false, "0x00000ABC"),
        (0x1018, 2, DataType::U32, Access::Ro, false, "0x00000402"),
        (0x1018, 3, DataType::U32, Access::Ro, false, "0x00010000"),
        (0x1018, 4, DataType::U32, Access::Ro, false, "0x00000000"),
        (0x1400, 0, DataType::U8, Access::Ro, false, "2"),
        (0x1400, 1, DataType::U32, Access::Rw, false, "$NODEID+0x200"),
        (0x1400, 2, DataType::U8, Access::Rw, false, "0xFF"),
        (0x1600, 0, DataType::U8, Access::Rw, false, "2"),
        (0x1600, 1, DataType::U32, Access::Rw, false, "0x60400010"),
        (0x1600, 2, DataType::U32, Access::Rw, false, "0x607A0020"),
        (0x1600, 3, DataType::U32, Access::Rw, false, "0x00000000"),
        (0x1600, 4, DataType::U32, Access::Rw, false, "0x00000000"),
        (0x1800, 0, DataType::U8, Access::Ro, false, "2"),
        (0x1800, 1, DataType::U32, Access::Rw, false, "$NODEID+0x180"),
        (0x1800, 2, DataType::U8, Access::Rw, false, "1"),
        (0x1A00, 0, DataType::U8, Access::Rw, false, "2"),
        (0x1A00, 1, DataType::U32, Access::Rw, false, "0x60410010"),
        (0x1A00, 2, DataType::U32, Access::Rw, false, "0x60640020"),
        (0x1A00, 3, DataType::U32, Access::Rw, false, "0x00000000"),
        (0x1A00, 4, DataType::U32, Access::Rw, false, "0x00000000"),
        (0x6040, 0, DataType::U16, Access::Rw, true, "0"),
        (0x6041, 0, DataType::U16, Access::Ro, true, "0"),
        (0x6060, 0, DataType::I8, Access::Rw, false, "0"),
        (0x6061, 0, DataType::I8, Access::Ro, true, "0"),
        (0x6064, 0, DataType::I32, Access::Ro, true, "0"),
        (0x607A, 0, DataType::I32, Access::Rw, true, "0"),
        (0x6098, 0, DataType::I8, Access::Rw, false, "37"),
        (0x60C2, 0, DataType::U8, Access::Ro, false, "2"),
        (0x60C2, 1, DataType::U8, Access::Rw, false, "1"),
        (0x60C2, 2, DataType::I8, Access::Rw, false, "-3"),
    ];

    #[test]
    fn the_shipped_eds_describes_exactly_the_simulated_drive() {
        let eds = load(SHIPPED);
        let mut got = Vec::new();
        for (index, object) in eds.objects() {
            for (sub, e) in object.subs() {
                let ty = DataType::from_code(e.data_type).expect("a basic type");
                got.push((index, sub, ty, e.access, e.pdo_mapping, e.default.clone().expect("a default")));
            }
        }
        let want: Vec<_> = TABLE.iter().map(|&(i, s, t, a, p, d)| (i, s, t, a, p, d.to_string())).collect();
        assert_eq!(got, want);
        let kinds: Vec<_> = eds.objects().map(|(i, o)| (i, o.kind)).filter(|(_, k)| *k != ObjectKind::Var).collect();
        use ObjectKind::{Array, Record};
        #[rustfmt::skip]
        let composite = [(0x1016, Array), (0x1018, Record), (0x1400, Record), (0x1600, Record), (0x1800, Record),
            (0x1A00, Record), (0x60C2, Record)];
        assert_eq!(kinds, composite);
        // Each composite object's sub 0 is the highest sub-index it has.
        for (index, object) in eds.objects().filter(|(_, o)| o.kind.has_subs()) {
            let highest = object.subs().map(|(s, _)| i128::from(s)).max();
            let count = object.sub(0).and_then(|e| e.default_value(1)).map(|v| v.expect("an integer"));
            // A mapping's sub 0 is how many entries are mapped, not how many there are.
            if index != od::RPDO1_MAP && index != od::TPDO1_MAP {
                assert_eq!(count, highest, "0x{index:04X}");
            }
        }
        assert_eq!(eds.entry(od::DEVICE_TYPE, 0).and_then(|e| e.default_value(1)), Some(Ok(0x0002_0192)));
        let identity =
            Identity { vendor_number: Some(0xABC), product_number: Some(0x402), revision_number: Some(0x0001_0000) };
        assert_eq!(eds.identity(), identity);
        // [DeviceInfo] and 0x1018 agree.
        let ids: Vec<_> = (1..=3).map(|s| eds.entry(od::IDENTITY, s).and_then(|e| e.default_value(1))).collect();
        assert_eq!(ids, [Some(Ok(0xABC)), Some(Ok(0x402)), Some(Ok(0x0001_0000))]);
    }

    #[test]
    fn the_shipped_eds_passes_the_check_with_and_without_homing() {
        let eds = load(SHIPPED);
        assert_eq!(check(&eds, Path::new(SHIPPED), false), Ok(()));
        assert_eq!(check(&eds, Path::new(SHIPPED), true), Ok(()));
        // The mappings it ships are the master's.
        let map = |index: u16, sub: u8| eds.entry(index, sub).and_then(|e| e.default_value(1)).map(|v| v.unwrap());
        let rx: Vec<_> = od::RPDO1_ENTRIES.iter().map(|&e| Some(i128::from(e))).collect();
        let tx: Vec<_> = od::TPDO1_ENTRIES.iter().map(|&e| Some(i128::from(e))).collect();
        assert_eq!([map(od::RPDO1_MAP, 1), map(od::RPDO1_MAP, 2)], rx[..]);
        assert_eq!([map(od::TPDO1_MAP, 1), map(od::TPDO1_MAP, 2)], tx[..]);
    }

    #[test]
    fn the_shipped_eds_lists_every_object_once_with_its_count() {
        // [MandatoryObjects], [OptionalObjects] and [ManufacturerObjects] (CiA 306 4.5):
        // `SupportedObjects=N` and `1=0xXXXX` .. `N=0xXXXX`; together, every object section.
        let text = std::fs::read_to_string(root().join(SHIPPED)).unwrap();
        let mut ini = Ini::new();
        let map = ini.read(text).unwrap();
        let mut listed = Vec::new();
        for list in ["mandatoryobjects", "optionalobjects", "manufacturerobjects"] {
            let keys = &map[list];
            let n = parse_integer(keys["supportedobjects"].as_deref().unwrap()).unwrap();
            assert_eq!(keys.len() as i128, n + 1, "[{list}]");
            for i in 1..=n {
                let v = parse_integer(keys[&i.to_string()].as_deref().unwrap()).unwrap();
                listed.push(u16::try_from(v).unwrap());
            }
        }
        let mandatory = [od::DEVICE_TYPE, od::ERROR_REGISTER, od::IDENTITY];
        assert_eq!(listed[..3], mandatory);
        listed.sort();
        let objects: Vec<u16> = load(SHIPPED).objects().map(|(i, _)| i).collect();
        assert_eq!(listed, objects);
        // And the RECORDs and ARRAYs say how many subs they have.
        let eds = load(SHIPPED);
        for (index, object) in eds.objects().filter(|(_, o)| o.kind.has_subs()) {
            let n = map[&format!("{index:04x}")]["subnumber"].as_deref().unwrap();
            assert_eq!(parse_integer(n), Some(object.subs().count() as i128), "0x{index:04X}");
        }
    }

    #[test]
    fn each_fixture_is_the_shipped_eds_with_one_line_changed() {
        // The lines after the leading comment block.
        fn body(rel: &str) -> Vec<String> {
            let text = std::fs::read_to_string(root().join(rel)).unwrap();
            text.lines().skip_while(|l| l.starts_with(';')).map(str::to_string).collect()
        }
        let shipped = body(SHIPPED);
        for f in ["missing-object", "wrong-type", "read-only", "not-mappable"] {
            let fixture = body(&format!("tests/data/eds/{f}.eds"));
            assert_eq!(fixture.len(), shipped.len(), "{f}");
            let differ = shipped.iter().zip(&fixture).filter(|(a, b)| a != b).count();
            assert_eq!(differ, 1, "{f}");
        }
    }

    #[test]
    fn a_missing_object_is_named_with_the_file() {
        let rel = "tests/data/eds/missing-object.eds";
        assert_eq!(
            only_problem(rel),
            "tests/data/eds/missing-object.eds: object 0x60C2:1 (interpolation time period) is missing; \
             the master writes it"
        );
    }

    #[test]
    fn a_wrong_data_type_is_named_with_both_types() {
        let rel = "tests/data/eds/wrong-type.eds";
        assert_eq!(
            only_problem(rel),
            "tests/data/eds/wrong-type.eds: object 0x1017:0 (producer heartbeat time) has data type UNSIGNED32, \
             the master writes UNSIGNED16"
        );
    }

    #[test]
    fn a_read_only_object_the_master_writes_is_named() {
        let rel = "tests/data/eds/read-only.eds";
        assert_eq!(
            only_problem(rel),
            "tests/data/eds/read-only.eds: object 0x6060:0 (modes of operation) is read-only; the master writes it"
        );
    }

    #[test]
    fn an_object_not_mappable_where_mapped_is_named() {
        let rel = "tests/data/eds/not-mappable.eds";
        assert_eq!(
            only_problem(rel),
            "tests/data/eds/not-mappable.eds: object 0x6064:0 (position actual value) is not PDO-mappable; \
             the master maps it into TPDO1"
        );
    }

    /// The shipped EDS with the first `from` replaced by `to` (which must be there).
    fn edited(from: &str, to: &str) -> Eds {
        let text = std::fs::read_to_string(root().join(SHIPPED)).unwrap();
        let changed = text.replacen(from, to, 1);
        assert_ne!(changed, text, "{from:?} is not in the shipped EDS");
        parse(&changed).unwrap_or_else(|e| panic!("{e}"))
    }

    fn messages(eds: &Eds, homing: bool) -> Vec<String> {
        problems(eds, Path::new("t.eds"), homing).iter().map(ToString::to_string).collect()
    }

    #[test]
    fn the_homing_method_counts_only_with_cia402_homing() {
        let eds = edited("[6098]", "[2098]");
        assert_eq!(messages(&eds, false), Vec::<String>::new());
        let with = ["t.eds: object 0x6098:0 (homing method) is missing; the master writes it"];
        assert_eq!(messages(&eds, true), with);
    }

    #[test]
    fn every_problem_is_named_once_in_bring_up_order() {
        // 0x6064 is used twice (mapped into TPDO1 and read): missing, it is named once.
        let eds = edited("[6064]", "[2064]");
        let once = ["t.eds: object 0x6064:0 (position actual value) is missing; the master maps it into TPDO1"];
        assert_eq!(messages(&eds, false), once);
        // Of the wrong type, once too.
        let eds = edited(
            "ParameterName=Position actual value\nObjectType=0x7\nDataType=0x0004",
            "ParameterName=P\nDataType=0x0003",
        );
        let once = [
            "t.eds: object 0x6064:0 (position actual value) has data type INTEGER16, the master maps INTEGER32 into TPDO1",
        ];
        assert_eq!(messages(&eds, false), once);
        // Write-only, it is named for each use: its mapping into TPDO1 and its read.
        let eds = edited(
            "ParameterName=Position actual value\nObjectType=0x7\nDataType=0x0004\nAccessType=ro",
            "ParameterName=P\nDataType=0x0004\nAccessType=wo",
        );
        let each = [
            "t.eds: object 0x6064:0 (position actual value) is write-only; the master maps it into TPDO1",
            "t.eds: object 0x6064:0 (position actual value) is write-only; the master reads it",
        ];
        assert_eq!(messages(&eds, false), each);
        // A constant controlword cannot be mapped into RPDO1; a string must be VISIBLE_STRING.
        let eds = edited(
            "ParameterName=Controlword\nObjectType=0x7\nDataType=0x0006\nAccessType=rw",
            "ParameterName=C\nDataType=0x0006\nAccessType=const",
        );
        assert_eq!(
            messages(&eds, false),
            ["t.eds: object 0x6040:0 (controlword) is constant; the master maps it into RPDO1"]
        );
        let eds = edited("DataType=0x0009", "DataType=0x000B");
        let string =
            ["t.eds: object 0x1008:0 (device name) has data type UNICODE_STRING, the master reads VISIBLE_STRING"];
        assert_eq!(messages(&eds, false), string);
    }

    #[test]
    fn section_and_key_names_are_case_insensitive() {
        let text = "\
[deviceinfo]
vendornumber=0xABC
PRODUCTNUMBER=1026
[1018]
parametername=Identity
OBJECTTYPE=0x9
[1018SUB1]
ParameterName=Vendor-ID
datatype=0x0007
AccessType=RO
pdomapping=0
DefaultValue=0x00000ABC
[1018Sub2]
PARAMETERNAME=Product code
DATATYPE=7
ACCESSTYPE=Const
[6040]
ParameterName=Controlword
DataType=0x0006
AccessType=RWW
PdoMapping=1
";
        let eds = parse(text).unwrap();
        let vendor = EdsEntry {
            name: "Vendor-ID".to_string(),
            data_type: 7,
            access: Access::Ro,
            pdo_mapping: false,
            default: Some("0x00000ABC".to_string()),
        };
        assert_eq!(eds.entry(0x1018, 1), Some(&vendor));
        assert_eq!(eds.entry(0x1018, 2).map(|e| e.access), Some(Access::Const));
        // No ObjectType is a VAR, at sub 0.
        let cw = eds.entry(0x6040, 0).unwrap();
        assert_eq!(
            (cw.access, cw.pdo_mapping, cw.access.readable(), cw.access.writable()),
            (Access::Rww, true, true, true)
        );
        assert_eq!(eds.object(0x6040).map(|o| o.kind), Some(ObjectKind::Var));
        assert_eq!(eds.object(0x1018).map(|o| o.name.as_str()), Some("Identity"));
        let identity = Identity { vendor_number: Some(0xABC), product_number: Some(1026), revision_number: None };
        assert_eq!(eds.identity(), identity);
        // A key written twice in two cases is refused, by line.
        let twice = parse("[1000]\nParameterName=a\nparametername=b\n").unwrap_err().to_string();
        assert_eq!(twice, "t.eds:3: parametername again in [1000] (first on line 2)");
        let twice = parse("[1018sub1]\nx=1\n[1018SUB1]\n").unwrap_err().to_string();
        assert_eq!(twice, "t.eds:3: section [1018SUB1] again (first on line 1)");
    }

    #[test]
    fn values_are_hex_decimal_octal_or_nodeid_sums() {
        assert_eq!(parse_integer("0x00020192"), Some(0x0002_0192));
        assert_eq!(parse_integer(" 0XFF "), Some(255));
        assert_eq!(parse_integer("100"), Some(100));
        assert_eq!(parse_integer("-3"), Some(-3));
        assert_eq!(parse_integer("-0x10"), Some(-16));
        assert_eq!(parse_integer("010"), Some(8));
        assert_eq!(parse_integer("0"), Some(0));
        for bad in [
            "",
            "-",
            "0x",
            "+5",
            "--5",
            "0x-5",
            "08",
            "1e3",
            "0x1G",
            "$NODEID",
            "99999999999999999999999999999999999999999",
        ] {
            assert_eq!(parse_integer(bad), None, "{bad:?}");
        }
        assert_eq!(parse_value("$NODEID+0x200", 5), Ok(0x205));
        assert_eq!(parse_value("0x180 + $nodeid", 0x7F), Ok(0x1FF));
        assert_eq!(parse_value("$NodeId", 3), Ok(3));
        assert_eq!(parse_value("0x80+$NODEID", 1), Ok(0x81));
        let bad = parse_value("$NODEID+", 1).unwrap_err().to_string();
        assert_eq!(bad, "`$NODEID+` is not an integer (decimal, 0x hex or 0 octal, or $NODEID plus such)");
        assert!(parse_value("$NODEID*2", 1).is_err());
        // The shipped PDO COB-IDs are relative to the node.
        let eds = load(SHIPPED);
        assert_eq!(eds.entry(od::RPDO1_COMM, 1).unwrap().default_value(3), Some(Ok(0x203)));
        assert_eq!(eds.entry(od::TPDO1_COMM, 1).unwrap().default_value(3), Some(Ok(0x183)));
        assert_eq!(eds.entry(od::DEVICE_NAME, 0).unwrap().default_value(3).map(|v| v.is_err()), Some(true));
    }

    #[test]
    fn comments_are_whole_lines_or_after_a_blank_semicolon() {
        let text = "\
; a comment
# another
[6098] ; the homing method
ParameterName=Homing method ; CiA 402
  ; an indented comment
DataType=0x0002
AccessType=rw
DefaultValue=37;not a comment
[1008]
ParameterName=Motor #1: name
DataType=0x0009
AccessType=const
DefaultValue=a; b
";
        let eds = parse(text).unwrap();
        let homing = eds.entry(0x6098, 0).unwrap();
        assert_eq!((homing.name.as_str(), homing.default.as_deref()), ("Homing method", Some("37;not a comment")));
        let name = eds.entry(0x1008, 0).unwrap();
        assert_eq!((name.name.as_str(), name.default.as_deref()), ("Motor #1: name", Some("a; b")));
        // CRLF line ends, a byte-order mark and Latin-1 read as well.
        let crlf = "\u{FEFF}[1017]\r\nParameterName=Heartbeat\r\nDataType=0x0006\r\nAccessType=rw\r\n";
        assert_eq!(parse(crlf).unwrap().entry(0x1017, 0).map(|e| e.data_type), Some(6));
        let latin1 = b"[2000]\nParameterName=Temp \xB0C\nDataType=0x0003\nAccessType=ro\n";
        let eds = Eds::parse(latin1, Path::new("t.eds")).unwrap();
        assert_eq!(eds.entry(0x2000, 0).map(|e| e.name.as_str()), Some("Temp \u{B0}C"));
    }

    #[test]
    fn compact_arrays_have_their_subs() {
        let text = "\
[1016]
ParameterName=Consumer heartbeat time
ObjectType=0x8
DataType=0x0007
AccessType=rw
DefaultValue=0
CompactSubObj=3
[1016Name]
NrOfEntries=1
2=Heartbeat of the master
";
        let eds = parse(text).unwrap();
        let count = eds.entry(0x1016, 0).unwrap();
        assert_eq!((count.data_type, count.access, count.default.as_deref()), (5, Access::Ro, Some("3")));
        assert_eq!(eds.entry(0x1016, 1).map(|e| (e.data_type, e.access)), Some((7, Access::Rw)));
        assert_eq!(eds.entry(0x1016, 2).map(|e| e.name.as_str()), Some("Heartbeat of the master"));
        assert_eq!(eds.entry(0x1016, 3).map(|e| e.name.as_str()), Some("Consumer heartbeat time3"));
        assert_eq!(eds.entry(0x1016, 4), None);
        let again = parse(&format!("{text}[1016sub2]\nParameterName=x\nDataType=7\nAccessType=rw\n")).unwrap_err();
        assert_eq!(again.to_string(), "t.eds:11: [1016sub2] describes 0x1016:2 again (first in [1016], line 1)");
    }

    #[test]
    fn syntax_errors_name_the_line() {
        let cases: &[(&str, &str)] = &[
            (
                "[1000]\nParameterName=a\nDataType 0x0007\n",
                "t.eds:3: expected `[section]` or `key=value`, found \"DataType 0x0007\"",
            ),
            ("\n\nParameterName=a\n", "t.eds:3: `ParameterName` before the first [section]"),
            ("[1000\n", "t.eds:1: a section header without its closing `]`: \"[1000\""),
            ("[1000]x\n", "t.eds:1: a section header without its closing `]`: \"[1000]x\""),
            ("; c\n[ ]\n", "t.eds:2: an empty section name `[]`"),
            ("[1000]\n=5\n", "t.eds:2: a value without a key: \"=5\""),
            ("[1000]\n[2000]\n[1000]\n", "t.eds:3: section [1000] again (first on line 1)"),
        ];
        for (text, want) in cases {
            assert_eq!(parse(text).unwrap_err().to_string(), *want);
        }
    }

    #[test]
    fn bad_objects_name_the_section_and_line() {
        let var = "ParameterName=x\nObjectType=0x7\nDataType=0x0007\nAccessType=ro\n";
        let one = format!("[1000]\n{var}");
        let cases: &[(String, &str)] = &[
            ("[1000]\nObjectType=0x7\n".into(), "t.eds:1: [1000] has no ParameterName"),
            ("[1000]\nParameterName=x\nAccessType=ro\n".into(), "t.eds:1: [1000] has no DataType"),
            ("[1000]\nParameterName=x\nDataType=7\n".into(), "t.eds:1: [1000] has no AccessType"),
            (one.replace("0x0007", "0x7Z"), "t.eds:4: [1000] DataType=0x7Z is not an integer"),
            (one.replace("0x0007", "0x10000"), "t.eds:4: [1000] DataType=0x10000 is out of range"),
            (one.replace("=ro", "=rx"), "t.eds:5: [1000] AccessType=rx is not one of ro, wo, rw, rwr, rww, const"),
            (format!("{one}PDOMapping=2\n"), "t.eds:6: [1000] PDOMapping=2 is not 0 or 1"),
            (
                one.replace("0x7\n", "0x4\n"),
                "t.eds:3: [1000] ObjectType=0x4 is not a CiA 306 object type (0x0 NULL, 0x2 DOMAIN, 0x5 DEFTYPE, \
                 0x6 DEFSTRUCT, 0x7 VAR, 0x8 ARRAY, 0x9 RECORD)",
            ),
            (format!("[1018sub1]\n{var}"), "t.eds:1: [1018sub1] is a sub-index of 0x1018, which has no section [1018]"),
            (
                format!("[1000]\n{var}[1000sub1]\n{var}"),
                "t.eds:6: [1000sub1] is a sub-index of 0x1000, a VAR (only an ARRAY, RECORD or DEFSTRUCT has sub-index sections)",
            ),
            (
                format!("[1018]\nParameterName=r\nObjectType=9\n[1018sub100]\n{var}"),
                "t.eds:4: [1018sub100] sub-index 0x100 is over 0xFF",
            ),
            (
                format!("[1018]\nParameterName=r\nObjectType=9\n[1018sub1]\n{var}[1018sub01]\n{var}"),
                "t.eds:9: [1018sub01] describes 0x1018:1 again (first in [1018sub1], line 4)",
            ),
            (
                "[DeviceInfo]\nVendorNumber=0x1FFFFFFFF\n".into(),
                "t.eds:2: [DeviceInfo] VendorNumber=0x1FFFFFFFF is out of range",
            ),
        ];
        for (text, want) in cases {
            assert_eq!(parse(text).unwrap_err().to_string(), *want, "{text}");
        }
        // An empty vendor number is none; other sections and keys are not read.
        let eds =
            parse("[DeviceInfo]\nVendorNumber=\n[FileInfo]\nAnything=at all\n[2000Value]\nNrOfEntries=x\n").unwrap();
        assert_eq!(eds.identity(), Identity::default());
        assert_eq!(eds.objects().count(), 0);
    }

    #[test]
    fn a_file_over_the_bound_is_refused_before_it_is_read() {
        let dir = tempfile::tempdir().unwrap();
        let big = dir.path().join("big.eds");
        // Sparse: the length is there, the bytes are not written.
        std::fs::File::create(&big).unwrap().set_len(MAX_EDS_BYTES + 1).unwrap();
        let e = Eds::load(&big).unwrap_err();
        assert_eq!(e, EdsError::TooLarge { file: big.clone() });
        assert_eq!(
            e.to_string(),
            format!("{}: over 4194304 bytes (4 MiB), more than an EDS may have; not read", big.display())
        );
        // A length the file system does not tell (a device) is bounded by the read.
        let zero = Path::new("/dev/zero");
        if zero.exists() {
            assert_eq!(Eds::load(zero), Err(EdsError::TooLarge { file: zero.to_path_buf() }));
        }
        // At the bound it is read.
        let edge = dir.path().join("edge.eds");
        let mut text = b"[1000]\nParameterName=x\nDataType=7\nAccessType=ro\n".to_vec();
        text.resize(MAX_EDS_BYTES as usize, b'\n');
        std::fs::write(&edge, &text).unwrap();
        assert!(Eds::load(&edge).unwrap().entry(0x1000, 0).is_some());
        let missing = dir.path().join("none.eds");
        let e = Eds::load(&missing).unwrap_err().to_string();
        assert!(e.starts_with(&format!("{}: ", missing.display())) && e.contains("No such file"), "{e}");
        assert!(matches!(Eds::load(dir.path()), Err(EdsError::Io { .. })));
    }

    /// A small deterministic generator (xorshift), for the mangled inputs.
    fn next(state: &mut u64) -> u64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        *state
    }

    #[test]
    fn mangled_eds_files_never_panic() {
        let shipped = std::fs::read(root().join(SHIPPED)).unwrap();
        let alphabet = b"[]=:;# \t\r\n0x$NODEIDsubSUBname+-\xff\xc3\xa9\x00";
        let mut state = 0x2545_F491_4F6C_DD1D_u64;
        let mut accepted = 0;
        for round in 0..1000 {
            let mut bytes = shipped.clone();
            for _ in 0..1 + next(&mut state) % 8 {
                let at = (next(&mut state) as usize) % bytes.len().max(1);
                match next(&mut state) % 4 {
                    0 => bytes[at] = alphabet[(next(&mut state) as usize) % alphabet.len()],
                    1 => bytes.insert(at, alphabet[(next(&mut state) as usize) % alphabet.len()]),
                    2 => {
                        bytes.remove(at);
                    }
                    _ => bytes.truncate(at),
                }
                if bytes.is_empty() {
                    break;
                }
            }
            if let Ok(eds) = Eds::parse(&bytes, Path::new("m.eds")) {
                accepted += 1;
                let _ = problems(&eds, Path::new("m.eds"), round % 2 == 0);
            }
        }
        // Most single edits land in a value or a name and still parse.
        assert!(accepted > 100, "{accepted} of 1000 parsed");
    }

    proptest::proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..600)) {
            if let Ok(eds) = Eds::parse(&bytes, Path::new("p.eds")) {
                let _ = problems(&eds, Path::new("p.eds"), true);
            }
        }

        #[test]
        fn eds_like_lines_never_panic(lines in proptest::collection::vec(
            "(\\[[0-9A-Fa-f]{4}([sS][uU][bB][0-9A-F]{1,3}|Name)?\\]|\\[DeviceInfo\\]|(ParameterName|ObjectType|DataType|AccessType|PDOMapping|DefaultValue|SubNumber|CompactSubObj|VendorNumber|[0-9])[=:][ -~]{0,12}|;.*|)",
            0..40,
        )) {
            let text = lines.join("\n");
            if let Ok(eds) = parse(&text) {
                for (_, o) in eds.objects() {
                    for (_, e) in o.subs() {
                        let _ = e.default_value(0x7F);
                    }
                }
                let _ = problems(&eds, Path::new("t.eds"), false);
            }
        }
    }

    /// The check of the shipped EDS in the Python `canopen` package (2.4.1), as an object
    /// dictionary of a `LocalNode`: every entry read with its type, access and value.
    const CANOPEN_CHECK: &str = r#"
import sys, canopen
from canopen.objectdictionary import ODVariable
node = canopen.LocalNode(1, sys.argv[1])
od = node.object_dictionary
seen = set()
for line in sys.argv[2].splitlines():
    index, sub, data_type, access, pdo, value = line.split("\t")
    index, sub, data_type, pdo = int(index), int(sub), int(data_type), pdo == "1"
    obj = od[index]
    var = obj if isinstance(obj, ODVariable) else obj[sub]
    got = (var.data_type, var.access_type, var.pdo_mappable)
    assert got == (data_type, access, pdo), f"{index:04X}:{sub}: {got}"
    raw = node.sdo[index].raw if isinstance(obj, ODVariable) else node.sdo[index][sub].raw
    want = value if data_type == 9 else int(value)
    assert raw == want, f"{index:04X}:{sub}: read {raw!r}, want {want!r}"
    seen.add((index, sub))
every = set()
for obj in od.values():
    every.update([(obj.index, 0)] if isinstance(obj, ODVariable) else [(obj.index, s) for s in obj.subindices])
assert every == seen, f"more objects: {sorted(every - seen)}"
info = od.device_information
assert (info.vendor_number, info.product_number, info.revision_number) == (0xABC, 0x402, 0x10000)
print(len(seen))
"#;

    #[test]
    fn the_shipped_eds_loads_in_python_canopen() {
        let probe = std::process::Command::new("python3").args(["-c", "import canopen"]).output();
        if !probe.is_ok_and(|o| o.status.success()) {
            eprintln!("skipped: python3 -c 'import canopen' fails (pip install canopen==2.4.1 python-can)");
            return;
        }
        let eds = load(SHIPPED);
        let mut rows = String::new();
        for &(index, sub, ty, access, pdo, _) in TABLE {
            let e = eds.entry(index, sub).unwrap();
            // Node 1: $NODEID+0x200 is 0x201.
            let value = match ty {
                DataType::VisibleString => e.default.clone().unwrap(),
                _ => e.default_value(1).unwrap().unwrap().to_string(),
            };
            rows.push_str(&format!("{index}\t{sub}\t{}\t{}\t{}\t{value}\n", ty.code(), access.as_str(), u8::from(pdo)));
        }
        let out = std::process::Command::new("python3")
            .args(["-c", CANOPEN_CHECK])
            .arg(root().join(SHIPPED))
            .arg(rows.trim_end())
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "canopen refused it: {stderr}");
        assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), TABLE.len().to_string());
    }
}
