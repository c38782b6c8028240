"""Neural FDI of free-swinging (FSJF) and locked (LJF) joints (paper §4.2) and its model files."""

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from coopft_drake.fdi.networks import MLP_INPUTS, MlpInference, MlpWeights, RbfnWeights
from coopft_drake.scenario import FDI_METHODS

MODEL_FORMAT = "coopft_drake.neural_fdi/1"
_MLP_KEYS = ("W1", "b1", "W2", "b2", "x_mean", "x_std", "y_mean", "y_std")


class ModelError(ValueError):
    """A neural FDI model file is missing, corrupt, or made for another system."""


@dataclass
class NeuralFdiModel:
    """Per-arm MLPs, the RBFN, and how they were made."""

    mlps: list
    rbfn: RbfnWeights
    meta: dict

    @property
    def num_arms(self) -> int:
        return len(self.mlps) if self.mlps else int(self.meta["num_arms"])

    @property
    def control_period(self) -> float:
        """The control period [s] the model was trained at (0.05 s for files that do not record it)."""
        return float(self.meta.get("control_period", 0.05))

    @property
    def residual_leak(self) -> float:
        """lambda of :func:`accumulate_residual` the RBFN was trained with (0 in older model files)."""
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
    meta = {**model.meta, "format": MODEL_FORMAT, "num_arms": model.num_arms, "residual": model.residual}
    np.savez_compressed(path, meta=json.dumps(meta), **arrays)


def load_model(path, num_arms: int | None = None) -> NeuralFdiModel:
    """Loads a model file; raises ModelError naming the file and what was expected.

    Checked completely here, so a bad file never reaches a run (NaN weights used to declare a false LJF
    at 0.2 s, inconsistent hidden sizes to crash at the first tick): every array present, numeric, of
    the shape the layout gives (per MLP: W1 (H, 12), b1 (H,), W2 (3, H), b2 (3,), x_mean / x_std (12,),
    y_mean / y_std (3,); RBFN: centres (K, 6m), widths (K,), W (K + 1, 6m + 1), r_std (3m,), zeta_scale a
    scalar), every value finite, the divisors (x_std, y_std, widths, r_std) > 0; and the metadata the
    detector reads: num_arms an integer >= 1, residual mlp or momentum, control_period a positive finite
    number, residual_leak in [0, 1), method a known one, kinematic_noise (if present) an object with
    positive finite sigma_q and sigma_v. The message names the array or the key."""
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
            names = [f"mlp{i}_{k}" for i in range(n_mlps) for k in _MLP_KEYS] + [f"rbfn_{k}" for k in _RBFN_KEYS]
            arrays = {name: _numeric_array(path, d, name) for name in names}
    except ModelError:
        raise
    except Exception as e:  # zip/npz/json/key errors: a corrupt or foreign file
        raise ModelError(f"{path}: not a readable neural FDI model ({type(e).__name__}: {e})") from None
    if num_arms is not None and m != num_arms:
        raise ModelError(
            f"{path} was trained for {m} arms, the scenario has {num_arms} (train one with `coopft train --arms {num_arms}`)"
        )
    _check_layout(path, arrays, n_mlps, m)
    mlps = [MlpWeights(*(arrays[f"mlp{i}_{k}"] for k in _MLP_KEYS)) for i in range(n_mlps)]
    rbfn = RbfnWeights(
        *(arrays[f"rbfn_{k}"] for k in ("centres", "widths", "W", "r_std")), float(arrays["rbfn_zeta_scale"].reshape(()))
    )
    return NeuralFdiModel(mlps, rbfn, meta)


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


def _numeric_array(path, d, name: str) -> np.ndarray:
    if name not in d.files:
        raise ModelError(f"{path}: array {name!r} is missing")
    a = d[name]
    if a.dtype.kind not in "biuf":
        raise ModelError(f"{path}: array {name!r} has dtype {a.dtype}, expected numbers")
    return np.array(a, dtype=float)


def _check_layout(path, arrays: dict, n_mlps: int, arms: int) -> None:
    """Every array's shape against the network layout (H hidden units per MLP, K RBFN centres, n = 3 m
    joints), every value finite, the divisors positive: ModelError naming the array."""
    n = 3 * arms
    hidden = arrays["mlp0_W1"].shape[0] if n_mlps and arrays["mlp0_W1"].ndim == 2 else None
    k = arrays["rbfn_centres"].shape[0] if arrays["rbfn_centres"].ndim == 2 else None
    want = {}
    for i in range(n_mlps):
        h = arrays[f"mlp{i}_W1"].shape[0] if arrays[f"mlp{i}_W1"].ndim == 2 else hidden
        want |= {
            f"mlp{i}_W1": ((h, MLP_INPUTS), f"(H, {MLP_INPUTS})"),
            f"mlp{i}_b1": ((h,), "(H,) with H the rows of W1"),
            f"mlp{i}_W2": ((3, h), "(3, H) with H the rows of W1"),
            f"mlp{i}_b2": ((3,), "(3,)"),
            f"mlp{i}_x_mean": ((MLP_INPUTS,), f"({MLP_INPUTS},)"),
            f"mlp{i}_x_std": ((MLP_INPUTS,), f"({MLP_INPUTS},)"),
            f"mlp{i}_y_mean": ((3,), "(3,)"),
            f"mlp{i}_y_std": ((3,), "(3,)"),
        }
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


def default_model_path(num_arms: int, residual: str = "mlp", method: str = "default", profile: str = "ideal") -> Path:
    """The model shipped with the package for ``num_arms`` arms (``residual`` "mlp" or "momentum"):
    default_m{m}.npz, momentum_m{m}.npz; with ``method`` "paper" the MLP + RBFN model trained the
    paper's way, paper_m{m}.npz (``coopft train --method paper``: raw residual). With ``profile``
    "realistic" the model trained on the realistic plant, default_realistic_m{m}.npz or
    paper_realistic_m{m}.npz (a detector trained on the ideal plant raises false alarms on it:
    docs/results.md), where one is shipped."""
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


def accumulate_residual(r: np.ndarray, previous: np.ndarray, leak: float) -> np.ndarray:
    """r_acc,k = r_k + lambda r_acc,k-1: the residual the RBFN classifies when the model was trained with
    a leak (beyond the paper, which classifies r_k). A fault's residual persists over samples while the
    fault-free one is mostly noise, so accumulating raises the fault's signal: with lambda = 0.5 a steady
    residual doubles while white noise grows by 1.15 (measured effect in docs/results.md)."""
    return r + leak * previous


def joint_criterion(
    k: int,
    zeta: np.ndarray,
    last: int,
    count: int,
    zeta_run: np.ndarray,
    faults: np.ndarray,
    d: int,
    t: float,
    max_faults: int = 1,
):
    """The fault criterion by joint (beyond the paper's per-class one, :func:`fault_criterion`).

    Joint j is declared faulty when one of its two classes (FSJF j or LJF j) wins ``d`` consecutive
    samples; its kind is then LJF if zeta_j (|q̇_j| < delta: the joint is at rest) held in most of those
    samples, else FSJF. The RBFN often alternates between the two kinds of the right joint while it is
    certain of the joint, which resets the per-class count; a locked joint's encoder stops, a free-swinging
    one moves with the chain. ``zeta_run`` (d,) holds zeta of the current joint over the current run,
    newest last. Returns (last joint, count, zeta_run, faults or None); joint -1 = normal won.
    """
    n = len(faults) // 2
    if k >= 2 * n:
        return -1, 0, np.zeros(d), None
    j = k % n
    if j == last:
        count += 1
        zeta_run = np.append(zeta_run[1:], zeta[j])
    else:
        count, zeta_run = 1, np.append(np.zeros(d - 1), zeta[j])
    full = np.sum(np.isfinite(faults)) >= max_faults
    if count >= d and not full and j not in faulty_joints_arms(faults):
        f = faults.copy()
        f[j + (n if zeta_run.mean() > 0.5 else 0)] = t
        return j, count, zeta_run, f
    return j, count, zeta_run, None


CRITERIA = ("joint", "paper")


class RbfnInference:
    """Allocation-free single-sample RBFN evaluation (scratch buffers only, no state)."""

    def __init__(self, w: RbfnWeights):
        self._w = w
        k, dim = w.centres.shape
        self._u = np.zeros(dim)
        self._diff = np.zeros((k, dim))
        self._d2 = np.zeros(k)
        self._phi = np.ones(k + 1)
        self._out = np.zeros(w.W.shape[1])
        self._scale = -0.5 / w.widths**2
        self._n = dim // 2

    def __call__(self, r: np.ndarray, zeta: np.ndarray) -> np.ndarray:
        w, n = self._w, self._n
        np.divide(r, w.r_std, out=self._u[:n])
        np.multiply(zeta, w.zeta_scale, out=self._u[n:])
        np.subtract(w.centres, self._u, out=self._diff)
        np.square(self._diff, out=self._diff)
        np.sum(self._diff, axis=1, out=self._d2)
        np.multiply(self._d2, self._scale, out=self._d2)
        np.exp(self._d2, out=self._phi[:-1])
        np.dot(self._phi, w.W, out=self._out)
        return self._out


def fault_criterion(k: int, last: int, count: int, faults: np.ndarray, d: int, t: float, max_faults: int = 1):
    """The paper's fault criterion for one sample: class k won; returns (count, faults or None).

    Fault k (k < 2n; the last class is normal operation) is declared when it wins ``d`` consecutive
    samples, unless ``max_faults`` are declared already or its arm carries one (faults one at a time, at
    most one per arm: the arm's residuals stop meaning anything once it is faulty)."""
    count = count + 1 if k == last else 1
    n = len(faults) // 2
    full = np.sum(np.isfinite(faults)) >= max_faults
    if k < len(faults) and count >= d and not full and k % n not in faulty_joints_arms(faults):
        f = faults.copy()
        f[k] = t
        return count, f
    return count, None


def faulty_joints_arms(faults: np.ndarray) -> set:
    """Stacked indices of every joint on an arm that already has a declared fault (FSJF or LJF)."""
    n = len(faults) // 2
    declared = np.isfinite(faults[:n]) | np.isfinite(faults[n:])
    return {3 * a + j for a in range(n // 3) if declared[3 * a : 3 * a + 3].any() for j in range(3)}


class ActuatorFdiSystem(LeafSystem):
    """What the FSJF/LJF detectors share: the four input ports, the residual and declaration outputs, and
    the RBFN + criterion decision on a residual (subclasses compute the residual in their tick)."""

    def __init__(
        self,
        num_joints: int,
        rbfn,
        period: float,
        consecutive: int,
        zeta_threshold: float,
        max_faults: int = 1,
        criterion: str | None = "joint",
        residual_leak: float = 0.0,
    ):
        super().__init__()
        n = int(num_joints)
        criterion = "joint" if criterion is None else criterion  # None: the default method's (see resolve_fdi)
        if criterion not in CRITERIA:
            raise ValueError(f"criterion {criterion!r}: expected one of {CRITERIA}")
        self._max_faults, self._criterion, self._leak = int(max_faults), criterion, float(residual_leak)
        self._n, self._T = n, float(period)
        self._d, self._delta = int(consecutive), float(zeta_threshold)
        self._rbfn = RbfnInference(rbfn)
        self._q = self.DeclareVectorInputPort("joint_position", n)
        self._v = self.DeclareVectorInputPort("joint_velocity", n)
        self._h = self.DeclareVectorInputPort("wrist_wrench", n)
        self._tau = self.DeclareVectorInputPort("joint_torque_commanded", n)
        self._run = self.DeclareDiscreteState(2)  # [winning class (paper) or joint (joint criterion), consecutive wins]
        self._zeta_run = self.DeclareDiscreteState(int(consecutive))  # joint criterion: zeta of the run's joint
        self._acc = self.DeclareDiscreteState(n)  # the accumulated residual (accumulate_residual)
        self._faults = self.DeclareDiscreteState(BasicVector(np.full(2 * n, np.nan)))
        self._resid = self.DeclareDiscreteState(n)
        self.DeclareStateOutputPort("joint_faults", self._faults)
        self.DeclareStateOutputPort("residual", self._resid)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._tick)

    @property
    def criterion(self) -> str:
        """The fault criterion: "joint" or "paper" (the per-class one)."""
        return self._criterion

    @property
    def residual_leak(self) -> float:
        """lambda of :func:`accumulate_residual` applied before the RBFN (0 = the raw residual)."""
        return self._leak

    @property
    def consecutive(self) -> int:
        """d of the criterion."""
        return self._d

    @property
    def zeta_threshold(self) -> float:
        """delta [rad/s] of the at-rest indicators."""
        return self._delta

    def _tick(self, context, state):
        raise NotImplementedError

    def _decide(self, context, state, r: np.ndarray, qd: np.ndarray) -> None:
        """Stores the residual, classifies [r (accumulated with the model's leak), zeta] and applies the
        criterion (``joint`` or the paper's per-class one)."""
        state.get_mutable_vector(self._resid).SetFromVector(r)
        if self._leak:
            r = accumulate_residual(r, context.get_discrete_state(self._acc).value(), self._leak)
            state.get_mutable_vector(self._acc).SetFromVector(r)
        faults = context.get_discrete_state(self._faults).value()
        zeta = (np.abs(qd) < self._delta).astype(float)
        masked = list(faulty_joints_arms(faults)) if self._max_faults > 1 else []
        if masked:  # a faulty arm looks normal to the classifier, so a later fault on another arm can show
            r = r.copy()
            r[masked] = 0.0
            zeta[masked] = 0.0
        k = int(self._rbfn(r, zeta).argmax())
        last, count = context.get_discrete_state(self._run).value().tolist()
        t = context.get_time()
        if self._criterion == "joint":
            zrun = context.get_discrete_state(self._zeta_run).value()
            k, count, zrun, declared = joint_criterion(
                k, zeta, int(last), int(count), zrun, faults, self._d, t, self._max_faults
            )
            state.get_mutable_vector(self._zeta_run).SetFromVector(zrun)
        else:
            count, declared = fault_criterion(k, int(last), int(count), faults, self._d, t, self._max_faults)
        state.get_mutable_vector(self._run).SetFromVector([k, count])
        if declared is not None:
            state.get_mutable_vector(self._faults).SetFromVector(declared)


class NeuralFDI(ActuatorFdiSystem):
    """FSJF/LJF detection and isolation with per-arm MLPs and an RBFN (paper §4.2).

    .. pydrake_system::

        name: NeuralFDI
        input_ports:
        - joint_position
        - joint_velocity
        - wrist_wrench
        - joint_torque_commanded
        output_ports:
        - joint_faults
        - residual

    Every ``period``: the residual of eq 12 compares the current velocities with each arm's MLP
    prediction from the previous sample's [q_i, q̇_i, h_i] and the torque commanded over the last period
    (the controller's held output); the RBFN classifies [r, zeta], r accumulated over samples if the
    model was trained so (:func:`accumulate_residual`); a fault is declared when ``consecutive`` (d = 4)
    samples in a row agree: on the joint (``criterion="joint"``, :func:`joint_criterion`, the default) or
    on the class (``criterion="paper"``, :func:`fault_criterion`). Inputs are the readings after the
    kinematic FDI (§4 order). Faults are declared one at a time, at most ``max_faults`` (default 1, the
    paper's) and one per arm: once an arm has a declared fault, its residuals and zeta are shown to the
    classifier as normal (zero) so that a later fault of another arm can still be isolated.
    ``joint_faults`` (2n) holds the declaration time per joint, FSJF first, LJF next (NaN while none);
    ``residual`` (3m) the last residual (Fig 5).
    """

    def __init__(
        self,
        model: NeuralFdiModel,
        period: float,
        consecutive: int = 4,
        zeta_threshold: float = 4e-3,
        max_faults: int = 1,
        criterion: str | None = "joint",
    ):
        n = 3 * model.num_arms
        super().__init__(n, model.rbfn, period, consecutive, zeta_threshold, max_faults, criterion, model.residual_leak)
        self._mlps = [MlpInference(w) for w in model.mlps]
        self._x = np.zeros(MLP_INPUTS)  # scratch
        self._prev = self.DeclareDiscreteState(3 * n + 1)  # [q, q̇, h] of the previous sample, valid flag

    def _tick(self, context, state):
        n = self._n
        q, qd, h = self._q.Eval(context), self._v.Eval(context), self._h.Eval(context)
        prev = context.get_discrete_state(self._prev).value()
        state.get_mutable_vector(self._prev).SetFromVector(np.concatenate([q, qd, h, [1.0]]))
        if prev[-1] < 0.5:
            return
        tau = self._tau.Eval(context)
        r = np.empty(n)
        for i, mlp in enumerate(self._mlps):
            sl = slice(3 * i, 3 * i + 3)
            self._x[0:3], self._x[3:6], self._x[6:9], self._x[9:12] = prev[sl], prev[n:][sl], prev[2 * n :][sl], tau[sl]
            r[sl] = qd[sl] - mlp(self._x)
        self._decide(context, state, r, qd)
