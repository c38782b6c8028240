"""Sensor fault channels: wrong joint position (JPF) or velocity (JVF) readings (paper §3)."""

from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from coopft_drake.faults.schedule import UPDATE_TOLERANCE
from coopft_drake.sensors.noise import gaussian, tick_index

STREAM_FAULT_NOISE = 10
PERIOD = "period"
"""SensorFaultChannel's default ``latch_period``: the control period."""


def corrupt_reading(value: float, fault, t: float, frozen_value: float, seed: int, period: float) -> float:
    """The faulty reading of one channel at time t (the fault is active).

    Modes: ``bias`` adds ``magnitude``; ``frozen`` holds the reading of the onset; ``drift`` adds
    ``magnitude * (t - onset)``; ``noise`` adds ``magnitude`` times a standard normal sample per tick;
    ``nonfinite`` reads NaN (a broken line or decoder).
    """
    mode = fault.mode
    if mode == "bias":
        return value + fault.magnitude
    if mode == "frozen":
        return frozen_value
    if mode == "drift":
        return value + fault.magnitude * (t - fault.onset)
    if mode == "noise":
        sample = gaussian(seed, STREAM_FAULT_NOISE + fault.index, tick_index(t, period), 1)[0]
        return value + fault.magnitude * sample
    if mode == "nonfinite":
        return float("nan")
    raise ValueError(f"unknown sensor fault mode {mode!r}")


class SensorFaultChannel(LeafSystem):
    """Passes a stacked sensor vector through, corrupting the channels of active faults.

    .. pydrake_system::

        name: SensorFaultChannel
        input_ports:
        - reading
        output_ports:
        - reading_out

    One channel serves one kind (JPF for positions, JVF for velocities). The faults and the seed are
    parameters of the context (:meth:`set_run`; defaults: the constructor's), so one built diagram serves
    runs with different faults. A ``frozen`` fault holds the reading of its onset: an update every
    ``latch_period`` (default ``period``; the station gives the plant step, between whose instants the
    plant state does not change) latches the reading at the last of its instants at or before the onset
    into discrete state, which is the reading at the onset; until then the output is the current
    reading. ``latch_period`` None: no frozen fault can act (no update at all; :meth:`set_run` refuses
    one). The output is a function of the input, that state and time;
    downstream periodic systems read it at their ticks.
    """

    def __init__(self, schedule, kind: str, num_joints: int, period: float, seed: int = 0, latch_period=PERIOD):
        super().__init__()
        self._kind = kind
        self._n, self._T = int(num_joints), float(period)
        self._latch = self._T if latch_period is PERIOD else None if latch_period is None else float(latch_period)
        self._in = self.DeclareVectorInputPort("reading", self._n)
        self._faults = self.DeclareAbstractParameter(AbstractValue.Make(self._own(schedule)))
        self._seed = self.DeclareNumericParameter(BasicVector([float(seed)]))
        self._frozen = self.DeclareDiscreteState(self._n)
        self._latched = self.DeclareDiscreteState(self._n)
        self.DeclareVectorOutputPort(
            "reading_out",
            self._n,
            self._calc,
            prerequisites_of_calc={
                self.all_input_ports_ticket(),
                self.xd_ticket(),
                self.time_ticket(),
                self.all_parameters_ticket(),
            },
        )
        if self._latch is not None:
            self.DeclarePeriodicDiscreteUpdateEvent(self._latch, 0.0, self._freeze)

    def _own(self, schedule) -> tuple:
        faults = tuple(f for f in schedule if f.kind == self._kind)
        if self._latch is None and any(f.mode == "frozen" for f in faults):
            raise ValueError(f"a frozen {self._kind} for a SensorFaultChannel built without latching (latch_period None)")
        return faults

    def set_run(self, context, schedule, seed: int) -> None:
        """Writes the run's faults (the ScheduledFaults of this channel's kind in ``schedule``) and noise
        seed into ``context``."""
        context.get_mutable_abstract_parameter(int(self._faults)).set_value(self._own(schedule))
        context.get_mutable_numeric_parameter(int(self._seed)).SetAtIndex(0, float(seed))

    def _faults_of(self, context) -> tuple:
        return context.get_abstract_parameter(int(self._faults)).get_value()

    def _freeze(self, context, discrete_state):
        t = context.get_time()
        due = [
            f
            for f in self._faults_of(context)
            if f.mode == "frozen" and t - UPDATE_TOLERANCE <= f.onset < t + self._latch - UPDATE_TOLERANCE
        ]
        if not due:
            return EventStatus.DidNothing()  # (most instants: one cheap test, the state untouched)
        latched = context.get_discrete_state(self._latched).value()
        x = context.get_discrete_state(self._frozen).value().copy()
        flags = latched.copy()
        u = self._in.Eval(context)
        for f in due:
            x[f.index], flags[f.index] = u[f.index], 1.0
        discrete_state.get_mutable_vector(self._frozen).SetFromVector(x)
        discrete_state.get_mutable_vector(self._latched).SetFromVector(flags)
        return EventStatus.Succeeded()

    def _calc(self, context, output):
        u = self._in.Eval(context)
        t = context.get_time()
        active = [f for f in self._faults_of(context) if f.active(t)]
        if not active:
            output.SetFromVector(u)
            return
        y = u.copy()
        frozen = context.get_discrete_state(self._frozen).value()
        latched = context.get_discrete_state(self._latched).value()
        seed = int(context.get_numeric_parameter(int(self._seed)).value()[0])
        for f in active:
            held = frozen[f.index] if latched[f.index] else u[f.index]
            y[f.index] = corrupt_reading(y[f.index], f, t, held, seed, self._T)
        output.SetFromVector(y)
