"""Counts a finished campaign again with the current counting rules, without simulating anything.

The per-run records (``DIR/runs``) hold everything Table 1 is counted from (:mod:`coopft_drake.evaluation.counting`,
:mod:`coopft_drake.evaluation.multi_counting`); when a count is added or its rule changes, an archived
campaign is counted again from its records instead of being re-run. The outputs (table.json, table.md,
records.parquet, figures/) go to ``--out``, never inside the campaign directory, which is only read
(a run file that is not to be trusted is reported, never moved aside or redone); table.json names the
campaign it was counted from (``recounted_from``) and keeps its parameters.
Run: ``.venv/bin/python -m coopft_drake.evaluation.retable DIR --out NEW_DIR`` (DIR: a `coopft evaluate`
output). Exit 2 with one line when DIR is no finished campaign (no campaign.json, a run missing or
not to be trusted, its parameters unusable), ``--out`` is inside DIR or cannot be written.
"""

import argparse
import json
import sys
from pathlib import Path

from coopft_drake.evaluation import table1 as T
from coopft_drake.evaluation.store import CampaignStore, CorruptRecord
from coopft_drake.evaluation.table1_report import make_table, write_outputs

PARAMS = ("sets", "protocol", "runs_per_class", "fault_free", "seed", "duration", "profile", "method", "split")
"""The campaign.json keys the run list is made from."""


def load_campaign(campaign_dir) -> tuple:
    """(parameters, records in the campaign's run order) of a finished campaign directory; raises
    CorruptRecord naming the first run that is missing or cannot be trusted."""
    d = Path(campaign_dir)
    try:
        params = json.loads((d / "campaign.json").read_text())
    except (OSError, ValueError) as e:
        raise CorruptRecord(f"{d / 'campaign.json'}: not a campaign's parameters ({e})") from None
    if not isinstance(params, dict):
        raise CorruptRecord(f"{d / 'campaign.json'}: not a campaign's parameters")
    missing = [k for k in PARAMS if k not in params]
    if missing:
        raise CorruptRecord(f"{d / 'campaign.json'}: lacks {', '.join(missing)}")
    try:
        runs = T.campaign_runs_of(params)
    except (TypeError, ValueError, KeyError) as e:
        raise CorruptRecord(f"{d / 'campaign.json'}: parameters that make no run list ({e})") from None
    store = CampaignStore(d, params)  # read only: not opened, so neither locked nor compared with this code
    records = []
    for job in runs:
        try:
            records.append(store.read(job.set_id, job.run, T.spec_fields(job.spec)))
        except CorruptRecord as e:
            raise CorruptRecord(f"{store.path(job.set_id, job.run)}: {e}") from None
    return params, records


def recount(campaign_dir, out_dir) -> dict:
    """Writes the outputs of ``campaign_dir``'s records counted with the current rules to ``out_dir``;
    returns table.json's content."""
    out, camp = Path(out_dir).resolve(), Path(campaign_dir).resolve()
    if out == camp or camp in out.parents:
        raise ValueError(f"--out {out_dir}: inside the campaign's own directory (its files are kept as they are)")
    params, records = load_campaign(campaign_dir)
    result = make_table(records, params["protocol"], params)
    result["recounted_from"] = str(campaign_dir)
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    write_outputs(Path(out_dir), records, result)
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("campaign_dir")
    ap.add_argument("--out", required=True, help="where the recounted table.json, table.md, records and figures go")
    args = ap.parse_args(argv)
    try:
        recount(args.campaign_dir, args.out)
    except (CorruptRecord, ValueError) as e:
        print(f"error: {args.campaign_dir}: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # writing the outputs
        print(f"error: --out {args.out}: {e.strerror or e}", file=sys.stderr)
        return 2
    print(f"wrote {Path(args.out) / 'table.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
