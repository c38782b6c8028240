"""Is one MLP good for any load? Fault-free residual statistics of the shipped model at two loads.

    python -m coopft_drake.evaluation.load_independence --runs 40

The MLPs take the wrist wrench h_i as an input, so the arm dynamics they learn should not depend on the
load (paper §4.2). The model was trained at 0.45 kg; this compares the std of its residuals (eq 12) over
seeded fault-free runs at 0.45 kg and at 0.025 kg (seeds disjoint from training).
"""

import argparse
import json

import numpy as np

from coopft_drake.fdi import dataset as DS
from coopft_drake.fdi.neural import default_model_path, load_model
from coopft_drake.training import generate


def residual_std(load_mass: float, runs: int, workers: int, mlps) -> np.ndarray:
    specs = [DS.RunSpec(8_000_000 + k, 4.0, load_mass, (-0.1, 0.1)[k % 2]) for k in range(runs)]
    data = generate(specs, workers, progress=False)
    R = np.vstack([DS.residual_features(r, mlps, 4e-3)[0] for r in data])
    return R.std(axis=0)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    mlps = load_model(default_model_path(2), 2).mlps
    heavy = residual_std(0.45, args.runs, args.workers, mlps)
    light = residual_std(0.025, args.runs, args.workers, mlps)
    ratio = light / heavy
    print(
        json.dumps(
            {
                "std_0.45": heavy.round(5).tolist(),
                "std_0.025": light.round(5).tolist(),
                "ratio": ratio.round(3).tolist(),
                "max_relative_change": float(np.abs(ratio - 1).max()),
            },
            indent=1,
        )
    )


if __name__ == "__main__":
    main()
