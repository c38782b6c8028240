"""The controller side's hardware interface: the station's ports, served over LCM by a servo board.

:func:`make_hardware_station` builds a ``Diagram`` named ``station`` with the same controller-side ports
as the simulated station (:data:`coopft_drake.plant.station.STATION_INPUTS` / ``STATION_OUTPUTS``), so the
FDI, supervisor and controllers are wired identically (tests/test_hardware_interface.py checks the names):

.. pydrake_system::

    name: station (hardware)
    input_ports:
    - joint_torque_commanded
    - joint_brake_commanded (optional)
    output_ports:
    - joint_position_measured
    - joint_velocity_estimated
    - wrist_wrench_measured
    - link_status

Inside: ``lcm_interface`` (drake's LcmInterfaceSystem, pumps the bus at every step) ->
``status_subscriber`` (LcmSubscriberSystem on ``link.status_channel``, through a
:class:`TolerantSerializer`: undecodable bytes become a ``malformed`` link fault, not an exception) -> ``status_decoder``
(:class:`ServoStatusDecoder`) -> the measured outputs; the inputs -> ``command_encoder``
(:class:`ServoCommandEncoder`) -> ``command_publisher`` (LcmPublisherSystem on ``link.command_channel``,
one command per control period, :data:`COMMAND_OFFSET` after each tick so it carries that tick's torque).
There is no plant, no sensor model and no fault injector on this side: the true state and the fault
schedule live in the servo board's process only. ``link_status`` reports link faults (see
:mod:`coopft_drake.hardware.link`); the supervisor brakes on them.
"""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem, ValueProducer
from pydrake.systems.lcm import LcmInterfaceSystem, LcmPublisherSystem, LcmSubscriberSystem, PySerializer

from coopft_drake.hardware.lcmtypes import servo_command_t, servo_status_t
from coopft_drake.hardware.link import (
    LINK_OK,
    LINK_STATUS_SIZE,
    LinkLimits,
    check_status,
)
from coopft_drake.hardware.messages import decode_status, make_command, tick_index, undecodable_status
from coopft_drake.plant.station import STATION_INPUTS, STATION_OUTPUTS, Station
from coopft_drake.scenario import Scenario, ScenarioError

PAIRING_SIZE = 2
"""``pairing`` vector of the status decoder (to the command encoder): the paired board's nonce as
[high 32 bits, low 32 bits] (exact in doubles; [0, 0] before the first accepted status)."""


def split_nonce(nonce: int) -> list:
    """A nonce (0 <= nonce < 2**64) -> [high 32 bits, low 32 bits] as floats (exact)."""
    nonce = int(nonce)
    return [float(nonce >> 32), float(nonce & 0xFFFFFFFF)]


def join_nonce(pair) -> int:
    """The inverse of :func:`split_nonce`."""
    return (int(pair[0]) << 32) | int(pair[1])


HARDWARE_OUTPUTS = (*STATION_OUTPUTS, "link_status")
"""Output ports of the hardware station: the simulated station's controller-side outputs, plus the link's
health (the simulated station's ``plant_state`` and ``query_object`` are truth that hardware lacks)."""

COMMAND_OFFSET_FRACTION = 1e-3
"""The command publisher fires this fraction of a period after each control tick (after the tick's
discrete updates, so the message carries the torque computed at the tick)."""


class TolerantSerializer(PySerializer):
    """drake's PySerializer for ``lcm_type``, except that bytes which do not decode become ``sentinel()``.

    LcmSubscriberSystem decodes the newest message in an update event at the simulator's next step, so a
    decode error there (``ValueError: Decode error``, or ``struct.error`` for truncated bytes) would end
    the run as an exception. With this serializer the subscriber outputs the stand-in message instead
    (:func:`coopft_drake.hardware.messages.undecodable_status` / ``undecodable_command``), which the
    decoders report as malformed. Stateless: the stand-in is made anew for each bad message.
    """

    def __init__(self, lcm_type, sentinel):
        super().__init__(lcm_type)
        self._type, self._sentinel = lcm_type, sentinel

    def __repr__(self):
        return f"TolerantSerializer({self._type.__name__})"

    def Deserialize(self, buffer, abstract_value):
        try:
            message = self._type.decode(buffer)
        except Exception:  # whatever lcm-gen's decoder raises: called from C++, it must not throw
            message = self._sentinel()
        abstract_value.set_value(message)


def make_tolerant_subscriber(channel: str, lcm_type, lcm, sentinel) -> LcmSubscriberSystem:
    """An LcmSubscriberSystem on ``channel`` whose undecodable messages become ``sentinel()``."""
    return LcmSubscriberSystem(channel, TolerantSerializer(lcm_type, sentinel), lcm)


def limits_from_scenario(scenario: Scenario) -> LinkLimits:
    return LinkLimits(scenario.link.max_missed_periods, scenario.link.max_status_age)


class ServoStatusDecoder(LeafSystem):
    """Status message -> the station's measured vectors, with the link checks of
    :func:`coopft_drake.hardware.link.check_status` at every control tick.

    .. pydrake_system::

        name: ServoStatusDecoder
        input_ports:
        - servo_status
        output_ports:
        - joint_position_measured
        - joint_velocity_estimated
        - wrist_wrench_measured
        - link_status
        - pairing

    At a tick, before this system's own update, the outputs are computed from the newest message and the
    state of the previous tick (so systems updating at the same tick read this tick's status); the
    periodic update stores the same result, which the outputs return until the next tick. When a status
    is not accepted (no new one, or a link fault) the readings of the last accepted status are held; after
    a fault everything stays latched. ``link_status``: see :data:`coopft_drake.hardware.link.LINK_STATUS_SIZE`.
    Pairing: the first accepted status fixes the board's nonce (``pairing``, see :data:`PAIRING_SIZE`; the
    command encoder copies it into every command); a later status with another nonce, or with nonce 0, is a
    ``foreign`` link fault.
    Discrete state: [link_status (6), time of the last update]; [held q, v, h]; [pairing (2)].
    """

    def __init__(self, num_joints: int, period: float, limits: LinkLimits):
        super().__init__()
        n = int(num_joints)
        self._n, self._T, self._limits = n, float(period), limits
        self._status = self.DeclareAbstractInputPort("servo_status", AbstractValue.Make(servo_status_t()))
        self._link = self.DeclareDiscreteState(BasicVector([LINK_OK, np.nan, 0.0, 0.0, -1.0, -1.0, -np.inf]))
        self._held = self.DeclareDiscreteState(3 * n)
        self._pair = self.DeclareDiscreteState(PAIRING_SIZE)
        size = LINK_STATUS_SIZE + 3 * n + PAIRING_SIZE
        self._tick = self.DeclareCacheEntry(
            "status decoder tick",
            ValueProducer(allocate=AbstractValue.Make(np.zeros(size)).Clone, calc=self._calc_tick),
            prerequisites_of_calc={self.all_input_ports_ticket(), self.xd_ticket(), self.time_ticket()},
        )
        deps = {self._tick.ticket()}
        for k, name in enumerate(STATION_OUTPUTS):
            self.DeclareVectorOutputPort(name, n, self._slice_output(LINK_STATUS_SIZE + k * n, n), prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort(
            "link_status", LINK_STATUS_SIZE, self._slice_output(0, LINK_STATUS_SIZE), prerequisites_of_calc=deps
        )
        self.DeclareVectorOutputPort(
            "pairing", PAIRING_SIZE, self._slice_output(LINK_STATUS_SIZE + 3 * n, PAIRING_SIZE), prerequisites_of_calc=deps
        )
        self.DeclarePeriodicDiscreteUpdateEvent(self._T, 0.0, self._update)

    def _slice_output(self, start: int, size: int):
        def calc(context, output):
            output.SetFromVector(self._tick.Eval(context)[start : start + size])

        return calc

    def _calc_tick(self, context, value):
        link = context.get_discrete_state(self._link).value()
        held = context.get_discrete_state(self._held).value()
        pair = context.get_discrete_state(self._pair).value()
        t = context.get_time()
        stored = link[:LINK_STATUS_SIZE]
        if t < link[-1] + self._T - 1e-9 or int(link[0]) != LINK_OK:  # already updated at this tick, or latched
            value.set_value(np.concatenate([stored, held, pair]))
            return
        s = decode_status(self._status.Eval(context), self._n)
        paired = join_nonce(pair)
        nonce_ok = s.nonce != 0 and (paired == 0 or s.nonce == paired)
        c = check_status(
            int(link[4]),
            int(link[2]),
            t,
            received=s.received,
            seq=s.seq,
            sample_time=s.time,
            well_formed=s.well_formed,
            finite=s.finite,
            limits=self._limits,
            decodable=s.decodable,
            nonce_ok=nonce_ok,
        )
        readings = np.concatenate([s.position, s.velocity, s.wrench]) if c.accept else held
        if c.accept and paired == 0:
            pair = split_nonce(s.nonce)
        fault_time = t if c.code != LINK_OK else np.nan
        bad_seq = s.seq if c.code != LINK_OK and s.received else -1
        status = [c.code, fault_time, c.missed, c.age, c.last_seq, bad_seq]
        value.set_value(np.concatenate([status, readings, pair]))

    def _update(self, context, discrete_state):
        tick = self._tick.Eval(context)
        n3 = 3 * self._n
        discrete_state.get_mutable_vector(self._link).SetFromVector(np.append(tick[:LINK_STATUS_SIZE], context.get_time()))
        discrete_state.get_mutable_vector(self._held).SetFromVector(tick[LINK_STATUS_SIZE : LINK_STATUS_SIZE + n3])
        discrete_state.get_mutable_vector(self._pair).SetFromVector(tick[LINK_STATUS_SIZE + n3 :])


class ServoCommandEncoder(LeafSystem):
    """The commanded torques and brakes -> a command message for the servo board.

    .. pydrake_system::

        name: ServoCommandEncoder
        input_ports:
        - joint_torque_commanded
        - joint_brake_commanded (optional)
        - link_status (optional)
        - pairing (optional)
        output_ports:
        - servo_command

    The message is stamped with the latest control tick t_k (``utime``), its index k (``seq``) and the
    paired board's nonce (``pairing``, from the status decoder; 0 when unconnected or not paired yet). An
    unconnected brake input means brakes released. Fail-safe: after a link fault (``link_status[0]`` > 0)
    the command is zero torque with every brake engaged, whatever the controller asks (the supervisor
    brakes too; this also covers diagrams without a supervisor). Stateless.
    """

    def __init__(self, num_joints: int, period: float):
        super().__init__()
        n = int(num_joints)
        self._n, self._T = n, float(period)
        self._tau = self.DeclareVectorInputPort("joint_torque_commanded", n)
        self._brake = self.DeclareVectorInputPort("joint_brake_commanded", n)
        self._link = self.DeclareVectorInputPort("link_status", LINK_STATUS_SIZE)
        self._pair = self.DeclareVectorInputPort("pairing", PAIRING_SIZE)
        self.DeclareAbstractOutputPort(
            "servo_command",
            lambda: AbstractValue.Make(servo_command_t()),
            self._calc,
            prerequisites_of_calc={self.all_input_ports_ticket(), self.time_ticket()},
        )

    def _calc(self, context, output):
        k = tick_index(context.get_time(), self._T)
        tau = self._tau.Eval(context)
        brake = self._brake.Eval(context) if self._brake.HasValue(context) else np.zeros(self._n)
        if self._link.HasValue(context) and int(self._link.Eval(context)[0]) != LINK_OK:
            tau, brake = np.zeros(self._n), np.ones(self._n)
        nonce = join_nonce(self._pair.Eval(context)) if self._pair.HasValue(context) else 0
        output.set_value(make_command(k * self._T, k, tau, brake, nonce))


def open_lcm(url: str):
    """A DrakeLcm on ``url``; a URL that LCM refuses is a ScenarioError naming ``lcm_url``."""
    from pydrake.lcm import DrakeLcm

    try:
        return DrakeLcm(url)
    except Exception as e:  # DrakeLcm raises RuntimeError with LCM's text
        raise ScenarioError(
            "lcm_url", f"LCM cannot open {url!r}: {str(e).splitlines()[0]}", "udpm://GROUP:PORT?ttl=0, memq://"
        ) from None


def make_hardware_station(scenario: Scenario, lcm, cooperative) -> Station:
    """The hardware station diagram (named ``station``) on the bus ``lcm`` (a DrakeLcm).

    ``cooperative`` is the controller's model of the robot (geometry, nominal configuration, limits,
    inertias), built by :func:`coopft_drake.plant.cooperative.add_cooperative_plant` in a builder of its
    own: it is not part of this diagram.
    """
    n = 3 * scenario.plant.arms
    period = scenario.control.period
    link = scenario.link
    builder = DiagramBuilder()
    builder.AddNamedSystem("lcm_interface", LcmInterfaceSystem(lcm))
    sub = builder.AddNamedSystem(
        "status_subscriber", make_tolerant_subscriber(link.status_channel, servo_status_t, lcm, undecodable_status)
    )
    decoder = builder.AddNamedSystem("status_decoder", ServoStatusDecoder(n, period, limits_from_scenario(scenario)))
    builder.Connect(sub.get_output_port(), decoder.GetInputPort("servo_status"))
    encoder = builder.AddNamedSystem("command_encoder", ServoCommandEncoder(n, period))
    builder.Connect(decoder.GetOutputPort("link_status"), encoder.GetInputPort("link_status"))
    builder.Connect(decoder.GetOutputPort("pairing"), encoder.GetInputPort("pairing"))
    pub = builder.AddNamedSystem(
        "command_publisher",
        LcmPublisherSystem.Make(
            link.command_channel, servo_command_t, lcm, publish_period=period, publish_offset=COMMAND_OFFSET_FRACTION * period
        ),
    )
    builder.Connect(encoder.GetOutputPort("servo_command"), pub.get_input_port())
    for name in STATION_INPUTS:
        builder.ExportInput(encoder.GetInputPort(name), name)
    for name in HARDWARE_OUTPUTS:
        builder.ExportOutput(decoder.GetOutputPort(name), name)
    diagram = builder.Build()
    diagram.set_name("station")
    return Station(diagram=diagram, cooperative=cooperative)
