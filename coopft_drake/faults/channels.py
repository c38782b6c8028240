"""Sensor fault channels: wrong joint position (JPF) or velocity (JVF) readings (paper §3)."""

from pydrake.systems.framework import LeafSystem

from coopft_drake.faults.injector import ONE_SHOT_PERIOD
from coopft_drake.sensors.noise import gaussian, tick_index

STREAM_FAULT_NOISE = 10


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

    One channel serves one kind (JPF for positions, JVF for velocities). ``frozen`` faults store the
    reading of their onset in discrete state (an event at the onset). The output is a function of the
    input, that state and time; downstream periodic systems read it at their ticks.
    """

    def __init__(self, schedule, kind: str, num_joints: int, period: float, seed: int = 0):
        super().__init__()
        self._faults = tuple(f for f in schedule if f.kind == kind)
        self._n, self._T, self._seed = int(num_joints), float(period), int(seed)
        self._in = self.DeclareVectorInputPort("reading", self._n)
        self._frozen = self.DeclareDiscreteState(self._n)
        self.DeclareVectorOutputPort(
            "reading_out",
            self._n,
            self._calc,
            prerequisites_of_calc={self.all_input_ports_ticket(), self.xd_ticket(), self.time_ticket()},
        )
        for t in sorted({f.onset for f in self._faults if f.mode == "frozen"}):
            self.DeclarePeriodicDiscreteUpdateEvent(ONE_SHOT_PERIOD, t, self._freeze)

    def _freeze(self, context, discrete_state):
        x = context.get_discrete_state(self._frozen).value().copy()
        u = self._in.Eval(context)
        for f in self._faults:
            if f.mode == "frozen" and abs(context.get_time() - f.onset) < 1e-9:
                x[f.index] = u[f.index]
        discrete_state.get_mutable_vector().SetFromVector(x)

    def _calc(self, context, output):
        u = self._in.Eval(context)
        t = context.get_time()
        active = [f for f in self._faults if f.active(t)]
        if not active:
            output.SetFromVector(u)
            return
        y = u.copy()
        frozen = context.get_discrete_state(self._frozen).value()
        for f in active:
            y[f.index] = corrupt_reading(y[f.index], f, t, frozen[f.index], self._seed, self._T)
        output.SetFromVector(y)
