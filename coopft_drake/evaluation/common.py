"""What the campaign scripts share: running records in parallel and writing their results."""

import json
import time
from pathlib import Path


def run_records(fn, jobs: list, workers: int, failed=None) -> tuple:
    """(records in job order, wall time [s]) of ``fn`` over ``jobs``: in this process with one worker, else
    on ``workers`` spawned processes (:func:`coopft_drake.evaluation.engines.run_local`). A job whose
    process died (the simulation crashed it) gets ``failed(job, message)`` as its record; without
    ``failed`` that raises RuntimeError naming the job."""
    from coopft_drake.evaluation.engines import run_local

    def on_failure(job, message):
        if failed is None:
            raise RuntimeError(f"a campaign run could not finish ({message}): {job!r}")
        return failed(job, message)

    t0 = time.perf_counter()
    if workers == 1:
        records = [fn(j) for j in jobs]
    else:
        by_index = {}
        for k, record, error in run_local(fn, dict(enumerate(jobs)), workers):
            by_index[k] = on_failure(jobs[k], error) if error is not None else record
        records = [by_index[k] for k in range(len(jobs))]
    return records, time.perf_counter() - t0


def failed_run_fields(faulty: bool, message: str) -> dict:
    """The summary fields of a run whose process died: not completed, no declarations (it counts as not
    detected), with the error message."""
    return {
        "completed": False,
        "diverged": False,
        "detections": [],
        "first_detection_delay": None,
        "isolated_correctly": False if faulty else None,
        "false_alarm": False,
        "error": message,
    }


def write_results(out_dir, records: list, result: dict) -> None:
    """``records.json`` (one entry per run) and ``table.json`` (the result) in ``out_dir``; prints the result."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "records.json").write_text(json.dumps(records, indent=1))
    (out / "table.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
