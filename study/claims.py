"""The paper's claims as data: what each says, what we measured, and a verdict computed by code.

A :class:`Claim` holds the paper's statement (section and a short quote), the quantity we
measure with its unit, the measured ``values``, a :class:`Comparison` (a named rule, a
reference and a threshold, and why that threshold) and the ``verdict`` that
:func:`verdict_of` computes from ``values`` and the comparison alone. ``claims.json`` is the
list of claims; :func:`verdict_of` applied to any of its entries gives its verdict again
(``tests/test_claims.py`` recomputes every one), so nothing in the report is a verdict
written by hand. ``rests_on`` names the summary rows or files the values come from.

Verdicts: ``reproduced``, ``partly``, ``not reproduced``, ``refuted`` (the measurement
contradicts the claim's direction), ``not testable here``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from study.cases import CONFIDENCE, success_interval

__all__ = [
    "RULES",
    "VERDICTS",
    "Claim",
    "Comparison",
    "build_claims",
    "claims_json",
    "fig3_values",
    "verdict_of",
]

VERDICTS = ("reproduced", "partly", "not reproduced", "refuted", "not testable here")

Values = Mapping[str, float | None]


@dataclass(frozen=True)
class Comparison:
    """How the measured values are judged.

    Attributes
    ----------
    rule : str
        A key of :data:`RULES`.
    reference : float or None
        The paper's number the values are compared with, where it gives one.
    threshold : float or None
        The rule's tolerance or bound, in the claim's unit (or relative, as the rule says).
    reason : str
        Why this threshold: what it means physically or what the paper's wording allows.
    """

    rule: str
    reference: float | None = None
    threshold: float | None = None
    reason: str = ""


@dataclass(frozen=True)
class Claim:
    """One claim of the paper against this study (module docstring)."""

    id: str
    section: str
    statement: str
    quantity: str
    unit: str
    values: dict[str, float | None]
    comparison: Comparison
    verdict: str = ""
    rests_on: tuple[str, ...] = ()
    notes: str = ""
    #: Its values are wall-clock measurements (they differ between identical runs;
    #: ``study diff`` leaves them out like the summary's timing columns).
    timing: bool = False

    def judged(self) -> Claim:
        """This claim with its verdict computed from its own values."""
        return replace(self, verdict=verdict_of(self.comparison, self.values))

    def to_json(self) -> dict[str, Any]:
        """JSON-safe dict (non-finite numbers become null)."""
        out = asdict(self)
        out["values"] = {k: _finite(v) for k, v in self.values.items()}
        out["rests_on"] = list(self.rests_on)
        return out


def _finite(v: float | None) -> float | None:
    if v is None or isinstance(v, bool):
        return v
    v = float(v)
    return v if math.isfinite(v) else None


def _known(values: Values, prefix: str = "") -> list[float]:
    return [
        float(v)
        for k, v in values.items()
        if k.startswith(prefix) and v is not None and math.isfinite(float(v))
    ]


# --------------------------------------------------------------------------- the rules
def _equal(c: Comparison, values: Values) -> str:
    got = _known(values)
    if not got or c.reference is None:
        return "not testable here"
    return "reproduced" if all(v == c.reference for v in got) else "not reproduced"


def _within_rel(c: Comparison, values: Values) -> str:
    got = _known(values)
    if not got or c.reference is None or c.threshold is None:
        return "not testable here"
    ok = [abs(v - c.reference) <= c.threshold * abs(c.reference) for v in got]
    return "reproduced" if all(ok) else "partly" if any(ok) else "not reproduced"


def _all_at_most(c: Comparison, values: Values) -> str:
    """Every value <= threshold; ``no_liftoff`` (a count, when given) are rows that ran but
    never lifted off (a slip, a fall): each a value that missed."""
    missed = int(values.get(NO_LIFTOFF) or 0)
    got = _known({k: v for k, v in values.items() if k != NO_LIFTOFF})
    if (not got and not missed) or c.threshold is None:
        return "not testable here"
    ok = [v <= c.threshold for v in got] + [False] * missed
    return "reproduced" if all(ok) else "partly" if any(ok) else "not reproduced"


#: The value key of :func:`_all_at_most` that counts rows without a liftoff.
NO_LIFTOFF = "no_liftoff"


def _ratio_at_least(c: Comparison, values: Values) -> str:
    """``numerator / denominator >= threshold`` ("significantly more", e.g. 10x)."""
    num, den = values.get("numerator"), values.get("denominator")
    if num is None or den is None or c.threshold is None or not den > 0:
        return "not testable here"
    ratio = float(num) / float(den)
    if ratio >= c.threshold:
        return "reproduced"
    return "partly" if ratio > 1 else "refuted"


def _virtual_beats_physical(c: Comparison, values: Values) -> str:
    """Fig. 3: at every point ``virtual@X`` <= threshold and < ``physical@X``."""
    points = [k.split("@", 1)[1] for k in values if k.startswith("virtual@")]
    pairs: list[tuple[float, float]] = []
    for p in points:
        v, ph = values[f"virtual@{p}"], values.get(f"physical@{p}")
        if v is not None and ph is not None:
            pairs.append((float(v), float(ph)))
    if not pairs or c.threshold is None:
        return "not testable here"
    threshold = c.threshold
    closer = [v < ph for v, ph in pairs]
    close = [v <= threshold for v, _ in pairs]
    if all(closer) and all(close):
        return "reproduced"
    if not any(closer):
        return "refuted"
    return "partly"


def _similar(c: Comparison, values: Values) -> str:
    """Fig. 4 similarity: every ``gap:<name>`` <= its ``bound:<name>``; ``partly`` when the
    liftoff-velocity gap (the paper's headline) holds but another does not."""
    names = [k.split(":", 1)[1] for k in values if k.startswith("gap:")]
    judged = {}
    for n in names:
        gap, bound = values.get(f"gap:{n}"), values.get(f"bound:{n}")
        if gap is not None and bound is not None:
            judged[n] = float(gap) <= float(bound)
    if not judged:
        return "not testable here"
    if all(judged.values()):
        return "reproduced"
    return "partly" if judged.get("liftoff_velocity", False) else "not reproduced"


def _fraction_at_least(c: Comparison, values: Values) -> str:
    """``successes / trials`` >= threshold: reproduced; some success: partly."""
    k, n = values.get("successes"), values.get("trials")
    if k is None or not n or c.threshold is None:
        return "not testable here"
    rate = float(k) / float(n)
    return "reproduced" if rate >= c.threshold else "partly" if k else "not reproduced"


def _not_testable(c: Comparison, values: Values) -> str:
    return "not testable here"


#: Every rule by name: (comparison, values) -> verdict.
RULES: dict[str, Callable[[Comparison, Values], str]] = {
    "equal": _equal,
    "within_rel": _within_rel,
    "all_at_most": _all_at_most,
    "ratio_at_least": _ratio_at_least,
    "virtual_beats_physical": _virtual_beats_physical,
    "similar": _similar,
    "fraction_at_least": _fraction_at_least,
    "not_testable": _not_testable,
}


def verdict_of(comparison: Comparison | Mapping[str, Any], values: Values) -> str:
    """The verdict of ``values`` under ``comparison`` (a :class:`Comparison` or its dict)."""
    c = comparison if isinstance(comparison, Comparison) else Comparison(**comparison)
    return RULES[c.rule](c, values)


# --------------------------------------------------------------------------- the claims
def _rows(rows: Iterable[Mapping[str, Any]], **match: str) -> list[Mapping[str, Any]]:
    return [
        r for r in rows if r.get("status") == "ok" and all(r.get(k) == v for k, v in match.items())
    ]


def _num(row: Mapping[str, Any], key: str) -> float | None:
    v = row.get(key)
    if v is None or isinstance(v, bool):
        return None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def _label(row: Mapping[str, Any]) -> str:
    return "/".join(p for p in (row["backend"], row.get("solver"), row.get("variant")) if p)


def _where(**match: str) -> str:
    return "summary.csv: " + ", ".join(f"{k}={v}" for k, v in match.items())


def _nnz_claims(rows: Sequence[Mapping[str, Any]], extra: Mapping[str, Any]) -> list[Claim]:
    qp = _rows(rows, scenario="biped_leap", backend="traction_qp")
    mpc = extra.get("mpc_paper_form") or {}
    return [
        Claim(
            "qp_nonzeros",
            "Sec. IV-B2.b",
            "the total number of nonzeros in the objective and constraint matrices in the QP "
            "of Sec. III-B is 11",
            "nonzeros of the biped's traction QP in the paper's counting (objective upper "
            "triangle + orthogonality row (28))",
            "-",
            {_label(r): _num(r, "qp_nnz") for r in qp},
            Comparison("equal", 11.0, None, "a count: exact equality"),
            rests_on=(_where(scenario="biped_leap", backend="traction_qp"),),
        ),
        Claim(
            "mpc_nonzeros",
            "Sec. IV-B2.b",
            "the number of nonzeros in H (44) in the MPC is approximately 70000",
            f"nnz of the condensed Hessian H of App. D in the paper's form, N = "
            f"{mpc.get('horizon', 'n/a')}",
            "-",
            {"paper form": _finite(mpc.get("nnz_H"))},
            Comparison("within_rel", 70000.0, 0.05, "'approximately': within 5 %"),
            rests_on=("claims.json input: the MPC's paper-form problem at touchdown",),
        ),
    ]


@dataclass(frozen=True)
class _CostNumbers:
    """The numbers of the timing claims and what they are: the QP's and the MPC's cost per
    trial, the MPC over decoupled ratio (numerator, denominator) [us], a phrase each saying
    what was timed, and the rows or files they rest on (qp, mpc, decoupled)."""

    qp: dict[str, float | None]
    qp_what: str
    mpc: dict[str, float | None]
    mpc_what: str
    ratio: tuple[float | None, float | None]
    ratio_what: str
    rests_on: tuple[str, str, str]


def _of(rows: Sequence[Mapping[str, Any]], **match: str) -> list[Mapping[str, Any]]:
    """Timing-pass rows (``study.timing_pass.COLUMNS``) whose fields equal ``match``."""
    return [r for r in rows if all(r.get(k) == v for k, v in match.items())]


def _pass_numbers(timing: Sequence[Mapping[str, Any]], cpu: str) -> _CostNumbers:
    """The timing claims' numbers from the timing pass (the controller replayed alone in one
    process, the median over its repeats)."""
    mono = {"scenario": "monoped_leap"}
    qp = _of(timing, **mono, backend="traction_qp", phase="anchoring")
    replan = _of(timing, **mono, backend="mpc", phase="mpc_replan")
    dec = _of(timing, **mono, backend="decoupled", phase="anchoring")
    mpc: dict[str, float | None] = {}
    for r in replan:
        mpc[f"{_label(r)} median"] = _num(r, "median_us")
        mpc[f"{_label(r)} p90"] = _num(r, "p90_us")
    medians = [v for v in (_num(r, "median_us") for r in replan) if v is not None]
    dec_known = [v for v in (_num(r, "median_us") for r in dec) if v is not None]
    where = (
        f"timing pass: Python wall clock of the controller replayed alone in one process on "
        f"{cpu or 'this CPU'}, median over the repeats"
    )
    return _CostNumbers(
        {_label(r): _num(r, "median_us") for r in qp},
        f"median time of the traction QP backend's compute per stance step, QP build and "
        f"solve, monoped ({where})",
        mpc,
        f"median and p90 of a whole MPC re-plan (relinearize, discretize, condense, solve) "
        f"in the form the study ran, monoped ({where})",
        (min(medians) if medians else None, max(dec_known) if dec_known else None),
        "the cheapest MPC re-plan (median) over the costliest decoupled anchoring step "
        f"(median), monoped ({where})",
        (
            _in_pass("traction_qp", "anchoring"),
            _in_pass("mpc", "mpc_replan"),
            _in_pass("decoupled", "anchoring"),
        ),
    )


def _in_pass(backend: str, phase: str) -> str:
    return f"timing.json: scenario=monoped_leap, backend={backend}, phase={phase}"


def _loop_numbers(rows: Sequence[Mapping[str, Any]], cpu: str) -> _CostNumbers:
    """The timing claims' numbers from the closed loop's summary (no timing pass ran)."""
    qp = _rows(rows, scenario="monoped_leap", backend="traction_qp")
    mpc = _rows(rows, scenario="monoped_leap", backend="mpc")
    dec = _rows(rows, scenario="monoped_leap", backend="decoupled")
    mpc_step = [_num(r, "step_time_p99_us") for r in mpc]
    mpc_known = [v for v in mpc_step if v is not None]
    dec_known = [v for v in (_num(r, "step_time_median_us") for r in dec) if v is not None]
    where = f"Python wall clock on {cpu or 'this CPU'}, closed loop, 1 BLAS thread"
    return _CostNumbers(
        {_label(r): _num(r, "solve_time_median_us") for r in qp},
        f"median solver time of the monoped's traction QP per solve ({where})",
        {_label(r): v for r, v in zip(mpc, mpc_step)},
        f"p99 controller time per step of the MPC, i.e. a whole re-plan (linearization, "
        f"condensing, solve) ({where})",
        (min(mpc_known) if mpc_known else None, max(dec_known) if dec_known else None),
        "the cheapest MPC re-plan (p99 step) over the costliest decoupled step (median), "
        f"monoped ({where})",
        (
            _where(scenario="monoped_leap", backend="traction_qp"),
            _where(scenario="monoped_leap", backend="mpc"),
            _where(scenario="monoped_leap", backend="decoupled"),
        ),
    )


#: What the paper-form MPC timing is (``mpc_paper_form`` of the monoped's claims).
PAPER_FORM_NOTE = "warm re-plans at the touchdown state, one per re-plan period (wall clock)"


def _cost_claims(
    rows: Sequence[Mapping[str, Any]],
    cpu: str,
    timing: Sequence[Mapping[str, Any]] = (),
    extra: Mapping[str, Any] | None = None,
) -> list[Claim]:
    """QP cost, MPC cost (the study's form and, from ``extra``, the paper's) and the ratio
    of the two anchorings: from the timing pass when it ran (``timing``), else from the
    closed loop's summary ``rows``."""
    n = _pass_numbers(timing, cpu) if timing else _loop_numbers(rows, cpu)
    paper = (extra or {}).get("mpc_paper_form") or {}
    mpc = dict(n.mpc)
    mpc_what = n.mpc_what
    if "replan_median_us" in paper:  # the paper's form, timed by the monoped's claims pass
        label = f"mpc/paper form/{paper.get('solver', '')}"
        mpc[f"{label} median"] = paper["replan_median_us"]
        mpc[f"{label} p90"] = paper["replan_p90_us"]
        mpc_what += (
            f"; and the paper's form (N = {paper.get('horizon')}, its three inputs per stage, "
            f"{paper.get('solver')}) timed over {PAPER_FORM_NOTE}"
        )
    return [
        Claim(
            "qp_cost",
            "Sec. IV-B2.b",
            "[the QP] is solved onboard Minitaur's embedded 180MHz Cortex-M4 microcontroller "
            "in a few hundred microseconds",
            n.qp_what,
            "us",
            n.qp,
            Comparison(
                "not_testable",
                None,
                None,
                "the claim is about a Cortex-M4 in C; this study runs Python on a desktop "
                "CPU, so it reports its own numbers beside the paper's",
            ),
            rests_on=(n.rests_on[0],),
            timing=True,
        ),
        Claim(
            "mpc_cost",
            "Sec. IV-B2.b",
            "the latter [the MPC] takes about 120ms on a desktop processor",
            mpc_what,
            "us",
            mpc,
            Comparison(
                "not_testable",
                120000.0,
                None,
                "MATLAB's solvers vs this implementation: a time is a property of the "
                "implementation; the ratio claim (hierarchical_cheaper) is the testable one",
            ),
            rests_on=(n.rests_on[1],),
            timing=True,
        ),
        Claim(
            "hierarchical_cheaper",
            "Sec. IV-B2.b",
            "[the hierarchical controller] is significantly more computationally-efficient "
            "than the MPC",
            n.ratio_what,
            "-",
            {"numerator": n.ratio[0], "denominator": n.ratio[1]},
            Comparison(
                "ratio_at_least",
                None,
                10.0,
                "'significantly': at least one order of magnitude per control step",
            ),
            rests_on=(n.rests_on[1], n.rests_on[2]),
            timing=True,
        ),
    ]


def _leap_claims(rows: Sequence[Mapping[str, Any]], trajectories: Trajectories) -> list[Claim]:
    dec = _rows(rows, scenario="monoped_leap", backend="decoupled")
    paper = [r for r in dec if str(r.get("variant", "")).startswith("paper")]
    claims = [
        Claim(
            "fig4_pitch_converges",
            "Sec. IV-B, Fig. 4",
            "correct the body orientation to a desired phi* while attaining a desired liftoff "
            "CoM velocity",
            "pitch error at liftoff of the decoupled anchoring, every template variant",
            "rad",
            _with_no_liftoff(dec, lambda r: _abs(_num(r, "pitch_error_at_liftoff"))),
            Comparison("all_at_most", None, 0.05, "the study's success tolerance on pitch"),
            rests_on=(_where(scenario="monoped_leap", backend="decoupled"),),
        ),
        Claim(
            "fig4_paper_template_reaches_target",
            "Sec. IV-B1, Fig. 4",
            "the template controller (30)-(34) attains the desired liftoff velocity",
            "liftoff velocity error of the paper's template (30)-(34) with decoupled anchoring",
            "m/s",
            _with_no_liftoff(paper, lambda r: _num(r, "liftoff_velocity_error")),
            Comparison(
                "all_at_most", None, 0.1, "the study's success tolerance on liftoff velocity"
            ),
            rests_on=(_where(scenario="monoped_leap", backend="decoupled", variant="paper*"),),
        ),
    ]
    for variant in ("paper", "paper_alpha"):
        claims.append(_similar_claim(rows, trajectories, variant))
    return claims


def _with_no_liftoff(
    rows: Sequence[Mapping[str, Any]], value: Callable[[Mapping[str, Any]], float | None]
) -> dict[str, float | None]:
    """``value`` of every row that lifted off, by label, and :data:`NO_LIFTOFF`: how many
    ran without lifting off (they missed the target; their error is undefined)."""
    out: dict[str, float | None] = {}
    missed = 0
    for r in rows:
        if _num(r, "liftoff_time_s") is None:
            missed += 1
        else:
            out[_label(r)] = value(r)
    out[NO_LIFTOFF] = float(missed)
    return out


def _abs(v: float | None) -> float | None:
    return None if v is None else abs(v)


#: Bounds of the Fig. 4 similarity claim and why (also stored in each claim's values).
SIMILARITY_BOUNDS = {
    "liftoff_velocity": (0.1, "m/s: the study's success tolerance on liftoff velocity"),
    "pitch": (0.05, "rad: the study's success tolerance on pitch"),
    "trace_rms": (0.2, "m/s: RMS gap of the CoM velocity traces over the common stance"),
    "switch_time": (0.01, "s: 10 control periods between the wait -> push switches"),
}

Trajectories = Callable[[str, str, str, str], Any]


def _similar_claim(
    rows: Sequence[Mapping[str, Any]], trajectories: Trajectories, variant: str
) -> Claim:
    """Fig. 4: the MPC and the decoupled anchoring with the same template ``variant``."""
    dec = _rows(rows, scenario="monoped_leap", backend="decoupled", variant=variant)
    mpc = _rows(rows, scenario="monoped_leap", backend="mpc", variant=variant)
    values: dict[str, float | None] = {}
    for name, (bound, _why) in SIMILARITY_BOUNDS.items():
        values[f"bound:{name}"] = bound
    if dec and mpc:
        a, b = dec[0], mpc[0]
        values["gap:liftoff_velocity"] = _gap(a, b, "liftoff_velocity_error")
        values["gap:pitch"] = _gap(a, b, "pitch_error_at_liftoff", absolute=True)
        ta = trajectories("monoped_leap", "decoupled", a.get("solver", ""), variant)
        tb = trajectories("monoped_leap", "mpc", b.get("solver", ""), variant)
        values["gap:trace_rms"] = _trace_rms(ta, tb)
        values["gap:switch_time"] = _switch_gap(ta, tb)
    guard = "the literal alpha (31)" if variant == "paper_alpha" else "the momentum guard"
    why = "; ".join(f"{n} <= {b:g} {w}" for n, (b, w) in SIMILARITY_BOUNDS.items())
    return Claim(
        f"fig4_mpc_similar_{variant}",
        "Sec. IV-B2.b, Fig. 4",
        "the state-of-the-art MPC-based WBC alternative yields performance similar to our "
        "proposed hierarchical anchoring",
        f"gaps between mpc and decoupled with the paper's template ({guard}): liftoff "
        "velocity error, |pitch error|, CoM velocity trace RMS, wait -> push switch time",
        "m/s, rad, m/s, s",
        values,
        Comparison("similar", None, None, why),
        rests_on=(
            _where(scenario="monoped_leap", backend="decoupled", variant=variant),
            _where(scenario="monoped_leap", backend="mpc", variant=variant),
            f"trajectories/monoped_leap__decoupled__{variant}.csv and the mpc one",
        ),
    )


def _gap(a: Mapping[str, Any], b: Mapping[str, Any], key: str, absolute: bool = False):
    va, vb = _num(a, key), _num(b, key)
    if va is None or vb is None:
        return None
    return abs(abs(va) - abs(vb)) if absolute else abs(va - vb)


def _stance(traj: Any) -> Any:
    cols = [c for c in traj.columns if c.startswith("contact_") and c != "contact_mode"]
    return traj[traj[cols].any(axis=1)]


def _trace_rms(ta: Any, tb: Any) -> float | None:
    """RMS of the CoM velocity difference over the stance both trials share [m/s]."""
    if ta is None or tb is None:
        return None
    sa, sb = _stance(ta), _stance(tb)
    n = min(len(sa), len(sb))
    if n < 3:
        return None
    dv = sa[["vx", "vz"]].to_numpy()[:n] - sb[["vx", "vz"]].to_numpy()[:n]
    return float(np.sqrt(np.mean(np.sum(dv * dv, axis=1))))


def _switch_time(traj: Any) -> float | None:
    if traj is None or "template_mode" not in traj:
        return None
    push = traj.index[traj["template_mode"] == 2]  # MODE_CODES["push"]
    return float(traj.loc[push[0], "t"]) if len(push) else None


def _switch_gap(ta: Any, tb: Any) -> float | None:
    a, b = _switch_time(ta), _switch_time(tb)
    return None if a is None or b is None else abs(a - b)


def _biped_claim(rows: Sequence[Mapping[str, Any]]) -> Claim:
    dec = _rows(rows, scenario="biped_leap", backend="decoupled")
    k, n = sum(bool(r.get("success")) for r in dec), len(dec)
    low, high = success_interval(k, n)
    per_case = {
        v: [bool(r.get("success")) for r in dec if r.get("variant") == v]
        for v in dict.fromkeys(str(r.get("variant")) for r in dec)
    }
    return Claim(
        "fig6_biped",
        "Sec. V-B, Fig. 6",
        "the pitch is corrected to level while the CoM velocities are servoed to pre-chosen "
        "targets",
        "successful biped leaps with decoupled anchoring (liftoff velocity and pitch within "
        "the study's tolerances, physically realizable) over the drawn starting conditions "
        "(initial pitch or footing height, stance height, initial velocity) of both cases",
        "trials",
        {
            "successes": float(k),
            "trials": float(n),
            f"success_ci{CONFIDENCE * 100:g}_low": low,
            f"success_ci{CONFIDENCE * 100:g}_high": high,
        },
        Comparison(
            "fraction_at_least", None, 0.9, "the paper shows 20 of 20 trials; allow 1 in 10"
        ),
        rests_on=(_where(scenario="biped_leap", backend="decoupled"), "cases.csv"),
        notes="; ".join(f"{v}: {sum(s)} of {len(s)}" for v, s in per_case.items()),
    )


def _fig3_notes(values: Mapping[str, float | None], threshold: float) -> str:
    """Where the claim holds: the grid points whose virtual CoM is within ``threshold``."""
    points = [k.split("@", 1)[1] for k in values if k.startswith("virtual@")]
    held = [p for p in points if (values[f"virtual@{p}"] or math.inf) <= threshold]
    closer = [
        p
        for p in points
        if (values[f"virtual@{p}"] or math.inf) < (values.get(f"physical@{p}") or -math.inf)
    ]
    return (
        f"virtual CoM within {threshold * 1000:g} mm of SLIP at {len(held)} of {len(points)} "
        f"points ({'; '.join(held) or 'none'}); closer than the physical CoM at "
        f"{len(closer)} of {len(points)}"
    )


def _fig3_claim(values: dict[str, float | None], grid: str) -> Claim:
    return Claim(
        "fig3_virtual_com_resembles_slip",
        "Sec. IV-A, Fig. 3",
        "the virtual CoM behavior closely resembles that of SLIP ... the 'classical' "
        "alternative of relying on template-like behavior of the actual CoM suffers from "
        "large disturbances",
        f"RMS distance to SLIP (26) until SLIP's liftoff of the virtual CoM and of the "
        f"physical CoM, decoupled anchoring, pinned toe as in the paper's simulation, over "
        f"{grid}",
        "m",
        values,
        Comparison(
            "virtual_beats_physical",
            None,
            FIG3_THRESHOLD,
            "10 mm (3 % of the 0.3 m leg): 'closely resembles'; and closer than the physical "
            "CoM at every point",
        ),
        rests_on=("extra hopper_slip runs of the claims pass (this grid)",),
        notes=_fig3_notes(values, FIG3_THRESHOLD),
    )


def _not_yet(cid: str, section: str, statement: str, why: str) -> Claim:
    return Claim(cid, section, statement, "-", "-", {}, Comparison("not_testable", None, None, why))


def build_claims(
    rows: Sequence[Mapping[str, Any]],
    extra: Mapping[str, Any],
    trajectories: Trajectories,
    fig3_values: dict[str, float | None] | None = None,
    fig3_grid: str = "",
    cpu: str = "",
    timing: Sequence[Mapping[str, Any]] = (),
) -> list[Claim]:
    """Every claim, judged, from the summary ``rows``, the scenarios' extra numbers
    (``extra``: e.g. the MPC's paper-form size), a trajectory lookup
    ``trajectories(scenario, backend, solver, variant) -> DataFrame | None`` and the Fig. 3
    grid values (:func:`fig3_values`) and the timing pass's rows ``timing``
    (``study.timing_pass.COLUMNS``; the timing claims fall back on the summary without
    them)."""
    claims = [
        *_nnz_claims(rows, extra),
        *_cost_claims(rows, cpu, timing, extra),
        *_leap_claims(rows, trajectories),
        _biped_claim(rows),
    ]
    if fig3_values is not None:
        claims.append(_fig3_claim(fig3_values, fig3_grid))
    claims.append(
        _not_yet(
            "less_reliant_on_model",
            "Sec. IV-B2.b",
            "the traction-aware version of the proposed Sec. III controller is less reliant "
            "on an accurate model",
            "judged by the model-reliance sweep on a plant that breaks Assumption 1, not by "
            "compare: `python -m study sweep --config sweeps/model_reliance.toml --out DIR` "
            "writes this claim, judged, to DIR/claims.json and DIR/report.html",
        )
    )
    return [c.judged() for c in claims]


def claims_json(claims: Iterable[Claim]) -> list[dict[str, Any]]:
    """The ``claims.json`` list."""
    return [c.to_json() for c in claims]


#: "Closely resembles SLIP" [m]: 10 mm, 3 % of the hopper's 0.3 m leg.
FIG3_THRESHOLD = 0.01

#: The Fig. 3 grid: initial pitch errors e0 = phi(0) - phi* [rad] and scalings of the
#: inertia ratio kappa = i_b / m_b of the hopper (its catalog value times these).
FIG3_PITCH_ERRORS = (0.25, 0.5, 1.0)
FIG3_KAPPA_SCALES = (0.5, 1.0, 2.0)


def _slip_liftoff(reference: Any, rest_length: float) -> int:
    """Index of SLIP's own liftoff: |r| back at the rest length, moving outward."""
    rho = np.hypot(reference.r[:, 0], reference.r[:, 1])
    rate = np.gradient(rho)
    after = np.flatnonzero((rho >= rest_length) & (rate > 0))
    after = after[after > 0]
    return int(after[0]) if after.size else len(rho)


def fig3_values(config: Any) -> tuple[dict[str, float | None], str]:
    """RMS distance to SLIP of the virtual and of the physical CoM (relative to the toe),
    until SLIP's liftoff, for the hopper with decoupled anchoring over
    :data:`FIG3_PITCH_ERRORS` x :data:`FIG3_KAPPA_SCALES`; the keys are
    ``virtual@e0=<e0>,kappa=<scale>x`` and ``physical@...`` [m]."""
    from study.metrics import virtual_com_series
    from study.scenarios import get_scenario

    spec = get_scenario("hopper_slip")
    base = config.section("hopper_slip")
    values: dict[str, float | None] = {}
    for e0 in FIG3_PITCH_ERRORS:
        for scale in FIG3_KAPPA_SCALES:
            # the paper's simulation of Fig. 3: pinned toes (the claim is about the anchoring's
            # template behaviour, not traction; the unilateral rows of compare show traction)
            cfg = replace(base, phi_initial=base.phi_target + e0, contact_model="pinned")
            nominal = spec.robot()
            model = spec.robot(inertia=nominal.inertia * scale)
            run = spec.run(cfg, "decoupled", plant=model, controller_model=model)
            key = f"e0={e0:g},kappa={scale:g}x"
            values[f"virtual@{key}"], values[f"physical@{key}"] = _slip_gaps(
                run, virtual_com_series(run)
            )
    grid = (
        f"initial pitch errors {', '.join(f'{e:g}' for e in FIG3_PITCH_ERRORS)} rad x "
        f"inertia ratio kappa {', '.join(f'{k:g}' for k in FIG3_KAPPA_SCALES)} x nominal"
    )
    return values, grid


def _slip_gaps(run: Any, virtual: Mapping[str, np.ndarray]) -> tuple[float | None, float | None]:
    tr, ref = run.trajectory, run.reference
    if ref is None:
        return None, None
    end = min(_slip_liftoff(ref, run.controller_model.legs[0].rest_length), len(tr))
    stance = tr.contact[:end].any(axis=1)
    if np.count_nonzero(stance) < 3:
        return None, None
    slip = ref.r[:end][stance]
    r = np.column_stack((virtual["rx"], virtual["rz"]))[:end][stance]
    phys = (tr.x[:end, :2] - tr.toes[:end, 0])[stance]
    rms = [float(np.sqrt(np.mean(np.sum((d - slip) ** 2, axis=1)))) for d in (r, phys)]
    return rms[0], rms[1]
