#!/usr/bin/env bash
# Compare two builds of tendon-teleop with `bench --quick`, run in turn (old, new, new,
# old) for ROUNDS rounds, so that both see the same machine: per design, the minimax
# resolver and the control step, the least and the median of each build's per-run
# medians and their ratios (new / old). On a shared machine one run of each is not
# enough: a run can be 30 % slower than the next for no reason in the code.
#
#   git worktree add /tmp/old REV && (cd /tmp/old && cargo build --release)
#   cargo build --release
#   bash scripts/bench-compare.sh /tmp/old/target/release/tendon-teleop target/release/tendon-teleop 20
#
# Usage: bench-compare.sh OLD_BINARY NEW_BINARY [ROUNDS]   (ROUNDS: default 20)
set -euo pipefail

if [[ $# -lt 2 ]]; then
    echo "usage: $0 OLD_BINARY NEW_BINARY [ROUNDS]" >&2
    exit 2
fi
old=$1 new=$2 rounds=${3:-20}
for b in "$old" "$new"; do
    [[ -x $b ]] || { echo "$0: $b is not an executable" >&2; exit 2; }
done
[[ $rounds =~ ^[1-9][0-9]*$ ]] || { echo "$0: ROUNDS must be a positive whole number, got $rounds" >&2; exit 2; }

out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
for i in $(seq "$rounds"); do
    "$old" bench --quick > "$out/old-$i-a.json"
    "$new" bench --quick > "$out/new-$i-a.json"
    "$new" bench --quick > "$out/new-$i-b.json"
    "$old" bench --quick > "$out/old-$i-b.json"
done

python3 - "$out" <<'PY'
import collections, glob, json, os, statistics, sys
runs = collections.defaultdict(list)
for path in glob.glob(os.path.join(sys.argv[1], "*.json")):
    build = os.path.basename(path).split("-")[0]
    for d in json.load(open(path))["designs"]:
        mm = d["resolvers"].get("minimax", {}).get("median_ns")
        if mm is not None:
            runs[(d["design"], "minimax", build)].append(mm)
        runs[(d["design"], "control step", build)].append(d["control_step"]["median_ns"])
print(f"{'design':32s} {'what':12s} {'least old':>10s} {'new':>8s} {'ratio':>6s}   {'median old':>10s} {'new':>8s} {'ratio':>6s}")
for design, what in sorted({(a, b) for a, b, _ in runs}):
    o, n = runs.get((design, what, "old")), runs.get((design, what, "new"))
    if not o or not n:
        continue  # a design only one build has
    lo, ln = min(o), min(n)
    mo, mn = statistics.median(o), statistics.median(n)
    print(f"{design:32s} {what:12s} {lo:8.1f}ns {ln:6.1f}ns {ln / lo:6.3f}   {mo:8.1f}ns {mn:6.1f}ns {mn / mo:6.3f}")
PY
