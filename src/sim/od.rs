//! The simulated drive's object dictionary (CiA 301 / CiA 402): the fixed table of every
//! object it has ([`OBJECTS`]: index, sub-index, data type, access, PDO mapping), the SDO
//! abort codes it answers with, and the communication parameters it stores ([`Comm`]: the
//! heartbeat producer and consumer, RPDO1 and TPDO1 with the CiA 301 rules for changing
//! them, [`Pdo`]).
//!
//! The table is what the shipped EDS (`config/eds/tendon-teleop-sim-drive.eds`) describes,
//! object for object:
//!
//! | object | type | access | value |
//! |---|---|---|---|
//! | 0x1000:0 device type | UNSIGNED32 | ro | 0x00020192 (CiA 402 servo drive) |
//! | 0x1001:0 error register | UNSIGNED8 | ro | bit 0 while in fault |
//! | 0x1008:0 device name | VISIBLE_STRING | const | [`DEVICE_NAME`] |
//! | 0x1016:0 / :1 consumer heartbeat | UNSIGNED8 ro = 1 / UNSIGNED32 rw | | node << 16 \| time \[ms\], default 0 (off) |
//! | 0x1017:0 producer heartbeat | UNSIGNED16 | rw | \[ms\], default `drive.heartbeat_ms`; 0 = none |
//! | 0x1018:0..4 identity | UNSIGNED8 ro = 4, UNSIGNED32 ro | | vendor 0x00000ABC, product 0x00000402, revision 0x00010000, serial = node id |
//! | 0x1400:0..2 RPDO1 communication | UNSIGNED8 ro = 2, UNSIGNED32 rw, UNSIGNED8 rw | | COB-ID 0x200 + node, type 0xFF |
//! | 0x1600:0..4 RPDO1 mapping | UNSIGNED8 rw, UNSIGNED32 rw | | 2: 0x60400010, 0x607A0020, 0, 0 |
//! | 0x1800:0..2 TPDO1 communication | UNSIGNED8 ro = 2, UNSIGNED32 rw, UNSIGNED8 rw | | COB-ID 0x180 + node, type 1 |
//! | 0x1A00:0..4 TPDO1 mapping | UNSIGNED8 rw, UNSIGNED32 rw | | 2: 0x60410010, 0x60640020, 0, 0 |
//! | 0x6040:0 controlword | UNSIGNED16 | rw, RPDO | |
//! | 0x6041:0 statusword | UNSIGNED16 | ro, TPDO | |
//! | 0x6060:0 modes of operation | INTEGER8 | rw | 6 (homing) or 8 (CSP) |
//! | 0x6061:0 modes of operation display | INTEGER8 | ro, TPDO | |
//! | 0x6064:0 position actual | INTEGER32 | ro, TPDO | \[counts\] |
//! | 0x607A:0 target position | INTEGER32 | rw, RPDO | \[counts\] |
//! | 0x6098:0 homing method | INTEGER8 | rw | 37, or 35 (both "current position") |
//! | 0x60C2:0..2 interpolation time period | UNSIGNED8 ro = 2, UNSIGNED8 rw, INTEGER8 rw | | (1, -3) |
//!
//! Pure data and rules: no I/O, no clock, no allocation.

use crate::can::od::{self as cod, DataType, PDO_OFF, unmapping};
use crate::can::sdo::{
    ABORT_DEVICE_STATE, ABORT_NO_OBJECT, ABORT_NO_SUBINDEX, ABORT_NOT_MAPPABLE, ABORT_PDO_LENGTH, ABORT_VALUE_RANGE,
};

/// 0x1000 value: CiA 402 (0x0192) servo drive (additional information 0x0002).
pub const DEVICE_TYPE: u32 = 0x0002_0192;
/// 0x1008 value: the device name, a segmented upload (longer than 4 bytes).
pub const DEVICE_NAME: &str = "tendon-teleop simulated CiA 402 drive";
/// 0x1018:1 vendor id.
pub const VENDOR_ID: u32 = 0x0000_0ABC;
/// 0x1018:2 product code.
pub const PRODUCT_CODE: u32 = 0x0000_0402;
/// 0x1018:3 revision number.
pub const REVISION: u32 = 0x0001_0000;
/// Mapping entries a PDO has (sub-indices 1 to 4 of 0x1600 / 0x1A00).
pub const MAX_ENTRIES: usize = 4;

pub use crate::can::od::Access;

/// Which PDO an object may be mapped into.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PdoDir {
    /// A receive PDO (master -> drive): RPDO1.
    Rx,
    /// A transmit PDO (drive -> master): TPDO1.
    Tx,
}

/// One object (one sub-index) of the dictionary.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ObjectDef {
    /// Index.
    pub index: u16,
    /// Sub-index.
    pub sub: u8,
    /// Data type.
    pub ty: DataType,
    /// SDO access.
    pub access: Access,
    /// The PDO it may be mapped into, if any.
    pub pdo: Option<PdoDir>,
}

impl ObjectDef {
    /// Size of the value \[bytes\] (the device name's length for the string).
    pub fn size(&self) -> usize {
        self.ty.size().unwrap_or(DEVICE_NAME.len())
    }
}

const fn obj(index: u16, sub: u8, ty: DataType, access: Access) -> ObjectDef {
    ObjectDef { index, sub, ty, access, pdo: None }
}

const fn mapped(index: u16, ty: DataType, access: Access, dir: PdoDir) -> ObjectDef {
    ObjectDef { index, sub: 0, ty, access, pdo: Some(dir) }
}

use Access::{Const, Ro, Rw};
use DataType::{I8, I32, U8, U16, U32, VisibleString};

/// Every object of the simulated drive, by index and sub-index (see the module's table).
pub const OBJECTS: &[ObjectDef] = &[
    obj(cod::DEVICE_TYPE, 0, U32, Ro),
    obj(cod::ERROR_REGISTER, 0, U8, Ro),
    obj(cod::DEVICE_NAME, 0, VisibleString, Const),
    obj(cod::HEARTBEAT_CONSUMER, 0, U8, Ro),
    obj(cod::HEARTBEAT_CONSUMER, 1, U32, Rw),
    obj(cod::HEARTBEAT_PRODUCER, 0, U16, Rw),
    obj(cod::IDENTITY, 0, U8, Ro),
    obj(cod::IDENTITY, 1, U32, Ro),
    obj(cod::IDENTITY, 2, U32, Ro),
    obj(cod::IDENTITY, 3, U32, Ro),
    obj(cod::IDENTITY, 4, U32, Ro),
    obj(cod::RPDO1_COMM, 0, U8, Ro),
    obj(cod::RPDO1_COMM, 1, U32, Rw),
    obj(cod::RPDO1_COMM, 2, U8, Rw),
    obj(cod::RPDO1_MAP, 0, U8, Rw),
    obj(cod::RPDO1_MAP, 1, U32, Rw),
    obj(cod::RPDO1_MAP, 2, U32, Rw),
    obj(cod::RPDO1_MAP, 3, U32, Rw),
    obj(cod::RPDO1_MAP, 4, U32, Rw),
    obj(cod::TPDO1_COMM, 0, U8, Ro),
    obj(cod::TPDO1_COMM, 1, U32, Rw),
    obj(cod::TPDO1_COMM, 2, U8, Rw),
    obj(cod::TPDO1_MAP, 0, U8, Rw),
    obj(cod::TPDO1_MAP, 1, U32, Rw),
    obj(cod::TPDO1_MAP, 2, U32, Rw),
    obj(cod::TPDO1_MAP, 3, U32, Rw),
    obj(cod::TPDO1_MAP, 4, U32, Rw),
    mapped(cod::CONTROLWORD, U16, Rw, PdoDir::Rx),
    mapped(cod::STATUSWORD, U16, Ro, PdoDir::Tx),
    obj(cod::MODES_OF_OPERATION, 0, I8, Rw),
    mapped(cod::MODES_DISPLAY, I8, Ro, PdoDir::Tx),
    mapped(cod::POSITION_ACTUAL, I32, Ro, PdoDir::Tx),
    mapped(cod::TARGET_POSITION, I32, Rw, PdoDir::Rx),
    obj(cod::HOMING_METHOD, 0, I8, Rw),
    obj(cod::INTERPOLATION_PERIOD, 0, U8, Ro),
    obj(cod::INTERPOLATION_PERIOD, 1, U8, Rw),
    obj(cod::INTERPOLATION_PERIOD, 2, I8, Rw),
];

/// The object `index:sub` of `table`, or the abort: 0x06020000 when no object has the
/// index, 0x06090011 when the index has no such sub-index.
pub fn find_in(table: &'static [ObjectDef], index: u16, sub: u8) -> Result<&'static ObjectDef, u32> {
    let mut index_exists = false;
    for o in table {
        if o.index == index {
            if o.sub == sub {
                return Ok(o);
            }
            index_exists = true;
        }
    }
    Err(if index_exists { ABORT_NO_SUBINDEX } else { ABORT_NO_OBJECT })
}

/// The drive's object `index:sub` ([`OBJECTS`]), or the abort (see [`find_in`]).
pub fn find(index: u16, sub: u8) -> Result<&'static ObjectDef, u32> {
    find_in(OBJECTS, index, sub)
}

/// The size in bytes of a mapping entry `entry` for a PDO of direction `dir`, or
/// [`ABORT_NOT_MAPPABLE`]: the object must exist, be mappable that way, and the entry's
/// length must be the object's (8, 16 or 32 bits).
pub fn mapped_size(entry: u32, dir: PdoDir) -> Result<usize, u32> {
    let (index, sub, bits) = unmapping(entry);
    let o = find(index, sub).map_err(|_| ABORT_NOT_MAPPABLE)?;
    match (o.pdo, o.ty.size()) {
        (Some(d), Some(size)) if d == dir && usize::from(bits) == 8 * size => Ok(size),
        _ => Err(ABORT_NOT_MAPPABLE),
    }
}

/// One PDO's communication and mapping parameters (0x1400 + 0x1600, or 0x1800 + 0x1A00).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pdo {
    /// Which way it goes.
    pub dir: PdoDir,
    /// Sub 1 of the communication parameter: bit 31 set = off (not valid), bits 0..10 the CAN id.
    pub cob_id: u32,
    /// Sub 2: 0 acyclic synchronous, 1..=240 every n-th SYNC, 254 / 255 event-driven.
    pub transmission: u8,
    /// Sub 0 of the mapping parameter: how many entries are in force.
    pub count: u8,
    /// Subs 1..=4: `index << 16 | sub << 8 | bits`.
    pub entries: [u32; MAX_ENTRIES],
}

/// Is `id` one of CiA 301's restricted CAN ids, which no PDO may use (NMT, SYNC's and
/// EMCY's neighbours excluded by the standard, SDO, NMT error control, LSS)?
fn restricted(id: u32) -> bool {
    matches!(id, 0x000..=0x07F | 0x101..=0x180 | 0x581..=0x5FF | 0x601..=0x67F | 0x6E0..=0x6FF | 0x701..=0x7FF)
}

impl Pdo {
    /// RPDO1's defaults: COB-ID 0x200 + node, event-driven (0xFF), controlword + target position.
    pub const fn rpdo1(node: u8) -> Pdo {
        Pdo {
            dir: PdoDir::Rx,
            cob_id: 0x200 + node as u32,
            transmission: 0xFF,
            count: 2,
            entries: [cod::RPDO1_ENTRIES[0], cod::RPDO1_ENTRIES[1], 0, 0],
        }
    }

    /// TPDO1's defaults: COB-ID 0x180 + node, every SYNC (1), statusword + position actual.
    pub const fn tpdo1(node: u8) -> Pdo {
        Pdo {
            dir: PdoDir::Tx,
            cob_id: 0x180 + node as u32,
            transmission: cod::TRANSMISSION_EVERY_SYNC,
            count: 2,
            entries: [cod::TPDO1_ENTRIES[0], cod::TPDO1_ENTRIES[1], 0, 0],
        }
    }

    /// True while the PDO exists (COB-ID bit 31 clear).
    pub fn valid(&self) -> bool {
        self.cob_id & PDO_OFF == 0
    }

    /// The CAN id it goes on.
    pub fn can_id(&self) -> u16 {
        (self.cob_id & 0x7FF) as u16
    }

    /// The entries in force (the first `count`).
    pub fn mapped(&self) -> &[u32] {
        &self.entries[..usize::from(self.count).min(MAX_ENTRIES)]
    }

    /// Its length \[bytes\]: the sum of the entries in force.
    pub fn len(&self) -> usize {
        self.mapped().iter().map(|&e| usize::from(unmapping(e).2) / 8).sum()
    }

    /// True when no entry is in force.
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Write sub 1. Bits 0..10 may change only while the PDO is off (before and after);
    /// a 29-bit id (bit 29), bits 11..28 or a restricted id in a valid COB-ID are refused
    /// with 0x06090030.
    pub fn set_cob_id(&mut self, v: u32) -> Result<(), u32> {
        let id = v & 0x1FFF_FFFF;
        if v & 0x2000_0000 != 0 || id > 0x7FF {
            return Err(ABORT_VALUE_RANGE);
        }
        let valid = v & PDO_OFF == 0;
        if valid && restricted(id) {
            return Err(ABORT_VALUE_RANGE);
        }
        if valid && self.valid() && id != self.cob_id & 0x7FF {
            return Err(ABORT_VALUE_RANGE);
        }
        self.cob_id = v;
        Ok(())
    }

    /// Write sub 2: 0..=240, 254 or 255 (252 / 253, remote requests, are not supported;
    /// 241..=251 are reserved): else 0x06090030.
    pub fn set_transmission(&mut self, v: u8) -> Result<(), u32> {
        if (241..=253).contains(&v) {
            return Err(ABORT_VALUE_RANGE);
        }
        self.transmission = v;
        Ok(())
    }

    /// Write the mapping's sub 0 (CiA 301: only while the PDO is off, else 0x08000022):
    /// at most 4 (0x06090030), every entry counted mappable (0x06040041) and together at
    /// most 64 bits (0x06040042).
    pub fn set_count(&mut self, n: u8) -> Result<(), u32> {
        if self.valid() {
            return Err(ABORT_DEVICE_STATE);
        }
        if usize::from(n) > MAX_ENTRIES {
            return Err(ABORT_VALUE_RANGE);
        }
        let mut bytes = 0;
        for &e in &self.entries[..usize::from(n)] {
            bytes += mapped_size(e, self.dir)?;
        }
        if bytes > 8 {
            return Err(ABORT_PDO_LENGTH);
        }
        self.count = n;
        Ok(())
    }

    /// Write mapping entry `sub` (1..=4): only while the PDO is off and the count is 0
    /// (else 0x08000022); a non-zero entry must be mappable ([`mapped_size`]) and fit 64
    /// bits alone.
    pub fn set_entry(&mut self, sub: u8, v: u32) -> Result<(), u32> {
        let i = usize::from(sub).wrapping_sub(1);
        if i >= MAX_ENTRIES {
            return Err(ABORT_NO_SUBINDEX);
        }
        if self.valid() || self.count != 0 {
            return Err(ABORT_DEVICE_STATE);
        }
        if v != 0 {
            mapped_size(v, self.dir)?;
        }
        self.entries[i] = v;
        Ok(())
    }
}

/// The communication parameters a drive stores (0x1016, 0x1017, 0x1400, 0x1600, 0x1800,
/// 0x1A00): what NMT reset communication restores.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Comm {
    /// 0x1017 producer heartbeat time \[ms\]; 0 = no heartbeat.
    pub heartbeat_ms: u16,
    /// 0x1016:1 consumer heartbeat: producer node in bits 16..23, time \[ms\] in bits 0..15; 0 = off.
    pub consumer: u32,
    /// RPDO1.
    pub rpdo: Pdo,
    /// TPDO1.
    pub tpdo: Pdo,
}

impl Comm {
    /// The defaults of node `node` with a producer heartbeat of `heartbeat_ms` \[ms\].
    pub fn defaults(node: u8, heartbeat_ms: u16) -> Comm {
        Comm { heartbeat_ms, consumer: 0, rpdo: Pdo::rpdo1(node), tpdo: Pdo::tpdo1(node) }
    }

    /// The consumer's (producer node, time \[ms\]), `None` when off (time 0).
    pub fn consumer(&self) -> Option<(u8, u16)> {
        let time = self.consumer as u16;
        (time != 0).then_some(((self.consumer >> 16) as u8, time))
    }

    /// Write 0x1016:1: bits 24..31 must be 0, and with a time the node must be 1..=127
    /// (else 0x06090030).
    pub fn set_consumer(&mut self, v: u32) -> Result<(), u32> {
        let node = (v >> 16) as u8;
        if v >> 24 != 0 || (v & 0xFFFF != 0 && !(1..=127).contains(&node)) {
            return Err(ABORT_VALUE_RANGE);
        }
        self.consumer = v;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_has_every_object_once_in_order() {
        for w in OBJECTS.windows(2) {
            assert!((w[0].index, w[0].sub) < (w[1].index, w[1].sub), "{:?} then {:?}", w[0], w[1]);
        }
        assert_eq!(OBJECTS.len(), 37);
        // Every object the master uses exists with its data type, readable or writable as used.
        for u in cod::MASTER_OBJECTS {
            let o = find(u.index, u.sub).unwrap_or_else(|e| panic!("{:#06X}:{}: {e:#010X}", u.index, u.sub));
            assert_eq!(o.ty, u.ty, "{:#06X}:{}", u.index, u.sub);
            let ok = match u.how {
                cod::Use::Read => o.access.readable(),
                cod::Use::Write => o.access.writable(),
                cod::Use::MapRx => o.pdo == Some(PdoDir::Rx) && o.access.writable(),
                cod::Use::MapTx => o.pdo == Some(PdoDir::Tx) && o.access.readable(),
            };
            assert!(ok, "{:#06X}:{} cannot be {}", u.index, u.sub, u.how.describe());
        }
    }

    #[test]
    fn a_missing_index_and_a_missing_sub_index_have_their_aborts() {
        assert_eq!(find(0x2000, 0), Err(ABORT_NO_OBJECT));
        assert_eq!(find(0x1018, 5), Err(ABORT_NO_SUBINDEX));
        assert_eq!(find(0x6064, 1), Err(ABORT_NO_SUBINDEX));
        assert_eq!(find(0x1008, 0).unwrap().size(), 37);
    }

    #[test]
    fn mapping_follows_direction_and_length() {
        assert_eq!(mapped_size(0x6040_0010, PdoDir::Rx), Ok(2));
        assert_eq!(mapped_size(0x607A_0020, PdoDir::Rx), Ok(4));
        assert_eq!(mapped_size(0x6061_0008, PdoDir::Tx), Ok(1));
        assert_eq!(mapped_size(0x6041_0010, PdoDir::Rx), Err(ABORT_NOT_MAPPABLE), "a statusword is not received");
        assert_eq!(mapped_size(0x6060_0008, PdoDir::Rx), Err(ABORT_NOT_MAPPABLE), "0x6060 is not mappable");
        assert_eq!(mapped_size(0x6064_0010, PdoDir::Tx), Err(ABORT_NOT_MAPPABLE), "the wrong length");
        assert_eq!(mapped_size(0x2000_0020, PdoDir::Tx), Err(ABORT_NOT_MAPPABLE), "no such object");
    }

    #[test]
    fn a_mapping_changes_only_with_the_pdo_off_and_the_count_zero() {
        let mut p = Pdo::tpdo1(3);
        assert_eq!(p.len(), 6);
        assert_eq!(p.set_entry(1, 0x6041_0010), Err(ABORT_DEVICE_STATE), "valid");
        assert_eq!(p.set_count(0), Err(ABORT_DEVICE_STATE), "valid");
        p.set_cob_id(PDO_OFF | 0x183).unwrap();
        assert_eq!(p.set_entry(1, 0x6041_0010), Err(ABORT_DEVICE_STATE), "count 2");
        p.set_count(0).unwrap();
        assert!(p.is_empty());
        assert_eq!(p.set_entry(5, 0), Err(ABORT_NO_SUBINDEX));
        assert_eq!(p.set_entry(1, 0x6040_0010), Err(ABORT_NOT_MAPPABLE));
        for (sub, e) in [(1, 0x6064_0020), (2, 0x6064_0020), (3, 0x6041_0010)] {
            p.set_entry(sub, e).unwrap();
        }
        assert_eq!(p.set_count(3), Err(ABORT_PDO_LENGTH), "80 bits");
        assert_eq!(p.set_count(5), Err(ABORT_VALUE_RANGE));
        p.set_count(2).unwrap();
        assert_eq!(p.len(), 8);
        p.set_cob_id(0x183).unwrap();
        assert!(p.valid());
        assert_eq!(p.mapped(), [0x6064_0020, 0x6064_0020]);
    }

    #[test]
    fn a_cob_id_changes_only_while_off_and_never_to_a_restricted_id() {
        let mut p = Pdo::rpdo1(2);
        assert_eq!(p.set_cob_id(0x302), Err(ABORT_VALUE_RANGE), "valid before and after");
        p.set_cob_id(0x202).unwrap(); // the same id: no change
        p.set_cob_id(PDO_OFF | 0x202).unwrap();
        p.set_cob_id(0x302).unwrap();
        assert_eq!(p.can_id(), 0x302);
        p.set_cob_id(PDO_OFF).unwrap();
        for bad in [0x000, 0x042, 0x602, 0x702, 0x7FF] {
            assert_eq!(p.set_cob_id(bad), Err(ABORT_VALUE_RANGE), "{bad:#X}");
            p.set_cob_id(PDO_OFF | bad).unwrap(); // off, any 11-bit id may be stored
        }
        assert_eq!(p.set_cob_id(0x2000_0302), Err(ABORT_VALUE_RANGE), "29-bit");
        assert_eq!(p.set_cob_id(0x0000_0802), Err(ABORT_VALUE_RANGE), "beyond 11 bits");
        assert_eq!(p.set_transmission(241), Err(ABORT_VALUE_RANGE));
        assert_eq!(p.set_transmission(252), Err(ABORT_VALUE_RANGE));
        p.set_transmission(1).unwrap();
        p.set_transmission(255).unwrap();
    }

    #[test]
    fn the_consumer_names_a_node_and_a_time() {
        let mut c = Comm::defaults(1, 100);
        assert_eq!(c.consumer(), None);
        c.set_consumer(0x007F_012C).unwrap();
        assert_eq!(c.consumer(), Some((0x7F, 300)));
        assert_eq!(c.set_consumer(0x0100_0064), Err(ABORT_VALUE_RANGE), "reserved bits");
        assert_eq!(c.set_consumer(0x0080_0064), Err(ABORT_VALUE_RANGE), "node 128");
        assert_eq!(c.set_consumer(0x0000_0064), Err(ABORT_VALUE_RANGE), "node 0 with a time");
        c.set_consumer(0x007F_0000).unwrap();
        assert_eq!(c.consumer(), None, "time 0: off");
    }
}
