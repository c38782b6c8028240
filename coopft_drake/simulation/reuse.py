"""Built diagrams reused across runs: a per-process cache keyed by a scenario's structure.

A campaign or a training-data generation simulates many runs that differ in a few values. Building the
diagram is part of a run's cost (the plant, its SDF parsing, the controller side), so each worker keeps
the diagrams it built (:class:`DiagramCache`) and gives every run a new default context of the one whose
structure matches, with the run's values written into it by
:meth:`coopft_drake.simulation.diagram.CoopftDiagram.set_run`, the same setter a fresh build goes through.

What a run sets (context parameters and initial state): the fault schedule (FSJF injector, LJF brakes,
JPF/JVF channels), the noise seeds (encoders, wrist F/T, fault channels, actuator current noise), the
nominal plan (trajectory), the supervisor's goal and plan end time, the load mass, the plant
profile's per-run draws (:func:`coopft_drake.plant.realism.resolve_realism`: link masses and inertias,
joint damping, static
and Coulomb friction with the Stribeck drop, actuator gain / bias / cogging phase, wrist F/T bias and
drift), and, where the arm bases are given (``plant.base_poses``; else the start pose places them), the
start pose: the plant's start configuration and the hybrid controller's design at it
(:func:`coopft_drake.simulation.controller_side.hybrid_design`). The run loop reads ``duration``. One of
these values is not in the context: a stiction actuator's effort limit (the static friction), which
Drake keeps in the plant (coopft_drake.plant.cooperative.set_plant_run writes it there, and
``simulate`` writes the build's back after the run: restore_plant_model), so a diagram serves one run at
a time. ``CoopftDiagram.set_run`` refuses a scenario of another structure.

Everything else is the key (:func:`structure_key`): the scenario with those fields blanked, plus

- which fault systems need an update at every plant step (any FSJF, any LJF after the start, any frozen
  JPF, any frozen JVF: :func:`coopft_drake.plant.station.fault_updates`): a run without them does not pay
  for those Python updates;
- which of the profile's parts the diagram has (stiction actuators, the Stribeck drop, viscous
  damping, the actuator model, wrist F/T offsets) and the profile's constants built into it (brake
  capacity and delay, nominal link inertias and centres, the Stribeck velocity, cogging amplitude and
  cycles, current noise, latency);
- ``control.model_error`` with the momentum detector (its model-error-scaled arms are built in); the
  load mass and the model error are otherwise per run (the load's inertia in the plant's context, the
  hybrid controller's design);
- everything else the scenario holds (arm count, geometry, time step, control period, detector, model
  file, FDI and supervisor settings, known joint faults, controller kind).

So runs of either profile share one diagram per set of fault-update flags.
"""

import os
import threading
from collections import OrderedDict

from coopft_drake.scenario import Scenario
from coopft_drake.simulation.structure import structure_key

__all__ = ["FRESH_ENV", "DiagramCache", "process_cache", "structure_key"]

FRESH_ENV = "COOPFT_FRESH_DIAGRAMS"
"""Environment variable: ``1`` makes :func:`process_cache` return None, so every run builds its own diagram
(the fresh-build path, for comparisons and benchmarks)."""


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
