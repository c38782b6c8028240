"""Running a scenario: simulate, detect divergence, write summary.json, log.npz and figures."""

import logging
import time
from pathlib import Path

from pydrake.systems.analysis import Simulator

from coopft_drake.plant.cooperative import restore_plant_model
from coopft_drake.scenario import Scenario
from coopft_drake.simulation.diagram import CoopftDiagram, build_diagram
from coopft_drake.simulation.interrupts import poll
from coopft_drake.simulation.outputs import tag_outputs, write_outputs
from coopft_drake.simulation.stepping import (  # noqa: F401 (DIVERGENCE_*: this module's names before)
    DIVERGENCE_JOINT_SPEED,
    DIVERGENCE_LOOP_ERROR,
    control_tick_boundaries,
    plant_divergence,
)
from coopft_drake.simulation.summary import (  # noqa: F401 (the log and summary builders: this module's names before)
    SQUEEZE_TRANSIENT,
    RunResult,
    collect_log,
    controller_side_final_state,
    detections_from_fdi,
    fault_fields,
    make_summary,
    supervisor_transitions,
)

log = logging.getLogger("coopft_drake")


def simulate(scenario: Scenario, out_dir=None, progress: bool = True, meshcat=None, reuse=None) -> RunResult:
    """Runs ``scenario``; writes its outputs into ``out_dir`` if given (:func:`.outputs.write_outputs`).

    Divergence stops the run early (``diverged: true``); an exception inside the simulation is logged,
    recorded in the summary (``error``) and re-raised after the outputs are written. A ``hardware: true``
    scenario runs the controller side against a servo board over LCM instead
    (:func:`coopft_drake.hardware.run.simulate_hardware`).

    ``meshcat`` (a pydrake Meshcat, simulated runs): the run is shown live there, paced at real time so
    it can be watched, and left as a recording in the viewer's Animations panel; None (the default): no
    visualizer in the diagram. ``scenario.replay`` adds replay.html and figures/animation.gif to the
    outputs, made from the logs after the run (:mod:`coopft_drake.simulation.visualization`).

    ``reuse`` (a :class:`coopft_drake.simulation.reuse.DiagramCache`, e.g. ``process_cache()``): the diagram
    comes from there (built once per structure, :func:`coopft_drake.simulation.reuse.structure_key`) and
    the run gets a new default context of it; None (the default): a diagram is built for this run. Both
    write the run's values through ``CoopftDiagram.set_run`` and give the same result. A run with
    ``meshcat`` always builds its own.
    """
    if scenario.hardware:
        from coopft_drake.hardware.run import simulate_hardware

        if meshcat is not None:
            log.warning("no live Meshcat view of a hardware run (replay: true gives its replay.html)")
        return simulate_hardware(scenario, out_dir, progress=progress)
    wall0 = time.perf_counter()
    if reuse is not None and meshcat is None:
        built = reuse.diagram_for(scenario)
    else:
        built = build_diagram(scenario, meshcat=meshcat)
    diagram = built.diagram
    simulator = Simulator(diagram)
    built = built.set_run(simulator.get_mutable_context(), scenario)
    if meshcat is not None:
        simulator.set_target_realtime_rate(1.0)
        meshcat.StartRecording(set_visualizations_while_recording=True)
    context = simulator.get_mutable_context()
    reason: list = []
    error = None
    try:
        simulator.Initialize()
        _advance_with_progress(simulator, built, scenario.duration, progress, reason)
    except BaseException as e:  # recorded (Ctrl-C included), then re-raised once the outputs exist
        error = e
        log.error("simulation failed at t = %.4f s: %s", context.get_time(), str(e) or type(e).__name__)
    wall = time.perf_counter() - wall0
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    try:
        data = collect_log(built, context, truth=True)
        data.update(controller_side_final_state(built, context))
        summary = make_summary(built, data, context.get_time(), wall, error, divergence=reason[-1] if reason else None)
    finally:  # the plant values a run writes outside its context go back to the build's
        restore_plant_model(built.cooperative)
    if summary.get("safe_stop"):
        log.warning("safe stop at t = %.3f s: %s (brakes on for the rest of the run)", *summary["safe_stop"].values())
    if out_dir is not None:
        write_outputs(Path(out_dir), built, summary, data)  # an interrupt in there leaves out_dir as it was
    if error is not None:
        if out_dir is not None:
            tag_outputs(error, out_dir)
        raise error
    return RunResult(summary=summary, log=data)


def _advance_with_progress(simulator: Simulator, built: CoopftDiagram, duration: float, progress: bool, reason: list) -> None:
    """Advances from control tick to control tick, checking for divergence at each (a per-step monitor
    would cost a Python call every plant step)."""
    from tqdm import tqdm

    context = simulator.get_mutable_context()
    boundaries = control_tick_boundaries(built.scenario)
    with tqdm(total=duration, unit="s", desc="simulating", delay=3.0, disable=not progress, leave=False) as bar:
        for k, t in enumerate(boundaries):
            poll()  # a Ctrl-C or SIGTERM recorded by polled_interrupts stops the run here
            simulator.AdvanceTo(t)
            if k % 10 == 0 or t >= duration:
                bar.update(context.get_time() - bar.n)
            why = plant_divergence(built, context)
            if why is not None:
                reason.append(why)
                log.warning("run diverged at t = %.3f s: %s", context.get_time(), why)
                break
