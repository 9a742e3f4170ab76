#!/usr/bin/env bash
# The real-time loop with the ROS 2 node off, publishing at 100 Hz and at 1 kHz, in turn
# (off, 100 Hz, 1 kHz, 1 kHz, 100 Hz, off), with a Cyclone DDS peer subscribed to every
# topic. Everything runs in a network namespace of its own (loopback up, multicast routed
# over it), so no DDS traffic leaves the machine. Needs root (unshare -n), a release build
# and PyPI's cyclonedds.
#
#   cargo build --release && bash scripts/ros2-bench.sh
#
# SECONDS_EACH (default 10) is each run's length; BIN the binary; PEER=latency subscribes
# the peer to setpoint_js only.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ -z "${ROS2_BENCH_NETNS:-}" ]; then
    exec unshare -n env ROS2_BENCH_NETNS=1 bash "$0" "$@"
fi
ip link set lo up
ip link set lo multicast on
ip route add 224.0.0.0/4 dev lo

BIN=${BIN:-target/release/tendon-teleop}
SECONDS_EACH=${SECONDS_EACH:-10}
work=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null || true; rm -rf "$work"' EXIT
(cat config/default.toml; printf '\n[ros2]\nrate_hz = 1000\n') > "$work/ros2-1k.toml"

# The peer reads standard input until it closes: keep it open with a pipe.
sleep 100000 | python3 tests/ros2/peer.py 0 /catheter ${PEER:-} > "$work/peer.out" &
for _ in $(seq 100); do
    grep -q '"ready"' "$work/peer.out" 2>/dev/null && break
    sleep 0.1
done
grep -q '"ready"' "$work/peer.out" || { echo "ros2-bench: the Cyclone DDS peer did not start (pip install cyclonedds==11.0.1)" >&2; exit 1; }

run() {
    local name=$1
    shift
    : > "$work/peer.out"
    "$BIN" bench loop --seconds "$SECONDS_EACH" "$@" 2>/dev/null > "$work/$name.json"
    python3 - "$name" "$work/$name.json" <<'EOF'
import json, sys
name, r = sys.argv[1], json.load(open(sys.argv[2]))
j, c, ros = r["jitter_us"], r["compute_us"], r.get("ros2")
node = f'{ros["node_cpu_percent"]:4.1f} %  dds {ros["dds_cpu_percent"]:4.1f} %  dropped {ros["dropped"]}' if ros else "   -"
print(f'{name:8} cycles {r["cycles"]:6}  overruns {r["overruns"]:3}  jitter p50/p99/p99.9/max '
      f'{j["p50"]:.0f} / {j["p99"]:.0f} / {j["p999"]:.0f} / {j["max"]:.0f} us  compute p50/p99 '
      f'{c["p50"]:.0f} / {c["p99"]:.0f} us  process {r["process_cpu_percent"]:5.1f} %  node {node}')
EOF
}

run off
run ros2-100 --ros2
run ros2-1k --ros2 --config "$work/ros2-1k.toml"
run ros2-1k --ros2 --config "$work/ros2-1k.toml"
run ros2-100 --ros2
run off
