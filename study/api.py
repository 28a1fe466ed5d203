"""The Python API: one trial in one call, results as pandas DataFrames.

>>> import study
>>> result = study.run("monoped_leap", "decoupled", variant="improved", phi_target=-0.8)
>>> result.summary[["success", "liftoff_velocity_error"]]      # doctest: +SKIP
>>> result.trajectory[["t", "px", "pz", "phi"]].head()           # doctest: +SKIP

Keyword overrides name fields of the scenario's config (``[monoped_leap]``: ``phi_target``,
``target_velocity``, ``contact_model``, ...) or of the backend's options (``[mpc]``:
``horizon``, ...), checked by their owners exactly as ``--set`` is; a name both have is
refused (use ``config=`` then). ``config`` (a :class:`~study.config.StudyConfig`, e.g. from
:func:`study.config.load_config`) sets everything else.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

from common.suggest import did_you_mean
from study.config import StudyConfig, load_config
from study.errors import ConfigError

if TYPE_CHECKING:
    import pandas as pd

    from study.scenarios import ScenarioRun

__all__ = ["RunResult", "run"]


@dataclass(frozen=True)
class RunResult:
    """One simulated trial.

    Attributes
    ----------
    summary : pandas.DataFrame
        One row: the columns of ``summary.csv`` (:mod:`study.metrics`).
    trajectory : pandas.DataFrame
        One row per control step: the columns of the trajectory files
        (:func:`study.metrics.trajectory_table`).
    run : ScenarioRun
        The simulation itself (``run.trajectory`` is the :class:`plants.Trajectory`).
    config : StudyConfig
        The fully resolved config the trial ran with.
    """

    summary: pd.DataFrame
    trajectory: pd.DataFrame
    run: ScenarioRun
    config: StudyConfig

    @property
    def success(self) -> bool:
        """Whether the trial met its task and was physically realizable."""
        return bool(self.summary["success"].iloc[0])


def _keys(config: StudyConfig, section: str) -> set[str]:
    if section not in config.sections:
        return set()
    return {f.name for f in fields(config.section(section))}


def _apply(config: StudyConfig, scenario: str, backend: str, values: dict[str, Any]) -> StudyConfig:
    own = {"scenario": _keys(config, scenario), "backend": _keys(config, backend)}
    both = sorted(set(values) & own["scenario"] & own["backend"])
    if both:
        raise ConfigError(
            f"{both[0]!r} is a key of both [{scenario}] and [{backend}]; set it through "
            "config= (study.config.load_config(overrides=[...]))"
        )
    for key, value in values.items():
        if key in own["scenario"]:
            section = scenario
        elif key in own["backend"]:
            section = backend
        else:
            hint = did_you_mean(key, own["scenario"] | own["backend"])
            raise ConfigError(f"unknown key {key!r} for [{scenario}] or [{backend}]{hint}")
        config = config.replace(section, **{key: value})
    return config


def run(
    scenario: str,
    backend: str = "decoupled",
    *,
    solver: str = "",
    variant: str = "",
    config: StudyConfig | None = None,
    **overrides: Any,
) -> RunResult:
    """Simulate one trial of ``scenario`` with ``backend`` and return its results.

    Parameters
    ----------
    scenario : str
        A scenario of :data:`study.scenarios.SCENARIOS` (e.g. ``"monoped_leap"``).
    backend : str
        A registered backend (e.g. ``"decoupled"``, ``"traction_qp"``, ``"mpc"``).
    solver : str
        The backend's solver ('' for its first study solver, none for backends without).
    variant : str
        The scenario's variant ('' for its first default one).
    config : StudyConfig, optional
        The study config (defaults everywhere if None).
    **overrides
        Fields of the scenario's config or of the backend's options (module docstring).

    Raises
    ------
    StudyError
        A bad name or value (one line naming it), or a pairing that cannot run.
    """
    from controllers.registry import backend_class
    from study.metrics import summary_row, trajectory_table, virtual_com_series
    from study.runner import Trial, run_trial
    from study.scenarios import get_scenario

    spec = get_scenario(scenario)
    cfg = _apply(config if config is not None else load_config(), scenario, backend, overrides)
    solvers = backend_class(backend).study_solvers
    chosen = solver or (solvers[0] if solvers else "")
    trial = Trial(scenario, backend, chosen, variant or spec.variant().name)
    result = run_trial(cfg, trial)
    virtual = virtual_com_series(result)
    s = cfg.study
    row = summary_row(result, s.success_velocity_tol, s.success_pitch_tol, s.deadline, virtual)
    import pandas as pd

    return RunResult(pd.DataFrame([row]), trajectory_table(result, virtual), result, cfg)
