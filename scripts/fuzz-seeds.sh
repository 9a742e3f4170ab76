#!/usr/bin/env bash
# Seed the fuzz corpora (fuzz/corpus/<target>/) from the repository's own data: the
# shipped configurations, the track script, the identify test's synthetic data set, tip
# targets on each shipped design, CAN frames of a start-up, and a short recording made by
# `play --record` when a tendon-teleop binary is built. The seeds written here are named
# data-* and stay out of git; the few hand-written ones committed beside them are seed-*.
# Idempotent; called by scripts/fuzz.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
c=fuzz/corpus
mkdir -p $c/wire $c/config_toml $c/config_json $c/replay $c/identify_csv $c/can_frames $c/ik $c/sdo $c/eds

# The configuration file: every shipped design.
for f in config/*.toml; do cp "$f" "$c/config_toml/data-$(basename "$f")"; done
# The drives' EDS: the shipped one and the test fixtures.
for f in config/eds/*.eds tests/data/eds/*.eds; do cp "$f" "$c/eds/data-$(basename "$f")"; done

python3 - "$c" <<'PY'
import json, math, pathlib, random, struct, sys, tomllib
c = pathlib.Path(sys.argv[1])

def put(target, name, data):
    p = c / target / f"data-{name}"
    p.write_bytes(data if isinstance(data, bytes) else data.encode())

# WebSocket messages and solve/play lines: the track script's lines, on each design
# (the first byte picks the design: 0 planar, 1 spatial, 2 two sections).
lines = [l for l in pathlib.Path("config/track-six-poses.jsonl").read_text().splitlines() if l.startswith("{")]
for i, l in enumerate(lines):
    for d in range(3):
        put("wire", f"track-{i}-{d}", bytes([d]) + l.encode())

# The configuration's JSON: each shipped TOML as JSON (PUT takes every key GET returns;
# the committed seed-*.json are whole documents, these reach the missing-key checks).
for f in sorted(pathlib.Path("config").glob("*.toml")):
    put("config_json", f.stem + ".json", json.dumps(tomllib.loads(f.read_text())))

# identify: the synthetic data set of tests/cli/identify.rs (40 points per direction on known
# lines, with pseudo-noise), columns in another order than identify writes them.
rng = random.Random(7)
rows = ["eps,kappa,moment_arm,tension,direction"]
for _ in range(40):
    for d, ka, ba, kb, bb in [("flex", 2500.0, 0.3, 4.9e-4, 1e-4), ("extend", 2080.0, -0.4, 4.3e-4, -2e-4)]:
        eps, kappa = 0.005 + 0.05 * rng.random(), 5.0 + 55.0 * rng.random()
        t = ka * eps + ba + rng.random() - 0.5
        m = kb * kappa + bb + 4e-4 * (rng.random() - 0.5)
        rows.append(f"{eps},{kappa},{m / t},{t},{d}")
put("identify_csv", "synthetic.csv", "\n".join(rows) + "\n")

# The inverse kinematics: design byte, the start q (m values), the target [x, y, z], as
# little-endian f64: straight starts to reachable, far and behind-the-base targets.
dims = [2, 3, 6]
targets = [(0.0, 0.0, 0.05), (0.01, 0.0, 0.045), (0.0, 0.02, 0.04), (0.0, 0.0, 0.2), (0.03, 0.0, -0.01), (0.0, 0.0, 0.0)]
for d, m in enumerate(dims):
    for i, t in enumerate(targets):
        start = [0.0] * m
        put("ik", f"{d}-{i}", bytes([d]) + struct.pack(f"<{m + 3}d", *start, *t))

# CAN: a start-up's frames of node 1 (NMT, SDO, controlword, SYNC, RPDO1, TPDO1,
# heartbeat), 11 bytes each: id (LE, top bit remote), length, 8 data bytes.
def frame(cid, data, rtr=False):
    return struct.pack("<HB", cid | (0x8000 if rtr else 0), len(data)) + bytes(data).ljust(8, b"\0")
frames = [
    frame(0x000, [0x01, 0x01]), frame(0x601, [0x2F, 0x60, 0x60, 0x00, 0x08, 0, 0, 0]),
    frame(0x581, [0x60, 0x60, 0x60, 0x00, 0, 0, 0, 0]), frame(0x701, [0x05]),
    frame(0x201, [0x0F, 0x00, 0xE8, 0x03, 0x00, 0x00]), frame(0x080, []),
    frame(0x181, [0x37, 0x02, 0xE8, 0x03, 0x00, 0x00]), frame(0x081, [0x10, 0x82, 0, 0, 0, 0, 0, 0]),
    frame(0x701, [], rtr=True),
]
put("can_frames", "startup.bin", b"".join(frames))

# SDO: a selector byte, then a drive's answers on 0x581: a boot-up, an expedited upload,
# a segmented upload of "tendon" (initiate, two segments), download acks, an abort.
answers = [
    frame(0x701, [0x00]), frame(0x581, [0x43, 0x00, 0x10, 0x00, 0x92, 0x01, 0x02, 0x00]),
    frame(0x581, [0x41, 0x08, 0x10, 0x00, 0x09, 0, 0, 0]), frame(0x581, [0x00, 0x74, 0x65, 0x6E, 0x64, 0x6F, 0x6E, 0x20]),
    frame(0x581, [0x1B, 0x61, 0x62, 0, 0, 0, 0, 0]), frame(0x581, [0x60, 0x00, 0x14, 0x01, 0, 0, 0, 0]),
    frame(0x581, [0x80, 0xC2, 0x60, 0x01, 0x00, 0x00, 0x02, 0x06]),
]
put("sdo", "upload.bin", bytes([0]) + b"".join(answers))
put("sdo", "download.bin", bytes([9]) + b"".join(answers))
PY

# replay: a short recording of the track script on the catheter, when a binary is built.
bin=""
for b in target/release/tendon-teleop target/debug/tendon-teleop; do
  if [ -x "$b" ]; then bin=$b; break; fi
done
if [ -n "$bin" ]; then
  if [ ! -s "$c/replay/data-track.mcap" ]; then
    printf '{"t": 0, "kappa": [20, 0]}\n{"t": 0.005, "kappa": [40, 10]}\n' >"$c/replay/.script.jsonl"
    "$bin" play --config config/catheter.toml --can virtual --seconds 0.05 --record "$c/replay/data-track.mcap" \
      "$c/replay/.script.jsonl" >/dev/null ||
      echo "fuzz-seeds: play --record failed: the replay corpus starts empty"
    rm -f "$c/replay/.script.jsonl"
  fi
else
  echo "fuzz-seeds: no tendon-teleop binary built: the replay corpus starts empty"
fi
echo "fuzz-seeds: $(find $c -type f | wc -l) seeds in $c"
