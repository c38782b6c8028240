"""Built diagrams reused across runs: a per-process cache keyed by a scenario's structure.

A campaign or a training-data generation simulates many runs that differ in a few values. Building the
diagram is part of a run's cost (the plant, its SDF parsing, the controller side), so each worker keeps
the diagrams it built (:class:`DiagramCache`) and gives every run a new default context of the one whose
structure matches, with the run's values written into it by
:meth:`coopft_drake.simulation.diagram.CoopftDiagram.set_run`, the same setter a fresh build goes through.

What a run sets (context parameters and initial state): the fault schedule (FSJF injector, LJF brakes,
JPF/JVF channels), the noise seeds (encoders, wrist F/T, fault channels, actuator current noise), the
nominal plan (trajectory) and the supervisor's goal and plan end time; the run loop reads ``duration``.

Everything else is the key (:func:`structure_key`): the scenario with those fields blanked, plus

- which fault systems need an update at every plant step (any FSJF, any LJF after the start, any frozen
  JPF, any frozen JVF: :func:`coopft_drake.plant.station.fault_updates`): a run without them does not pay
  for those Python updates;
- the plant profile's per-run draws (:func:`coopft_drake.plant.realism.resolve_realism`) that the diagram
  holds: the stiction actuators' effort limits (static friction with its spread: Drake keeps a joint
  actuator's effort limit in the plant, not in the context; the Stribeck terms follow them), and the
  link masses and inertias, joint damping, actuator gain / bias / cogging phase, wrist F/T bias and
  drift (drawn with the friction from the run seed, which keys them anyway);
- ``load_mass``, ``control.model_error`` and the start pose (``plant.load_initial_pose``): the hybrid
  controller's gains are designed on them and it holds its gains outside the context (the momentum
  FDI its model-error-scaled arms); the start pose also sets the plant's default joint angles;
- everything else the scenario holds (arm count, geometry, time step, control period, detector, model
  file, FDI and supervisor settings, known joint faults, controller kind).

So runs of the ideal profile share one diagram per (load mass, model error, fault-update flags), and
runs of the realistic profile (every seed another plant) get a diagram each.
"""

import dataclasses
import hashlib
import os
import threading
from collections import OrderedDict

import numpy as np

from coopft_drake.faults.schedule import schedule_from_scenario
from coopft_drake.plant.realism import resolve_realism
from coopft_drake.plant.station import fault_updates
from coopft_drake.scenario import Scenario, TrajectoryConfig

FRESH_ENV = "COOPFT_FRESH_DIAGRAMS"
"""Environment variable: ``1`` makes :func:`process_cache` return None, so every run builds its own diagram
(the fresh-build path, for comparisons and benchmarks)."""


def structure_key(scenario: Scenario) -> str:
    """A digest of what fixes the diagram of ``scenario``: two scenarios with the same key differ only in
    values :meth:`~coopft_drake.simulation.diagram.CoopftDiagram.set_run` writes (see the module text)."""
    per_run_free = dataclasses.replace(
        scenario,
        seed=0,
        duration=1.0,
        faults=[],
        trajectory=TrajectoryConfig(),
        replay=False,
    )
    updates = fault_updates(schedule_from_scenario(scenario.faults))
    text = repr(per_run_free) + repr(_realism_structure(scenario)) + repr(updates)  # dataclass reprs: every field
    return hashlib.sha256(text.encode()).hexdigest()


def _realism_structure(scenario: Scenario) -> tuple:
    """The per-run plant draws the built diagram holds (None where the profile leaves them inactive, so
    that runs of the ideal profile, whose draws change nothing, share a key)."""
    r = resolve_realism(scenario)

    def values(a):
        return None if a is None else np.asarray(a, dtype=float).tolist()

    actuator = None
    if r.has_actuator_model:
        phase = r.ripple_phase if np.any(r.ripple > 0) else None
        actuator = (values(r.torque_gain), values(r.torque_bias), values(phase), values(r.torque_noise), r.latency)
    wrench = (values(r.wrench_bias), values(r.wrench_drift)) if r.has_wrench_offsets else None
    return (
        values(r.viscous),
        values(r.coulomb),
        values(r.static),
        r.stribeck_velocity,
        values(r.holding_torque),
        r.brake_delay,
        values(r.mass_scale),
        values(r.inertia_scale),
        values(r.link_inertia),
        values(r.link_com),
        actuator,
        wrench,
    )


class DiagramCache:
    """Built diagrams by :func:`structure_key`, at most ``size`` of them (least recently used dropped).

    ``simulate(scenario, reuse=cache)`` (coopft_drake.simulation.run.simulate) takes its diagram from
    here. ``hits`` and ``builds`` count the look-ups. A cache belongs to one process (one thread at a
    time): a diagram is simulated by one run at a time."""

    def __init__(self, size: int = 16):
        self.size = int(size)
        self._built: OrderedDict = OrderedDict()
        self.hits = 0
        self.builds = 0

    def diagram_for(self, scenario: Scenario):
        """The built diagram (a CoopftDiagram) of ``scenario``'s structure: a cached one, or a new build
        (cached). Its per-run values are those of the scenario it was built for: a run sets its own
        (:meth:`~coopft_drake.simulation.diagram.CoopftDiagram.set_run`)."""
        from coopft_drake.simulation.diagram import build_diagram

        key = structure_key(scenario)
        built = self._built.get(key)
        if built is not None:
            self.hits += 1
            self._built.move_to_end(key)
            return built
        built = build_diagram(scenario)
        self.builds += 1
        self._built[key] = built
        while len(self._built) > self.size:
            self._built.popitem(last=False)
        return built

    def __len__(self) -> int:
        return len(self._built)


_CACHES = threading.local()


def process_cache() -> DiagramCache | None:
    """This process's DiagramCache (made on first use; campaign and training workers each have theirs,
    and so has each thread of a process, since a diagram serves one run at a time), or None when the
    environment variable ``COOPFT_FRESH_DIAGRAMS`` is ``1`` (every run builds anew)."""
    if os.environ.get(FRESH_ENV, "") == "1":
        return None
    cache = getattr(_CACHES, "cache", None)
    if cache is None:
        cache = _CACHES.cache = DiagramCache()
    return cache
