"""What the campaign scripts share: running records in parallel and writing their results."""

import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path


def run_records(fn, jobs: list, workers: int, chunksize: int = 2) -> tuple:
    """(records in job order, wall time [s]) of ``fn`` over ``jobs`` on ``workers`` processes."""
    t0 = time.perf_counter()
    if workers == 1:
        records = [fn(j) for j in jobs]
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            records = list(pool.map(fn, jobs, chunksize=chunksize))
    return records, time.perf_counter() - t0


def write_results(out_dir, records: list, result: dict) -> None:
    """``records.json`` (one entry per run) and ``table.json`` (the result) in ``out_dir``; prints the result."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "records.json").write_text(json.dumps(records, indent=1))
    (out / "table.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))
