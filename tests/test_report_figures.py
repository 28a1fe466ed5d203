"""The report's figures: every figure listed for a scenario exists for it, every axis says
its quantity and unit, coinciding curves are told apart, hybrid events are marked,
snapshots run left to right in time, the animation is embedded (its frames go to the PDF),
and what a timing figure timed is written in its caption; bounds (friction cone, actuator
limits) are drawn where the results record them and said to be absent where they do not."""

from __future__ import annotations

import base64
import io
import json
import re

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from reports.plotting import Figure, plt
from reports.snapshots import ANIMATION_FRAMES
from reports.style import coincident, styles
from reports.timing import REPLAN, phases
from reports.trials import Trial, events

#: Generic figures every scenario gets (besides the paper analogs scenarios.json lists).
GENERIC = ("animation", "animation_frames", "contact", "efforts", "timing")
#: Axes whose ticks are categories (no unit applies).
CATEGORICAL = {
    "benchmark",
    "trial (backend / solver / variant)",
    "backend / solver / scenario",
    "backend / solver",
}


def figure_ids(html: str) -> set[str]:
    return set(re.findall(r'<figure id="([^"]+)"', html))


def caption(html: str, figure_id: str) -> str:
    m = re.search(
        rf'<figure id="{re.escape(figure_id)}".*?<figcaption>(.*?)</figcaption>', html, re.S
    )
    assert m, figure_id
    return m.group(1)


@pytest.fixture(scope="module")
def drawn(rich_run) -> list[dict]:
    return json.loads((rich_run.parent / "drawn.json").read_text())


def test_every_listed_and_generic_figure_exists_for_every_scenario(compare_run):
    html = (compare_run / "report.html").read_text()
    ids = figure_ids(html)
    manifest = json.loads((compare_run / "scenarios.json").read_text())
    assert set(manifest) == {"hopper_slip", "monoped_leap", "biped_leap"}
    for scenario, entry in manifest.items():
        names = [*entry["figures"], *GENERIC]
        if not any(n.endswith("snapshots") for n in names):
            names.append("snapshots")
        for name in names:
            pattern = re.compile(rf"fig-{scenario}-{name}(-[\w-]+)?$")
            assert any(pattern.match(i) for i in ids), (scenario, name)
    for variant in manifest["monoped_leap"]["variants"]:
        assert f"fig-monoped_leap-fig4-{variant}" in ids  # one Fig. 4 per template variant
    files = [p for p in (compare_run / "figures").iterdir() if not p.name.startswith(".")]
    for path in files:
        assert path.read_bytes()[:4] in (b"\x89PNG", b"GIF8"), path


def test_the_animation_is_embedded_and_the_pdf_gets_its_frames(compare_run):
    html = (compare_run / "report.html").read_text()
    for scenario in ("hopper_slip", "monoped_leap", "biped_leap"):
        m = re.search(
            rf'<figure id="fig-{scenario}-animation" class="screen"><img src="data:image/gif;'
            r'base64,([^"]+)"',
            html,
        )
        assert m, scenario
        gif = Image.open(io.BytesIO(base64.b64decode(m.group(1))))
        assert gif.n_frames == ANIMATION_FRAMES
        assert f'<figure id="fig-{scenario}-animation_frames" class="print">' in html
    assert "@media print" in html and ".screen { display: none; }" in html


def test_every_axis_has_a_quantity_and_a_unit(drawn):
    assert len(drawn) >= 20
    for fig in drawn:
        for ax in fig["axes"]:
            for label in (ax["xlabel"], ax["ylabel"]):
                assert label, (fig["title"], ax)
                assert label in CATEGORICAL or re.search(r"\[[^\]]+\]", label), (fig, label)


def test_curves_that_coincide_are_named_and_events_are_in_the_legend(drawn):
    legends = [
        x for fig in drawn for x in fig["legend"] + [y for a in fig["axes"] for y in a["legend"]]
    ]
    assert any("(= decoupled / improved)" in x for x in legends)  # the copied oracle row
    assert {"touchdown", "template mode switch", "liftoff"} <= set(legends)


def test_snapshots_run_left_to_right_in_time(drawn):
    strips = [f for f in drawn if "snapshots from touchdown to liftoff" in f["title"]]
    assert len(strips) == 3
    for fig in strips:
        for ax in fig["axes"]:
            times = [float(re.search(r"t = ([\d.]+) s", t).group(1)) for t in ax["xticks"]]
            assert len(times) >= 5 and times == sorted(times) and times[0] < times[-1]


def test_timing_captions_say_what_was_timed(compare_run):
    html = (compare_run / "report.html").read_text()
    prov = json.loads((compare_run / "provenance.json").read_text())
    for scenario in ("hopper_slip", "monoped_leap", "biped_leap"):
        text = caption(html, f"fig-{scenario}-timing")
        assert scenario in text and "Python wall clock" in text
        assert prov["cpu"] in text and "OPENBLAS_NUM_THREADS = 1" in text


def test_bounds_are_drawn_where_recorded_and_said_absent_otherwise(rich_run, compare_run):
    rich = (rich_run / "report.html").read_text()
    plain = (compare_run / "report.html").read_text()
    assert "μ = 0.8" in caption(rich, "fig-monoped_leap-contact")
    assert "not recorded" in caption(rich, "fig-hopper_slip-contact")
    efforts = caption(rich, "fig-monoped_leap-efforts")
    assert "leg 0 shank ±150 N" in efforts and "leg 0 hip ±12.5 N m" in efforts
    assert "no actuator limits are recorded" in caption(plain, "fig-monoped_leap-efforts")


def test_optional_inputs_get_their_figures_and_tables(rich_run, compare_run):
    rich = (rich_run / "report.html").read_text()
    plain = (compare_run / "report.html").read_text()
    for present in ('id="fig-bench"', '<table id="bench">'):  # bench.json
        assert present in rich and present not in plain, present
    for written in (  # compare writes these itself: horizons/<trial>.csv, timing.json
        'id="fig-monoped_leap-horizon-improved"',
        'id="fig-monoped_leap-timing_pass"',
        '<table id="monoped_leap-timing-pass">',
    ):
        assert written in rich and written in plain, written
    assert '<table id="monoped_leap-deadlines">' in plain  # the pass's own timing.json


def _trial(**columns) -> Trial:
    row = pd.Series({"scenario": "s", "backend": "decoupled", "solver": "", "variant": ""})
    return Trial(row, pd.DataFrame(columns))


def test_events_are_touchdown_mode_switch_and_liftoff():
    t = np.arange(8) * 0.001
    trial = _trial(
        t=t,
        mode=["flight", "flight", "wait", "wait", "push", "push", "flight", "flight"],
        f0_x=np.zeros(8),
        f0_z=[0, 0, 5, 5, 5, 5, 0, 0],
        contact_0=[False, False, True, True, True, True, False, False],
    )
    ev = events(trial)
    assert ev.touchdown == (0.002,) and ev.switch == (0.004,) and ev.liftoff == (0.006,)


def test_replan_steps_are_their_own_phase():
    traj = pd.DataFrame({"t": [0, 1, 2], "mode": ["wait", "wait", "push"], "replanned": [1, 0, 1]})
    assert list(phases(traj)) == [REPLAN, "wait", REPLAN]


def test_coinciding_curves_get_other_styles_and_a_note():
    y = np.linspace(0, 1, 50)
    assert coincident([[y], [y + 1e-6], [y + 0.5], [y + 0.5]]) == [None, 0, None, 2]
    assert coincident([[y, y], [y, y + 0.5]]) == [None, None]  # all quantities must agree
    trials = [_trial(t=y, phi=v) for v in (y, y.copy(), y + 0.5)]
    looks = styles(trials, key=lambda tr: [tr.traj["phi"].to_numpy()])
    assert looks[1].label.endswith("(= decoupled)") and looks[2].label == "decoupled"
    assert looks[1].linestyle != looks[0].linestyle and looks[1].linewidth < looks[0].linewidth


def test_sweep_heatmap_and_lines_label_their_units(tmp_path, monkeypatch):
    from report_data import describe

    from reports.sweep import sweep_figures

    grid = [(m, n) for m in (-0.2, 0.0, 0.2) for n in (0.0, 0.01)]
    df = pd.DataFrame(
        [
            {"backend": b, "solver": "", "p:mismatch.mass": m, "p:noise.phi": n,
             "success": m == 0.0, "liftoff_velocity_error": abs(m), "pitch_error_at_liftoff": n,
             "step_time_median_us": 20.0, "step_time_p99_us": 40.0}
            for b in ("decoupled", "mpc") for m, n in grid
        ]
    )  # fmt: skip
    drawn = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: (drawn.append(describe(fig)), close(fig)))
    made = sweep_figures(df, tmp_path)
    assert {f.key for f in made} == {"sweep", "sweep_heatmap", "sweep_step_times"}
    heat = next(d for d in drawn if any(a["title"] == "mpc" for a in d["axes"]))
    assert heat["axes"][0]["xlabel"] == "true body mass error [-]"
    assert heat["axes"][0]["ylabel"] == "pitch φ noise std [rad]"
    for fig in drawn:
        for ax in fig["axes"]:
            assert re.search(r"\[[^\]]+\]", ax["xlabel"]) and re.search(r"\[[^\]]+\]", ax["ylabel"])


def _stand_in_drawer(results, scenario, out):
    """A scenario's 'figures': one file naming the process that drew it."""
    import os

    path = out / f"{scenario}.txt"
    path.write_text(str(os.getpid()))
    return [Figure(scenario, f"drawn for {scenario}", path, scenario)]


def test_figures_drawn_on_two_processes_are_the_same_figures(compare_run, tmp_path, monkeypatch):
    """make_figures(jobs=2) draws each scenario in a worker process: the same figures, in
    the scenarios' order, as one process (a stand-in drawer records which process drew)."""
    import os

    import reports.figures as figures
    from reports.results import load_results

    monkeypatch.setattr(figures, "_scenario_figures", _stand_in_drawer)  # the fork has it
    results = load_results(compare_run)
    one = figures.make_figures(results, tmp_path / "one", jobs=1)
    two = figures.make_figures(results, tmp_path / "two", jobs=2)
    names = results.scenario_names()
    keys = [(f.key, f.caption) for f in one if f.key in names]
    assert keys == [(f.key, f.caption) for f in two if f.key in names]
    assert [k for k, _ in keys] == names
    pids = {f.path.read_text() for f in two if f.key in names}
    assert str(os.getpid()) not in pids  # drawn in the workers
