#!/usr/bin/env bash
# The outputs of a binary that must not change in a refactor (solve, solve with two sections, ik and check-config on every shipped design, track, a play recording and its replay): $1 the binary, $2 the directory for them. play itself is sampled on the wall clock, so its lines are kept without loop timing and the comparison is the replay of one recording (rec-before.mcap) by both binaries.
set -u
bin=$1; out=$2; mkdir -p $out; cd /work/main
printf '{"kappa": 40.0, "eps": 0.05}\n{"kappa": 80.0}\n{"kappa": -30, "eps": 0.1}\n{"kappa": 1e9}\n{"kappa": "x"}\n' > /tmp/golden/cmds.jsonl
printf '{"kappa": [20.0, 10.0]}\n{"kappa": [60.0, -30.0], "eps": 0.02}\n' > /tmp/golden/cmds2.jsonl
printf '{"tip": [0.01, 0.0, 0.05]}\n{"tip": [0.02, 0.01, 0.04]}\n{"tip": [0.5, 0, 0]}\n' > /tmp/golden/tips.jsonl
printf '{"t": 0.0, "kappa": 20.0}\n{"t": 0.3, "kappa": 40.0, "eps": 0.05}\n{"t": 0.6, "kappa": -10.0}\n' > /tmp/golden/play.jsonl
for c in config/*.toml; do
  n=$(basename $c .toml)
  for r in minimax min_norm; do :; done
  $bin solve --config $c < /tmp/golden/cmds.jsonl > $out/solve-$n.out 2>&1; echo "rc $?" >> $out/solve-$n.out
  $bin solve --config $c < /tmp/golden/cmds2.jsonl > $out/solve2-$n.out 2>&1; echo "rc $?" >> $out/solve2-$n.out
  $bin ik --config $c < /tmp/golden/tips.jsonl > $out/ik-$n.out 2>&1; echo "rc $?" >> $out/ik-$n.out
  $bin check-config $c > $out/check-$n.out 2>&1; echo "rc $?" >> $out/check-$n.out
done
$bin track --config config/catheter-bench.toml config/track-six-poses.jsonl > $out/track.out 2>&1; echo "rc $?" >> $out/track.out
rm -f /tmp/golden/rec-$(basename $out).mcap
$bin play --config config/default.toml --record /tmp/golden/rec-$(basename $out).mcap --seconds 1.5 /tmp/golden/play.jsonl > /tmp/golden/play-$(basename $out).raw 2>&1
# play's telemetry lines carry loop timing: compare without it
python3 - /tmp/golden/play-$(basename $out).raw $out/play.out <<'PY'
import json,sys
out=open(sys.argv[2],'w')
for l in open(sys.argv[1]):
    try: d=json.loads(l)
    except Exception: out.write(l); continue
    for k in ('loop','t','seq'):
        d.pop(k,None)
    out.write(json.dumps(d,sort_keys=True)+'\n')
PY
$bin replay --config config/default.toml /tmp/golden/rec-before.mcap > $out/replay.out 2>&1; echo "rc $?" >> $out/replay.out
