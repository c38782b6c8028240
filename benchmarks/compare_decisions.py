"""Regression as decisions and results: the same scenarios in two checkouts, side by side.

For each scenario of compare_logs.CASES, each checkout (in its own process, its ``coopft_drake`` first on
sys.path) runs ``simulate`` and reports its detections (kind, arm, joint, time), its reconfigurations
(time, event) and its final load error. A pair agrees when the declarations and transitions are the same
(kind, arm, joint, event; times within ``--time-tolerance``) and the final errors are within
``--error-tolerance`` [m, rad] of each other.

    git worktree add /tmp/base SHA
    .venv/bin/python benchmarks/compare_decisions.py /tmp/base .
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

CHILD = """
import json, sys
sys.path.insert(0, sys.argv[1])
sys.path.insert(0, sys.argv[2])
import coopft_drake
assert coopft_drake.__file__.startswith(sys.argv[1]), coopft_drake.__file__
from compare_logs import CASES
from pydrake.common.yaml import yaml_load_typed
from coopft_drake.scenario import Scenario
from coopft_drake.simulation.run import simulate
out = {}
for name, text in CASES.items():
    s = simulate(yaml_load_typed(schema=Scenario, data=text, defaults=Scenario()), progress=False).summary
    out[name] = {
        "detections": [[d["kind"], d["arm"], d["joint"], d["time"]] for d in s["detections"]],
        "reconfigurations": [[r.get("event", r.get("controller")), r["time"]] for r in s["reconfigurations"]],
        "final_load_error": [s["final_load_error"]["position"], s["final_load_error"]["orientation"]],
    }
print(json.dumps(out))
"""


def decisions(root: Path) -> dict:
    here = str(Path(__file__).resolve().parent)
    r = subprocess.run([sys.executable, "-c", CHILD, str(root.resolve()), here], capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base")
    ap.add_argument("new")
    ap.add_argument("--time-tolerance", type=float, default=0.051, help="[s] (default: one control period)")
    ap.add_argument("--error-tolerance", type=float, nargs=2, default=(5e-4, 5e-3), metavar=("M", "RAD"))
    args = ap.parse_args()
    a, b = decisions(Path(args.base)), decisions(Path(args.new))
    differ = 0
    for name in a:
        x, y = a[name], b[name]
        same_kinds = [d[:3] for d in x["detections"]] == [d[:3] for d in y["detections"]] and [
            r[0] for r in x["reconfigurations"]
        ] == [r[0] for r in y["reconfigurations"]]
        times = [abs(p[3] - q[3]) for p, q in zip(x["detections"], y["detections"], strict=False)] + [
            abs(p[1] - q[1]) for p, q in zip(x["reconfigurations"], y["reconfigurations"], strict=False)
        ]
        errors = [abs(p - q) for p, q in zip(x["final_load_error"], y["final_load_error"], strict=True)]
        ok = (
            same_kinds
            and max(times, default=0.0) <= args.time_tolerance
            and all(e <= t for e, t in zip(errors, args.error_tolerance, strict=True))
        )
        differ += not ok
        print(
            f"{name}: {'same decisions' if ok else 'DIFFERS'}; detections {x['detections']} -> {y['detections']}; "
            f"transitions {[r[0] for r in x['reconfigurations']]} -> {[r[0] for r in y['reconfigurations']]}; "
            f"largest time shift {max(times, default=0.0):.3f} s; "
            f"final error {x['final_load_error']} -> {y['final_load_error']}"
        )
    sys.exit(1 if differ else 0)


if __name__ == "__main__":
    main()
