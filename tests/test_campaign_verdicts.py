"""The scenario suite's NHC verdicts. On the short manoeuvres one drive cannot decide whether NHC
helps: its gain is within the noise of one realisation. There a scenario's
``[expectations.nhc_verdict]`` names the campaign that decides (``campaigns/<name>.toml``, six world
seeds), the configuration, and the verdict per realism profile (stereovo/verdict.py: bootstrap
interval of the geometric-mean ratio and signed-rank test, at 95 %). The single-drive bounds beside
it stay as regression bars (NHC may not cost more than a fifth on that drive).

The default run checks the campaign's committed records (``results/campaigns/<name>/records.parquet``,
re-made by ``stereovo campaign``) still give every verdict a scenario states, so that neither can
change without the other; ``pytest -m campaign`` runs the campaign again with today's estimator
(about an hour here on two cores) and checks the same verdicts.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from stereovo import simulated
from stereovo.campaign_report import expected_verdict_mismatches, group_ratios

REPO = Path(__file__).resolve().parents[1]


def stated_verdicts() -> dict[str, dict[str, dict]]:
    """{campaign: {scenario: its [expectations.nhc_verdict]}} over the suite's scenarios."""
    out: dict[str, dict[str, dict]] = {}
    for path in simulated.suite_scenarios(slow=False) + simulated.suite_scenarios(slow=True):
        doc = tomllib.loads(path.read_text())
        expected = doc.get("expectations", {}).get("nhc_verdict")
        if expected is not None:
            out.setdefault(expected.get("campaign", ""), {})[doc["name"]] = expected
    return out


def committed_rows(campaign: str) -> list[dict]:
    import pyarrow.parquet as pq

    path = REPO / "results" / "campaigns" / campaign / "records.parquet"
    assert path.is_file(), f"an [expectations.nhc_verdict] names campaign {campaign!r}, but {path} is not in the repository"
    return pq.read_table(path).to_pylist()


def committed_ratios(campaign: str):
    return group_ratios(committed_rows(campaign))


def mismatches(campaign: str, ratios) -> list[str]:
    """Every stated verdict of ``campaign`` the ratios contradict, one line each."""
    return [line for name, expected in stated_verdicts()[campaign].items()
            for line in expected_verdict_mismatches(name, expected, ratios)]  # fmt: skip


def test_the_short_manoeuvres_state_campaign_verdicts():
    """Every short manoeuvre of the suite whose NHC gain one drive cannot decide states its verdict."""
    stated = {name for by_scenario in stated_verdicts().values() for name in by_scenario}
    manoeuvres = {"straight_200m", "turn_90", "s_curve", "roundabout", "stop_and_go", "u_turn", "hill", "misaligned_mount"}
    assert manoeuvres <= stated, f"no [expectations.nhc_verdict] in {sorted(manoeuvres - stated)}"


@pytest.mark.parametrize("campaign", sorted(stated_verdicts()) or ["(none)"])
def test_committed_campaign_records_give_the_stated_verdicts(campaign):
    if campaign == "(none)":
        pytest.skip("no scenario states an NHC verdict")
    assert (REPO / "campaigns" / f"{campaign}.toml").is_file(), f"campaigns/{campaign}.toml not found"
    problems = mismatches(campaign, committed_ratios(campaign))
    assert not problems, "\n".join(problems)


def test_mutation_swapped_estimators_contradict_the_stated_verdicts():
    """The check can fail: records with VO and VO+NHC swapped turn the misaligned mount's "hurts"
    into "helps", and it says so, naming the scenario, profile and configuration."""
    rows = committed_rows("nhc_gain")
    for r in rows:
        r["vo_rel_pct"], r["vo_nhc_rel_pct"] = r["vo_nhc_rel_pct"], r["vo_rel_pct"]
    expected = stated_verdicts()["nhc_gain"]["misaligned_mount"]
    problems = expected_verdict_mismatches("misaligned_mount", expected, group_ratios(rows))
    assert problems and all("misaligned_mount (" in p and "'hurts'" in p and "helps at 95 %" in p for p in problems)
    assert expected_verdict_mismatches("misaligned_mount", {**expected, "foggy": "hurts"}, committed_ratios("nhc_gain"))
    assert expected_verdict_mismatches("turn_90", {"campaign": "nhc_gain", "clean": "better"}, committed_ratios("nhc_gain"))


@pytest.mark.slow
@pytest.mark.campaign
@pytest.mark.render
@pytest.mark.parametrize("campaign", sorted(stated_verdicts()) or ["(none)"])
def test_the_campaign_run_today_gives_the_stated_verdicts(campaign, tmp_path):
    """The campaign again, with today's estimator, at the size its committed records were made at."""
    import pyarrow.parquet as pq

    from stereovo.campaign import load_campaign, run_campaign

    if campaign == "(none)":
        pytest.skip("no scenario states an NHC verdict")
    committed = committed_rows(campaign)
    (w, h), = {(r["width"], r["height"]) for r in committed}  # fmt: skip
    spec = load_campaign(REPO / "campaigns" / f"{campaign}.toml", seeds=len({r["seed"] for r in committed}), size=(w, h))
    run_campaign(spec, tmp_path / campaign, workers=2)
    problems = mismatches(campaign, group_ratios(pq.read_table(tmp_path / campaign / "records.parquet").to_pylist()))
    assert not problems, "\n".join(problems)
