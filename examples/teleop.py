"""The WebSocket client that trajectory.py and recording.py share (not run by itself).

It connects to `ws://HOST:PORT/ws`, reads the server's hello, authenticates with the
operator token and takes the operator lease, then keeps reading in the background: the
latest telemetry is at hand, and any error, a lost lease or a closed connection is raised
at the next send. Every wait has a timeout. A `Failure` carries the one-line message and
the exit code: 2 for the user's mistake (no token, a wrong token), 1 for everything else.
"""
import argparse
import asyncio
import contextlib
import json
import os
import sys
import time

try:
    from websockets.asyncio.client import connect
    from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidStatus
except ImportError:
    sys.exit("needs the websockets package: pip install -r examples/requirements.txt")

TOKEN_ENV = "TENDON_TELEOP_TOKEN"


class Failure(Exception):
    """A one-line reason to stop, and the exit code."""

    def __init__(self, message, code=1):
        super().__init__(message)
        self.code = code


def arguments(description):
    """The arguments every client takes: where the server is, the token, the timeout."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--host", default="127.0.0.1", help="server address (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="server port (default 8080)")
    p.add_argument("--token", default=os.environ.get(TOKEN_ENV),
                   help=f"operator token (default: ${TOKEN_ENV}, the variable serve reads; "
                        "prefer it: a command line is visible to every user)")
    p.add_argument("--timeout", type=float, default=5.0,
                   help="seconds to wait for any answer of the server (default 5)")
    return p


def token_of(args):
    if not args.token:
        raise Failure(f"no operator token: set {TOKEN_ENV} (as for serve) or pass --token", 2)
    return args.token


class Session:
    """One WebSocket connection that has taken the operator lease."""

    def __init__(self, ws, hello, timeout):
        self.ws, self.hello, self.timeout = ws, hello, timeout
        self.latest = None             # the latest telemetry message
        self.problem = None            # the first error, lost lease or close, as a Failure
        self.lease_lost = False
        self.reader = asyncio.create_task(self._read())

    async def _read(self):
        try:
            async for raw in self.ws:
                m = json.loads(raw)
                if m.get("type") == "telemetry":
                    self.latest = m
                elif self.problem is None and m.get("type") in ("error", "lease_lost"):
                    self.lease_lost = m["type"] == "lease_lost"
                    self.problem = Failure(f"server: {m.get('code', m['type'])}: {m.get('message', '')}")
        except ConnectionClosed:
            pass
        except ValueError:
            self.problem = self.problem or Failure("the server sent a message that is not JSON")
        if self.problem is None:
            self.problem = Failure("the server closed the connection")

    async def send(self, message):
        if self.problem is not None:
            raise self.problem
        await asyncio.wait_for(self.ws.send(json.dumps(message)), self.timeout)

    def q(self, kappa, eps=None):
        """A command's q for this design: the same curvature in every section of a design
        of several, bending in x on a spatial one; eps left out is the server's default."""
        one = {"kappa": [kappa, 0.0] if self.hello.get("spatial") else kappa}
        if eps is not None:
            one["eps"] = eps
        q_des = (self.latest or {}).get("q_des", {})
        if "sections" in q_des:
            return {"sections": [dict(one) for _ in q_des["sections"]]}
        return one

    async def close(self):
        """Leave holding: a stop (unless the lease is gone), then close the connection."""
        if not self.lease_lost:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self.ws.send('{"type": "stop"}'), 1.0)
        await self.ws.close()
        self.reader.cancel()

    async def telemetry(self, accept=lambda m: True):
        """The next telemetry message that `accept` takes, within the timeout."""
        seen, end = self.latest, time.monotonic() + self.timeout
        while time.monotonic() < end:
            await asyncio.sleep(0.005)
            if self.problem is not None:
                raise self.problem
            if self.latest is not seen and accept(self.latest):
                return self.latest
            seen = self.latest
        raise Failure(f"no telemetry as expected within {self.timeout:g} s")


async def _answer(ws, timeout, kinds):
    """The next message of one of `kinds` (telemetry skipped), within the timeout."""
    while True:
        m = json.loads(await asyncio.wait_for(ws.recv(), timeout))
        if m.get("type") in kinds:
            return m


async def operator(args, take_over=False):
    """Connect, authenticate and take the lease; the caller ends with `session.close()`."""
    url = f"ws://{args.host}:{args.port}/ws"
    token = token_of(args)
    try:
        # proxy=None: the server is on the lab's network, never behind a web proxy.
        ws = await connect(url, open_timeout=args.timeout, close_timeout=args.timeout, proxy=None)
    except (asyncio.TimeoutError, TimeoutError):  # before OSError, of which it is one
        raise Failure(f"cannot reach {url}: no answer within {args.timeout:g} s") from None
    except InvalidStatus as e:
        raise Failure(f"{url} refused the WebSocket: HTTP {e.response.status_code}") from None
    except (OSError, InvalidHandshake) as e:
        raise Failure(f"cannot reach {url}: {e} (is `tendon-teleop serve` running there?)") from None
    try:
        hello = await _answer(ws, args.timeout, ("hello",))
        await ws.send(json.dumps({"type": "auth", "token": token, "take_over": take_over}))
        m = await _answer(ws, args.timeout, ("auth", "error"))
        if m["type"] == "auth" and m.get("ok") and m.get("role") == "operator":
            return Session(ws, hello, args.timeout)
        if m["type"] == "auth":  # refused: the reason follows as an error
            m = await _answer(ws, args.timeout, ("error",))
        code = m.get("code")
        if code == "bad_token":
            raise Failure(f"wrong token: the server refused it ({TOKEN_ENV} must be the one serve has)", 2)
        if code == "lease_held":
            raise Failure("another operator holds the lease (--take-over takes it from them)")
        raise Failure(f"authentication refused: {code}: {m.get('message', '')}")
    except (asyncio.TimeoutError, TimeoutError):
        await ws.close()
        raise Failure(f"{url} did not answer within {args.timeout:g} s") from None
    except ConnectionClosed as e:
        raise Failure(f"{url} closed the connection: {e}") from None
    except Failure:
        await ws.close()
        raise


def run(main, prog):
    """Run `main()`; a Failure is one line on stderr and its exit code, Ctrl-C 130."""
    try:
        main()
    except Failure as f:
        print(f"{prog}: error: {f}", file=sys.stderr)
        sys.exit(f.code)
    except KeyboardInterrupt:
        sys.exit(130)
