"""The direct-drive motors and their amplifiers: what reaches the joint of a commanded torque.

applied = gain * command + bias + A sin(cycles q + phase) + noise, per joint (``plant.actuator``): the
torque-constant error and the amplifier offset are drawn per run, the cogging torque follows the joint
angle, the current noise is a new sample every control period. With a ``latency`` the command of tick
t_k reaches the joint at t_k + latency (computation and output time of the controller's computer).
"""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from coopft_drake.sensors.noise import STREAM_ACTUATOR, gaussian_list, tick_index


def actuator_torque(command, gain, bias, ripple, cycles: int, phase, q, noise_std, noise) -> np.ndarray:
    """The applied torque of the actuator model (module docstring), one joint per element."""
    return (
        np.asarray(gain) * np.asarray(command)
        + np.asarray(bias)
        + np.asarray(ripple) * np.sin(cycles * np.asarray(q) + np.asarray(phase))
        + np.asarray(noise_std) * np.asarray(noise)
    )


class ActuatorModel(LeafSystem):
    """The actuator model between the controller's command and the fault injector.

    .. pydrake_system::

        name: ActuatorModel
        input_ports:
        - joint_torque_commanded
        - plant_state
        output_ports:
        - joint_torque_actuated

    Discrete state, updated once per control period at offset ``latency``: the angle-dependent and
    random part (cogging at the joint angle then, a current-noise sample) and, with a latency, the
    latched command. ``plant_state`` is the plant's [q; v]; ``position_indices`` picks the stacked joint
    angles. Seeded by the numeric parameter ``seed``; the per-run draws (torque gain, bias, cogging
    phase) are the numeric parameter ``draws`` [gain; bias; phase] (:meth:`set_draws`), the rest
    (cogging amplitude and cycles, noise std, latency) is structure.
    """

    def __init__(self, realism, position_indices, num_states: int, period: float, seed: int = 0):
        super().__init__()
        r = realism
        self._n = n = len(position_indices)
        self._idx = np.asarray(position_indices, dtype=int)
        self._ripple, self._cycles = np.asarray(r.ripple, float), int(r.ripple_cycles)
        self._noise_std = np.asarray(r.torque_noise, float)
        self._any_noise = bool(np.any(self._noise_std > 0))
        self._T = float(period)
        self._latency = float(r.latency)
        self._cmd = self.DeclareVectorInputPort("joint_torque_commanded", n)
        self._x = self.DeclareVectorInputPort("plant_state", int(num_states))
        self._seed = self.DeclareNumericParameter(BasicVector([float(seed)]))
        draws = np.concatenate([np.asarray(v, float) for v in (r.torque_gain, r.torque_bias, r.ripple_phase)])
        self._draws = self.DeclareNumericParameter(BasicVector(draws))
        self._offset = self.DeclareDiscreteState(np.asarray(r.torque_bias, float))
        self._latched = self.DeclareDiscreteState(np.zeros(n))
        prereq = {self.xd_ticket(), self.all_parameters_ticket()}
        if self._latency <= 0.0:
            prereq.add(self.input_port_ticket(self._cmd.get_index()))
        self.DeclarePeriodicDiscreteUpdateEvent(self._T, self._latency, self._update)
        self.DeclareVectorOutputPort("joint_torque_actuated", n, self._calc, prerequisites_of_calc=prereq)

    def set_seed(self, context, seed: int) -> None:
        """Writes the run's current-noise seed into ``context``."""
        context.get_mutable_numeric_parameter(int(self._seed)).SetAtIndex(0, float(seed))

    def set_draws(self, context, gain, bias, phase) -> None:
        """Writes the run's torque gain, bias and cogging phase (n each) into ``context``, and the bias as
        the initial applied offset (what the first plant step sees, before the first update)."""
        n = self._n
        value = np.concatenate([np.asarray(v, dtype=float).reshape(n) for v in (gain, bias, phase)])
        context.get_mutable_numeric_parameter(int(self._draws)).SetFromVector(value)
        context.get_mutable_discrete_state(self._offset).SetFromVector(value[n : 2 * n])

    def _update(self, context, discrete_state):
        q = self._x.Eval(context)[self._idx]
        if self._any_noise:
            seed = int(context.get_numeric_parameter(self._seed).value()[0])
            noise = gaussian_list(seed, STREAM_ACTUATOR, tick_index(context.get_time() - self._latency, self._T), self._n)
        else:
            noise = np.zeros(self._n)
        n, d = self._n, context.get_numeric_parameter(int(self._draws)).value()
        gain, bias, phase = d[:n], d[n : 2 * n], d[2 * n :]
        offset = actuator_torque(np.zeros(n), gain, bias, self._ripple, self._cycles, phase, q, self._noise_std, noise)
        discrete_state.get_mutable_vector(self._offset).SetFromVector(offset)
        if self._latency > 0.0:
            discrete_state.get_mutable_vector(self._latched).SetFromVector(self._cmd.Eval(context))

    def _calc(self, context, output):
        cmd = self._cmd.Eval(context) if self._latency <= 0.0 else context.get_discrete_state(self._latched).value()
        gain = context.get_numeric_parameter(int(self._draws)).value()[: self._n]
        output.SetFromVector(gain * cmd + context.get_discrete_state(self._offset).value())
