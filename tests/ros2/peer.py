"""An independent ROS 2 peer for tests/ros2: Eclipse Cyclone DDS (PyPI `cyclonedds`) with
the DDS names and types ROS 2 gives its topics (`rt/<ns>/measured_js`,
`sensor_msgs::msg::dds_::JointState_`), written here from the ROS message definitions.

Usage: python3 peer.py DOMAIN NAMESPACE [latency]

It reads every topic of the server's node and prints each sample as one JSON line on
stdout, {"topic": ..., "msg": {...}, "recv_ns": ...} (telemetry topics at most every
20 ms each, so the test's reader keeps up), and ros_discovery_info's nodes as
{"topic": "ros_discovery_info", "nodes": [[ns, name], ...]}. It takes JSON lines on stdin:
{"publish": "servo_jp", "msg": {...}} writes one sample, {"repeat": "servo_jp", "msg":
{...}, "hz": 50} writes it at that rate until {"repeat": null}, {"quit": true} ends. Each setpoint_js sample's stamp and the moment
its listener heard it are printed in batches ({"topic": "latency", "pairs": [[stamp_ns,
receipt_ns], ...]}); with "latency" that is all it reads.
"""

import json
import math
import os
import select
import sys
import time
import typing
from dataclasses import asdict, dataclass

from cyclonedds.core import Listener, Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.internal import InvalidSample
from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float32, float64, int32, sequence, uint8, uint32
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic


@dataclass
class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32
    nanosec: uint32


@dataclass
class Duration(IdlStruct, typename="builtin_interfaces::msg::dds_::Duration_"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time
    frame_id: str


@dataclass
class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
    header: Header
    name: sequence[str]
    position: sequence[float64]
    velocity: sequence[float64]
    effort: sequence[float64]


@dataclass
class Point(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point
    orientation: Quaternion


@dataclass
class PoseStamped(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header
    pose: Pose


@dataclass
class Transform(IdlStruct, typename="geometry_msgs::msg::dds_::Transform_"):
    translation: Vector3
    rotation: Quaternion


@dataclass
class TransformStamped(IdlStruct, typename="geometry_msgs::msg::dds_::TransformStamped_"):
    header: Header
    child_frame_id: str
    transform: Transform


@dataclass
class TFMessage(IdlStruct, typename="tf2_msgs::msg::dds_::TFMessage_"):
    transforms: sequence[TransformStamped]


@dataclass
class ColorRGBA(IdlStruct, typename="std_msgs::msg::dds_::ColorRGBA_"):
    r: float32
    g: float32
    b: float32
    a: float32


@dataclass
class CompressedImage(IdlStruct, typename="sensor_msgs::msg::dds_::CompressedImage_"):
    header: Header
    format: str
    data: sequence[uint8]


@dataclass
class UVCoordinate(IdlStruct, typename="visualization_msgs::msg::dds_::UVCoordinate_"):
    u: float32
    v: float32


@dataclass
class MeshFile(IdlStruct, typename="visualization_msgs::msg::dds_::MeshFile_"):
    filename: str
    data: sequence[uint8]


@dataclass
class Marker(IdlStruct, typename="visualization_msgs::msg::dds_::Marker_"):
    header: Header
    ns: str
    id: int32
    type: int32
    action: int32
    pose: Pose
    scale: Vector3
    color: ColorRGBA
    lifetime: Duration
    frame_locked: bool
    points: sequence[Point]
    colors: sequence[ColorRGBA]
    texture_resource: str
    texture: CompressedImage
    uv_coordinates: sequence[UVCoordinate]
    text: str
    mesh_resource: str
    mesh_file: MeshFile
    mesh_use_embedded_materials: bool


@dataclass
class KeyValue(IdlStruct, typename="diagnostic_msgs::msg::dds_::KeyValue_"):
    key: str
    value: str


@dataclass
class DiagnosticStatus(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticStatus_"):
    level: uint8
    name: str
    message: str
    hardware_id: str
    values: sequence[KeyValue]


@dataclass
class DiagnosticArray(IdlStruct, typename="diagnostic_msgs::msg::dds_::DiagnosticArray_"):
    header: Header
    status: sequence[DiagnosticStatus]


@dataclass
class OperatingState(IdlStruct, typename="crtk_msgs::msg::dds_::OperatingState_"):
    header: Header
    state: str
    is_homed: bool
    is_busy: bool


@dataclass
class StringStamped(IdlStruct, typename="crtk_msgs::msg::dds_::StringStamped_"):
    header: Header
    string: str


@dataclass
class Gid(IdlStruct, typename="rmw_dds_common::msg::dds_::Gid_"):
    data: array[uint8, 16]


@dataclass
class NodeEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::NodeEntitiesInfo_"):
    node_namespace: str
    node_name: str
    reader_gid_seq: sequence[Gid]
    writer_gid_seq: sequence[Gid]


@dataclass
class ParticipantEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"):
    gid: Gid
    node_entities_info_seq: sequence[NodeEntitiesInfo]


# The reader QoS ROS 2 tools use: best effort for streams (matches any writer), reliable
# and transient local for state.
STREAM = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(4))
LATCHED = Qos(Policy.Reliability.Reliable(0), Policy.Durability.TransientLocal, Policy.History.KeepLast(1))
RELIABLE = Qos(Policy.Reliability.Reliable(0), Policy.History.KeepLast(16))

READ = {
    "measured_js": (JointState, STREAM),
    "setpoint_js": (JointState, STREAM),
    "actuators/measured_js": (JointState, STREAM),
    "actuators/setpoint_js": (JointState, STREAM),
    "measured_cp": (PoseStamped, STREAM),
    "setpoint_cp": (PoseStamped, STREAM),
    "operating_state": (OperatingState, LATCHED),
    "/tf": (TFMessage, RELIABLE),
    "backbone": (Marker, STREAM),
    "/diagnostics": (DiagnosticArray, RELIABLE),
}
WRITE = {
    "servo_jp": (JointState, STREAM),
    "servo_cp": (PoseStamped, STREAM),
    "actuators/servo_jp": (JointState, STREAM),
    "state_command": (StringStamped, RELIABLE),
}
# Printed every time (a test waits for each change); the others at most every 20 ms.
EVERY = {"operating_state", "/diagnostics"}
PRINT_PERIOD_NS = 20_000_000


def dds_name(ns, topic):
    return "rt" + topic if topic.startswith("/") else "rt" + ns + "/" + topic


def plain(x):
    """A sample as JSON-able data (NaN and infinities as strings)."""
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    if isinstance(x, dict):
        return {k: plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [plain(v) for v in x]
    return x


def build(cls, value):
    """A message of type cls from JSON-ish data (missing fields take ROS's defaults)."""
    if hasattr(cls, "__dataclass_fields__"):
        fields = cls.__dataclass_fields__
        kwargs = {}
        hints = cls.__annotations__
        for name in fields:
            t = hints[name]
            v = (value or {}).get(name)
            kwargs[name] = build_field(t, v)
        return cls(**kwargs)
    return value


def build_field(t, v):
    if hasattr(t, "__dataclass_fields__"):
        return build(t, v)
    args = typing.get_args(t)
    meta = args[1] if len(args) > 1 else None
    if isinstance(meta, (sequence, array)):
        inner = meta.subtype
        items = v or []
        if hasattr(inner, "__dataclass_fields__"):
            return [build(inner, i) for i in items]
        return [build_field(inner, i) for i in items]
    if t is str:
        return v or ""
    if t is bool:
        return bool(v)
    base = args[0] if args else t
    if base is float:
        return float(v) if v is not None else 0.0
    return 0 if v is None else int(v)


def valid(samples):
    """The samples with data: a writer's end (dispose, unregister) comes as an InvalidSample."""
    return [s for s in samples if not isinstance(s, InvalidSample)]


def main():
    domain, ns = int(sys.argv[1]), sys.argv[2]
    # "latency": only the latency probe (nothing else competes for the interpreter).
    probe_only = sys.argv[3:] == ["latency"]
    dp = DomainParticipant(domain)
    readers = {} if probe_only else {t: DataReader(dp, Topic(dp, dds_name(ns, t), c), qos=q) for t, (c, q) in READ.items()}
    disc = DataReader(dp, Topic(dp, "ros_discovery_info", ParticipantEntitiesInfo), qos=LATCHED)
    writers = {t: (c, DataWriter(dp, Topic(dp, dds_name(ns, t), c), qos=q)) for t, (c, q) in WRITE.items()}
    # The latency probe: a second reader of setpoint_js whose listener notes each sample's
    # receipt the moment it arrives ([stamp, receipt] pairs, printed in batches).
    arrivals = []

    def on_data(reader):
        now = time.time_ns()
        for s in valid(reader.take(16)):
            arrivals.append([s.header.stamp.sec * 1_000_000_000 + s.header.stamp.nanosec, now])

    probe = DataReader(
        dp, Topic(dp, dds_name(ns, "setpoint_js"), JointState), qos=STREAM, listener=Listener(on_data_available=on_data)
    )
    out = sys.stdout
    last_print = {}
    repeat = None
    next_repeat = 0.0
    print(json.dumps({"ready": True}), file=out, flush=True)
    assert probe is not None
    pending = b""
    while True:
        # Lines are read from the descriptor itself: a buffered readline would keep a
        # second line that arrived with the first out of select's sight.
        r, _, _ = select.select([sys.stdin.fileno()], [], [], 0.002)
        if r:
            chunk = os.read(sys.stdin.fileno(), 65536)
            if not chunk:
                return
            pending += chunk
        while b"\n" in pending:
            line, pending = pending.split(b"\n", 1)
            req = json.loads(line)
            if req.get("quit"):
                return
            if "publish" in req:
                cls, w = writers[req["publish"]]
                w.write(build(cls, req["msg"]))
            if "repeat" in req:
                repeat = None if req["repeat"] is None else (req["repeat"], req["msg"], 1.0 / req.get("hz", 50))
                next_repeat = 0.0
        if repeat is not None and time.monotonic() >= next_repeat:
            cls, w = writers[repeat[0]]
            w.write(build(cls, repeat[1]))
            next_repeat = time.monotonic() + repeat[2]
        now = time.time_ns()
        for topic, reader in readers.items():
            samples = valid(reader.take(16))
            if not samples:
                continue
            if topic not in EVERY and now - last_print.get(topic, 0) < PRINT_PERIOD_NS:
                continue
            last_print[topic] = now
            for s in samples if topic in EVERY else samples[-1:]:
                line = {"topic": topic, "msg": plain(asdict(s)), "recv_ns": now}
                print(json.dumps(line), file=out, flush=True)
        if arrivals:
            batch, arrivals[:] = arrivals[:], []
            print(json.dumps({"topic": "latency", "pairs": batch}), file=out, flush=True)
        for s in valid(disc.take(8)):
            nodes = [[n.node_namespace, n.node_name] for n in s.node_entities_info_seq]
            print(json.dumps({"topic": "ros_discovery_info", "nodes": nodes}), file=out, flush=True)


if __name__ == "__main__":
    main()
