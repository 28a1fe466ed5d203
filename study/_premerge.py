"""TEMPORARY (until the h1 merge): the backend Options, solvers and study_solvers the
controllers' registry will declare (``backend_class(name).Options`` ...). Deleted at merge."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from common.errors import ParameterError, check_range
from controllers.registry import _lookup
from study.scenarios.base import nonnegative

_PAPER_Q_WAIT = (0.0, 5000.0, 2000.0, 0.0, 50.0, 2.0)
_PAPER_Q_PUSH = (0.0, 0.0, 10.0, 500.0, 500.0, 10.0)


@dataclass(frozen=True)
class _NoOptions:
    pass


@dataclass(frozen=True)
class TractionQPOptions:
    q_phi: float = 100.0
    q_v: float = 1.0
    reg: float = 1e-6
    friction: bool = True
    solver: str = "daqp"

    def __post_init__(self) -> None:
        check_range("q_phi", self.q_phi, low=0.0)
        check_range("q_v", self.q_v, low=0.0)
        check_range("reg", self.reg, low=0.0, low_inclusive=True)


@dataclass(frozen=True)
class MPCOptions:
    horizon: int = 100
    dt: float = 1e-3
    recompute_period: float = 0.01
    friction: bool = True
    form: str = "fast"
    cone: bool = True
    reference: str = "constant"
    solver: str = "daqp"
    q_wait: tuple[float, ...] = _PAPER_Q_WAIT
    r_wait: tuple[float, ...] = (0.01, 0.01, 0.0)
    q_push: tuple[float, ...] = _PAPER_Q_PUSH
    r_push: tuple[float, ...] = (0.01, 0.01, 0.0)

    def __post_init__(self) -> None:
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, int) or self.horizon < 1:
            raise ParameterError(f"horizon = {self.horizon!r}; allowed: an integer >= 1")
        check_range("dt", self.dt, low=0.0, unit="s")
        for name, n in (("q_wait", 6), ("r_wait", 3), ("q_push", 6), ("r_push", 3)):
            object.__setattr__(self, name, nonnegative(name, getattr(self, name), n))


_SPECS: dict[str, tuple[type, tuple[str, ...], tuple[str, ...]]] = {
    "traction_qp": (TractionQPOptions, ("daqp", "osqp", "clarabel"), ("daqp", "osqp", "clarabel")),
    "mpc": (MPCOptions, ("daqp", "osqp", "clarabel", "cvxpy"), ("daqp",)),
}


def backend_class(name: str) -> Any:
    info = _lookup(name)
    from controllers.errors import BackendUnavailable

    if not info.available:
        raise BackendUnavailable(info.reason)
    import importlib

    module, cls = info.entry_point.split(":")
    real = getattr(importlib.import_module(module), cls)
    opts, solvers, study = _SPECS.get(name, (_NoOptions, (), ()))
    return type(
        "X",
        (),
        {
            "Options": opts,
            "solvers": solvers,
            "study_solvers": study,
            "capabilities": real.capabilities,
        },
    )


def translate(name: str, options: dict[str, Any]) -> dict[str, Any]:
    """pre-merge: MPC weights as the dict the current MPCBackend takes."""
    if name != "mpc" or "q_wait" not in options:
        return options
    out = dict(options)
    w = {k: out.pop(k) for k in ("q_wait", "r_wait", "q_push", "r_push")}
    out["weights"] = {"wait": (w["q_wait"], w["r_wait"]), "push": (w["q_push"], w["r_push"])}
    return out


def make_backend(name: str, gains: tuple[float, float] | None = None, **options: Any) -> Any:
    """pre-merge: the current registry's make_backend with MPC weights translated and the
    pointwise backends' pitch gains as options."""
    from controllers.registry import make_backend as real

    opts = translate(name, options)
    if gains is not None and name != "mpc":
        opts.setdefault("kp", gains[0])
        opts.setdefault("kd", gains[1])
    return real(name, **opts)
