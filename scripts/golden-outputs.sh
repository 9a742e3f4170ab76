#!/usr/bin/env bash
# The outputs of the binary that a refactor must not change, to diff before and after:
#
#   scripts/golden-outputs.sh OLD-BINARY /tmp/g/before
#   scripts/golden-outputs.sh NEW-BINARY /tmp/g/after /tmp/g/before/rec.mcap
#   diff -r -x rec.mcap /tmp/g/before /tmp/g/after && echo identical
#
# Written to OUT: solve (one and two sections), ik and check-config on every shipped design,
# track on the bench catheter, play of a short script recorded to OUT/rec.mcap (its lines
# other than telemetry, and its last telemetry line, settled, without the loop timing: the
# lines between sample the transients on the wall clock, and the sensor samples at its
# own rate on it), and the replay of RECORDING
# (default: OUT/rec.mcap) with the replayed run's CAN frames, commands and telemetry. play
# runs on the wall clock, so two plays never record the same cycles: give the second run
# the first run's recording, so both binaries replay the same file. Each output ends with
# its exit code.
set -u
[ $# -ge 2 ] || { echo "usage: $0 BINARY OUT-DIR [RECORDING.mcap]" >&2; exit 2; }
bin=$(realpath "$1"); out=$(realpath -m "$2"); rec=${3:+$(realpath "$3")}
mkdir -p "$out"
cd "$(dirname "$0")/.."
inputs=$(mktemp -d); trap 'rm -rf "$inputs"' EXIT
printf '{"kappa": 40.0, "eps": 0.05}\n{"kappa": 80.0}\n{"kappa": -30, "eps": 0.1}\n{"kappa": 1e9}\n{"kappa": "x"}\n' > "$inputs/cmds.jsonl"
printf '{"kappa": [20.0, 10.0]}\n{"kappa": [60.0, -30.0], "eps": 0.02}\n' > "$inputs/cmds2.jsonl"
printf '{"tip": [0.01, 0.0, 0.05]}\n{"tip": [0.02, 0.01, 0.04]}\n{"tip": [0.5, 0, 0]}\n' > "$inputs/tips.jsonl"
printf '{"t": 0.0, "kappa": 20.0}\n{"t": 0.3, "kappa": 40.0, "eps": 0.05}\n{"t": 0.6, "kappa": -10.0}\n' > "$inputs/play.jsonl"
for c in config/*.toml; do
  n=$(basename "$c" .toml)
  "$bin" solve --config "$c" < "$inputs/cmds.jsonl" > "$out/solve-$n.out" 2>&1; echo "rc $?" >> "$out/solve-$n.out"
  "$bin" solve --config "$c" < "$inputs/cmds2.jsonl" > "$out/solve2-$n.out" 2>&1; echo "rc $?" >> "$out/solve2-$n.out"
  "$bin" ik --config "$c" < "$inputs/tips.jsonl" > "$out/ik-$n.out" 2>&1; echo "rc $?" >> "$out/ik-$n.out"
  "$bin" check-config "$c" > "$out/check-$n.out" 2>&1; echo "rc $?" >> "$out/check-$n.out"
done
"$bin" track --config config/catheter-bench.toml config/track-six-poses.jsonl > "$out/track.out" 2>&1; echo "rc $?" >> "$out/track.out"
rm -f "$out/rec.mcap"
"$bin" play --config config/default.toml --record "$out/rec.mcap" --seconds 1.5 "$inputs/play.jsonl" > "$inputs/play.raw" 2>&1
echo "rc $?" >> "$inputs/play.raw"
python3 - "$inputs/play.raw" "$out/play.out" <<'PY'
import json, sys
out, last = open(sys.argv[2], "w"), None
for line in open(sys.argv[1]):
    try:
        d = json.loads(line)
    except ValueError:
        out.write(line)
        continue
    for k in ("loop", "t", "seq", "sensor"):
        d.pop(k, None)
    if d.get("type") == "telemetry":
        last = d
    else:
        out.write(json.dumps(d, sort_keys=True) + "\n")
out.write(json.dumps(last, sort_keys=True) + "\n")
PY
"$bin" replay --config config/default.toml "${rec:-$out/rec.mcap}" > "$out/replay.out" 2>&1; echo "rc $?" >> "$out/replay.out"
# The replayed run's CAN frames, commands and telemetry (simulated time: deterministic); its
# config and event channels carry the wall clock and the file name, so they are left out.
rm -rf "$out/replayed.mcap" "$out/replayed"
"$bin" replay --config config/default.toml "${rec:-$out/rec.mcap}" --out "$out/replayed.mcap" > /dev/null 2>&1
"$bin" export "$out/replayed.mcap" --out "$out/replayed" > /dev/null 2>&1; echo "rc $?" >> "$out/replay.out"
rm -f "$out/replayed.mcap" "$out/replayed/config.csv" "$out/replayed/event.csv"
