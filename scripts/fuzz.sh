#!/usr/bin/env bash
# Fuzz what crosses a trust boundary: every target of fuzz/ (cargo-fuzz, libFuzzer) for
# FUZZ_SECONDS seconds each (default 30), from the seeds of scripts/fuzz-seeds.sh. Fails
# when any target crashes (a panic, a failed assertion, a timeout or running out of
# memory), naming the target; the input that did it is left in fuzz/artifacts/<target>/
# (reproduce: cargo +nightly fuzz run <target> fuzz/artifacts/<target>/<file>).
# FUZZ_TARGETS="wire ik" runs only those, FUZZ_SKIP="replay" all but those. Each target prints one summary line:
#   fuzz <target>: <executions> executions in <s> s, corpus <n> inputs, <findings> findings
# (<findings>: the files in fuzz/artifacts/<target>/, earlier runs' included).
# Needs cargo-fuzz (installed when missing) and, for AddressSanitizer, the nightly toolchain.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TERM_COLOR=never
secs=${FUZZ_SECONDS:-30}
all="wire config_toml config_json replay identify_csv can_frames ik sdo eds"
targets=${FUZZ_TARGETS:-$all}
# FUZZ_SKIP="replay": targets left out, each said (a target with an open finding, see the
# the book's fuzzing chapter, docs/src/fuzzing.md), so that the others still gate.
for t in ${FUZZ_SKIP:-}; do
  targets=$(echo " $targets " | sed "s/ $t / /")
  echo "fuzz $t: SKIPPED (FUZZ_SKIP)"
done

# AddressSanitizer needs the nightly toolchain; where it is missing and cannot be
# installed, the targets run on stable without a sanitizer (-s none), which still finds
# every panic, failed assertion, timeout and memory blow-up, and says so.
toolchain=+nightly
sanitizer=()
if ! rustup run nightly rustc --version >/dev/null 2>&1; then
  echo "== the nightly toolchain (for AddressSanitizer)"
  if ! rustup toolchain install nightly --profile minimal; then
    echo "fuzz: no nightly toolchain here: fuzzing on stable without AddressSanitizer (-s none)"
    toolchain=+stable
    sanitizer=(-s none)
  fi
fi
if ! cargo fuzz --version >/dev/null 2>&1; then
  echo "== cargo-fuzz"
  cargo install cargo-fuzz --locked
fi

bash scripts/fuzz-seeds.sh
echo "== cargo $toolchain fuzz build ${sanitizer[*]} ($targets)"
for t in $targets; do
  cargo "$toolchain" fuzz build "${sanitizer[@]}" "$t"
done

failed=()
for t in $targets; do
  echo "== fuzz $t for $secs s"
  log=$(mktemp)
  mkdir -p "fuzz/corpus/$t" "fuzz/artifacts/$t"
  # -timeout: one input taking 10 s is a finding; -rss_limit_mb: so is 2 GiB of memory.
  if cargo "$toolchain" fuzz run "${sanitizer[@]}" "$t" -- -max_total_time="$secs" -timeout=10 -rss_limit_mb=2048 \
      -print_final_stats=1 >"$log" 2>&1; then
    status=0
  else
    status=$?
  fi
  runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  took=$(sed -n 's/^Done [0-9]* runs in \([0-9]*\) second.*/\1/p' "$log" | tail -1)
  corpus=$(find "fuzz/corpus/$t" -type f | wc -l)
  findings=$(find "fuzz/artifacts/$t" -type f | wc -l)
  if [ "$status" = 0 ]; then
    echo "fuzz $t: ${runs:-?} executions in ${took:-$secs} s, corpus $corpus inputs, $findings findings"
  else
    echo "fuzz $t: crashed after ${runs:-?} executions, corpus $corpus inputs, $findings findings"
    echo "fuzz $t FAILED (exit $status): what failed, then the end of its log:"
    grep -a -m1 -A3 "panicked at\|ERROR: AddressSanitizer\|ERROR: libFuzzer" "$log" || true
    tail -n 40 "$log"
    failed+=("$t")
  fi
  rm -f "$log"
done

if [ ${#failed[@]} -gt 0 ]; then
  echo "fuzzing found crashes in: ${failed[*]} (inputs in fuzz/artifacts/)"
  exit 1
fi
echo "fuzzing: every target ran $secs s without a crash"
