"""Independent checks of `tendon-teleop identify` for tests/cli/identify.rs, printing one JSON line.

    python3 tests/cli/identify_check.py fit FILE.csv
        The stiffness identification of the CSV (columns direction, tension, moment_arm,
        kappa, eps, any order) by numpy's least squares (numpy.polyfit, degree 1), with
        the keys identify prints: per direction the slopes of F = tension over eps and of
        M = tension x moment_arm over kappa, their arithmetic and geometric means, the
        hysteresis F_flex(e) - F_extend(e) at e = the mean eps of all points, the count.

    python3 tests/cli/identify_check.py svg FILE.svg...
        Parse each file as XML (the standard library's ElementTree; any error fails) and
        print {"FILE": {"root": tag, "texts": [every <text> element's text]}}.
"""
import csv
import json
import math
import sys
import xml.etree.ElementTree as ET


def geometric(a, b):
    if a >= 0 and b >= 0:
        return math.sqrt(a * b)
    if a <= 0 and b <= 0:
        return -math.sqrt(a * b)
    return None


def fit(path):
    import numpy as np

    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out = {}
    lines = {}
    for d in ("flex", "extend"):
        r = [x for x in rows if x["direction"].strip() == d]
        t = np.array([float(x["tension"]) for x in r])
        arm = np.array([float(x["moment_arm"]) for x in r])
        kappa = np.array([float(x["kappa"]) for x in r])
        eps = np.array([float(x["eps"]) for x in r])
        lines[d] = np.polyfit(eps, t, 1)
        out["ka_" + d] = float(lines[d][0])
        out["kb_" + d] = float(np.polyfit(kappa, t * arm, 1)[0])
    out["ka"] = (out["ka_flex"] + out["ka_extend"]) / 2
    out["kb"] = (out["kb_flex"] + out["kb_extend"]) / 2
    out["ka_geometric"] = geometric(out["ka_flex"], out["ka_extend"])
    out["kb_geometric"] = geometric(out["kb_flex"], out["kb_extend"])
    e = float(np.mean([float(x["eps"]) for x in rows]))
    out["hysteresis_n"] = float(np.polyval(lines["flex"], e) - np.polyval(lines["extend"], e))
    out["points"] = len(rows)
    return out


def svg(paths):
    out = {}
    for p in paths:
        root = ET.parse(p).getroot()
        texts = ["".join(el.itertext()).strip() for el in root.iter() if el.tag.split("}")[-1] == "text"]
        out[p] = {"root": root.tag.split("}")[-1], "texts": texts}
    return out


if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "fit":
        print(json.dumps(fit(sys.argv[2])))
    elif len(sys.argv) >= 3 and sys.argv[1] == "svg":
        print(json.dumps(svg(sys.argv[2:])))
    else:
        sys.exit(__doc__)
