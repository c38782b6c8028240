"""Supervisor (paper §3, Fig 1): normal -> fault declared -> replanned -> reconfigured.

This version handles free-swinging joints: when the neural FDI declares an FSJF, the supervisor either
replans the load motion as a cubic from the current (estimated) load pose and velocity to the original
goal (§3, control.trajectory.cubic_plan_from_state) or brakes every joint, then replans from rest, and
switches the controller to the passive-joint law (§5.2). Sensor faults need no switch (§5.1: the
kinematic FDI's substitution keeps the fault-free law). After an LJF the load has one degree of freedom
less: the supervisor replans (from the current velocity) to the nearest goal reachable with the joint
locked and switches to the locked-joint law (§5.3).
"""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from coopft_drake.control.trajectory import LoadPlan, cubic_plan_from_state
from coopft_drake.hardware.link import LINK_STATUS_SIZE
from coopft_drake.kinematics.planar import CooperativeGeometry, chain_kinematics

MODE_NORMAL, MODE_PASSIVE, MODE_LOCKED = 0, 1, 2
REPLAN_MIN_DURATION = 1.5
"""[s] shortest replanned motion: the rest of the nominal plan, but at least this long."""


def encode_plan(plan: LoadPlan | None) -> np.ndarray:
    """[active, t0, duration, coeffs (18)] for the trajectory source's ``replan`` input."""
    if plan is None:
        return np.zeros(21)
    return np.concatenate([[1.0, plan.t0, plan.duration], plan.coeffs.ravel()])


def decode_plan(v: np.ndarray) -> LoadPlan | None:
    if v[0] < 0.5:
        return None
    return LoadPlan(t0=float(v[1]), duration=float(v[2]), coeffs=np.asarray(v[3:21]).reshape(3, 6))


STRATEGIES = {"current_velocity": 1, "brake": 2}
BRAKE_HOLD = 0.2
"""[s] the brakes hold every joint after an FSJF under the brake strategy, before the replan from rest."""
AUTO_MAX_LOAD_SPEED = 0.1
"""auto: above this load speed [m/s, or rad/s for the orientation] at the declaration, brake (§6: the
current-velocity replan "should not be applied in cases where the velocities of the load are high").
The campaigns' random plans (up to 4 cm per axis and 0.2 rad in 2 s or more, quintic: peak speed
1.875 d/T) peak below 0.053 m/s and 0.19 rad/s; the default Fig 3 plan at 0.02 m/s and 0.063 rad/s."""


def reachable_goal_with_locked_joint(
    q: np.ndarray, locked: int, goal: np.ndarray, geometry: CooperativeGeometry, angle_weight: float = 0.2
) -> np.ndarray:
    """§3 / §5.3: the load pose nearest to ``goal`` that the chain can reach with joint ``locked`` held at
    its current angle: arm f = locked // 3 keeps that joint, its two others move (least squares on
    [x, y, angle_weight * theta] over them), and every other arm must reach the result (IK)."""
    from scipy.optimize import least_squares

    from coopft_drake.kinematics.planar import cooperative_inverse_kinematics, load_pose_from_arm, wrap_angle

    f, j = divmod(int(locked), 3)
    qf = np.array(q[3 * f : 3 * f + 3], dtype=float)
    free = [k for k in range(3) if k != j]
    w = np.array([1.0, 1.0, angle_weight])

    def pose(x):
        qq = qf.copy()
        qq[free] = x
        return load_pose_from_arm(qq, geometry.bases[f], geometry.grasps[f], geometry.link_lengths)

    def resid(x):
        d = pose(x) - goal
        d[2] = wrap_angle(d[2])
        return w * d

    sol = least_squares(resid, qf[free], method="lm")
    best = pose(sol.x)
    cooperative_inverse_kinematics(best, geometry)  # raises UnreachablePoseError if another arm cannot follow
    return best


def choose_strategy(strategy: str, v_o: np.ndarray, current_velocity_plan_problem: str | None) -> str:
    """§3: brake + replan from rest, or replan from the current velocity without brakes. ``auto`` brakes
    when the load is fast or the current-velocity plan leaves the reachable/joint-limit-safe set."""
    if strategy != "auto":
        return strategy
    if np.linalg.norm(v_o[:2]) > AUTO_MAX_LOAD_SPEED or abs(v_o[2]) > AUTO_MAX_LOAD_SPEED:
        return "brake"
    return "brake" if current_velocity_plan_problem else "current_velocity"


class Supervisor(LeafSystem):
    """Switches the controller and replans when a joint fault is declared (paper §3, Fig 1).

    .. pydrake_system::

        name: Supervisor
        input_ports:
        - joint_faults
        - joint_position
        - joint_velocity
        - link_status (only with ``link_input=True``)
        output_ports:
        - controller_mode
        - replan
        - joint_brake_commanded

    ``controller_mode`` = [mode (0 normal, 1 passive joint, 2 locked joint), stacked joint index, time of
    the switch, strategy (1 current velocity, 2 brake)]; ``replan`` = the replanned trajectory (see
    :func:`encode_plan`), inactive until a replan; ``joint_brake_commanded`` = 1.0 per joint while the
    brakes hold (the run loop applies it at its next step boundary, one period later). All discrete
    state, changed at ticks. Strategy ``brake``: all brakes on at the
    declaration, released BRAKE_HOLD later with a replan from rest; ``current_velocity``: replan at once
    from the current load velocity; ``auto``: :func:`choose_strategy`.

    With ``link_input=True`` (hardware runs, coopft_drake/hardware) a link fault on ``link_status``
    (``link_status[0]`` > 0, see :mod:`coopft_drake.hardware.link`) engages every brake for good at the
    tick it is reported, whatever the mode; the run loop then logs why and stops the run.
    """

    def __init__(
        self,
        geometry: CooperativeGeometry,
        goal: np.ndarray,
        nominal_end: float,
        period: float,
        strategy: str,
        joint_lower=None,
        joint_upper=None,
        link_input: bool = False,
    ):
        super().__init__()
        n = 3 * geometry.num_arms
        self._g, self._goal, self._end, self._strategy = geometry, np.asarray(goal, dtype=float), float(nominal_end), strategy
        self._lower, self._upper = joint_lower, joint_upper
        self._faults = self.DeclareVectorInputPort("joint_faults", 2 * n)
        self._q = self.DeclareVectorInputPort("joint_position", n)
        self._v = self.DeclareVectorInputPort("joint_velocity", n)
        self._link = self.DeclareVectorInputPort("link_status", LINK_STATUS_SIZE) if link_input else None
        self._mode = self.DeclareDiscreteState(BasicVector([MODE_NORMAL, -1.0, np.nan, 0.0]))
        self._plan = self.DeclareDiscreteState(21)
        self._brake = self.DeclareDiscreteState(BasicVector(np.append(np.zeros(n), np.nan)))  # [brakes, release time]
        self.DeclareStateOutputPort("controller_mode", self._mode)
        self.DeclareStateOutputPort("replan", self._plan)
        self.DeclareVectorOutputPort("joint_brake_commanded", n, self._calc_brake, prerequisites_of_calc={self.xd_ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._tick)
        self._n = n

    def _calc_brake(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._brake).value()[: self._n])

    def _replan(self, context, state, zero_velocity: bool):
        t = context.get_time()
        ck = chain_kinematics(self._q.Eval(context), self._g)
        x_o, v_o = ck.load_pose(), ck.load_twist(self._v.Eval(context))
        plan = cubic_plan_from_state(
            x_o, 0.0 * v_o if zero_velocity else v_o, self._goal, max(self._end - t, REPLAN_MIN_DURATION), t
        )
        state.get_mutable_vector(self._plan).SetFromVector(encode_plan(plan))

    def _tick(self, context, state):
        t = context.get_time()
        brake = context.get_discrete_state(self._brake).value()
        if self._link is not None and self._link.HasValue(context) and self._link.Eval(context)[0] > 0.5:
            if not np.all(brake[: self._n] == 1.0) or np.isfinite(brake[-1]):  # link fault: every brake, never released
                state.get_mutable_vector(self._brake).SetFromVector(np.append(np.ones(self._n), np.nan))
            return
        if np.isfinite(brake[-1]) and t >= brake[-1] - 1e-9:  # release the brakes, replan from rest
            state.get_mutable_vector(self._brake).SetFromVector(np.append(np.zeros(self._n), np.nan))
            self._replan(context, state, zero_velocity=True)
            return
        if context.get_discrete_state(self._mode).value()[0] != MODE_NORMAL or self._strategy == "none":
            return
        faults = self._faults.Eval(context)
        declared = np.flatnonzero(np.isfinite(faults))
        if len(declared) == 0:
            return
        k = int(declared[0])
        if k >= self._n:  # LJF (§5.3): replan to the nearest goal reachable with the joint locked
            locked = k - self._n
            q = self._q.Eval(context)
            ck = chain_kinematics(q, self._g)
            x_o, v_o = ck.load_pose(), ck.load_twist(self._v.Eval(context))
            try:
                goal = reachable_goal_with_locked_joint(q, locked, self._goal, self._g)
            except ValueError:  # no reachable goal near: stay where the load is
                goal = x_o
            plan = cubic_plan_from_state(x_o, v_o, goal, max(self._end - t, REPLAN_MIN_DURATION), t)
            state.get_mutable_vector(self._mode).SetFromVector([MODE_LOCKED, locked, t, STRATEGIES["current_velocity"]])
            state.get_mutable_vector(self._plan).SetFromVector(encode_plan(plan))
            return
        ck = chain_kinematics(self._q.Eval(context), self._g)
        x_o, v_o = ck.load_pose(), ck.load_twist(self._v.Eval(context))
        problem = None
        if self._strategy == "auto" and self._lower is not None:
            from coopft_drake.control.trajectory import check_plan_feasible

            trial = cubic_plan_from_state(x_o, v_o, self._goal, max(self._end - t, REPLAN_MIN_DURATION), t)
            problem = check_plan_feasible(trial, self._g, self._lower, self._upper)
        strategy = choose_strategy(self._strategy, v_o, problem)
        state.get_mutable_vector(self._mode).SetFromVector([MODE_PASSIVE, k, t, STRATEGIES[strategy]])
        if strategy == "brake":
            state.get_mutable_vector(self._brake).SetFromVector(np.append(np.ones(self._n), t + BRAKE_HOLD))
        else:
            self._replan(context, state, zero_velocity=False)
