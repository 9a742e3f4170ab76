"""Fit a catheter's axial and bending stiffness, Ka and Kb, from single-tendon data (Fig. 6).

    python3 examples/fit_fig6.py my-catheter.csv
    python3 examples/fit_fig6.py --write-sample /tmp/fig6.csv    # synthetic data, then its fit

Runs `tendon-teleop identify --data FILE.csv` (the binary from --binary, else
$TENDON_TELEOP, else `tendon-teleop` on PATH) and prints the fitted Ka and Kb. The CSV has
a header row and the columns direction (flex | extend), tension [N] (drive side),
moment_arm [m] (the tendon's distance from the neutral axis), kappa [1/m] (toward the
tendon) and eps [-], one row per pose: at least three poses per direction. Without a file
it fits fig6-sample.csv beside this script, written by --write-sample from the paper's
catheter (Ka = 2281 N, Kb = 458 N mm^2, tendons at 1.5 mm) with friction and sensor noise.
Needs no server. Exit 2 for a missing file or binary and for data identify refuses (its
line is shown), 1 when identify fails otherwise.
"""
import argparse
import csv
import json
import math
import os
import random
import subprocess
import sys
from pathlib import Path

PROG = "fit_fig6.py"
SAMPLE = Path(__file__).resolve().parent / "fig6-sample.csv"
KA, KB, ARM = 2281.0, 4.58e-4, 0.0015  # the paper's catheter: N, N m^2, m


def write_sample(path, seed):
    """The paper's protocol on a model catheter: articulating lengths of 60, 70, 80 mm, bends
    of 90, 180, 270 degrees, each approached in flexion and in extension. Friction in the
    conduit makes the drive-side tension 8 % and 0.3 N more than the section sees while the
    tendon is pulled in, as much less while it is let out (the two lines of Fig. 6); the
    shape sensor adds noise of 0.5 1/m and 1e-4 on kappa and eps, the load cell 0.05 N."""
    rng = random.Random(seed)
    with open(path, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(["direction", "tension", "moment_arm", "kappa", "eps"])
        for direction, sign in (("flex", 1.0), ("extend", -1.0)):
            for length in (0.06, 0.07, 0.08):
                for angle in (90, 180, 270):
                    kappa = math.radians(angle) / length
                    section = KB * kappa / ARM            # eq. (26): Kb kappa = d tau
                    eps = section / KA                    # Ka eps = tau
                    tension = section * (1 + 0.08 * sign) + 0.3 * sign + rng.gauss(0, 0.05)
                    w.writerow([direction, f"{tension:.3f}", ARM,
                                f"{kappa + rng.gauss(0, 0.5):.2f}", f"{eps + rng.gauss(0, 1e-4):.5f}"])


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("csv", nargs="?", help=f"the data (default {SAMPLE.name} beside this script)")
    p.add_argument("--binary", default=os.environ.get("TENDON_TELEOP", "tendon-teleop"),
                   help="the tendon-teleop binary (default: $TENDON_TELEOP, else tendon-teleop on PATH)")
    p.add_argument("--write-sample", metavar="FILE", help="write synthetic data to FILE first, then fit it")
    p.add_argument("--seed", type=int, default=6, help="seed of the synthetic noise (default 6)")
    p.add_argument("--out", metavar="DIR", help="also let identify write its CSV and the Fig. 6 SVGs there")
    p.add_argument("--timeout", type=float, default=30.0, help="seconds identify may take (default 30)")
    args = p.parse_args()
    if args.write_sample:
        if args.csv:
            p.error("give either a CSV to fit or --write-sample FILE, not both")
        write_sample(args.write_sample, args.seed)
        print(f"wrote {args.write_sample}")
    data = Path(args.write_sample or args.csv or SAMPLE)
    if not data.is_file():
        fail(f"no such file: {data}", 2)
    cmd = [args.binary, "identify", "--data", str(data)] + (["--out", args.out] if args.out else [])
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=args.timeout)
    except FileNotFoundError:
        fail(f"cannot run {args.binary}: not found (--binary PATH or TENDON_TELEOP=PATH)", 2)
    except subprocess.TimeoutExpired:
        fail(f"{args.binary} identify took more than {args.timeout:g} s", 1)
    if r.returncode != 0:
        why = r.stderr.strip().splitlines()[-1] if r.stderr.strip() else f"exit {r.returncode}"
        fail(f"identify refused {data}: {why}", 2 if r.returncode == 2 else 1)
    fit = json.loads(r.stdout)
    print(f"{fit['points']} points from {data}")
    print(f"Ka = {fit['ka']:.1f} N (flexion {fit['ka_flex']:.1f}, extension {fit['ka_extend']:.1f}, "
          f"geometric mean {fmt(fit['ka_geometric'], 1)})")
    print(f"Kb = {fit['kb']:.4g} N m^2 = {fit['kb'] * 1e6:.1f} N mm^2 (flexion {fit['kb_flex'] * 1e6:.1f}, "
          f"extension {fit['kb_extend'] * 1e6:.1f}, geometric mean {fmt(fit['kb_geometric'], 1e6)} N mm^2)")
    print(f"hysteresis {fit['hysteresis_n']:.2f} N between the flexion and extension lines")
    if data.resolve() == SAMPLE or args.write_sample:
        print(f"(the synthetic data's catheter: Ka = {KA:.0f} N, Kb = {KB * 1e6:.0f} N mm^2)")
    if args.out:
        print(f"identify.csv, fig6c.svg and fig6d.svg in {args.out}")


def fmt(x, scale):
    return "n/a (the slopes' signs differ)" if x is None else f"{x * scale:.1f}"


def fail(message, code):
    print(f"{PROG}: error: {message}", file=sys.stderr)
    sys.exit(code)


if __name__ == "__main__":
    main()
