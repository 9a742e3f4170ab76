#!/usr/bin/env bash
# Run the Python examples of examples/ against a fresh server and check them:
#
#   scripts/run-examples.sh BINARY        # e.g. target/release/tendon-teleop
#
# Starts `BINARY serve` on a free loopback port with a generated operator token
# (TENDON_TELEOP_TOKEN) and a temporary recordings directory (a copy of
# config/default.toml with server.recordings_dir replaced), waits for /healthz, then runs
# trajectory.py, recording.py and fit_fig6.py (also writing its sample data again, which must
# be examples/fig6-sample.csv byte for byte), and trajectory.py with a wrong token and
# against a port nobody serves. Each must give its exit code and a key line of its output.
# Installs examples/requirements.txt (pip, quietly) when websockets is missing. Stops the
# server and removes the temporary directory at the end; exit 1 on any failure.
set -euo pipefail
[ $# -eq 1 ] || { echo "usage: $0 BINARY" >&2; exit 2; }
bin=$(realpath "$1")
[ -x "$bin" ] || { echo "run-examples.sh: $1 is not an executable" >&2; exit 2; }
cd "$(dirname "$0")/.."

if ! python3 -c 'import websockets.asyncio.client' 2>/dev/null; then
  echo "== pip install -r examples/requirements.txt"
  python3 -m pip install --quiet --disable-pip-version-check -r examples/requirements.txt
fi

tmp=$(mktemp -d)
server=
cleanup() {
  if [ -n "$server" ] && kill -0 "$server" 2>/dev/null; then
    kill -TERM "$server" 2>/dev/null || true
    for _ in $(seq 50); do kill -0 "$server" 2>/dev/null || break; sleep 0.1; done
    kill -KILL "$server" 2>/dev/null || true
    wait "$server" 2>/dev/null || true
  fi
  rm -rf "$tmp"
}
trap cleanup EXIT

free_port() {
  python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}
port=$(free_port)
idle_port=$(free_port)
TENDON_TELEOP_TOKEN=examples-$(python3 -c 'import secrets; print(secrets.token_hex(12))')
export TENDON_TELEOP_TOKEN

sed "s|^recordings_dir = \"recordings\"|recordings_dir = \"$tmp/recordings\"|" config/default.toml > "$tmp/config.toml"
grep -q "^recordings_dir = \"$tmp/recordings\"" "$tmp/config.toml" \
  || { echo "run-examples.sh: no recordings_dir line to replace in config/default.toml" >&2; exit 1; }

echo "== $bin serve --bind 127.0.0.1:$port (log: $tmp/server.log)"
"$bin" serve --config "$tmp/config.toml" --bind "127.0.0.1:$port" > "$tmp/server.log" 2>&1 &
server=$!
if ! python3 - "$port" "$server" <<'PY'
import os, sys, time, urllib.request
port, pid = sys.argv[1], int(sys.argv[2])
opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))
end = time.monotonic() + 20
while time.monotonic() < end:
    try:
        os.kill(pid, 0)
    except OSError:
        sys.exit("the server exited")
    try:
        with opener.open(f"http://127.0.0.1:{port}/healthz", timeout=1) as r:
            if r.status == 200:
                sys.exit(0)
    except OSError:
        time.sleep(0.2)
sys.exit("no /healthz within 20 s")
PY
then
  echo "run-examples.sh: the server did not come up; its log:" >&2
  cat "$tmp/server.log" >&2
  exit 1
fi

failures=0
# expect NAME CODE PATTERN -- COMMAND...: run COMMAND (at most 60 s), show its output, and
# check its exit code and that a line of its output (stdout and stderr) matches PATTERN.
expect() {
  local name=$1 code=$2 pattern=$3 rc=0
  shift 4
  echo "== $name: $*"
  timeout 60 "$@" > "$tmp/out" 2>&1 || rc=$?
  sed 's/^/   | /' "$tmp/out"
  if [ "$rc" != "$code" ]; then
    echo "FAIL $name: exit $rc, expected $code"; failures=$((failures + 1))
  elif ! grep -Eq -- "$pattern" "$tmp/out"; then
    echo "FAIL $name: no line matches /$pattern/"; failures=$((failures + 1))
  else
    echo "ok   $name"
  fi
}

ex=examples
expect trajectory 0 '^stopped: state (holding|stopped)' -- python3 $ex/trajectory.py --port "$port"
expect recording 0 '^recorded .+\.mcap: [0-9]+ bytes' -- python3 $ex/recording.py --port "$port" --name examples.mcap
file=$tmp/recordings/examples.mcap
if [ -s "$file" ] && grep -q "^recorded $file: $(stat -c %s "$file") bytes" "$tmp/out"; then
  echo "ok   recording: $file exists with the size reported"
else
  echo "FAIL recording: $file missing or not of the size reported"; failures=$((failures + 1))
fi
expect fit_fig6 0 '^Ka = 22[0-9]{2}\.[0-9] N' -- python3 $ex/fit_fig6.py --binary "$bin"
expect fit_fig6-write 0 '^Kb = .* = 4[0-9]{2}\.[0-9] N mm\^2' -- python3 $ex/fit_fig6.py --binary "$bin" --write-sample "$tmp/fig6.csv"
if cmp -s "$tmp/fig6.csv" $ex/fig6-sample.csv; then
  echo "ok   fit_fig6-write: writes examples/fig6-sample.csv as shipped"
else
  echo "FAIL fit_fig6-write: --write-sample differs from examples/fig6-sample.csv"; failures=$((failures + 1))
fi
expect wrong-token 2 'error: wrong token' -- env TENDON_TELEOP_TOKEN=not-the-servers-token python3 $ex/trajectory.py --port "$port"
expect unreachable 1 'error: cannot reach ws://127\.0\.0\.1:'"$idle_port" -- python3 $ex/trajectory.py --port "$idle_port"

if ! kill -0 "$server" 2>/dev/null; then
  echo "FAIL the server exited during the examples; its log:"; cat "$tmp/server.log"; failures=$((failures + 1))
fi
if [ "$failures" -ne 0 ]; then
  echo "run-examples.sh: $failures check(s) failed"
  exit 1
fi
echo "run-examples.sh: every example passed"
