"""Read a tendon-teleop recording with the `mcap` package (PyPI), independently of the
Rust reader, and print one JSON line of what it found, for tests/record/recording.rs.

    python3 tests/record/record_check.py FILE.mcap [--stream]

Without --stream: the indexed reader (summary, schemas, every message in log-time order).
With --stream: the streaming reader from the start, for a file cut short (no summary,
possibly a partial last chunk): every message before the cut, and where reading stopped.
"""
import json
import sys

from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Channel, Message, Schema


def stream(path):
    schemas, channels = {}, {}
    out = {"topics": {}, "cycles": [], "error": None}
    with open(path, "rb") as f:
        try:
            for r in StreamReader(f, skip_magic=False).records:
                if isinstance(r, Schema):
                    schemas[r.id] = r.name
                elif isinstance(r, Channel):
                    channels[r.id] = (r.topic, schemas.get(r.schema_id))
                elif isinstance(r, Message):
                    topic, _ = channels[r.channel_id]
                    out["topics"][topic] = out["topics"].get(topic, 0) + 1
                    if topic == "/telemetry":
                        out["cycles"].append(json.loads(r.data)["cycle"])
        except Exception as e:  # the cut: a partial record or chunk
            out["error"] = f"{type(e).__name__}: {e}"
    out["schemas"] = {t: s for t, s in channels.values()}
    return out


def indexed(path):
    out = {"topics": {}, "cycles": [], "commands": [], "events": [], "can_dirs": {}, "config": None}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        out["schemas"] = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
        out["encodings"] = {c.topic: c.message_encoding for c in summary.channels.values()}
        out["schema_encodings"] = {c.topic: summary.schemas[c.schema_id].encoding for c in summary.channels.values()}
        out["message_count"] = summary.statistics.message_count
        out["chunks"] = len(summary.chunk_indexes)
        out["compression"] = sorted({c.compression for c in summary.chunk_indexes})
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            t = channel.topic
            out["topics"][t] = out["topics"].get(t, 0) + 1
            d = json.loads(message.data)
            if t == "/telemetry":
                out["cycles"].append(d["cycle"])
            elif t == "/command":
                out["commands"].append(d)
            elif t == "/event":
                out["events"].append(d)
            elif t == "/can":
                out["can_dirs"][d["dir"]] = out["can_dirs"].get(d["dir"], 0) + 1
            elif t == "/config" and out["config"] is None:
                out["config"] = d["config"]
    return out


if __name__ == "__main__":
    path = sys.argv[1]
    r = stream(path) if "--stream" in sys.argv[2:] else indexed(path)
    print(json.dumps(r))
