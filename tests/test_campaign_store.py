"""Campaign directory: atomic run files with checksums, parameter manifest (coopft_drake.evaluation.store)."""

import json

import pytest

from coopft_drake.evaluation.store import CampaignParamsError, CampaignStore, CorruptRecord, decode_record, encode_record

PARAMS = {"sets": [1], "protocol": "paper", "runs_per_class": 1, "seed": 0}


def record(run=0, seed=5):
    return {"set": 1, "run": run, "seed": seed, "fault": None, "detections": [], "wall_time": 0.5}


def test_record_roundtrip_and_corruption_is_detected():
    text = encode_record(record())
    assert decode_record(text) == record()
    with pytest.raises(CorruptRecord, match="JSON"):
        decode_record(text[: len(text) // 2])  # truncated
    with pytest.raises(CorruptRecord, match="checksum"):
        decode_record(text.replace('"seed": 5', '"seed": 6'))  # garbled but valid JSON
    with pytest.raises(CorruptRecord):
        decode_record("[]")


def test_store_saves_loads_and_rejects_bad_files(tmp_path):
    store = CampaignStore(tmp_path, PARAMS)
    store.open()
    store.save(record(0))
    store.save(record(1))
    assert store.load(1, 0, {"seed": 5}) == record(0)
    assert store.load(1, 2, {"seed": 5}) is None  # not there
    assert store.load(1, 1, {"seed": 7}) is None  # another run's record at that place
    p = store.path(1, 0)
    p.write_bytes(p.read_bytes()[:20])
    assert store.load(1, 0, {"seed": 5}) is None  # truncated: redo
    assert not list(tmp_path.rglob("*.tmp"))


def test_store_refuses_other_parameters(tmp_path):
    CampaignStore(tmp_path, PARAMS).open()
    CampaignStore(tmp_path, dict(PARAMS)).open()  # the same parameters: continue
    with pytest.raises(CampaignParamsError, match="runs_per_class 1 there, 2 now"):
        CampaignStore(tmp_path, {**PARAMS, "runs_per_class": 2}).open()
    assert json.loads((tmp_path / "campaign.json").read_text()) == PARAMS


def test_store_refuses_run_files_without_manifest_and_cleans_temporaries(tmp_path):
    store = CampaignStore(tmp_path, PARAMS)
    store.open()
    store.save(record(0))
    leftover = store.path(1, 3).with_name(".run0003.json.123.tmp")
    leftover.write_text("{")
    (tmp_path / "campaign.json").unlink()
    with pytest.raises(CampaignParamsError, match="no campaign.json"):
        CampaignStore(tmp_path, PARAMS).open()
    (tmp_path / "campaign.json").write_text(json.dumps(PARAMS))
    CampaignStore(tmp_path, PARAMS).open()
    assert not leftover.exists()


def test_a_second_campaign_on_the_same_directory_is_refused(tmp_path):
    """The directory lock: another process (here: another store) cannot open it while the first has it."""
    import subprocess
    import sys

    a = CampaignStore(tmp_path / "c", {"x": 1})
    a.open()
    code = (
        "import sys; from coopft_drake.evaluation.store import CampaignStore, CampaignParamsError\n"
        f"s = CampaignStore({str(tmp_path / 'c')!r}, {{'x': 1}})\n"
        "try:\n    s.open()\nexcept CampaignParamsError as e:\n    print(e); sys.exit(3)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 3 and "in use by another coopft evaluate" in r.stdout
