"""Claims as data (study.claims): every verdict is a rule applied to the claim's own stored
numbers, so it can be recomputed from claims.json alone."""

from __future__ import annotations

import json
import math

import pytest

from study.claims import (
    RULES,
    VERDICTS,
    Comparison,
    build_claims,
    claims_json,
    fig3_values,
    verdict_of,
)
from study.config import load_config


@pytest.mark.parametrize(
    ("comparison", "values", "verdict"),
    [
        (Comparison("equal", 11.0), {"a": 11.0, "b": 11.0}, "reproduced"),
        (Comparison("equal", 11.0), {"a": 11.0, "b": 5.0}, "not reproduced"),
        (Comparison("equal", 11.0), {"a": None}, "not testable here"),
        (Comparison("within_rel", 70000.0, 0.05), {"x": 69000.0}, "reproduced"),
        (Comparison("within_rel", 70000.0, 0.05), {"x": 40000.0}, "not reproduced"),
        (Comparison("all_at_most", None, 0.1), {"a": 0.05, "b": 0.09}, "reproduced"),
        (Comparison("all_at_most", None, 0.1), {"a": 0.05, "b": 0.2}, "partly"),
        (Comparison("all_at_most", None, 0.1), {"a": 0.3}, "not reproduced"),
        (
            Comparison("ratio_at_least", None, 10.0),
            {"numerator": 50, "denominator": 2},
            "reproduced",
        ),
        (Comparison("ratio_at_least", None, 10.0), {"numerator": 5, "denominator": 2}, "partly"),
        (Comparison("ratio_at_least", None, 10.0), {"numerator": 1, "denominator": 2}, "refuted"),
        (
            Comparison("virtual_beats_physical", None, 0.01),
            {"virtual@a": 0.005, "physical@a": 0.02},
            "reproduced",
        ),
        (
            Comparison("virtual_beats_physical", None, 0.01),
            {"virtual@a": 0.005, "physical@a": 0.02, "virtual@b": 0.03, "physical@b": 0.05},
            "partly",
        ),
        (
            Comparison("virtual_beats_physical", None, 0.01),
            {"virtual@a": 0.02, "physical@a": 0.01},
            "refuted",
        ),
        (
            Comparison("similar"),
            {"gap:liftoff_velocity": 0.05, "bound:liftoff_velocity": 0.1},
            "reproduced",
        ),
        (
            Comparison("similar"),
            {
                "gap:liftoff_velocity": 0.05,
                "bound:liftoff_velocity": 0.1,
                "gap:pitch": 0.2,
                "bound:pitch": 0.05,
            },
            "partly",
        ),
        (
            Comparison("similar"),
            {"gap:liftoff_velocity": 0.5, "bound:liftoff_velocity": 0.1},
            "not reproduced",
        ),
        (Comparison("fraction_at_least", None, 0.9), {"successes": 9, "trials": 10}, "reproduced"),
        (Comparison("fraction_at_least", None, 0.9), {"successes": 3, "trials": 10}, "partly"),
        (Comparison("not_testable"), {"a": 1.0}, "not testable here"),
    ],
)
def test_each_rule_gives_the_verdict_its_numbers_call_for(comparison, values, verdict):
    assert comparison.rule in RULES and verdict in VERDICTS
    assert verdict_of(comparison, values) == verdict


def _row(**kw):
    base = {"status": "ok", "solver": "", "variant": "", "success": True}
    return {**base, **kw}


ROWS = [
    _row(scenario="biped_leap", backend="traction_qp", solver="daqp", variant="unlevel", qp_nnz=11),
    _row(scenario="biped_leap", backend="decoupled", variant="unlevel"),
    _row(scenario="biped_leap", backend="decoupled", variant="uneven", success=False),
    _row(
        scenario="monoped_leap",
        backend="decoupled",
        variant="paper",
        liftoff_velocity_error=0.46,
        pitch_error_at_liftoff=0.003,
        step_time_median_us=20.0,
    ),
    _row(
        scenario="monoped_leap",
        backend="mpc",
        solver="daqp",
        variant="paper",
        liftoff_velocity_error=0.36,
        pitch_error_at_liftoff=-0.046,
        step_time_p99_us=4000.0,
    ),
    _row(scenario="monoped_leap", backend="decoupled", variant="x", status="error"),
]


def test_claims_json_alone_reproduces_every_verdict():
    """Write claims.json, read it back, recompute each verdict from its own values."""
    claims = build_claims(ROWS, {"mpc_paper_form": {"nnz_H": 70000, "horizon": 100}}, _none)
    data = json.loads(json.dumps(claims_json(claims)))
    assert len({c["id"] for c in data}) == len(data)
    for claim in data:
        assert claim["verdict"] in VERDICTS
        assert verdict_of(claim["comparison"], claim["values"]) == claim["verdict"], claim["id"]
        assert (claim["section"] and claim["statement"] and claim["comparison"]["reason"]) or (
            claim["verdict"] == "not testable here"
        )
    by_id = {c["id"]: c for c in data}
    assert by_id["qp_nonzeros"]["verdict"] == "reproduced"
    assert by_id["mpc_nonzeros"]["verdict"] == "reproduced"
    fig6 = by_id["fig6_biped"]["values"]
    assert (fig6["successes"], fig6["trials"]) == (1.0, 2.0)
    # 1 of 2: Wilson's interval is centred on 0.5 with half-width
    # z / (1 + z^2/n) * sqrt(p (1 - p) / n + z^2 / (4 n^2)), n = 2, p = 1/2 (closed form)
    z = 1.959963984540054
    half = z * math.sqrt(0.25 / 2 + z * z / 16) / (1 + z * z / 2)
    assert fig6["success_ci95_low"] == pytest.approx(0.5 - half, rel=1e-9)
    assert fig6["success_ci95_high"] == pytest.approx(0.5 + half, rel=1e-9)
    assert by_id["fig6_biped"]["verdict"] == "partly"
    assert by_id["fig4_paper_template_reaches_target"]["verdict"] == "not reproduced"
    assert by_id["hierarchical_cheaper"]["values"] == {"numerator": 4000.0, "denominator": 20.0}
    # the similarity gaps come from the rows: |0.46 - 0.36| and ||0.003| - |-0.046||
    sim = by_id["fig4_mpc_similar_paper"]["values"]
    assert sim["gap:liftoff_velocity"] == pytest.approx(0.10)
    assert sim["gap:pitch"] == pytest.approx(0.043)
    assert by_id["less_reliant_on_model"]["verdict"] == "not testable here"


def _none(*args):
    return None


def test_fig3_grid_compares_the_virtual_and_physical_com_with_slip():
    """The hopper's virtual CoM tracks SLIP better than the physical CoM at every grid point,
    and both gaps grow with the initial pitch error (the O(phi, phidot) remainder of (13))."""
    values, grid = fig3_values(load_config())
    assert "rad" in grid and "kappa" in grid
    points = [k.split("@", 1)[1] for k in values if k.startswith("virtual@")]
    assert len(points) == 9
    for p in points:
        assert values[f"virtual@{p}"] < values[f"physical@{p}"]
    small = values["virtual@e0=0.25,kappa=1x"]
    large = values["virtual@e0=1,kappa=1x"]
    assert small < large


def test_the_model_reliance_verdict_is_computed_from_a_sweep(tmp_path):
    """A small one-factor-at-a-time sweep of the body mass error, traction QP and MPC: the
    claim's totals are each backend's swing from its own nominal trial, and its verdict is
    the rule applied to them."""
    from study.sweep import load_sweep, run_sweep
    from study.sweep.verdict import model_reliance_claim

    path = tmp_path / "s.toml"
    path.write_text(
        '[sweep]\nscenario = "monoped_leap"\nbackends = ["traction_qp:daqp", "mpc:daqp"]\n'
        'variants = ["improved"]\n[sweep.oat]\n"mismatch.mass" = [-0.2, 0.2]\n'
    )
    run_sweep(load_sweep(path), tmp_path / "o")
    claim = model_reliance_claim(tmp_path / "o", {})
    data = claim.to_json()
    assert data["values"]["numerator"] is not None and data["values"]["denominator"] is not None
    assert verdict_of(data["comparison"], data["values"]) == data["verdict"] != ""
    assert {k for k in data["values"] if k.startswith("total:")} == {
        "total:monoped_leap: traction_qp/daqp/improved",
        "total:monoped_leap: mpc/daqp/improved",
    }


def test_rows_that_never_lift_off_miss_an_all_at_most_claim():
    """A row that ran but never lifted off (a slip) has no liftoff error: it counts as a
    miss, not as a missing number (the paper template 'attains the target' is not judged
    'not testable' when it slips)."""
    rule = Comparison("all_at_most", None, 0.1, "")
    assert verdict_of(rule, {"a": 0.01, "no_liftoff": 0.0}) == "reproduced"
    assert verdict_of(rule, {"a": 0.01, "no_liftoff": 1.0}) == "partly"
    assert verdict_of(rule, {"no_liftoff": 2.0}) == "not reproduced"
    assert verdict_of(rule, {"no_liftoff": 0.0}) == "not testable here"
    rows = [
        _row(scenario="monoped_leap", backend="decoupled", variant="paper", liftoff_time_s=None,
             liftoff_velocity_error=None, pitch_error_at_liftoff=None),
        _row(scenario="monoped_leap", backend="decoupled", variant="improved",
             liftoff_time_s=0.27, liftoff_velocity_error=0.002, pitch_error_at_liftoff=0.001),
    ]  # fmt: skip
    claims = {c.id: c for c in build_claims(rows, {}, lambda *a: None)}
    target = claims["fig4_paper_template_reaches_target"]
    assert target.values["no_liftoff"] == 1.0 and target.verdict == "not reproduced"
    assert claims["fig4_pitch_converges"].verdict == "partly"


def test_the_mpc_cost_claim_shows_the_papers_form_beside_the_studys():
    """The monoped's claims pass times whole re-plans in the paper's form; the MPC cost
    claim lists them beside the form the study runs (both forms, as the issue asks)."""
    extra = {
        "mpc_paper_form": {"horizon": 100, "solver": "daqp", "replan_median_us": 9000.0,
                           "replan_p90_us": 9500.0, "nnz_H": 70000, "variables": 300,
                           "constraints": 100},
    }  # fmt: skip
    claims = {c.id: c for c in build_claims(ROWS, extra, lambda *a: None)}
    cost = claims["mpc_cost"]
    assert cost.values["mpc/paper form/daqp median"] == 9000.0
    assert cost.values["mpc/paper form/daqp p90"] == 9500.0
    assert "paper's form" in cost.quantity and cost.verdict == "not testable here"


def test_the_monoped_claims_time_the_paper_form():
    from study.scenarios import get_scenario

    paper = get_scenario("monoped_leap").claims(load_config())["mpc_paper_form"]
    assert paper["nnz_H"] == 70000
    assert 0 < paper["replan_median_us"] <= paper["replan_p90_us"]
