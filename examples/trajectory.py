"""Drive the catheter through a smooth curvature trajectory over the WebSocket.

    TENDON_TELEOP_TOKEN=... python3 examples/trajectory.py --port 8080

Connects to ws://HOST:PORT/ws, authenticates with the operator token (taking the lease),
sends a sine in curvature, kappa(t) = A sin(2 pi f t), at RATE commands a second, each with
its sequence number `seq`, prints a telemetry line every half second (state, q, tensions),
then sends a stop, waits until the controller holds, and exits 0. It stops the controller
on Ctrl-C too. Errors are one line on stderr: exit 2 for no or a wrong token, 1 for the rest
(server not reachable, lease held by another operator, an error from the server, a fault).
A design of several sections gets the same curvature in every section; a spatial one bends
in x. The filter clips what the design cannot produce (`clipped` in the lines).
"""
import asyncio
import math

import teleop

PROG = "trajectory.py"


def fmt_q(q):
    def one(s):
        k = s["kappa"]
        k = f"[{k[0]:+.1f}, {k[1]:+.1f}]" if isinstance(k, list) else f"{k:+.1f}"
        return f"kappa={k} 1/m eps={s['eps']:.3f}"

    return "; ".join(one(s) for s in q["sections"]) if "sections" in q else one(q)


def line(m):
    tensions = " ".join(f"{x:.2f}" for x in m["tensions"])
    clipped = " clipped" if m.get("clipped") else ""
    return f"t={m['t']:8.3f} s  {m['state']:<8} q: {fmt_q(m['q'])}{clipped}  tensions [N]: {tensions}"


def check_state(m):
    if m["state"] == "fault":
        names = ", ".join(f.get("name", "?") for f in m.get("faults", [])) or "unnamed"
        raise teleop.Failure(f"the controller is in fault ({names}); a reset clears it")


async def main(args):
    session = await teleop.operator(args, take_over=args.take_over)
    print(f"operator of {', '.join(session.hello['tendons'])} at {session.hello['rate_hz']} Hz")
    loop = asyncio.get_running_loop()
    try:
        first = await session.telemetry()
        check_state(first)
        print(f"start:   {line(first)}")
        n = max(1, round(args.seconds * args.rate))
        start = loop.time()
        next_print = 0.5
        for seq in range(1, n + 1):
            t = seq / args.rate
            kappa = args.amplitude * math.sin(2 * math.pi * args.frequency * t)
            await session.send({"type": "command", **session.q(kappa, args.eps), "seq": seq})
            if t >= next_print and session.latest is not None:
                check_state(session.latest)
                print(line(session.latest))
                next_print += 0.5
            await asyncio.sleep(max(0.0, start + t - loop.time()))  # absolute deadlines
        await session.send({"type": "stop"})
        m = await session.telemetry(lambda m: m["state"] != "running")
        print(f"stopped: state {m['state']}, {line(m)}")
    finally:  # also on Ctrl-C or a failure: a stop, then close
        await session.close()


if __name__ == "__main__":
    p = teleop.arguments(__doc__.splitlines()[0])
    p.add_argument("--amplitude", type=float, default=40.0, help="A [1/m] (default 40)")
    p.add_argument("--frequency", type=float, default=0.5, help="f [Hz] (default 0.5)")
    p.add_argument("--seconds", type=float, default=4.0,
                   help="duration [s] (default 4: two periods, ending straight)")
    p.add_argument("--rate", type=float, default=50.0, help="commands a second, 1 to 200 (default 50)")
    p.add_argument("--eps", type=float, default=None,
                   help="axial strain [-] (default: none sent, the server's controller.axial_strain)")
    p.add_argument("--take-over", action="store_true", help="take the lease from another operator")
    a = p.parse_args()
    if not 1 <= a.rate <= 200 or a.seconds <= 0:
        p.error("--rate must be within 1 to 200 and --seconds positive")
    teleop.run(lambda: asyncio.run(main(a)), PROG)
