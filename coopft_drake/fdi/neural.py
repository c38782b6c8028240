"""Neural FDI of free-swinging (FSJF) and locked (LJF) joints (paper §4.2): the Drake systems.

The model files are handled in coopft_drake.fdi.neural_model, the per-sample decision (residual
accumulation, RBFN, criteria) in coopft_drake.fdi.neural_decision; both are re-exported here.
"""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from coopft_drake.fdi.networks import MLP_INPUTS, MlpInference
from coopft_drake.fdi.neural_decision import (
    CRITERIA,
    FAULT_ALARM_SIZE,
    RUN_ROWS,
    FaultAlarm,
    RbfnInference,
    accumulate_residual,
    confident_vote,
    fault_criterion,
    faulty_joints_arms,
    in_force,
    joint_criterion,
    locked_joint,
    run_at_rest,
)
from coopft_drake.fdi.neural_model import (
    MODEL_FORMAT,
    ModelError,
    NeuralFdiModel,
    check_model_method,
    default_model_path,
    fdi_model_path,
    load_model,
    save_model,
)
from coopft_drake.sensors.link_status import LINK_STATUS_SIZE, readings_fresh

__all__ = [
    "CRITERIA",
    "MODEL_FORMAT",
    "ActuatorFdiSystem",
    "MlpInference",
    "ModelError",
    "NeuralFDI",
    "NeuralFdiModel",
    "RbfnInference",
    "accumulate_residual",
    "check_model_method",
    "default_model_path",
    "fault_criterion",
    "faulty_joints_arms",
    "fdi_model_path",
    "joint_criterion",
    "load_model",
    "locked_joint",
    "run_at_rest",
    "save_model",
]


BRAKE_SETTLE_TICKS = 7
"""Ticks after the last braked one during which the detectors still hold their decision: a brake grips and
releases over its pneumatic delay, so the first samples after a release still carry brake torque."""


class ActuatorFdiSystem(LeafSystem):
    """What the FSJF/LJF detectors share: the input ports, the residual and declaration outputs, and the
    RBFN + criterion decision on a residual (subclasses compute the residual in their tick).

    The residual models the arms' own dynamics, which a gripping brake is not part of: while any brake is
    commanded (the optional ``joint_brake_commanded`` input, the supervisor's own command) and for
    BRAKE_SETTLE_TICKS after, the residual is still computed and output, but no evidence accumulates and
    nothing is declared (the run counters restart). The same hold follows a newly declared sensor fault
    (the optional ``sensor_faults`` input, the kinematic FDI's declarations: the joint's readings switch to
    estimates) and each of this detector's own declarations. On hardware, the ``link_status`` input
    (``link_input=True``: the LCM station's, :mod:`~coopft_drake.sensors.link_status`) holds the decision
    in a tick whose readings are the last status held (a missed tick or a link fault) and in the ticks
    after whose residual still starts from them (one for the MLP's one-step residual): a held reading of
    a moving joint would read as a joint at rest.

    The optional ``joint_faults_cancelled`` input (the supervisor's: per column, when its active test
    found every joint healthy after this detector's declaration there, or another fault than the
    declared one) withdraws those declarations:
    they stay in ``joint_faults`` (the record of what was declared, which the summary reads) but no
    longer mask their arm, count towards ``max_faults`` or select a mode MLP, and a cancelled column is
    not declared again nor alarmed on (the joint's other kind and the arm's other joints can be).
    ``joint_faults_in_force`` is ``joint_faults`` without them: what the kinematic FDI takes as the
    faulty joints.

    The optional ``joint_faults_found`` input (the supervisor's: faults its active tests found where
    nothing was declared, those of the hedge and of a search on lost tracking, and the corrections of
    declarations; the ``joint_faults`` layout) is adopted: at the next tick those faults are in ``joint_faults`` with
    the time the test found them, as if declared here (masked, counted towards ``max_faults``, and seen
    by everything that reads the declarations)."""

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
        declared=None,
        consecutive_after_fault: int | None = None,
        confident_margin: float | None = None,
        confident_margin_after_fault: float | None = None,
        lock_span: float | None = None,
        lock_arm: bool = False,
        link_input: bool = False,
    ):
        super().__init__()
        n = int(num_joints)
        criterion = "joint" if criterion is None else criterion  # None: the default method's (see resolve_fdi)
        if criterion not in CRITERIA:
            raise ValueError(f"criterion {criterion!r}: expected one of {CRITERIA}")
        self._max_faults, self._criterion, self._leak = int(max_faults), criterion, float(residual_leak)
        self._n, self._T = n, float(period)
        self._d, self._delta = int(consecutive), float(zeta_threshold)
        self._d_after = self._d if consecutive_after_fault is None else int(consecutive_after_fault)
        self._margin = None if confident_margin is None else float(confident_margin)
        self._margin_after = None if confident_margin_after_fault is None else float(confident_margin_after_fault)
        self._lock_span = None if lock_span is None else float(lock_span)
        if lock_arm and self._lock_span is None:
            raise ValueError("lock_arm judges the arm's joints by lock_span: give one")
        self._lock_arm = bool(lock_arm)
        self._rbfn = RbfnInference(rbfn)
        self._q = self.DeclareVectorInputPort("joint_position", n)
        self._v = self.DeclareVectorInputPort("joint_velocity", n)
        self._h = self.DeclareVectorInputPort("wrist_wrench", n)
        self._tau = self.DeclareVectorInputPort("joint_torque_commanded", n)
        self._brake = self.DeclareVectorInputPort("joint_brake_commanded", n)
        self._sensor = self.DeclareVectorInputPort("sensor_faults", 2 * n)
        self._found = self.DeclareVectorInputPort("joint_faults_found", 2 * n)
        self._cancelled = self.DeclareVectorInputPort("joint_faults_cancelled", 2 * n)
        self._link = self.DeclareVectorInputPort("link_status", LINK_STATUS_SIZE) if link_input else None
        self._stale_after = 1  # ticks after a held status whose residual still starts from it (subclasses: more)
        # [ticks the decision is still held, sensor faults declared so far]
        self._held = self.DeclareDiscreteState(2)
        self._run = self.DeclareDiscreteState(2)  # [winning class (paper) or joint (joint criterion), consecutive wins]
        # joint criterion: zeta of the run's joint, the LJF-class vote and every joint's angle reading over
        # the last max(d, d after a fault) samples (joint_criterion's run, row-major)
        self._run_size = max(self._d, self._d_after)
        self._vote_run = self.DeclareDiscreteState((RUN_ROWS + n) * self._run_size)
        self._acc = self.DeclareDiscreteState(n)  # the accumulated residual (accumulate_residual)
        # declaration time per joint (FSJF first, LJF next), NaN while none; ``declared``: known at the start
        initial = np.full(2 * n, np.nan) if declared is None else np.asarray(declared, dtype=float).reshape(2 * n)
        self._faults = self.DeclareDiscreteState(BasicVector(initial))
        self._resid = self.DeclareDiscreteState(n)
        self.DeclareStateOutputPort("joint_faults", self._faults)
        self.DeclareVectorOutputPort(
            "joint_faults_in_force",
            2 * n,
            self._calc_in_force,
            prerequisites_of_calc={self.xd_ticket(), self._cancelled.ticket()},
        )
        self.DeclareStateOutputPort("residual", self._resid)
        self.DeclareVectorOutputPort(
            "fault_alarm",
            FAULT_ALARM_SIZE,
            self._calc_alarm,
            prerequisites_of_calc={self.xd_ticket(), self._found.ticket(), self._cancelled.ticket()},
        )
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
    def consecutive_after_fault(self) -> int:
        """d of the criterion once a joint fault is declared (own, adopted or known)."""
        return self._d_after

    @property
    def zeta_threshold(self) -> float:
        """delta [rad/s] of the at-rest indicators."""
        return self._delta

    def _tick(self, context, state):
        raise NotImplementedError

    def _calc_alarm(self, context, output):
        """The FaultAlarm record: active while the classifier's current run of samples votes for a fault
        that could still be declared (the joint not declared, fewer than ``max_faults`` declared: the
        first anomalous residual, before the criterion's d samples), and the joint it votes for."""
        last, count = (int(v) for v in context.get_discrete_state(self._run).value())
        n = self._n
        joint = last if self._criterion == "joint" else (last % n if 0 <= last < 2 * n else -1)
        record = context.get_discrete_state(self._faults).value()
        active = self._active(context, record)
        declared = np.isfinite(active)
        if self._found.HasValue(context):
            declared = declared | np.isfinite(self._found.Eval(context))
        refused = np.isfinite(record) & ~np.isfinite(active)  # withdrawn: the supervisor tested the joint
        room = np.sum(declared) < self._max_faults
        fresh = joint >= 0 and room and not (declared[joint] or declared[n + joint] or refused[joint] or refused[n + joint])
        alarm = FaultAlarm(np.array([0.0, -1.0, 0.0]))
        if fresh and count >= 1:
            alarm.active, alarm.joint, alarm.votes = 1.0, float(joint), float(count)
        output.SetFromVector(np.asarray(alarm))

    def _calc_in_force(self, context, output):
        output.SetFromVector(self._active(context, context.get_discrete_state(self._faults).value()))

    def _active(self, context, faults: np.ndarray) -> np.ndarray:
        """``faults`` (the declaration record) without the declarations the supervisor's tests cancelled
        (the optional ``joint_faults_cancelled`` input: a column declared no later than its cancellation):
        what masks arms, counts towards ``max_faults`` and selects the mode MLPs."""
        return in_force(faults, self._cancelled.Eval(context) if self._cancelled.HasValue(context) else None)

    def _braked(self, context, state) -> bool:
        """True while a brake is commanded, at a newly declared sensor fault, or within BRAKE_SETTLE_TICKS
        of either; in a tick of held readings and the ``_stale_after`` ticks after it (updates the hold
        counter)."""
        held, sensors = context.get_discrete_state(self._held).value()
        now = float(np.isfinite(self._sensor.Eval(context)).sum()) if self._sensor.HasValue(context) else sensors
        braked = self._brake.HasValue(context) and np.any(self._brake.Eval(context) > 0.5)
        if braked or now != sensors:
            state.get_mutable_vector(self._held).SetFromVector([BRAKE_SETTLE_TICKS, now])
            return True
        if self._link is not None and not readings_fresh(self._link.Eval(context)):
            state.get_mutable_vector(self._held).SetFromVector([max(held, float(self._stale_after)), now])
            return True
        if held > 0:
            state.get_mutable_vector(self._held).SetFromVector([held - 1, now])
            return True
        return False

    def _decide(self, context, state, r: np.ndarray, qd: np.ndarray) -> None:
        """Stores the residual, classifies [r (accumulated with the model's leak), zeta] and applies the
        criterion (``joint`` or the paper's per-class one); while braked (:meth:`_braked`) only stores it."""
        state.get_mutable_vector(self._resid).SetFromVector(r)
        record = context.get_discrete_state(self._faults).value()
        faults = self._active(context, record)  # the declarations in force
        if self._found.HasValue(context):  # adopt the supervisor's findings (also over a withdrawn declaration)
            found = self._found.Eval(context)
            new = np.isfinite(found) & ~np.isfinite(faults)
            if new.any():
                record, faults = np.where(new, found, record), np.where(new, found, faults)
                state.get_mutable_vector(self._faults).SetFromVector(record)
        if self._braked(context, state):
            state.get_mutable_vector(self._run).SetFromVector([-1.0, 0.0])
            state.get_mutable_vector(self._acc).SetFromVector(np.zeros(self._n))
            return
        if self._leak:
            r = accumulate_residual(r, context.get_discrete_state(self._acc).value(), self._leak)
            state.get_mutable_vector(self._acc).SetFromVector(r)
        zeta = (np.abs(qd) < self._delta).astype(float)
        masked = list(faulty_joints_arms(faults)) if self._max_faults > 1 else []
        if masked:  # a faulty arm looks normal to the classifier, so a later fault on another arm can show
            r = r.copy()
            r[masked] = 0.0
            zeta[masked] = 0.0
        out = self._rbfn(r, zeta)
        k = int(out.argmax())
        last, count = context.get_discrete_state(self._run).value().tolist()
        t = context.get_time()
        d = self._d_after if masked else self._d
        if self._margin is not None and not masked and self._criterion == "joint" and d > 1 and k < 2 * self._n:
            run = int(count) + 1 if k % self._n == int(last) else 1  # the joint's votes in a row with this one
            if run >= d - 1 and confident_vote(out, k, self._n) >= self._margin:  # one sample fewer for a clear vote
                d -= 1
        k_class = k
        if self._criterion == "joint":
            run = context.get_discrete_state(self._vote_run).value().reshape(RUN_ROWS + self._n, self._run_size)
            readings = self._q.Eval(context)
            vote = (k, zeta, int(last), int(count), run, faults, d, t, self._max_faults, readings, self._lock_span)
            lock_arm = self._lock_arm and bool(masked)  # once a joint fault is in force
            k, count, run, declared = joint_criterion(*vote, lock_arm)
            if lock_arm and declared is not None and np.isfinite(record[np.isfinite(declared) & ~np.isfinite(faults)]).any():
                # a test cancelled the still joint's lock: the vote stands
                k, count, run, declared = joint_criterion(*vote, False)
            state.get_mutable_vector(self._vote_run).SetFromVector(run.reshape(-1))
        else:
            count, declared = fault_criterion(k, int(last), int(count), faults, d, t, self._max_faults)
        state.get_mutable_vector(self._run).SetFromVector([k, count])
        if masked and declared is not None and self._margin_after is not None:
            if confident_vote(out, k_class, self._n) < self._margin_after:  # under a reconfigured law: a clear vote only
                declared = None  # (the run goes on; a later clear vote of the same joint declares it)
        new = np.isfinite(declared) & ~np.isfinite(faults) if declared is not None else None
        if new is not None and not np.isfinite(record[new]).any():  # (a cancelled column is not declared again)
            state.get_mutable_vector(self._faults).SetFromVector(np.where(new, declared, record))
            held = context.get_discrete_state(self._held).value()
            state.get_mutable_vector(self._held).SetFromVector([BRAKE_SETTLE_TICKS, held[1]])


class NeuralFDI(ActuatorFdiSystem):
    """FSJF/LJF detection and isolation with per-arm MLPs and an RBFN (paper §4.2).

    .. pydrake_system::

        name: NeuralFDI
        input_ports:
        - joint_position
        - joint_velocity
        - wrist_wrench
        - joint_torque_commanded
        - joint_brake_commanded (optional)
        - sensor_faults (optional)
        - joint_faults_found (optional)
        - joint_faults_cancelled (optional)
        - link_status (only with ``link_input=True``)
        output_ports:
        - joint_faults
        - joint_faults_in_force
        - residual
        - fault_alarm

    Every ``period``: the residual of eq 12 compares the current velocities with each arm's MLP prediction
    from the previous sample's [q_i, q̇_i, h_i] and the torque commanded over the last period (the
    controller's held output); the RBFN classifies [r, zeta], r accumulated over samples if the model was
    trained so (:func:`accumulate_residual`); a fault is declared when ``consecutive`` (d = 4) samples in a
    row agree: on the joint (``criterion="joint"``, :func:`joint_criterion`, the default) or on the class
    (``criterion="paper"``, :func:`fault_criterion`). With ``confident_margin`` (joint criterion only,
    before any joint fault is declared) d - 1 samples do when the last vote leads every other class by that
    much (:func:`~coopft_drake.fdi.neural_decision.confident_vote`); with ``confident_margin_after_fault``,
    once a joint fault is declared, a declaration also needs its last vote to lead by that much (the run
    goes on until one does). The joint criterion's kind is LJF when the joint was at rest over the run:
    with ``lock_span`` [rad] its angle readings spanned at most that much, else zeta held in most samples
    (:func:`~coopft_drake.fdi.neural_decision.run_at_rest`); with ``lock_arm`` too, once a joint fault is
    declared, votes all for the LJF class of a moving joint whose arm has exactly one other joint at rest
    declare that one an LJF (:func:`~coopft_drake.fdi.neural_decision.locked_joint`). Inputs are the
    readings after the kinematic FDI (§4 order). Faults are declared one at a time, at most ``max_faults``
    (default 1, the paper's) and one per arm: once an arm has a declared fault, its residuals and zeta are
    shown to the classifier as normal (zero) so that a later fault of another arm can still be isolated,
    and each other arm is predicted by the model's MLP for that mode, its residual scaled by the mode's
    ratio (coopft_drake.fdi.neural_model.ModeMlp; an arm the model has no mode MLP for keeps its fault-free
    one). ``joint_faults`` (2n) holds the declaration time per joint, FSJF first, LJF next (NaN while
    none); ``residual`` (3m) the last residual (Fig 5)."""

    def __init__(
        self,
        model: NeuralFdiModel,
        period: float,
        consecutive: int = 4,
        zeta_threshold: float = 4e-3,
        max_faults: int = 1,
        criterion: str | None = "joint",
        declared=None,
        consecutive_after_fault: int | None = None,
        confident_margin: float | None = None,
        confident_margin_after_fault: float | None = None,
        lock_span: float | None = None,
        lock_arm: bool = False,
        link_input: bool = False,
    ):
        n = 3 * model.num_arms
        super().__init__(
            n,
            model.rbfn,
            period,
            consecutive,
            zeta_threshold,
            max_faults,
            criterion,
            model.residual_leak,
            declared,
            consecutive_after_fault,
            confident_margin,
            confident_margin_after_fault,
            lock_span,
            lock_arm,
            link_input,
        )
        self._mlps = [MlpInference(w) for w in model.mlps]
        self._modes = {}  # (FSJF/LJF column of joint_faults, arm) -> (MlpInference, residual scale)
        if self._max_faults > 1:  # with one fault per run no later fault is looked for under a reconfigured law
            for mode in model.modes:
                column = mode.index + (0 if mode.kind == "FSJF" else n)
                self._modes[(column, mode.arm)] = (MlpInference(mode.weights), np.asarray(mode.scale, dtype=float))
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
        modes = self._arm_modes(context) if self._modes else {}
        for i, fault_free in enumerate(self._mlps):
            sl = slice(3 * i, 3 * i + 3)
            self._x[0:3], self._x[3:6], self._x[6:9], self._x[9:12] = prev[sl], prev[n:][sl], prev[2 * n :][sl], tau[sl]
            mlp, scale = modes.get(i, (fault_free, None))
            r[sl] = qd[sl] - mlp(self._x)
            if scale is not None:
                r[sl] *= scale
        self._decide(context, state, r, qd)

    def _arm_modes(self, context) -> dict:
        """arm -> (MLP, residual scale) of the mode it works in: the earliest declared fault (own
        declaration, adopted finding or known fault) of another arm for which the model has a mode MLP;
        arms without one use their fault-free MLP; a declaration the supervisor cancelled (found healthy, or
        corrected by its test: the correction is then adopted as a finding) selects none."""
        faults = self._active(context, context.get_discrete_state(self._faults).value())
        declared = sorted((t, c) for c, t in enumerate(faults) if np.isfinite(t))
        chosen = {}
        for _, column in declared:
            for arm in range(len(self._mlps)):
                if arm not in chosen and (column, arm) in self._modes:
                    chosen[arm] = self._modes[(column, arm)]
        return chosen
