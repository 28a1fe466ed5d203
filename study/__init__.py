"""Experiments: scenarios, the closed loop, metrics, benchmarks and the CLI.

* :mod:`study.scenarios`: one module per scenario, each a spec (config, template, variants,
  robot, initial state, metrics, figures) in the registry ``SCENARIOS``;
* :mod:`study.config`: the config built from its owners' dataclasses (``[study]``, one
  section per scenario and per backend), TOML and ``--set``;
* :mod:`study.runner`: the comparison (trials, output directory); :mod:`study.metrics`:
  the summary row and the trajectory table; :mod:`study.diff`: two outputs compared;
* :mod:`study.outputs`: the ``--out`` folder of ``compare`` (what may be written there,
  atomically, and what ``--force`` replaces); :mod:`study.workers`: worker processes
  (capped, quiet on Ctrl-C, gone with their parent);
* :mod:`study.sweep`: robustness sweeps; :mod:`study.bench`: timing benchmarks;
* :mod:`study.cli`: ``python -m study --help``;
* :func:`study.run` (:mod:`study.api`): one trial from Python, results as DataFrames.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from study.api import RunResult, run

__all__ = ["RunResult", "run"]


def __getattr__(name: str) -> Any:
    """:func:`run` and :class:`RunResult`, imported on first use: importing the package
    loads no numpy, so ``python -m study`` (:mod:`study.__main__`) pins the BLAS threads
    before numpy is loaded."""
    if name in __all__:
        from study import api

        return getattr(api, name)
    raise AttributeError(f"module 'study' has no attribute {name!r}")
