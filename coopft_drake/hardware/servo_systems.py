"""The servo board's Drake systems: the command decoder (command message -> the station's torque and
brake inputs) and the status sampler (the station's readings at each control tick -> status message)."""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem

from coopft_drake.hardware.lcmtypes import servo_command_t, servo_status_t
from coopft_drake.hardware.messages import decode_command, make_status, tick_index


class ServoCommandDecoder(LeafSystem):
    """Command message -> the station's torque and brake inputs (the board's side of the link).

    .. pydrake_system::

        name: ServoCommandDecoder
        input_ports:
        - servo_command
        output_ports:
        - joint_torque_commanded
        - joint_brake_commanded
        - command_seq

    Before the first command: zero torque, brakes released, ``command_seq`` -1. A command of the wrong
    size or with non-finite torques is replaced by zero torque with every brake engaged. Discrete state
    ``safe`` (1 after the board's watchdog tripped, set by :meth:`trip`): from then on zero torque and
    every brake, whatever arrives.
    """

    def __init__(self, num_joints: int):
        super().__init__()
        self._n = int(num_joints)
        self._cmd = self.DeclareAbstractInputPort("servo_command", AbstractValue.Make(servo_command_t()))
        self._safe = self.DeclareDiscreteState(BasicVector([0.0]))
        deps = {self.all_input_ports_ticket(), self.xd_ticket()}
        self.DeclareVectorOutputPort("joint_torque_commanded", self._n, self._calc_torque, prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("joint_brake_commanded", self._n, self._calc_brake, prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("command_seq", 1, self._calc_seq, prerequisites_of_calc=deps)

    def trip(self, context) -> None:
        """Latches the safe state in ``context`` (this system's context)."""
        context.get_mutable_discrete_state(self._safe).SetFromVector([1.0])

    def _decoded(self, context):
        return decode_command(self._cmd.Eval(context), self._n)

    def _calc_torque(self, context, output):
        safe = context.get_discrete_state(self._safe).value()[0] > 0.5
        output.SetFromVector(np.zeros(self._n) if safe else self._decoded(context).torque)

    def _calc_brake(self, context, output):
        safe = context.get_discrete_state(self._safe).value()[0] > 0.5
        output.SetFromVector(np.ones(self._n) if safe else self._decoded(context).brake)

    def _calc_seq(self, context, output):
        output.SetFromVector([float(self._decoded(context).seq)])


class ServoStatusSampler(LeafSystem):
    """Samples the station's readings at every control tick into a status message (the board's side).

    .. pydrake_system::

        name: ServoStatusSampler
        input_ports:
        - joint_position_measured
        - joint_velocity_estimated
        - wrist_wrench_measured
        - joint_brake_applied
        - command_seq
        output_ports:
        - servo_status

    A periodic discrete update at t_k = k * period stores the inputs, exactly where the in-process
    controller reads the station: after the plant's step at t_k (Drake applies the discrete plant's step
    before the other updates at the same time), before the sensors' own updates at t_k. The output is the
    message of the latest sample, stamped t_k (``utime``) and k (``seq``). Discrete state: [q, v, h, brakes
    (n each), command seq, tick index (-1 before the first sample)].
    """

    def __init__(self, num_joints: int, period: float):
        super().__init__()
        n = int(num_joints)
        self._n, self._T = n, float(period)
        self._inputs = [
            self.DeclareVectorInputPort(name, n)
            for name in ("joint_position_measured", "joint_velocity_estimated", "wrist_wrench_measured", "joint_brake_applied")
        ]
        self._seq = self.DeclareVectorInputPort("command_seq", 1)
        self._sample = self.DeclareDiscreteState(BasicVector(np.concatenate([np.zeros(4 * n), [-1.0, -1.0]])))
        self.DeclareAbstractOutputPort(
            "servo_status",
            lambda: AbstractValue.Make(servo_status_t()),
            self._calc,
            prerequisites_of_calc={self.xd_ticket()},
        )
        self.DeclarePeriodicDiscreteUpdateEvent(self._T, 0.0, self._update)

    def _update(self, context, discrete_state):
        k = tick_index(context.get_time(), self._T)
        values = [port.Eval(context) for port in self._inputs]
        discrete_state.get_mutable_vector(self._sample).SetFromVector(np.concatenate([*values, self._seq.Eval(context), [k]]))

    def _calc(self, context, output):
        x = context.get_discrete_state(self._sample).value()
        n = self._n
        k = int(x[-1])
        output.set_value(make_status(k * self._T, k, int(x[-2]), x[:n], x[n : 2 * n], x[2 * n : 3 * n], x[3 * n : 4 * n]))
