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
    angles. Seeded by the numeric parameter ``seed``.
    """

    def __init__(self, realism, position_indices, num_states: int, period: float, seed: int = 0):
        super().__init__()
        r = realism
        self._n = n = len(position_indices)
        self._idx = np.asarray(position_indices, dtype=int)
        self._gain, self._bias = np.asarray(r.torque_gain, float), np.asarray(r.torque_bias, float)
        self._ripple, self._cycles, self._phase = np.asarray(r.ripple, float), int(r.ripple_cycles), np.asarray(r.ripple_phase)
        self._noise_std = np.asarray(r.torque_noise, float)
        self._any_noise = bool(np.any(self._noise_std > 0))
        self._T = float(period)
        self._latency = float(r.latency)
        self._cmd = self.DeclareVectorInputPort("joint_torque_commanded", n)
        self._x = self.DeclareVectorInputPort("plant_state", int(num_states))
        self._seed = self.DeclareNumericParameter(BasicVector([float(seed)]))
        self._offset = self.DeclareDiscreteState(np.asarray(self._bias, float))
        self._latched = self.DeclareDiscreteState(np.zeros(n))
        prereq = {self.xd_ticket()}
        if self._latency <= 0.0:
            prereq.add(self.input_port_ticket(self._cmd.get_index()))
        self.DeclarePeriodicDiscreteUpdateEvent(self._T, self._latency, self._update)
        self.DeclareVectorOutputPort("joint_torque_actuated", n, self._calc, prerequisites_of_calc=prereq)

    def set_seed(self, context, seed: int) -> None:
        """Writes the run's current-noise seed into ``context``."""
        context.get_mutable_numeric_parameter(int(self._seed)).SetAtIndex(0, float(seed))

    def _update(self, context, discrete_state):
        q = self._x.Eval(context)[self._idx]
        if self._any_noise:
            seed = int(context.get_numeric_parameter(self._seed).value()[0])
            noise = gaussian_list(seed, STREAM_ACTUATOR, tick_index(context.get_time() - self._latency, self._T), self._n)
        else:
            noise = np.zeros(self._n)
        offset = actuator_torque(
            np.zeros(self._n), self._gain, self._bias, self._ripple, self._cycles, self._phase, q, self._noise_std, noise
        )
        discrete_state.get_mutable_vector(self._offset).SetFromVector(offset)
        if self._latency > 0.0:
            discrete_state.get_mutable_vector(self._latched).SetFromVector(self._cmd.Eval(context))

    def _calc(self, context, output):
        cmd = self._cmd.Eval(context) if self._latency <= 0.0 else context.get_discrete_state(self._latched).value()
        output.SetFromVector(self._gain * cmd + context.get_discrete_state(self._offset).value())
