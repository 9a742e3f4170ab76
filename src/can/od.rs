//! The object dictionary's vocabulary (CiA 301 / CiA 402): the indices of the objects the
//! master reads, writes and maps, their data types and access, and [`MASTER_OBJECTS`], the
//! one list of every object the bring-up touches. The simulated drive's dictionary, the EDS
//! check and the bring-up all take their objects from here.
//!
//! Pure constants and lookups: no I/O, no allocation.

/// 0x1000 device type (u32, ro): low 16 bits the device profile, 0x0192 = CiA 402.
pub const DEVICE_TYPE: u16 = 0x1000;
/// 0x1001 error register (u8, ro).
pub const ERROR_REGISTER: u16 = 0x1001;
/// 0x1008 manufacturer device name (visible string, const).
pub const DEVICE_NAME: u16 = 0x1008;
/// 0x1016 consumer heartbeat time (array of u32: node << 16 | period \[ms\]).
pub const HEARTBEAT_CONSUMER: u16 = 0x1016;
/// 0x1017 producer heartbeat time (u16 \[ms\], rw).
pub const HEARTBEAT_PRODUCER: u16 = 0x1017;
/// 0x1018 identity (record: 1 vendor id, 2 product code, 3 revision, 4 serial number; u32, ro).
pub const IDENTITY: u16 = 0x1018;
/// 0x1400 RPDO1 communication parameter (1 COB-ID u32, 2 transmission type u8).
pub const RPDO1_COMM: u16 = 0x1400;
/// 0x1600 RPDO1 mapping parameter (0 count u8, 1.. entries u32 = index << 16 | sub << 8 | bits).
pub const RPDO1_MAP: u16 = 0x1600;
/// 0x1800 TPDO1 communication parameter (1 COB-ID u32, 2 transmission type u8).
pub const TPDO1_COMM: u16 = 0x1800;
/// 0x1A00 TPDO1 mapping parameter (0 count u8, 1.. entries u32).
pub const TPDO1_MAP: u16 = 0x1A00;
/// 0x6040 controlword (u16).
pub const CONTROLWORD: u16 = 0x6040;
/// 0x6041 statusword (u16).
pub const STATUSWORD: u16 = 0x6041;
/// 0x6060 modes of operation (i8).
pub const MODES_OF_OPERATION: u16 = 0x6060;
/// 0x6061 modes of operation display (i8).
pub const MODES_DISPLAY: u16 = 0x6061;
/// 0x6064 position actual value (i32 \[counts\]).
pub const POSITION_ACTUAL: u16 = 0x6064;
/// 0x607A target position (i32 \[counts\]).
pub const TARGET_POSITION: u16 = 0x607A;
/// 0x6098 homing method (i8).
pub const HOMING_METHOD: u16 = 0x6098;
/// 0x60C2 interpolation time period (1 value u8, 2 exponent i8: value x 10^exponent s).
pub const INTERPOLATION_PERIOD: u16 = 0x60C2;

/// Device profile number of CiA 402 drives, the low 16 bits of 0x1000.
pub const PROFILE_CIA402: u32 = 0x0192;
/// COB-ID bit 31: the PDO does not exist (is off).
pub const PDO_OFF: u32 = 0x8000_0000;
/// Transmission type 1: synchronous, every SYNC.
pub const TRANSMISSION_EVERY_SYNC: u8 = 1;
/// Mode of operation 6: homing.
pub const MODE_HOMING: i8 = 6;
/// Homing method 37: the current position is home (CiA 402).
pub const HOMING_CURRENT_POSITION: i8 = 37;
/// Homing method 35: the current position is home (the older number of 37).
pub const HOMING_CURRENT_POSITION_OLD: i8 = 35;
/// Controlword bit 4 in homing mode: homing operation start (rising edge).
pub const CW_HOMING_START: u16 = 0x0010;
/// Statusword bit 10: target reached (with bit 12 in homing mode: homing done).
pub const SW_TARGET_REACHED: u16 = 0x0400;
/// Statusword bit 12 in homing mode: homing attained.
pub const SW_HOMING_ATTAINED: u16 = 0x1000;
/// Statusword bit 13 in homing mode: homing error.
pub const SW_HOMING_ERROR: u16 = 0x2000;

/// RPDO1's mapping the master writes: controlword (16 bits), target position (32 bits).
pub const RPDO1_ENTRIES: [u32; 2] = [mapping(CONTROLWORD, 0, 16), mapping(TARGET_POSITION, 0, 32)];
/// TPDO1's mapping the master writes: statusword (16 bits), position actual (32 bits).
pub const TPDO1_ENTRIES: [u32; 2] = [mapping(STATUSWORD, 0, 16), mapping(POSITION_ACTUAL, 0, 32)];

/// A PDO mapping entry: `index << 16 | sub << 8 | bits`.
pub const fn mapping(index: u16, sub: u8, bits: u8) -> u32 {
    (index as u32) << 16 | (sub as u32) << 8 | bits as u32
}

/// The parts of a PDO mapping entry: (index, sub, bits).
pub const fn unmapping(entry: u32) -> (u16, u8, u8) {
    ((entry >> 16) as u16, (entry >> 8) as u8, entry as u8)
}

/// A CANopen basic data type (CiA 301 table 44), by its EDS `DataType` number.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DataType {
    /// 0x0001 BOOLEAN.
    Boolean,
    /// 0x0002 INTEGER8.
    I8,
    /// 0x0003 INTEGER16.
    I16,
    /// 0x0004 INTEGER32.
    I32,
    /// 0x0005 UNSIGNED8.
    U8,
    /// 0x0006 UNSIGNED16.
    U16,
    /// 0x0007 UNSIGNED32.
    U32,
    /// 0x0009 VISIBLE_STRING.
    VisibleString,
}

impl DataType {
    /// The type of an EDS `DataType` number; `None` for a type the master never uses.
    pub fn from_code(code: u16) -> Option<DataType> {
        Some(match code {
            0x0001 => DataType::Boolean,
            0x0002 => DataType::I8,
            0x0003 => DataType::I16,
            0x0004 => DataType::I32,
            0x0005 => DataType::U8,
            0x0006 => DataType::U16,
            0x0007 => DataType::U32,
            0x0009 => DataType::VisibleString,
            _ => return None,
        })
    }

    /// The EDS `DataType` number.
    pub fn code(self) -> u16 {
        match self {
            DataType::Boolean => 0x0001,
            DataType::I8 => 0x0002,
            DataType::I16 => 0x0003,
            DataType::I32 => 0x0004,
            DataType::U8 => 0x0005,
            DataType::U16 => 0x0006,
            DataType::U32 => 0x0007,
            DataType::VisibleString => 0x0009,
        }
    }

    /// Size in bytes; `None` for a string (any length).
    pub fn size(self) -> Option<usize> {
        match self {
            DataType::Boolean | DataType::I8 | DataType::U8 => Some(1),
            DataType::I16 | DataType::U16 => Some(2),
            DataType::I32 | DataType::U32 => Some(4),
            DataType::VisibleString => None,
        }
    }

    /// The CiA 301 name (`"UNSIGNED32"`).
    pub fn name(self) -> &'static str {
        match self {
            DataType::Boolean => "BOOLEAN",
            DataType::I8 => "INTEGER8",
            DataType::I16 => "INTEGER16",
            DataType::I32 => "INTEGER32",
            DataType::U8 => "UNSIGNED8",
            DataType::U16 => "UNSIGNED16",
            DataType::U32 => "UNSIGNED32",
            DataType::VisibleString => "VISIBLE_STRING",
        }
    }
}

/// How the master uses an object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Use {
    /// Read by SDO (upload): the object must be readable (ro, rw, rwr, rww, const).
    Read,
    /// Written by SDO (download): the object must be writable (rw, wo, rww, rwr).
    Write,
    /// Mapped into RPDO1 (master -> drive): writable and PDO-mappable.
    MapRx,
    /// Mapped into TPDO1 (drive -> master): readable and PDO-mappable.
    MapTx,
}

impl Use {
    /// `"read"`, `"written"`, `"mapped into RPDO1"`, `"mapped into TPDO1"`.
    pub fn describe(self) -> &'static str {
        match self {
            Use::Read => "read",
            Use::Write => "written",
            Use::MapRx => "mapped into RPDO1",
            Use::MapTx => "mapped into TPDO1",
        }
    }
}

/// When the master uses an object.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum When {
    /// Always.
    Always,
    /// Only with `drive.homing = "cia402"`.
    HomingCia402,
}

/// One object the master uses: index, sub-index, data type, how, when.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ObjectUse {
    /// Object index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// The data type the master reads or writes.
    pub ty: DataType,
    /// How it is used.
    pub how: Use,
    /// When.
    pub when: When,
}

const fn o(index: u16, sub: u8, ty: DataType, how: Use) -> ObjectUse {
    ObjectUse { index, sub, ty, how, when: When::Always }
}

/// Every object the master reads, writes or maps, in bring-up order (an object used two
/// ways is listed once per way).
pub const MASTER_OBJECTS: &[ObjectUse] = &[
    o(DEVICE_TYPE, 0, DataType::U32, Use::Read),
    o(IDENTITY, 1, DataType::U32, Use::Read),
    o(IDENTITY, 2, DataType::U32, Use::Read),
    o(IDENTITY, 3, DataType::U32, Use::Read),
    o(IDENTITY, 4, DataType::U32, Use::Read),
    o(DEVICE_NAME, 0, DataType::VisibleString, Use::Read),
    o(RPDO1_COMM, 1, DataType::U32, Use::Write),
    o(RPDO1_COMM, 2, DataType::U8, Use::Write),
    o(RPDO1_MAP, 0, DataType::U8, Use::Write),
    o(RPDO1_MAP, 1, DataType::U32, Use::Write),
    o(RPDO1_MAP, 2, DataType::U32, Use::Write),
    o(TPDO1_COMM, 1, DataType::U32, Use::Write),
    o(TPDO1_COMM, 2, DataType::U8, Use::Write),
    o(TPDO1_MAP, 0, DataType::U8, Use::Write),
    o(TPDO1_MAP, 1, DataType::U32, Use::Write),
    o(TPDO1_MAP, 2, DataType::U32, Use::Write),
    o(CONTROLWORD, 0, DataType::U16, Use::MapRx),
    o(TARGET_POSITION, 0, DataType::I32, Use::MapRx),
    o(STATUSWORD, 0, DataType::U16, Use::MapTx),
    o(POSITION_ACTUAL, 0, DataType::I32, Use::MapTx),
    o(INTERPOLATION_PERIOD, 1, DataType::U8, Use::Write),
    o(INTERPOLATION_PERIOD, 2, DataType::I8, Use::Write),
    o(HEARTBEAT_PRODUCER, 0, DataType::U16, Use::Write),
    o(HEARTBEAT_CONSUMER, 1, DataType::U32, Use::Write),
    ObjectUse { index: HOMING_METHOD, sub: 0, ty: DataType::I8, how: Use::Write, when: When::HomingCia402 },
    ObjectUse { index: CONTROLWORD, sub: 0, ty: DataType::U16, how: Use::Write, when: When::HomingCia402 },
    o(MODES_OF_OPERATION, 0, DataType::I8, Use::Write),
    o(MODES_DISPLAY, 0, DataType::I8, Use::Read),
    o(STATUSWORD, 0, DataType::U16, Use::Read),
    o(POSITION_ACTUAL, 0, DataType::I32, Use::Read),
];

/// The CiA 301 / 402 name of an object the master uses (`"0x60C2 interpolation time
/// period"` is written as its index and this), or `"object"`.
pub fn object_name(index: u16) -> &'static str {
    match index {
        DEVICE_TYPE => "device type",
        ERROR_REGISTER => "error register",
        DEVICE_NAME => "device name",
        HEARTBEAT_CONSUMER => "consumer heartbeat time",
        HEARTBEAT_PRODUCER => "producer heartbeat time",
        IDENTITY => "identity",
        RPDO1_COMM => "RPDO1 communication",
        RPDO1_MAP => "RPDO1 mapping",
        TPDO1_COMM => "TPDO1 communication",
        TPDO1_MAP => "TPDO1 mapping",
        CONTROLWORD => "controlword",
        STATUSWORD => "statusword",
        MODES_OF_OPERATION => "modes of operation",
        MODES_DISPLAY => "modes of operation display",
        POSITION_ACTUAL => "position actual value",
        TARGET_POSITION => "target position",
        HOMING_METHOD => "homing method",
        INTERPOLATION_PERIOD => "interpolation time period",
        _ => "object",
    }
}

/// 0x60C2's (value, exponent) for a control period \[us\]: 1000 us = (1, -3), 500 us =
/// (5, -4), 250 us = (25, -5); `None` when no u8 value with an exponent from -6 to 0 gives it.
pub fn interpolation_period(period_us: u32) -> Option<(u8, i8)> {
    // period = value x 10^exp s = value x 10^(exp + 6) us: take the largest exponent that
    // divides evenly, then the value must fit a u8.
    let mut p = u64::from(period_us);
    if p == 0 {
        return None;
    }
    let mut exp: i8 = -6;
    while p % 10 == 0 && exp < 0 {
        p /= 10;
        exp += 1;
    }
    u8::try_from(p).ok().map(|v| (v, exp))
}

/// Names of the EMCY error code classes (CiA 301 table 21, CiA 402 for 0x8611), by the
/// most specific match: `"following error"`, `"CAN overrun"`, `"current"`, ...
pub fn emcy_class(code: u16) -> &'static str {
    match code {
        0x0000 => "error reset or no error",
        0x8110 => "CAN overrun",
        0x8120 => "CAN in error passive",
        0x8130 => "heartbeat or life guard error",
        0x8140 => "recovered from bus-off",
        0x8611 => "following error",
        0x8250 => "RPDO timeout",
        0x8210 => "PDO not processed: length error",
        0x8220 => "PDO length exceeded",
        0xFF00..=0xFFFF => "device specific",
        _ => match code >> 12 {
            0x1 => "generic",
            0x2 => "current",
            0x3 => "voltage",
            0x4 => "temperature",
            0x5 => "device hardware",
            0x6 => "device software",
            0x7 => "additional modules",
            0x8 => "monitoring",
            0x9 => "external error",
            0xF => "additional functions",
            _ => "unknown",
        },
    }
}

/// How SDO may access an object: an EDS `AccessType`, and the simulated drives' objects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Access {
    /// `ro`: read only.
    Ro,
    /// `wo`: write only.
    Wo,
    /// `rw`: read and write.
    Rw,
    /// `rwr`: read and write, on process input (mapped into a TPDO).
    Rwr,
    /// `rww`: read and write, on process output (mapped into an RPDO).
    Rww,
    /// `const`: read only, never changes.
    Const,
}

impl Access {
    /// The access of an EDS `AccessType` value, in any case (`"RO"` is `ro`).
    pub fn parse(text: &str) -> Option<Access> {
        let text = text.trim();
        [Access::Ro, Access::Wo, Access::Rw, Access::Rwr, Access::Rww, Access::Const]
            .into_iter()
            .find(|a| a.as_str().eq_ignore_ascii_case(text))
    }

    /// The EDS spelling: `"ro"`, `"wo"`, `"rw"`, `"rwr"`, `"rww"`, `"const"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Access::Ro => "ro",
            Access::Wo => "wo",
            Access::Rw => "rw",
            Access::Rwr => "rwr",
            Access::Rww => "rww",
            Access::Const => "const",
        }
    }

    /// An SDO upload may read it: every access but `wo`.
    pub fn readable(self) -> bool {
        !matches!(self, Access::Wo)
    }

    /// An SDO download may write it: `wo`, `rw`, `rwr`, `rww`.
    pub fn writable(self) -> bool {
        matches!(self, Access::Wo | Access::Rw | Access::Rwr | Access::Rww)
    }

    /// In words, for a message: `"read-only"`, `"write-only"`, `"constant"`, ...
    pub fn describe(self) -> &'static str {
        match self {
            Access::Ro => "read-only",
            Access::Wo => "write-only",
            Access::Rw => "read-write",
            Access::Rwr => "read-write (process input)",
            Access::Rww => "read-write (process output)",
            Access::Const => "constant",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolation_period_encodes_the_spec_examples() {
        assert_eq!(interpolation_period(1000), Some((1, -3)));
        assert_eq!(interpolation_period(500), Some((5, -4)));
        assert_eq!(interpolation_period(250), Some((25, -5)));
        assert_eq!(interpolation_period(2000), Some((2, -3)));
        assert_eq!(interpolation_period(10_000), Some((1, -2)));
        assert_eq!(interpolation_period(333), None);
        assert_eq!(interpolation_period(0), None);
    }

    #[test]
    fn mapping_entries_are_the_spec_words() {
        assert_eq!(RPDO1_ENTRIES, [0x6040_0010, 0x607A_0020]);
        assert_eq!(TPDO1_ENTRIES, [0x6041_0010, 0x6064_0020]);
        assert_eq!(unmapping(0x607A_0020), (0x607A, 0, 32));
    }

    #[test]
    fn emcy_classes_by_most_specific_match() {
        assert_eq!(emcy_class(0x8611), "following error");
        assert_eq!(emcy_class(0x8110), "CAN overrun");
        assert_eq!(emcy_class(0x8130), "heartbeat or life guard error");
        assert_eq!(emcy_class(0x2310), "current");
        assert_eq!(emcy_class(0x3210), "voltage");
        assert_eq!(emcy_class(0x4310), "temperature");
        assert_eq!(emcy_class(0x5530), "device hardware");
        assert_eq!(emcy_class(0xFF01), "device specific");
    }
}
