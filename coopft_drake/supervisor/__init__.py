"""The supervisor (paper §3, Fig 1): from declared faults to controller switch and trajectory replanning.

Modules: :mod:`~coopft_drake.supervisor.records` (the codes and vector records of its signals),
:mod:`~coopft_drake.supervisor.checks` (is the reconfigured law possible, reachable goal, strategy,
active test decision), :mod:`~coopft_drake.supervisor.logic` (the pure step function),
:mod:`~coopft_drake.supervisor.supervisor` (the LeafSystem), :mod:`~coopft_drake.sensors.link_status`
(the hardware link record it reads).
"""

from coopft_drake.supervisor.supervisor import Supervisor

__all__ = ["Supervisor"]
