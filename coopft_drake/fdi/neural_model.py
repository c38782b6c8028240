"""The neural FDI's model files (paper §4.2 networks): the model record, saving, loading with every
check a run relies on, and which file a scenario's detector loads."""

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from coopft_drake.fdi.networks import MLP_INPUTS, MlpWeights, RbfnWeights
from coopft_drake.scenario import FDI_METHODS

MODEL_FORMAT = "coopft_drake.neural_fdi/1"
_MLP_KEYS = ("W1", "b1", "W2", "b2", "x_mean", "x_std", "y_mean", "y_std")


class ModelError(ValueError):
    """A neural FDI model file is missing, corrupt, or made for another system."""


JOINT_FAULT_KINDS = ("FSJF", "LJF")


@dataclass
class ModeMlp:
    """The residual model (eq 10-12) of one arm while another arm's declared joint fault has it working
    under a reconfigured law (§5.2 / §5.3): the arm's own MLP for that mode (or its fault-free MLP, where no
    mode MLP predicted the mode better: coopft_drake.fdi.mode_training.fit_modes), and the per-joint ratio
    (<= 1) of the fault-free residual spread to this mode's, which brings the mode's residual back to the
    scale the RBFN learned.

    Why per mode: the MLP's inputs [q_i, q̇_i, h_i, tau_i] hold the wrist wrench at the sample only; under
    a reconfigured law the wrench changes within the period in ways the fault-free data never showed,
    so the fault-free MLP's one-step prediction of the healthy arm fails there (docs/results.md, "Several
    faults per run")."""

    kind: str
    """The declared fault's kind: FSJF or LJF."""
    index: int
    """The declared fault's stacked joint index (on another arm than ``arm``)."""
    arm: int
    """The arm (0-based) this MLP predicts."""
    weights: MlpWeights
    scale: np.ndarray
    """(3,) in (0, 1]: the residual of this mode is multiplied by it before the classifier."""


@dataclass
class NeuralFdiModel:
    """Per-arm MLPs, the RBFN, the per-mode MLPs (possibly none), and how they were made."""

    mlps: list
    rbfn: RbfnWeights
    meta: dict
    modes: list = field(default_factory=list)
    """:class:`ModeMlp` entries, at most one per (kind, index, arm); a mode without one uses the arm's
    fault-free MLP."""

    @property
    def num_arms(self) -> int:
        return len(self.mlps) if self.mlps else int(self.meta["num_arms"])

    @property
    def control_period(self) -> float:
        """The control period [s] the model was trained at (0.05 s for files that do not record it)."""
        return float(self.meta.get("control_period", 0.05))

    @property
    def residual_leak(self) -> float:
        """lambda of coopft_drake.fdi.neural_decision.accumulate_residual the RBFN was trained with (0 in
        files that do not record it)."""
        return float(self.meta.get("residual_leak", 0.0))

    @property
    def residual(self) -> str:
        """ "mlp" (eq 10-12) or "momentum" (the model-based baseline: no MLPs in the file)."""
        return self.meta.get("residual", "mlp")

    @property
    def method(self) -> str:
        """The ``coopft train --method`` the model was made with ("default" in files that do not record it)."""
        return str(self.meta.get("method", "default"))


def save_model(path, model: NeuralFdiModel) -> None:
    arrays = {}
    for i, w in enumerate(model.mlps):
        for k in _MLP_KEYS:
            arrays[f"mlp{i}_{k}"] = getattr(w, k)
    for k in ("centres", "widths", "W", "r_std"):
        arrays[f"rbfn_{k}"] = getattr(model.rbfn, k)
    arrays["rbfn_zeta_scale"] = np.array(model.rbfn.zeta_scale)
    for k, mode in enumerate(model.modes):
        for key in _MLP_KEYS:
            arrays[f"mode{k}_{key}"] = getattr(mode.weights, key)
        arrays[f"mode{k}_scale"] = np.asarray(mode.scale, dtype=float)
    meta = {**model.meta, "format": MODEL_FORMAT, "num_arms": model.num_arms, "residual": model.residual}
    meta["modes"] = [{"kind": m.kind, "index": int(m.index), "arm": int(m.arm)} for m in model.modes]
    np.savez_compressed(path, meta=json.dumps(meta), **arrays)


def load_model(path, num_arms: int | None = None) -> NeuralFdiModel:
    """Loads a model file; raises ModelError naming the file and what was expected.

    Checked completely here, so a bad file never reaches a run (NaN weights would declare false faults,
    inconsistent hidden sizes would crash the first tick): every array present, numeric, of
    the shape the layout gives (per MLP: W1 (H, 12), b1 (H,), W2 (3, H), b2 (3,), x_mean / x_std (12,),
    y_mean / y_std (3,); RBFN: centres (K, 6m), widths (K,), W (K + 1, 6m + 1), r_std (3m,), zeta_scale a
    scalar; per mode MLP the MLP's arrays and scale (3,) in (0, 1]), every value finite, the divisors
    (x_std, y_std, widths, r_std) > 0; and the metadata the detector reads: num_arms an integer >= 1,
    residual mlp or momentum, control_period a positive finite number, residual_leak in [0, 1), method a
    known one, kinematic_noise (if present) an object with positive finite sigma_q and sigma_v, modes (if
    present) a list of {kind FSJF/LJF, index a joint, arm another arm than the joint's}, one per (kind,
    index, arm). The message names the array or the key."""
    path = Path(path)
    if not path.is_file():
        if path.parent == default_model_path(2).parent and path.name.startswith(("paper_", "default_realistic_")):
            m = path.stem.rsplit("_m", 1)[-1]
            paper, realistic = path.name.startswith("paper_"), "_realistic_" in path.name
            if paper:
                what = "fdi.method paper needs a model trained on the raw residual"
            else:
                what = "plant.profile realistic needs a model trained on the realistic plant"
            options = (" --method paper --budget paper" if paper else "") + (" --profile realistic" if realistic else "")
            raise ModelError(
                f"{what} and none is shipped ({path} not found): train one with `coopft train{options} --arms {m} "
                f"--out DIR` and set fdi.model: DIR/model_m{m}.npz"
            )
        raise ModelError(f"neural FDI model {path} not found (make one with `coopft train --out DIR`)")
    try:
        with np.load(path, allow_pickle=False) as d:
            meta = json.loads(str(d["meta"]))
            if not isinstance(meta, dict):
                raise ModelError(f"{path}: metadata 'meta' is not a JSON object")
            if meta.get("format") != MODEL_FORMAT:
                raise ModelError(f"{path}: format {meta.get('format')!r}, expected {MODEL_FORMAT!r}")
            _check_meta(path, meta)
            m = meta["num_arms"]
            n_mlps = 0 if meta.get("residual", "mlp") == "momentum" else m
            modes = _check_modes(path, meta, m)
            names = [f"mlp{i}_{k}" for i in range(n_mlps) for k in _MLP_KEYS] + [f"rbfn_{k}" for k in _RBFN_KEYS]
            names += [f"mode{i}_{k}" for i in range(len(modes)) for k in (*_MLP_KEYS, "scale")]
            arrays = {name: _numeric_array(path, d, name) for name in names}
    except ModelError:
        raise
    except Exception as e:  # zip/npz/json/key errors: a corrupt or foreign file
        raise ModelError(f"{path}: not a readable neural FDI model ({type(e).__name__}: {e})") from None
    if num_arms is not None and m != num_arms:
        raise ModelError(
            f"{path} was trained for {m} arms, the scenario has {num_arms} (train one with `coopft train --arms {num_arms}`)"
        )
    _check_layout(path, arrays, n_mlps, m, len(modes))
    mlps = [MlpWeights(*(arrays[f"mlp{i}_{k}"] for k in _MLP_KEYS)) for i in range(n_mlps)]
    rbfn = RbfnWeights(
        *(arrays[f"rbfn_{k}"] for k in ("centres", "widths", "W", "r_std")), float(arrays["rbfn_zeta_scale"].reshape(()))
    )
    mode_mlps = [
        ModeMlp(
            e["kind"], e["index"], e["arm"], MlpWeights(*(arrays[f"mode{i}_{k}"] for k in _MLP_KEYS)), arrays[f"mode{i}_scale"]
        )
        for i, e in enumerate(modes)
    ]
    return NeuralFdiModel(mlps, rbfn, meta, mode_mlps)


_RBFN_KEYS = ("centres", "widths", "W", "r_std", "zeta_scale")
_RESIDUALS = ("mlp", "momentum")
_POSITIVE = ("x_std", "y_std", "rbfn_widths", "rbfn_r_std")
"""Arrays that divide (or scale a width): every entry must be > 0."""


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _check_meta(path, meta: dict) -> None:
    """The metadata keys the detector reads, checked for type and range (ModelError naming the key)."""

    def bad(key, want):
        raise ModelError(f"{path}: metadata {key!r} is {meta[key]!r}, expected {want}")

    if "num_arms" not in meta:
        raise ModelError(f"{path}: metadata 'num_arms' is missing")
    if not (isinstance(meta["num_arms"], int) and not isinstance(meta["num_arms"], bool) and meta["num_arms"] >= 1):
        bad("num_arms", "an integer >= 1")
    if "residual" in meta and meta["residual"] not in _RESIDUALS:
        bad("residual", f"one of {', '.join(_RESIDUALS)}")
    if "control_period" in meta and not (_is_number(meta["control_period"]) and meta["control_period"] > 0):
        bad("control_period", "a positive finite number of seconds")
    if "residual_leak" in meta and not (_is_number(meta["residual_leak"]) and 0.0 <= meta["residual_leak"] < 1.0):
        bad("residual_leak", "a number in [0, 1)")
    if "method" in meta and meta["method"] not in FDI_METHODS:
        bad("method", f"one of {', '.join(FDI_METHODS)}")
    noise = meta.get("kinematic_noise")
    if "kinematic_noise" in meta and not isinstance(noise, dict):
        bad("kinematic_noise", "an object with sigma_q and sigma_v")
    for k in ("sigma_q", "sigma_v") if noise is not None else ():
        if not (_is_number(noise.get(k)) and noise[k] > 0):
            raise ModelError(f"{path}: metadata 'kinematic_noise.{k}' is {noise.get(k)!r}, expected a positive finite number")


def _check_modes(path, meta: dict, arms: int) -> list:
    """The ``modes`` metadata (absent: none), checked entry by entry (ModelError naming the entry)."""
    modes = meta.get("modes", [])
    if not isinstance(modes, list):
        raise ModelError(f"{path}: metadata 'modes' is {modes!r}, expected a list")
    seen = set()
    for i, e in enumerate(modes):
        where = f"{path}: metadata 'modes[{i}]'"
        if not isinstance(e, dict) or e.get("kind") not in JOINT_FAULT_KINDS:
            raise ModelError(f"{where} is {e!r}, expected an object with kind one of {', '.join(JOINT_FAULT_KINDS)}")
        for key, high in (("index", 3 * arms), ("arm", arms)):
            v = e.get(key)
            if not (isinstance(v, int) and not isinstance(v, bool) and 0 <= v < high):
                raise ModelError(f"{where}.{key} is {v!r}, expected an integer in [0, {high})")
        if e["index"] // 3 == e["arm"]:
            raise ModelError(f"{where}: arm {e['arm']} is the arm of the declared joint {e['index']}, expected another arm")
        key = (e["kind"], e["index"], e["arm"])
        if key in seen:
            raise ModelError(f"{where}: a second entry for {key}")
        seen.add(key)
    return modes


def _numeric_array(path, d, name: str) -> np.ndarray:
    if name not in d.files:
        raise ModelError(f"{path}: array {name!r} is missing")
    a = d[name]
    if a.dtype.kind not in "biuf":
        raise ModelError(f"{path}: array {name!r} has dtype {a.dtype}, expected numbers")
    return np.array(a, dtype=float)


def _check_layout(path, arrays: dict, n_mlps: int, arms: int, n_modes: int = 0) -> None:
    """Every array's shape against the network layout (H hidden units per MLP, K RBFN centres, n = 3 m
    joints), every value finite, the divisors positive, the mode scales in (0, 1]: ModelError naming the
    array."""
    n = 3 * arms
    k = arrays["rbfn_centres"].shape[0] if arrays["rbfn_centres"].ndim == 2 else None
    want = {}
    for prefix in [f"mlp{i}" for i in range(n_mlps)] + [f"mode{i}" for i in range(n_modes)]:
        h = arrays[f"{prefix}_W1"].shape[0] if arrays[f"{prefix}_W1"].ndim == 2 else None
        want |= {
            f"{prefix}_W1": ((h, MLP_INPUTS), f"(H, {MLP_INPUTS})"),
            f"{prefix}_b1": ((h,), "(H,) with H the rows of W1"),
            f"{prefix}_W2": ((3, h), "(3, H) with H the rows of W1"),
            f"{prefix}_b2": ((3,), "(3,)"),
            f"{prefix}_x_mean": ((MLP_INPUTS,), f"({MLP_INPUTS},)"),
            f"{prefix}_x_std": ((MLP_INPUTS,), f"({MLP_INPUTS},)"),
            f"{prefix}_y_mean": ((3,), "(3,)"),
            f"{prefix}_y_std": ((3,), "(3,)"),
        }
    want |= {f"mode{i}_scale": ((3,), "(3,)") for i in range(n_modes)}
    want |= {
        "rbfn_centres": ((k, 2 * n), f"(K, {2 * n}) for {arms} arms"),
        "rbfn_widths": ((k,), "(K,) with K the rows of rbfn_centres"),
        "rbfn_W": (((k or 0) + 1, 2 * n + 1), f"(K + 1, {2 * n + 1}) for {arms} arms"),
        "rbfn_r_std": ((n,), f"({n},) for {arms} arms"),
    }
    for name, (shape, text) in want.items():
        a = arrays[name]
        if a.shape != shape or 0 in a.shape:
            raise ModelError(f"{path}: array {name!r} has shape {a.shape}, expected {text}")
    if arrays["rbfn_zeta_scale"].size != 1:
        raise ModelError(f"{path}: array 'rbfn_zeta_scale' has shape {arrays['rbfn_zeta_scale'].shape}, expected a scalar")
    for name, a in arrays.items():
        if not np.all(np.isfinite(a)):
            bad = int(np.sum(~np.isfinite(a)))
            raise ModelError(f"{path}: array {name!r} holds {bad} non-finite values (NaN or inf)")
        if name.endswith(_POSITIVE) and not np.all(a > 0):
            raise ModelError(f"{path}: array {name!r} holds values <= 0 (it divides: expected > 0)")
        if name.endswith("_scale") and name.startswith("mode") and not np.all((a > 0) & (a <= 1)):
            raise ModelError(f"{path}: array {name!r} holds values outside (0, 1] (a residual scale)")


def default_model_path(num_arms: int, residual: str = "mlp", method: str = "default", profile: str = "ideal") -> Path:
    """The model shipped with the package for ``num_arms`` arms (``residual`` "mlp" or "momentum"):
    default_m{m}.npz, momentum_m{m}.npz; with ``method`` "paper" the MLP + RBFN model trained the
    paper's way, paper_m{m}.npz (``coopft train --method paper``: raw residual). With ``profile``
    "realistic" the model trained on the realistic plant, default_realistic_m{m}.npz or
    paper_realistic_m{m}.npz (a detector trained on the ideal plant raises false alarms on it), where
    one is shipped."""
    from coopft_drake.plant.models import models_root

    if residual == "momentum":
        name = f"momentum_m{num_arms}.npz"
    else:
        kind = "paper" if method == "paper" else "default"
        name = f"{kind}_realistic_m{num_arms}.npz" if profile == "realistic" else f"{kind}_m{num_arms}.npz"
    return models_root() / "neural_fdi" / name


def fdi_model_path(fdi, num_arms: int, residual: str = "mlp", profile: str = "ideal") -> Path:
    """The model file the FSJF/LJF detector of a scenario's FDI settings loads: ``fdi.model``, else the
    one shipped for the arm count, residual, method and plant profile (:func:`default_model_path`).
    ``fdi`` is a ``coopft_drake.scenario.FdiConfig`` (resolved or not: the method is read as it is)."""
    return Path(fdi.model) if fdi.model else default_model_path(num_arms, residual, fdi.method, profile)


def check_model_method(path, model: "NeuralFdiModel", method: str) -> None:
    """Raises ModelError unless ``model`` can serve ``fdi.method`` ``method``.

    The paper's method classifies the raw residual of eq 12, so it needs a model whose RBFN learned the
    raw residual: residual_leak 0 (``coopft train --method paper``, or any model trained with
    ``--residual-leak 0``). The default method takes any model: the detector always accumulates the
    residual with the leak the model records, so the RBFN sees online what it learned; a paper-trained
    model under the default method is the raw-residual detector with the joint criterion."""
    if method == "paper" and model.residual_leak != 0.0:
        raise ModelError(
            f"{path} was trained on the accumulated residual (residual_leak {model.residual_leak:g}); fdi.method paper "
            "classifies the raw residual (residual_leak 0): train a model with `coopft train --method paper --out DIR` "
            f"and set fdi.model: DIR/model_m{model.num_arms}.npz, or use fdi.method default"
        )
