"""The per-mode MLPs of a neural FDI model (coopft_drake.fdi.neural_model.ModeMlp): fitted on mode runs.

A mode is one declared joint fault (kind, stacked joint index) and the reconfigured law it brings; the
arms without the fault then work in that mode. For each mode and each such arm, an MLP of the same
layout as the fault-free one (eq 10-11) is fitted on that arm's samples under the fault's law, those the
detector judges (coopft_drake.fdi.dataset.mode_patterns). HOLDOUT of the mode's runs (whole runs: samples
of one run are correlated, so a random split of samples would flatter the fit) are kept out of the fit,
and on them the mode MLP must predict the mode better (residual rms) than the fault-free MLP, or the arm
keeps the fault-free MLP. The residual scale is the ratio, per joint and at most 1, of the fault-free
MLP's residual rms on the fault-free part of the same runs (before each fault's onset) to the mode's
residual rms: the mode MLP's on the held-out runs, or, where the arm keeps its fault-free MLP, that
MLP's on all the mode's runs (it was fitted on none of them). The same statistic on both sides, so a
healthy arm in the mode reaches the RBFN at the scale of fault-free operation whichever MLP predicts it.

The runs are simulated by the layer above (coopft_drake.training); this module fits what they give.
"""

import numpy as np

from coopft_drake.fdi import dataset as DS
from coopft_drake.fdi.neural_model import JOINT_FAULT_KINDS, ModeMlp, NeuralFdiModel
from coopft_drake.fdi.training import _train_mlps

HOLDOUT = 0.2
"""Share of each mode's runs (whole runs) kept out of its MLP's fit to measure the mode's residual spread."""
MODE_SEED_OFFSET = 1000
"""The mode MLPs' fit seeds follow the arms' own (seed * 100 + arm) at this offset, one per fit."""
MIN_MODE_PATTERNS = 200
"""A mode with fewer samples of an arm than this keeps that arm's fault-free MLP (too little to fit 12-H-3)."""


def _rms(residual: np.ndarray) -> np.ndarray:
    """(3,) root mean square of residuals (N, 3): their spread and any bias (a mode the fault-free MLP
    mispredicts by an offset has a small std but a large rms)."""
    return np.sqrt(np.mean(np.square(residual), axis=0))


def _fault_free_rms(model: NeuralFdiModel, runs, arm: int) -> np.ndarray:
    """(3,) the fault-free MLP's residual rms on the fault-free part of ``runs`` (before each onset); the
    training report's validation std where the runs have none."""
    X, Y = DS.pre_onset_patterns(runs, arm)
    if len(X) == 0:
        return np.asarray(model.meta["training"]["mlp"][arm]["residual_std"], dtype=float)
    return _rms(Y - model.mlps[arm].predict(X))


def mode_scale(fault_free, mode) -> np.ndarray:
    """(3,) residual scale of a mode: the fault-free residual spread over the mode's, per joint, at most 1."""
    ff, md = np.asarray(fault_free, dtype=float), np.asarray(mode, dtype=float)
    return np.minimum(1.0, ff / np.maximum(md, 1e-12))


def fit_modes(model: NeuralFdiModel, runs, *, hidden: int = 37, seed: int = 0, epochs: int = 2000, workers=None, log=print):
    """(list of ModeMlp, list of per-mode metrics) fitted on ``runs`` (mode runs and known-fault runs,
    RunData with ``summary["reconfigured_at"]`` / ``["reconfigured_until"]``). ``model`` gives the arm
    count and the fault-free MLPs; a (mode, arm) with fewer than MIN_MODE_PATTERNS
    samples keeps the fault-free MLP unscaled; one whose mode MLP predicts its held-out runs no better
    (mean residual rms) than the fault-free MLP gets a ModeMlp holding the fault-free MLP with the mode's
    residual scale (none where that scale is 1 throughout); all are reported."""
    arms = model.num_arms
    ff_rms = [_fault_free_rms(model, runs, a) for a in range(arms)]
    keys, jobs, metrics = [], [], []
    for kind in JOINT_FAULT_KINDS:
        for index in range(3 * arms):
            for arm in range(arms):
                if arm == index // 3:
                    continue
                per_run = [p for p in (DS.mode_patterns([r], kind, index, arm) for r in runs) if len(p[0])]
                n_held = int(round(HOLDOUT * len(per_run)))
                X, Y = DS.stack_patterns(per_run[: len(per_run) - n_held])
                if len(X) < MIN_MODE_PATTERNS or not n_held:
                    metrics.append({"kind": kind, "index": index, "arm": arm, "patterns": int(len(X)), "skipped": True})
                    continue
                keys.append((kind, index, arm, (X, Y), DS.stack_patterns(per_run[len(per_run) - n_held :]), n_held))
                jobs.append((X, Y, hidden, seed * 100 + MODE_SEED_OFFSET + len(jobs), epochs))
    modes = []
    for (kind, index, arm, fit_set, (Xh, Yh), n_held), (w, m) in zip(keys, _train_mlps(jobs, workers), strict=True):
        held_rms = _rms(Yh - w.predict(Xh))
        general_rms = _rms(Yh - model.mlps[arm].predict(Xh))
        entry = {"kind": kind, "index": index, "arm": arm, **m, "held_out_runs": n_held}
        entry |= {"held_out_residual_rms": held_rms.tolist(), "held_out_residual_rms_fault_free_mlp": general_rms.tolist()}
        if np.mean(held_rms) >= np.mean(general_rms):  # the fault-free MLP predicts this mode as well: it stays
            # ... but its residual in this mode is still wider than in fault-free operation: scaled back, on
            # all the mode's runs (none of them was in its fit)
            Xa, Ya = DS.stack_patterns([fit_set, (Xh, Yh)])
            scale = mode_scale(ff_rms[arm], _rms(Ya - model.mlps[arm].predict(Xa)))
            entry |= {"kept": False, "mlp": "fault_free", "scale": scale.tolist()}
            metrics.append(entry)
            if np.any(scale < 1.0):
                modes.append(ModeMlp(kind, index, arm, model.mlps[arm], scale))
            log(
                f"mode {kind} arm {index // 3 + 1} joint {index % 3 + 1}, arm {arm + 1}: the fault-free MLP does as "
                f"well, its residual scaled by {np.round(scale, 2).tolist()}"
            )
            continue
        scale = mode_scale(ff_rms[arm], held_rms)
        modes.append(ModeMlp(kind, index, arm, w, scale))
        metrics.append(entry | {"kept": True, "scale": scale.tolist()})
        log(
            f"mode MLP {kind} arm {index // 3 + 1} joint {index % 3 + 1}, arm {arm + 1}: {m['patterns']} patterns, "
            f"residual rms on {n_held} held-out runs {np.round(held_rms, 4).tolist()} rad/s, "
            f"scale {np.round(scale, 2).tolist()}"
        )
    return modes, metrics
