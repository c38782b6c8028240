"""Table 1's outputs from the campaign's records: table.json's content beside the paper's values,
table.md, records.parquet and figures/."""

import json
import logging
import threading
from pathlib import Path

from coopft_drake.evaluation import counting, multi_counting
from coopft_drake.evaluation.store import write_atomic
from coopft_drake.evaluation.table1_specs import SETS

log = logging.getLogger("coopft_drake")

PAPER_TABLE1 = {
    1: {"detection": 0.9361, "isolation": 0.7222, "false_alarm": 0.0667, "mtd": 0.469},
    2: {"detection": 0.9250, "isolation": 0.6861, "false_alarm": 0.0, "mtd": 0.419},
    3: {"detection": 0.9028, "isolation": 0.7444, "false_alarm": 0.0, "mtd": 0.458},
}
"""The paper's Table 1 per set (Tinós, Terra, Bergerman 2007, §6): rates as fractions, MTD [s]."""


def make_table(records: list, protocol: str, params: dict) -> dict:
    """table.json's content (without the wall times) from the records of every set (a pure function)."""
    sets = sorted({r["set"] for r in records})
    out = {
        "protocol": protocol,
        "profile": params.get("profile", "ideal"),
        "method": params.get("method", "default"),
        "split": params.get("split", "test"),
        "parameters": params,
        "sets": [],
    }
    for set_id in sets:
        mine = [r for r in records if r["set"] == set_id]
        row = {
            "set": set_id,
            "load_mass": SETS[set_id][1],
            "trajectory_group": SETS[set_id][0],
            **counting.set_table(mine),  # protocol multi: counted on each run's first fault
            "paper": PAPER_TABLE1[set_id],
        }
        if protocol == "multi":
            row["multi"] = multi_counting.multi_set_table(mine)
        out["sets"].append(row)
    return out


def preload_output_libraries() -> threading.Thread:
    """Imports what :func:`write_outputs` needs (matplotlib's figure and Agg canvas, pyarrow and the pandas
    that pyarrow's conversions import) on a daemon thread, started while the runs go on in the workers:
    the campaign process waits for them anyway, and these imports take about as long as the outputs. Join
    the returned thread before writing or returning (an interpreter that exits during an extension
    module's import can crash); an import that fails here fails again, with its message, where the
    outputs are written."""

    def load():
        try:  # (no backend is chosen here: write_campaign_figures does that, on the calling thread)
            import matplotlib.backends.backend_agg  # noqa: F401
            import matplotlib.figure  # noqa: F401
            import pandas  # noqa: F401
            import pyarrow.parquet  # noqa: F401
        except Exception:  # noqa: BLE001 (write_outputs reports it)
            pass

    thread = threading.Thread(target=load, name="coopft-preload-outputs", daemon=True)
    thread.start()
    return thread


def write_outputs(out: Path, records: list, result: dict) -> None:
    """records.parquet, figures/, then table.md and table.json (each written atomically)."""
    from coopft_drake.evaluation.campaign_figures import write_campaign_figures
    from coopft_drake.evaluation.records import write_parquet

    write_parquet(records, out / "records.parquet")
    try:
        write_campaign_figures(out / "figures", records, result)
    except Exception as e:  # a plotting problem must not lose the table
        log.error("campaign figures failed: %s", e)
        result["figures_error"] = str(e)
    write_atomic(out / "table.md", table_md(result))
    write_atomic(out / "table.json", json.dumps(result, indent=2) + "\n")


def _pct(x) -> str:
    return "–" if x is None else f"{100 * x:.1f} %"


def _sec(x) -> str:
    return "–" if x is None else f"{x:.3f} s"


def table_md(result: dict) -> str:
    """The table as markdown: ours beside the paper's, then per kind, per joint, the kind confusion."""
    head = (
        "| set | load | runs | detected (ours / paper) | isolated (ours / paper) | false alarms (ours / paper) "
        "| MTD (ours / paper) |"
    )
    title = (
        f"# Table 1, protocol `{result['protocol']}`, profile `{result.get('profile', 'ideal')}`, "
        f"method `{result.get('method', 'default')}`, split `{result.get('split', 'test')}` (ours / the paper's)"
    )
    lines = [title, "", head, "|---|---|---|---|---|---|---|"]
    for s in result["sets"]:
        p = s["paper"]
        runs = f"{s['faulty_runs']} + {s['fault_free_runs']}"
        det = f"{_pct(s['detection_rate'])} / {_pct(p['detection'])}"
        iso = f"{_pct(s['isolation_rate'])} / {_pct(p['isolation'])}"
        fa = f"{_pct(s['false_alarm_rate'])} / {_pct(p['false_alarm'])}"
        lines.append(f"| {s['set']} | {s['load_mass']} kg | {runs} | {det} | {iso} | {fa} | {_sec(s['mtd'])} / {p['mtd']} s |")
    lines += [""]
    notes = [
        f"set {s['set']}: {s['declarations_before_onset']} faulty runs declared a fault before the onset, "
        f"{s['failed_runs']} runs failed, {s['diverged_runs']} diverged"
        for s in result["sets"]
    ]
    lines += [f"- {n}" for n in notes]
    lines += [
        "",
        "## Per kind",
        "",
        "| set | kind | runs | detected | isolated | MTD | load at goal |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in result["sets"]:
        for kind, k in s["by_kind"].items():
            lines.append(
                f"| {s['set']} | {kind} | {k['faulty_runs']} | {_pct(k['detection_rate'])} | {_pct(k['isolation_rate'])} | "
                f"{_sec(k['mtd'])} | {_pct(k.get('at_goal_rate'))} |"
            )
    lines += ["", "## Per joint", "", "| set | fault | runs | detected | isolated | MTD |", "|---|---|---|---|---|---|"]
    for s in result["sets"]:
        for name, k in s["by_joint"].items():
            lines.append(
                f"| {s['set']} | {name} | {k['faulty_runs']} | {k['detected']} | {k['isolated']} | {_sec(k['mtd'])} |"
            )
    if result["protocol"] == "multi":
        lines += _multi_md(result)
    lines += ["", "## Confusion: injected kind (rows) against the first declared kind after the onset (columns)", ""]
    for s in result["sets"]:
        cols = list(next(iter(s["confusion"].values())).keys()) if s["confusion"] else []
        lines += [f"Set {s['set']}:", "", "| injected | " + " | ".join(cols) + " |", "|---|" + "---|" * len(cols)]
        for kind, row in s["confusion"].items():
            lines.append(f"| {kind} | " + " | ".join(str(row[c]) for c in cols) + " |")
        lines.append("")
    return "\n".join(lines)


def _multi_md(result: dict) -> list:
    """Protocol multi: per fault rank, then what happened after the first reconfiguration."""
    lines = [
        "",
        "## Two faults per run (protocol multi), per fault rank",
        "",
        "| set | pairs | rank | runs | detected | isolated | isolated (confirmed) | MTD | time to confirmed isolation |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in result["sets"]:
        m = s["multi"]
        for name, block in (("all", m), *m["by_pair"].items()):
            for rank, k in block["by_rank"].items():
                lines.append(
                    f"| {s['set']} | {name} | {rank} | {block['runs']} | {_pct(k['detection_rate'])} | "
                    f"{_pct(k['isolation_rate'])} | {_pct(k['isolation_rate_confirmed'])} | {_sec(k['mtd'])} | "
                    f"{_sec(k['mean_time_to_confirmed_isolation'])} |"
                )
    lines += [
        "",
        "| set | pairs | runs | spurious declaration after 1st reconfiguration | spurious reconfiguration | diverged "
        "| safe stops | task completed (feasible) | safe stop (infeasible) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in result["sets"]:
        m = s["multi"]
        for name, b in (("all", m), *m["by_pair"].items()):
            lines.append(
                f"| {s['set']} | {name} | {b['runs']} | {b['spurious_runs']} ({_pct(b['spurious_rate'])}) | "
                f"{b['spurious_reconfiguration_runs']} ({_pct(b['spurious_reconfiguration_rate'])}) | "
                f"{b['diverged_runs']} | {b['safe_stops']} | {b['completed_feasible']} / {b['feasible_runs']} | "
                f"{b['safe_stop_infeasible']} / {b['infeasible_runs']} |"
            )
    return lines
