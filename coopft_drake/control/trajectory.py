"""Desired load trajectories: the nominal plan, the §3 replanner, and seeded random trajectories.

A plan is a polynomial per load coordinate [x, y, theta] of degree <= 5 in the time since its start,
held constant (zero velocity and acceleration) after its duration. Pure numpy; the LeafSystem that
samples it is :class:`LoadTrajectorySource`.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.common.containers import namedview
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from coopft_drake.kinematics.planar import (
    CooperativeGeometry,
    UnreachablePoseError,
    arm_kinematics_terms,
    cooperative_inverse_kinematics,
)


@dataclass(frozen=True)
class LoadPlan:
    """x_d(t) = sum_k coeffs[:, k] (t - t0)^k for t0 <= t <= t0 + duration, held outside.

    Attributes:
        t0: start time [s].
        duration: [s], > 0.
        coeffs: (3, 6) polynomial coefficients, lowest order first.
    """

    t0: float
    duration: float
    coeffs: np.ndarray

    @property
    def goal(self) -> np.ndarray:
        return evaluate_plan(self, self.t0 + self.duration)[0]


def _positive_duration(duration) -> float:
    T = float(duration)
    if not T > 0.0:  # also rejects NaN
        raise ValueError(f"plan duration must be > 0, got {duration!r}")
    return T


def quintic_plan(x0, x1, duration: float, t0: float = 0.0) -> LoadPlan:
    """Rest-to-rest quintic from x0 to x1 (zero velocity and acceleration at both ends): the nominal plan."""
    x0, x1 = np.asarray(x0, dtype=float), np.asarray(x1, dtype=float)
    d, T = x1 - x0, _positive_duration(duration)
    c = np.zeros((3, 6))
    c[:, 0] = x0
    c[:, 3] = 10.0 * d / T**3
    c[:, 4] = -15.0 * d / T**4
    c[:, 5] = 6.0 * d / T**5
    return LoadPlan(t0=float(t0), duration=T, coeffs=c)


PLAN_SIZE = 21
"""Length of a plan vector (the supervisor's ``replan`` output, the trajectory source's ``replan`` input)."""
PlanRecord = namedview(
    "PlanRecord",
    ["active", "t0", "duration", *(f"{axis}_c{k}" for axis in ("x", "y", "theta") for k in range(6))],
)
"""A plan as a vector: [active (1.0, or 0.0 = no plan), t0 [s], duration [s], the coefficients of x, y and
theta, lowest order first (``x_c0`` ... ``theta_c5``: :attr:`LoadPlan.coeffs` row by row)]."""


def encode_plan(plan: LoadPlan | None) -> np.ndarray:
    """The :data:`PlanRecord` vector of ``plan`` (all zeros for None = no replan): how the supervisor
    sends a replan to the trajectory source's ``replan`` input."""
    if plan is None:
        return np.zeros(PLAN_SIZE)
    return np.concatenate([[1.0, plan.t0, plan.duration], plan.coeffs.ravel()])


def decode_plan(v: np.ndarray) -> LoadPlan | None:
    """The plan of an :func:`encode_plan` vector (None when inactive)."""
    r = PlanRecord(v)
    if r.active < 0.5:
        return None
    return LoadPlan(t0=float(r.t0), duration=float(r.duration), coeffs=np.asarray(r[3:PLAN_SIZE]).reshape(3, 6))


def cubic_plan_from_state(x_now, v_now, x_goal, duration: float, t0: float) -> LoadPlan:
    """§3 replanning: a third-order polynomial that starts at the current load pose and velocity and
    ends at rest at ``x_goal`` after ``duration`` (the paper's "current velocity" strategy; with
    ``v_now = 0`` it is the replan after braking)."""
    x0, v0, x1 = (np.asarray(a, dtype=float) for a in (x_now, v_now, x_goal))
    T = _positive_duration(duration)
    c = np.zeros((3, 6))
    c[:, 0] = x0
    c[:, 1] = v0
    c[:, 2] = (3.0 * (x1 - x0) - 2.0 * v0 * T) / T**2
    c[:, 3] = (-2.0 * (x1 - x0) + v0 * T) / T**3
    return LoadPlan(t0=float(t0), duration=T, coeffs=c)


def evaluate_plan(plan: LoadPlan, t: float):
    """(x_d, v_d, a_d) at time t."""
    tau = min(max(t - plan.t0, 0.0), plan.duration)
    held = t - plan.t0 > plan.duration or t < plan.t0
    powers = np.array([1.0, tau, tau * tau, tau**3, tau**4, tau**5])
    x = plan.coeffs @ powers
    if held:
        return x, np.zeros(3), np.zeros(3)
    v = plan.coeffs[:, 1:] @ (_D1 * powers[:5])
    a = plan.coeffs[:, 2:] @ (_D2 * powers[:4])
    return x, v, a


_D1 = np.arange(1.0, 6.0)
_D2 = np.arange(2.0, 6.0) * np.arange(1.0, 5.0)


def check_plan_feasible(
    plan: LoadPlan,
    geometry: CooperativeGeometry,
    joint_lower,
    joint_upper,
    *,
    samples: int = 40,
    limit_margin: float = 0.2,
    min_singular_value: float = 0.03,
    elbows=None,
) -> str | None:
    """None if every arm can follow ``plan``; else why not (unreachable, a joint within ``limit_margin``
    rad of a limit, or an arm Jacobian's smallest singular value below ``min_singular_value`` m), the
    first problem in time (at one sample: reach, then limits, then arm by arm the singular values)."""
    lower = np.asarray(joint_lower) + limit_margin
    upper = np.asarray(joint_upper) - limit_margin
    times = np.linspace(plan.t0, plan.t0 + plan.duration, samples)
    jacobians, stop = [], None  # the samples' [J_i rows 0, 1] up to the first reach or limit problem
    for t in times:
        x = evaluate_plan(plan, t)[0]
        try:
            q = cooperative_inverse_kinematics(x, geometry, elbows)
        except UnreachablePoseError as e:
            stop = str(e)
            break
        if np.any(q < lower) or np.any(q > upper):
            stop = f"a joint comes within {limit_margin} rad of its limit at t = {t:.2f} s"
            break
        jacobians.extend(term[2:4] for term in arm_kinematics_terms(q, geometry))
    if jacobians:  # every 2x3 J_i in one batched SVD (the same LAPACK call per matrix)
        smallest = np.linalg.svd(np.array(jacobians), compute_uv=False).min(axis=1)
        low = np.flatnonzero(smallest < min_singular_value)
        if low.size:
            k, i = divmod(int(low[0]), geometry.num_arms)
            return f"arm {i + 1} comes near a singular configuration at t = {times[k]:.2f} s"
    return stop


def random_plan(
    rng: np.random.Generator,
    x0,
    geometry: CooperativeGeometry,
    joint_lower,
    joint_upper,
    *,
    max_displacement=(0.04, 0.04, 0.2),
    duration_range=(2.0, 4.0),
    t0: float = 0.0,
    max_tries: int = 200,
) -> LoadPlan:
    """A seeded random rest-to-rest plan from x0: displacement uniform in +-max_displacement, duration
    uniform in duration_range, redrawn until :func:`check_plan_feasible` accepts it."""
    lim = np.asarray(max_displacement, dtype=float)
    for _ in range(max_tries):
        goal = np.asarray(x0, dtype=float) + rng.uniform(-lim, lim)
        plan = quintic_plan(x0, goal, rng.uniform(*duration_range), t0)
        if check_plan_feasible(plan, geometry, joint_lower, joint_upper) is None:
            return plan
    raise RuntimeError(f"no feasible random plan from {x0} in {max_tries} draws")


class LoadTrajectorySource(LeafSystem):
    """The desired load motion.

    .. pydrake_system::

        name: LoadTrajectorySource
        output_ports:
        - load_desired

    ``load_desired`` is [x_d (3), v_d (3), a_d (3)] of the current plan at the context time; the periodic
    controller reads it at its ticks. The nominal plan lives in abstract state (initial value: the
    constructor's ``plan``); with ``with_replan_input``, an active plan on the ``replan`` input (the
    supervisor's, see :func:`encode_plan`) takes over.
    """

    def __init__(self, plan: LoadPlan, with_replan_input: bool = False):
        super().__init__()
        self._plan = self.DeclareAbstractState(AbstractValue.Make(plan))
        self._replan = self.DeclareVectorInputPort("replan", PLAN_SIZE) if with_replan_input else None
        self.DeclareVectorOutputPort(
            "load_desired",
            9,
            self._calc,
            prerequisites_of_calc={self.time_ticket(), self.abstract_state_ticket(self._plan), self.all_input_ports_ticket()},
        )

    def plan_state_index(self) -> int:
        return int(self._plan)

    def set_plan(self, context, plan: LoadPlan) -> None:
        """Writes the run's nominal plan into ``context`` (its initial abstract state)."""
        context.get_mutable_abstract_state(int(self._plan)).set_value(plan)

    def _calc(self, context, output):
        plan = context.get_abstract_state(self._plan).get_value()
        if self._replan is not None and self._replan.HasValue(context):
            plan = decode_plan(self._replan.Eval(context)) or plan
        x, v, a = evaluate_plan(plan, context.get_time())
        output.SetFromVector(np.concatenate([x, v, a]))
