#!/usr/bin/env python3
"""A CiA 402 drive emulated on the Python `canopen` package (an independent CANopen stack),
for the VM suite's tests of the project's CANopen master (tests/vcan/canopen.rs).

    canopen_drive.py --iface vcan0 --eds DRIVE.eds --node 1 [--node 2 ...]
                     [--position COUNTS] [--max-speed COUNTS_PER_S]

Each node is a `canopen.LocalNode` built from the EDS: python-canopen's own SDO server
answers every SDO (expedited and segmented, its own abort codes) from the object dictionary
the EDS describes. What LocalNode lacks, this file adds, on the same dictionary:

- NMT slave: boot-up (0x700 + node, [0x00]) at start and after NMT reset node / reset
  communication (then pre-operational), start / stop / enter pre-operational, and the
  heartbeat producer with the period in 0x1017 and the NMT state;
- PDOs as the dictionary says now: a received RPDO is decoded by the mapping in 0x1600
  (count and entries as the master wrote them) on the COB-ID in 0x1400:1 and copied into the
  dictionary at the next SYNC (transmission types 0-240; at once for 254/255); TPDO1 is
  built from 0x1A00 and sent on 0x1800:1 every n-th SYNC (n = 0x1800:2). Mapping writes are
  checked as CiA 301 says (the PDO must be off, the object must exist and be mappable, the
  bits must fit in 8 bytes) with the standard abort codes;
- the CiA 402 power state machine on the controlword (0x06 shutdown, 0x07 switch on, 0x0F
  enable operation, 0x80 fault reset, 0x02 quick stop, 0x00 disable voltage), cyclic
  synchronous position (0x6060 = 8: the position follows 0x607A at most --max-speed, the
  step per SYNC from 0x60C2's interpolation period) and homing mode 6 with methods 35/37
  (the current position becomes 0);
- the heartbeat consumer of 0x1016:1 (node << 16 | ms, armed by the first heartbeat heard):
  a silent master is EMCY 0x8130 and a quick stop (then switch on disabled, as quick stop
  option code 2), NMT pre-operational (0x1029's default);
- SIGUSR1: a reboot of every node of this process: silent for 200 ms, the dictionary back
  to the EDS's defaults (the position is an absolute encoder's and is kept), boot-up again,
  switch on disabled. SIGTERM / SIGINT: exit 0.

It prints one line to stdout when it listens: `canopen_drive: nodes 1,2 on vcan0 ...`.
Log lines go to stderr.
"""

import argparse
import signal
import struct
import sys
import threading
import time

import can
import canopen
from canopen.objectdictionary import ODVariable
from canopen.sdo import SdoAbortedError

NMT_BOOT, NMT_STOPPED, NMT_OPERATIONAL, NMT_PREOP = 0x00, 0x04, 0x05, 0x7F
SYNC_ID, NMT_ID = 0x080, 0x000

# CiA 402 power states and their statusword bits (bits 0-3, 5, 6).
NOT_READY, SWITCH_ON_DISABLED, READY, SWITCHED_ON, ENABLED, QUICK_STOP, FAULT = range(7)
STATE_BITS = {
    NOT_READY: 0x0000,
    SWITCH_ON_DISABLED: 0x0040,
    READY: 0x0021,
    SWITCHED_ON: 0x0023,
    ENABLED: 0x0027,
    QUICK_STOP: 0x0007,
    FAULT: 0x0008,
}
SW_VOLTAGE_ENABLED, SW_REMOTE, SW_TARGET_REACHED, SW_BIT12 = 0x0010, 0x0200, 0x0400, 0x1000

ABORT_READ_ONLY = 0x06010002
ABORT_NO_OBJECT = 0x06020000
ABORT_NOT_MAPPABLE = 0x06040041
ABORT_PDO_LENGTH = 0x06040042
ABORT_INCOMPATIBLE = 0x06040043
ABORT_NO_SUB = 0x06090011
ABORT_RANGE = 0x06090030
ABORT_DEVICE_STATE = 0x08000022

EMCY_HEARTBEAT = 0x8130
EMCY_PDO_LENGTH = 0x8210
ERR_GENERIC, ERR_COMMUNICATION = 0x01, 0x10

PDO_OFF = 0x80000000
MODE_HOMING, MODE_CSP = 6, 8
QUICK_STOP_HOLD_S = 0.05


def log(msg):
    print(f"canopen_drive: {msg}", file=sys.stderr, flush=True)


class Drive:
    """One node: a LocalNode and what this file adds to it. Every method runs with the
    process's lock held (the notifier thread's callbacks and the main loop share it)."""

    def __init__(self, proc, node_id, eds, position):
        self.proc = proc
        self.id = node_id
        self.node = canopen.LocalNode(node_id, eds)
        self.od = self.node.object_dictionary
        self.node.add_write_callback(self.on_write)
        self.nmt = NMT_BOOT
        self.silent_until = 0.0
        self.position = position
        self.power = SWITCH_ON_DISABLED
        self.quick_stop_since = None
        self.fault_reset_prev = False
        self.homing_prev = False
        self.homed = False
        self.rpdo_pending = None
        self.sync_count = 0
        self.next_heartbeat = 0.0
        self.consumer = None  # (node, period s)
        self.consumer_last = None
        self.rx_cob = None  # RPDO1's COB-ID while it is on
        self.subscribed = {}  # role -> COB-ID subscribed
        self.pdo_cache = None
        self.warned_length = False

    # --- the dictionary -------------------------------------------------------------

    def var(self, index, sub=0):
        obj = self.od[index]
        return obj if isinstance(obj, ODVariable) else obj[sub]

    def get(self, index, sub=0):
        return self.var(index, sub).decode_raw(self.node.get_data(index, sub))

    def put(self, index, sub, value):
        self.node.set_data(index, sub, self.var(index, sub).encode_raw(value))

    def lookup(self, index, sub):
        """The variable at index:sub, or the abort that names why there is none."""
        if index not in self.od:
            raise SdoAbortedError(ABORT_NO_OBJECT)
        obj = self.od[index]
        if isinstance(obj, ODVariable):
            if sub != 0:
                raise SdoAbortedError(ABORT_NO_SUB)
            return obj
        if sub not in obj:
            raise SdoAbortedError(ABORT_NO_SUB)
        return obj[sub]

    def on_write(self, index, subindex, od, data):
        """Every write into the dictionary, by SDO or by this file, before it is stored:
        refuse what CiA 301 / 402 refuse, follow what changes behaviour."""
        if self.proc.internal:
            return
        value = od.decode_raw(bytes(data))
        if index in (0x1600, 0x1A00):
            comm = 0x1400 if index == 0x1600 else 0x1800
            if self.get(comm, 1) & PDO_OFF == 0:
                # The mapping of a PDO that exists may not change (CiA 301 7.5.2.36).
                raise SdoAbortedError(ABORT_DEVICE_STATE)
            if subindex == 0:
                if value > 4:
                    raise SdoAbortedError(ABORT_RANGE)
                bits = 0
                for s in range(1, value + 1):
                    bits += self.check_entry(index, self.get(index, s))
                if bits > 64:
                    raise SdoAbortedError(ABORT_PDO_LENGTH)
            else:
                if self.get(index, 0) != 0:
                    raise SdoAbortedError(ABORT_DEVICE_STATE)
                if value != 0:
                    self.check_entry(index, value)
            self.pdo_cache = None
        elif index in (0x1400, 0x1800):
            if subindex == 1:
                old = self.get(index, 1)
                if value & 0x20000000 or (
                    old & PDO_OFF == 0 and value & PDO_OFF == 0 and (old ^ value) & 0x7FF
                ):
                    # No 29-bit ids; the id of a PDO that exists may not change.
                    raise SdoAbortedError(ABORT_RANGE)
            elif subindex == 2 and 241 <= value <= 253:
                # Reserved transmission types (and RTR-only ones, not supported here).
                raise SdoAbortedError(ABORT_RANGE)
            self.pdo_cache = None
            if index == 0x1400 and subindex == 1:
                # Listen on the new COB-ID before the write is acknowledged.
                self.rx_cob = None if value & PDO_OFF else value & 0x7FF
                self.proc.update_subscriptions()
        elif index == 0x1016 and subindex == 1:
            node, ms = (value >> 16) & 0x7F, value & 0xFFFF
            self.consumer = (node, ms / 1000.0) if node and ms else None
            self.consumer_last = None
            self.proc.update_subscriptions()
        elif index == 0x1017:
            self.next_heartbeat = time.monotonic() + value / 1000.0
        elif index == 0x6060:
            if value not in (0, MODE_HOMING, MODE_CSP):
                raise SdoAbortedError(ABORT_RANGE)
            self.proc.after_write.append(lambda: self.put_internal(0x6061, 0, value))
        elif index == 0x6040:
            # A controlword by SDO acts at once (one by RPDO at its SYNC).
            self.proc.after_write.append(self.control)

    def check_entry(self, map_index, entry):
        """The bits a mapping entry maps, or the abort why it cannot be mapped."""
        index, sub, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
        var = self.lookup(index, sub)
        rx = map_index == 0x1600
        if not var.pdo_mappable or not (var.writable if rx else var.readable):
            raise SdoAbortedError(ABORT_NOT_MAPPABLE)
        if bits != len(var):
            raise SdoAbortedError(ABORT_INCOMPATIBLE)
        return bits

    def put_internal(self, index, sub, value):
        with self.proc.internal_write():
            self.put(index, sub, value)

    def pdo(self, comm, mapping):
        """(COB-ID or None when off, transmission type, [(index, sub, bytes)]) of a PDO now."""
        cob = self.get(comm, 1)
        entries = []
        for s in range(1, self.get(mapping, 0) + 1):
            e = self.get(mapping, s)
            entries.append((e >> 16, (e >> 8) & 0xFF, (e & 0xFF) // 8))
        return (None if cob & PDO_OFF else cob & 0x7FF), self.get(comm, 2), entries

    def pdos(self):
        if self.pdo_cache is None:
            self.pdo_cache = (self.pdo(0x1400, 0x1600), self.pdo(0x1800, 0x1A00))
        return self.pdo_cache

    # --- NMT --------------------------------------------------------------------------

    def boot(self, reset_application):
        """Reset communication (and the application): the dictionary's defaults, boot-up,
        pre-operational."""
        keep = lambda index: index >= 0x2000 and not reset_application  # noqa: E731
        for index in list(self.node.data_store):
            if not keep(index):
                del self.node.data_store[index]
        if reset_application:
            self.power = SWITCH_ON_DISABLED
            self.quick_stop_since = None
            self.homed = False
        with self.proc.internal_write():
            self.put(0x6064, 0, self.position)
            if reset_application:
                self.put(0x607A, 0, self.position)
            self.put(0x6041, 0, self.statusword())
        self.pdo_cache = None
        self.rpdo_pending = None
        self.sync_count = 0
        self.consumer = None
        self.consumer_last = None
        cob = self.get(0x1400, 1)
        self.rx_cob = None if cob & PDO_OFF else cob & 0x7FF
        self.proc.update_subscriptions()
        self.nmt = NMT_BOOT
        self.send(0x700 + self.id, bytes([NMT_BOOT]))
        self.nmt = NMT_PREOP
        self.next_heartbeat = time.monotonic() + self.get(0x1017) / 1000.0

    def on_nmt(self, data):
        if len(data) < 2 or data[1] not in (0, self.id):
            return
        cmd = data[0]
        if cmd == 0x01:
            self.nmt = NMT_OPERATIONAL
        elif cmd == 0x02:
            self.nmt = NMT_STOPPED
        elif cmd == 0x80:
            self.nmt = NMT_PREOP
        elif cmd == 0x81:
            log(f"node {self.id}: NMT reset node")
            self.boot(reset_application=True)
        elif cmd == 0x82:
            log(f"node {self.id}: NMT reset communication")
            self.boot(reset_application=False)

    def send(self, cob, data):
        self.proc.network.send_message(cob, data)

    def silent(self):
        return time.monotonic() < self.silent_until

    # --- PDOs and the drive ------------------------------------------------------------

    def on_rpdo(self, data):
        if self.nmt != NMT_OPERATIONAL:
            return
        (cob, ttype, _), _ = self.pdos()
        if cob is None:
            return
        if ttype >= 254:
            self.apply_rpdo(bytes(data))
            self.cycle(self.interpolation_period())
        else:
            self.rpdo_pending = bytes(data)

    def apply_rpdo(self, data):
        (_, _, entries), _ = self.pdos()
        need = sum(n for _, _, n in entries)
        if len(data) < need:
            # CiA 301: a PDO shorter than its mapping is not processed; EMCY 0x8210.
            if not self.warned_length:
                self.warned_length = True
                self.node.emcy.send(EMCY_PDO_LENGTH, ERR_GENERIC | ERR_COMMUNICATION)
            return
        at = 0
        with self.proc.internal_write():
            for index, sub, n in entries:
                self.node.set_data(index, sub, data[at : at + n])
                at += n

    def on_sync(self):
        if self.nmt != NMT_OPERATIONAL:
            return
        if self.rpdo_pending is not None:
            self.apply_rpdo(self.rpdo_pending)
            self.rpdo_pending = None
        self.cycle(self.interpolation_period())
        _, (cob, ttype, entries) = self.pdos()
        self.sync_count += 1
        if cob is not None and 1 <= ttype <= 240 and self.sync_count % ttype == 0:
            self.send(cob, b"".join(self.node.get_data(i, s)[:n] for i, s, n in entries))

    def interpolation_period(self):
        period = self.get(0x60C2, 1) * 10.0 ** self.get(0x60C2, 2)
        return period if 0 < period <= 1.0 else 0.001

    def statusword(self):
        sw = STATE_BITS[self.power] | SW_REMOTE
        if self.power in (READY, SWITCHED_ON, ENABLED, QUICK_STOP):
            sw |= SW_VOLTAGE_ENABLED
        mode = self.get(0x6061)
        if self.power == ENABLED and mode == MODE_CSP:
            sw |= SW_BIT12  # drive follows the command value
        if mode == MODE_HOMING and self.homed:
            sw |= SW_BIT12 | SW_TARGET_REACHED  # homing attained
        return sw

    def command(self, cw):
        """The power state machine on one controlword (CiA 402 figure 'state machine')."""
        fault_reset = bool(cw & 0x80)
        rising = fault_reset and not self.fault_reset_prev
        self.fault_reset_prev = fault_reset
        s = self.power
        if s == FAULT:
            if rising:
                self.power = SWITCH_ON_DISABLED
            return
        if fault_reset:
            return
        if cw & 0x02 == 0:  # disable voltage
            self.power = SWITCH_ON_DISABLED
        elif cw & 0x06 == 0x02:  # quick stop
            if s == ENABLED:
                self.power, self.quick_stop_since = QUICK_STOP, time.monotonic()
            elif s in (READY, SWITCHED_ON):
                self.power = SWITCH_ON_DISABLED
        elif cw & 0x0F == 0x06:  # shutdown
            if s in (SWITCH_ON_DISABLED, SWITCHED_ON, ENABLED):
                self.power = READY
        elif cw & 0x0F == 0x07:  # switch on / disable operation
            if s in (READY, ENABLED):
                self.power = SWITCHED_ON
        elif cw & 0x0F == 0x0F:  # enable operation
            if s in (SWITCHED_ON, QUICK_STOP):
                self.power = ENABLED
                self.quick_stop_since = None

    def control(self):
        """The controlword now in the dictionary applied (homing started on bit 4's rising
        edge in mode 6: methods 35 and 37 take the current position as 0 at once); the
        statusword and the position updated."""
        cw = self.get(0x6040)
        was = self.power
        self.command(cw)
        if self.power == ENABLED and was != ENABLED:
            log(f"node {self.id}: operation enabled at {self.position}")
        start = bool(cw & 0x10) and self.power == ENABLED and self.get(0x6061) == MODE_HOMING
        if start and not self.homing_prev and self.get(0x6098) in (35, 37):
            log(f"node {self.id}: homed (method {self.get(0x6098)}) at {self.position}: now 0")
            self.position, self.homed = 0, True
        self.homing_prev = start
        self.settle_quick_stop()
        with self.proc.internal_write():
            self.put(0x6064, 0, self.position)
            self.put(0x6041, 0, self.statusword())

    def cycle(self, dt):
        """One control cycle: the controlword, the motion, the statusword and position."""
        self.control()
        if self.power == ENABLED and self.get(0x6061) == MODE_CSP:
            step = max(1, int(self.proc.max_speed * dt))
            self.position += max(-step, min(step, self.get(0x607A) - self.position))
        with self.proc.internal_write():
            self.put(0x6064, 0, self.position)
            self.put(0x6041, 0, self.statusword())

    def settle_quick_stop(self):
        # Quick stop option code 2: stop, then switch on disabled.
        if self.power == QUICK_STOP and time.monotonic() - self.quick_stop_since >= QUICK_STOP_HOLD_S:
            self.power, self.quick_stop_since = SWITCH_ON_DISABLED, None

    # --- heartbeats -----------------------------------------------------------------------

    def on_heartbeat(self, node, data):
        if self.consumer and node == self.consumer[0] and data and data[0] != NMT_BOOT:
            self.consumer_last = time.monotonic()

    def tick(self, now):
        """The main loop's share: the heartbeat producer, the consumer's timeout."""
        period = self.get(0x1017) / 1000.0
        if period > 0 and now >= self.next_heartbeat:
            self.send(0x700 + self.id, bytes([self.nmt]))
            self.next_heartbeat = max(self.next_heartbeat + period, now + period / 2)
        if self.consumer and self.consumer_last is not None and now - self.consumer_last > self.consumer[1]:
            log(f"node {self.id}: heartbeat of node {self.consumer[0]} lost: quick stop, EMCY 0x8130")
            self.consumer_last = None
            with self.proc.internal_write():
                self.put(0x1001, 0, ERR_GENERIC | ERR_COMMUNICATION)
            self.node.emcy.send(EMCY_HEARTBEAT, ERR_GENERIC | ERR_COMMUNICATION)
            if self.power == ENABLED:
                self.power, self.quick_stop_since = QUICK_STOP, now
            if self.nmt == NMT_OPERATIONAL:
                self.nmt = NMT_PREOP
        if self.quick_stop_since is not None:
            self.settle_quick_stop()
            with self.proc.internal_write():
                self.put(0x6041, 0, self.statusword())


class Process:
    """The drives of one process on one interface, the lock they share, the main loop."""

    def __init__(self, args):
        self.lock = threading.RLock()
        self.internal = False
        self.after_write = []
        self.max_speed = args.max_speed
        self.iface = args.iface
        self.reboot_requested = False
        self.stop = False
        self.network = canopen.Network()
        self.drives = {}
        for n in args.node:
            d = Drive(self, n, args.eds, args.position)
            self.drives[n] = d
            self.network.add_node(d.node)
            # This file's NMT slave replaces LocalNode's (which has no boot-up after a
            # reset, and whose heartbeat producer, started by a write of 0x1017, needs the
            # kernel's CAN broadcast manager); the SDO server stays python-canopen's, behind
            # the silence gate.
            self.network.unsubscribe(NMT_ID, d.node.nmt.on_command)
            d.node._write_callbacks.remove(d.node.nmt.on_write)
            self.network.unsubscribe(d.node.sdo.rx_cobid, d.node.sdo.on_request)
            self.network.subscribe(d.node.sdo.rx_cobid, self.gate(d, self.sdo_request))
        self.network.subscribe(NMT_ID, self.on_nmt)
        self.network.subscribe(SYNC_ID, self.on_sync)
        self.network.connect(interface="socketcan", channel=args.iface, receive_own_messages=False)

    class _Internal:
        def __init__(self, proc):
            self.proc = proc

        def __enter__(self):
            self.prev, self.proc.internal = self.proc.internal, True

        def __exit__(self, *exc):
            self.proc.internal = self.prev

    def internal_write(self):
        """Writes of this file's own (statusword, position, RPDO data) skip on_write's checks."""
        return Process._Internal(self)

    def gate(self, drive, handler):
        def call(can_id, data, timestamp):
            with self.lock:
                if not drive.silent():
                    handler(drive, can_id, data)
                    self.after()

        return call

    def after(self):
        while self.after_write:
            self.after_write.pop(0)()

    def sdo_request(self, drive, can_id, data):
        drive.node.sdo.on_request(can_id, data, 0.0)

    def on_nmt(self, can_id, data, timestamp):
        with self.lock:
            for d in self.drives.values():
                if not d.silent():
                    d.on_nmt(data)
            self.after()

    def on_sync(self, can_id, data, timestamp):
        with self.lock:
            for d in self.drives.values():
                if not d.silent():
                    d.on_sync()
            self.after()

    def update_subscriptions(self):
        """Subscribe each drive's RPDO COB-ID and its consumer's heartbeat as they are now
        (or are being written), and let the kernel pass only the ids the drives use."""
        ids = {NMT_ID, SYNC_ID}
        for d in self.drives.values():
            ids.add(d.node.sdo.rx_cobid)
            want = {"rpdo": d.rx_cob, "heartbeat": 0x700 + d.consumer[0] if d.consumer else None}
            for role, cob in want.items():
                old = d.subscribed.get(role)
                if old == cob:
                    if cob is not None:
                        ids.add(cob)
                    continue
                if old is not None:
                    self.network.unsubscribe(old, d.subscribed.pop(role + "_cb"))
                d.subscribed[role] = cob
                if cob is not None:
                    ids.add(cob)
                    if role == "rpdo":
                        cb = self.gate(d, lambda drive, cid, data: drive.on_rpdo(data))
                    else:
                        cb = self.gate(d, lambda drive, cid, data: drive.on_heartbeat(cid - 0x700, data))
                    d.subscribed[role + "_cb"] = cb
                    self.network.subscribe(cob, cb)
        self.network.bus.set_filters([{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in sorted(ids)])

    def reboot(self):
        now = time.monotonic()
        log("SIGUSR1: every node reboots (silent 200 ms, then boot-up)")
        for d in self.drives.values():
            d.silent_until = now + 0.2
        return now + 0.2

    def run(self):
        with self.lock:
            for d in self.drives.values():
                d.boot(reset_application=True)
            self.after()
        nodes = ",".join(str(n) for n in self.drives)
        print(
            f"canopen_drive: nodes {nodes} on {self.iface} "
            f"(python-canopen {canopen.__version__}, python-can {can.__version__})",
            flush=True,
        )
        reboot_at = None
        while not self.stop:
            time.sleep(0.005)
            now = time.monotonic()
            with self.lock:
                if self.reboot_requested:
                    self.reboot_requested = False
                    reboot_at = self.reboot()
                if reboot_at is not None and now >= reboot_at:
                    reboot_at = None
                    for d in self.drives.values():
                        d.boot(reset_application=True)
                for d in self.drives.values():
                    if not d.silent():
                        d.tick(now)
                self.after()
        self.network.disconnect()


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--iface", default="vcan0")
    p.add_argument("--eds", required=True)
    p.add_argument("--node", type=int, action="append", required=True, help="node id (repeat for more)")
    p.add_argument("--position", type=int, default=0, help="position actual at power-on [counts]")
    p.add_argument("--max-speed", type=float, default=200000.0, help="CSP speed limit [counts/s]")
    args = p.parse_args()
    proc = Process(args)

    def on_usr1(signum, frame):
        proc.reboot_requested = True

    def on_term(signum, frame):
        proc.stop = True

    signal.signal(signal.SIGUSR1, on_usr1)
    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, on_term)
    proc.run()


if __name__ == "__main__":
    main()
