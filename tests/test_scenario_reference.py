"""docs/scenario.md is generated from the scenario dataclasses and must be current."""

from pathlib import Path

from coopft_drake.scenario.reference import reference_markdown

ROOT = Path(__file__).resolve().parents[1]


def test_docs_scenario_md_is_current():
    assert (ROOT / "docs" / "scenario.md").read_text() == reference_markdown(), (
        "docs/scenario.md is stale: .venv/bin/python -m coopft_drake.scenario.reference > docs/scenario.md"
    )


def test_every_key_has_a_meaning():
    rows = [line for line in reference_markdown().splitlines() if line.startswith("| `")]
    assert len(rows) > 60
    for row in rows:
        assert row.rstrip(" |").split("|")[-1].strip(), f"undocumented key: {row}"
    text = reference_markdown()
    for key in ("`plant.profile`", "`fdi.method`", "`faults[i].kind`", "`plant.friction.coulomb`"):
        assert key in text, key
