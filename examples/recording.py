"""Record a short command sequence to an MCAP file on the server, over the REST API.

    TENDON_TELEOP_TOKEN=... python3 examples/recording.py --port 8080

Starts a recording (POST /api/recording, Bearer token) under a file name in the server's
recordings directory (`server.recordings_dir`), takes the operator lease over the WebSocket,
sends a few curvature steps (0, +K, -K, 0 1/m, half a second each at 50 commands a second),
a stop, stops the recording and prints the file and size the server reports. When the file
is on this machine and the `mcap` package is installed (pip install mcap), it reads it back
and prints the messages per channel. Exit 2 for no or a wrong token or a malformed file
name, 1 for the rest (server not reachable, a name that exists, a recording running).
"""
import asyncio
import json
import os
import time
import urllib.error
import urllib.request

import teleop

PROG = "recording.py"


def rest(args, body=None):
    """GET (body None) or POST /api/recording; the answer's JSON, or a Failure."""
    url = f"http://{args.host}:{args.port}/api/recording"
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method="GET" if body is None else "POST")
    req.add_header("Authorization", f"Bearer {teleop.token_of(args)}")
    req.add_header("Content-Type", "application/json")
    opener = urllib.request.build_opener(urllib.request.ProxyHandler({}))  # never a web proxy
    try:
        with opener.open(req, timeout=args.timeout) as r:
            return json.loads(r.read())
    except urllib.error.HTTPError as e:
        try:
            answer = json.loads(e.read())
        except ValueError:
            answer = {}
        if e.code == 500 and answer.get("state") == "failed":
            raise teleop.Failure(f"the recording failed: {answer.get('error')}") from None
        reason = answer.get("error") or e.reason
        if e.code == 401:
            raise teleop.Failure(f"wrong token: {reason}", 2) from None
        raise teleop.Failure(f"{url}: HTTP {e.code}: {reason}", 2 if e.code == 400 else 1) from None
    except (urllib.error.URLError, OSError) as e:
        why = getattr(e, "reason", e)
        raise teleop.Failure(f"cannot reach {url}: {why} (is `tendon-teleop serve` running there?)") from None


def settle(args, answer, pending, want):
    """Poll while the state is `pending` (the disk is slow), at most the timeout."""
    end = time.monotonic() + args.timeout
    while answer["state"] == pending and time.monotonic() < end:
        time.sleep(0.1)
        answer = rest(args)
    if answer["state"] != want:
        raise teleop.Failure(f"the recording is {answer['state']}, not {want}: {answer.get('error')}")
    return answer


async def steps(args):
    session = await teleop.operator(args, take_over=args.take_over)
    try:
        await session.telemetry()  # the design's shape of q, for session.q
        seq = 0
        for kappa in (0.0, args.kappa, -args.kappa, 0.0):
            for _ in range(25):
                seq += 1
                await session.send({"type": "command", **session.q(kappa), "seq": seq})
                await asyncio.sleep(0.02)
            m = await session.telemetry()
            print(f"kappa {kappa:+6.1f} 1/m: state {m['state']}, tensions [N] "
                  + " ".join(f"{x:.2f}" for x in m["tensions"]))
        await session.send({"type": "stop"})
        await session.telemetry(lambda m: m["state"] != "running")
        return seq
    finally:  # also on Ctrl-C or a failure: a stop, then close
        await session.close()


def read_back(path):
    try:
        from mcap.reader import make_reader
    except ImportError:
        print("(pip install mcap to read the file back here)")
        return
    if not os.path.isfile(path):
        print(f"({path} is not on this machine: not read back)")
        return
    counts = {}
    with open(path, "rb") as f:
        for _schema, channel, _message in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    for topic in sorted(counts):
        print(f"  {topic}: {counts[topic]} messages")


def main(args):
    teleop.token_of(args)
    name = args.name or time.strftime("example-%Y%m%d-%H%M%S.mcap")
    started = settle(args, rest(args, {"action": "start", "path": name}), "starting", "recording")
    print(f"recording to {started['path']}")
    try:
        sent = asyncio.run(steps(args))
    except BaseException:  # the commands failed: stop the recording, report the first failure
        try:
            rest(args, {"action": "stop"})
        except teleop.Failure:
            pass
        raise
    stopped = settle(args, rest(args, {"action": "stop"}), "stopping", "off")
    print(f"sent {sent} commands and a stop")
    print(f"recorded {stopped['path']}: {stopped['bytes']} bytes, {stopped['messages']} messages, "
          f"{stopped['seconds']:.2f} s, {stopped['dropped']} dropped")
    read_back(stopped["path"])


if __name__ == "__main__":
    p = teleop.arguments(__doc__.splitlines()[0])
    p.add_argument("--name", help="file name in the server's recordings directory, ending in .mcap "
                                  "(default example-YYYYMMDD-HHMMSS.mcap); an existing one is refused")
    p.add_argument("--kappa", type=float, default=30.0, help="step size K [1/m] (default 30)")
    p.add_argument("--take-over", action="store_true", help="take the lease from another operator")
    a = p.parse_args()
    teleop.run(lambda: main(a), PROG)
