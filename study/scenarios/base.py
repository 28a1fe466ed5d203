"""The scenario spec: everything the study knows about one experiment, declared in one place.

A :class:`Scenario` owns its config dataclass (every parameter documented with its unit and
validated when the config is built), the template class it anchors, its study variants, the
robot it runs on, the template controller and the initial state it builds, the metrics and
report figures it adds, and :meth:`Scenario.run`, which simulates one trial and returns a
:class:`ScenarioRun`. The runner, the metrics, the CLI, the benchmarks and the sweep read the
spec; none of them knows a scenario by name.

Adding a scenario: a module in :mod:`study.scenarios` with a :class:`ScenarioConfig` subclass
and a :class:`Scenario` subclass, and one line in :data:`study.scenarios.SCENARIOS`.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from functools import partial
from types import MappingProxyType
from typing import TYPE_CHECKING, Any, ClassVar, Generic, TypeVar, cast

import numpy as np

import plants
from common.errors import ParameterError, check_array, check_range
from controllers import Capabilities, ControlStack, ProblemSize, TemplateController
from controllers.errors import UnsupportedPairing
from controllers.interface import PredictedHorizon, problem_from_columns
from controllers.latency import DELAY_MODES, ComputeDelay, DelayedStack
from controllers.registry import make_backend
from controllers.templates.models import Rollout
from plants import FloatingTorsoModel, HybridState, Trajectory
from study.errors import check_choice

if TYPE_CHECKING:
    from controllers.oracle import OracleTask
    from study.config import StudyConfig

__all__ = [
    "ONE_RUN",
    "Scenario",
    "ScenarioConfig",
    "ScenarioRun",
    "TouchdownConfig",
    "Variant",
    "nonnegative",
    "pair",
    "target_metrics",
]


def pair(name: str, value: object) -> tuple[float, float]:
    """``value`` as a finite (x, z) pair, or :class:`ParameterError` naming ``name``."""
    arr = check_array(name, value, (2,))
    return float(arr[0]), float(arr[1])


def nonnegative(name: str, value: object, n: int) -> tuple[float, ...]:
    """``value`` as ``n`` finite values >= 0 (e.g. diagonal weights), or
    :class:`ParameterError` naming ``name``."""
    arr = check_array(name, value, (n,))
    if (arr < 0).any():
        raise ParameterError(f"{name} = {arr.tolist()}; allowed: {n} values >= 0")
    return tuple(float(v) for v in arr)


#: The simulated plants a scenario can run on (:attr:`ScenarioConfig.plant`).
PLANTS = ("exact", "mujoco")
#: The compute-delay modes of :attr:`ScenarioConfig.compute_delay`.
COMPUTE_DELAYS = ("none", *DELAY_MODES)
#: The times [s] of the compute-delay models (:attr:`ScenarioConfig.compute_delay_s`, ...).
_DELAY_SECONDS = (
    "compute_delay_s",
    "compute_cost_step_s",
    "compute_cost_solve_s",
    "compute_cost_iteration_s",
)


@dataclass(frozen=True, kw_only=True)
class ScenarioConfig:
    """What every scenario sets: the pitch loop (15) and the simulated closed loop.

    Each scenario's config subclass gives the first four their defaults.

    Attributes
    ----------
    phi_target : float
        Pitch target phi* [rad], within +-``PHI_LIMIT``.
    kp, kd : float
        Pitch gains of (15) [N m/rad, N m s/rad], kp > 0, kd >= 0; every backend and the
        improved leap planner receive them.
    t_final : float
        Longest simulated time [s], at least one control period and at most
        ``MAX_CONTROL_STEPS`` of them; the trial ends at the first liftoff.
    control_rate : float
        Control (zero-order hold) rate [Hz], > 0 (the paper: 1 kHz); its period reaches the
        backend.
    substeps : int
        RK4 steps per control period, 1 to ``MAX_SUBSTEPS``.
    contact_model : {"unilateral", "pinned"}
        Toe contact model: ``unilateral`` Coulomb contact (the physical default) or
        ``pinned``, the paper's idealization (sticking, bilateral toes; every row run with it
        says so in its ``contact_model`` column and counts its violations).
    plant : {"exact", "mujoco"}
        The simulated robot: the exact Assumption-1 hybrid simulator, or MuJoCo
        (:mod:`plants.mujoco`), which breaks Assumption 1 with massive legs and soft contact
        (``unilateral`` only). The controllers keep the Assumption-1 model either way.
    leg_mass : float
        Mass of each leg on the MuJoCo plant [kg], half at the toe; the exact plant admits
        only 0 (massless legs, Assumption 1). 1 % of the body is 0.03 kg on the monoped.
    contact_time_constant, contact_damping_ratio : float
        MuJoCo's contact softness [s] and damping [-] (its solref; 2 ms and 1: MuJoCo's
        default impedance, the stiffest that keeps a pivoting toe in contact).
    mujoco_timestep : float
        MuJoCo's integration step [s], a divisor of the control period.
    compute_delay : {"none", "fixed", "measured", "cost"}
        Compute latency in the loop (:mod:`controllers.latency`): ``none`` applies each
        command at its own control instant (the simulator's ideal); otherwise the command
        computed at step k is applied from step k + ceil(t_k / T), t_k ``compute_delay_s``
        (``fixed``), the step's own measured compute time (``measured``: depends on the
        machine and its load, so the trial does too) or the cost model below (``cost``). A
        variant that names a mode (:attr:`Variant.compute_delay`) runs with its own.
    compute_delay_s : float
        ``fixed``: the compute time of every step [s], finite, >= 0 (default 0.12 s: the
        paper's MATLAB MPC solve, Sec. IV-B; one longer than the trial applies no command).
    compute_cost_step_s, compute_cost_solve_s, compute_cost_iteration_s : float
        ``cost``: t_k = step + solve [the step solved] + iteration x (solver iterations) [s],
        each finite and >= 0: the backend's own counters priced (machine independent).
    """

    #: Largest |phi_target| and |phi_initial| the scenario accepts [rad].
    PHI_LIMIT: ClassVar[float] = 1.5
    #: Most control steps of a trial (t_final * control_rate): the trajectory keeps one row
    #: of ~100 floats per step (~80 MB at the limit) and a step costs up to ~1 ms.
    MAX_CONTROL_STEPS: ClassVar[int] = 100_000
    #: Most RK4 steps per control period (with MAX_CONTROL_STEPS: 10^7 RK4 steps a trial).
    MAX_SUBSTEPS: ClassVar[int] = 100

    phi_target: float
    kp: float
    kd: float
    t_final: float
    control_rate: float = 1000.0
    substeps: int = 1
    contact_model: str = "unilateral"
    plant: str = "exact"
    leg_mass: float = 0.0
    contact_time_constant: float = 0.002
    contact_damping_ratio: float = 1.0
    mujoco_timestep: float = 1e-4
    compute_delay: str = "none"
    compute_delay_s: float = 0.12
    compute_cost_step_s: float = 0.0
    compute_cost_solve_s: float = 0.0
    compute_cost_iteration_s: float = 0.0

    def __post_init__(self) -> None:
        lim = self.PHI_LIMIT
        check_range("phi_target", self.phi_target, low=-lim, high=lim, unit="rad")
        check_range("kp", self.kp, low=0.0, unit="N m/rad")
        check_range("kd", self.kd, low=0.0, low_inclusive=True, unit="N m s/rad")
        check_range("t_final", self.t_final, low=0.0, unit="s")
        check_range("control_rate", self.control_rate, low=0.0, unit="Hz")
        self._check_steps()
        steps = self.substeps
        if (
            isinstance(steps, bool)
            or not isinstance(steps, int)
            or not 1 <= steps <= (self.MAX_SUBSTEPS)
        ):
            raise ParameterError(
                f"substeps = {steps!r}; allowed: an integer from 1 to {self.MAX_SUBSTEPS}"
            )
        check_choice("contact_model", self.contact_model, [m.value for m in plants.ContactModel])
        check_choice("plant", self.plant, PLANTS)
        check_range("contact_time_constant", self.contact_time_constant, low=0.0, unit="s")
        check_range("contact_damping_ratio", self.contact_damping_ratio, low=0.0, unit="")
        check_range("mujoco_timestep", self.mujoco_timestep, low=0.0, high=1e-2, unit="s")
        if self.plant == "exact":
            if check_range("leg_mass", self.leg_mass, unit="kg") != 0.0:
                raise ParameterError(
                    f"leg_mass = {self.leg_mass:g} kg on plant = 'exact'; allowed: 0 (massless "
                    "legs, Assumption 1), or plant = 'mujoco' for massive legs"
                )
        else:
            check_range("leg_mass", self.leg_mass, low=0.0, unit="kg")
            if self.contact_model != "unilateral":
                raise ParameterError(
                    f"contact_model = {self.contact_model!r} with plant = 'mujoco'; allowed: "
                    "'unilateral' (MuJoCo's contact is physical)"
                )
        check_choice("compute_delay", self.compute_delay, COMPUTE_DELAYS)
        for name in _DELAY_SECONDS:
            check_range(name, getattr(self, name), low=0.0, low_inclusive=True, unit="s")

    def compute_delay_model(self, mode: str = "") -> ComputeDelay | None:
        """The compute delay of ``mode`` (''; the config's ``compute_delay``) with this
        config's times, None for ``none``."""
        chosen = mode or self.compute_delay
        if chosen == "none":
            return None
        return ComputeDelay(
            chosen,
            delay_s=self.compute_delay_s,
            step_s=self.compute_cost_step_s,
            solve_s=self.compute_cost_solve_s,
            iteration_s=self.compute_cost_iteration_s,
        )

    def simulator(self) -> Callable[..., Trajectory]:
        """``plants.simulate`` for the exact plant, else the MuJoCo plant with this config's
        leg mass and contact (same signature)."""
        if self.plant == "exact":
            return plants.simulate
        from plants.mujoco import MujocoOptions, simulate_mujoco

        options = MujocoOptions(
            leg_mass=self.leg_mass,
            contact_time_constant=self.contact_time_constant,
            contact_damping_ratio=self.contact_damping_ratio,
            timestep=self.mujoco_timestep,
        )

        def simulate(model, state, controller, sim_options, *, observe=None):
            return simulate_mujoco(model, state, controller, sim_options, options, observe=observe)

        return simulate

    def _check_steps(self) -> None:
        """t_final spans one control period at least (the simulator would silently run a
        whole one) and ``MAX_CONTROL_STEPS`` at most."""
        period, limit = 1.0 / self.control_rate, self.MAX_CONTROL_STEPS
        if self.t_final < period * (1 - 1e-9):
            raise ParameterError(
                f"t_final = {self.t_final:g} s is shorter than one control period "
                f"({period:g} s at control_rate = {self.control_rate:g} Hz); allowed: "
                f">= {period:g} s"
            )
        if self.t_final * self.control_rate > limit:
            raise ParameterError(
                f"t_final = {self.t_final:g} s at control_rate = {self.control_rate:g} Hz is "
                f"{self.t_final * self.control_rate:.3g} control steps; allowed: at most "
                f"{limit} (t_final <= {limit * period:g} s)"
            )

    @property
    def pitch_gains(self) -> tuple[float, float]:
        """(kp, kd) of (15)."""
        return (self.kp, self.kd)

    @property
    def control_period(self) -> float:
        """1 / control_rate [s]."""
        return 1.0 / self.control_rate


@dataclass(frozen=True, kw_only=True)
class TouchdownConfig(ScenarioConfig):
    """A scenario around one touchdown: its body state there (fields of
    :class:`ScenarioConfig` too; the subclass gives the defaults).

    Attributes
    ----------
    touchdown_velocity : (float, float)
        CoM velocity at touchdown [m/s].
    touchdown_angle : float
        CoM-to-toe angle from straight down at touchdown [rad], within +-1.2 (negative: the
        toe ahead in -x).
    phi_initial : float
        Pitch at touchdown [rad], within +-``PHI_LIMIT``.
    """

    touchdown_velocity: tuple[float, float]
    touchdown_angle: float
    phi_initial: float

    def __post_init__(self) -> None:
        super().__post_init__()
        velocity = pair("touchdown_velocity", self.touchdown_velocity)
        object.__setattr__(self, "touchdown_velocity", velocity)
        check_range("touchdown_angle", self.touchdown_angle, low=-1.2, high=1.2, unit="rad")
        lim = self.PHI_LIMIT
        check_range("phi_initial", self.phi_initial, low=-lim, high=lim, unit="rad")


@dataclass(frozen=True)
class Variant:
    """A way of running a scenario that the study compares (one value of ``variant``).

    Attributes
    ----------
    name : str
        The ``variant`` column of the results ('' for the one run of a scenario without
        variants).
    summary : str
        One line for ``python -m study list``.
    backend_options : mapping
        ``{backend: {option: config field}}``: with that backend the variant sets the
        backend option to the value of the scenario config's field.
    other_backends : str
        If not empty, the variant runs only with the backends of ``backend_options``; with
        any other the trial is skipped with this reason.
    default : bool
        ``compare`` runs it by default (the scenario's ``variants`` key).
    compute_delay : str
        The compute-delay mode it runs with (:attr:`ScenarioConfig.compute_delay`; '': the
        config's).
    axis : str
        The study axis it varies beyond the paper's setup (e.g. ``compute latency``,
        ``re-plan rate``); '' for a variant of the paper's experiment (a template or its
        tuning). The paper's claims are judged on the '' variants only.
    """

    name: str
    summary: str
    backend_options: Mapping[str, Mapping[str, str]] = field(default_factory=dict)
    other_backends: str = ""
    default: bool = True
    compute_delay: str = ""
    axis: str = ""

    def __post_init__(self) -> None:
        if self.compute_delay:
            check_choice("compute_delay", self.compute_delay, COMPUTE_DELAYS)

    def refusal(self, backend: str) -> str:
        """Why the variant does not run with ``backend`` ('' when it does)."""
        if self.other_backends and backend not in self.backend_options:
            return self.other_backends
        return ""

    def options(self, config: ScenarioConfig, backend: str) -> dict[str, Any]:
        """The backend options this variant sets for ``backend``."""
        fields = self.backend_options.get(backend, {})
        return {option: getattr(config, name) for option, name in fields.items()}


@dataclass(frozen=True)
class ScenarioRun:
    """One simulated trial and what it needs for metrics and reports.

    Attributes
    ----------
    scenario, backend, solver, variant : str
        What ran (solver '' for a backend without one).
    trajectory : Trajectory
        The closed-loop simulation.
    plant, controller_model : FloatingTorsoModel
        The true plant and the controller's own model.
    phi_target : float
        phi* [rad].
    target_velocity : tuple of float or None
        Liftoff target [m/s] (None when the scenario has none).
    template : str
        Template class anchored.
    capabilities : Capabilities
        What the backend declared (horizon, template coordinates, ...).
    contact_model : {"unilateral", "pinned"}
        The toe contact model the trial ran with.
    reference : Rollout or None
        The scenario's template model rolled out from the touchdown state and sampled at the
        trajectory's times, when it has one in closed form (``hopper_slip``: SLIP (26)).
    horizons : tuple of PredictedHorizon
        What a horizon backend predicted at each re-plan (empty for the others).
    """

    scenario: str
    backend: str
    solver: str
    variant: str
    trajectory: Trajectory
    plant: FloatingTorsoModel
    controller_model: FloatingTorsoModel
    phi_target: float
    target_velocity: tuple[float, float] | None
    template: str
    capabilities: Capabilities
    contact_model: str = "unilateral"
    reference: Rollout | None = None
    horizons: tuple[PredictedHorizon, ...] = ()

    @property
    def problem(self) -> ProblemSize | None:
        """The last problem size the backend reported (solver-based backends), as logged."""
        return problem_from_columns(self.trajectory.diagnostics)

    @property
    def liftoff(self) -> plants.Event | None:
        """The first liftoff event, if any."""
        events = self.trajectory.events_named("liftoff")
        return events[0] if events else None


#: The variant of a scenario without variants: its one run, variant ''.
ONE_RUN = Variant("", "the scenario's one run")

C = TypeVar("C", bound=ScenarioConfig)
V = TypeVar("V", bound=Variant)


class Scenario(ABC, Generic[C, V]):
    """The spec of one scenario (module docstring).

    Attributes
    ----------
    name : str
        Registered name (``study.scenarios``, the ``scenario`` column, the config section).
    summary : str
        One line for ``python -m study list``.
    Config : type
        Its frozen config dataclass (a :class:`ScenarioConfig`), the ``[name]`` section.
    template_class : {"UA", "CFA", "FA"}
        The template class it anchors (backends that do not anchor it are skipped).
    variants : tuple of Variant
        Its study variants; :data:`ONE_RUN` alone when it has none.
    figures : tuple of str
        Names of the report figures (:mod:`reports.figures`) drawn from its results.
    reference_name : str
        Column prefix of :attr:`ScenarioRun.reference` in the trajectory table.
    simulation_settings : mapping
        :class:`plants.SimulationOptions` fields beyond those of the config.
    """

    name: ClassVar[str]
    summary: ClassVar[str]
    Config: type[C]
    template_class: ClassVar[str]
    variants: tuple[V, ...]
    figures: ClassVar[tuple[str, ...]] = ()
    reference_name: ClassVar[str] = ""
    simulation_settings: ClassVar[Mapping[str, Any]] = MappingProxyType({})
    #: Whether each variant starts from its own state (one oracle row per variant) or all
    #: share one (one oracle row for the scenario).
    oracle_per_variant: ClassVar[bool] = False

    def default_config(self) -> C:
        """The scenario's config at its defaults (every subclass field has one)."""
        return cast(Callable[[], C], self.Config)()

    # ---------------------------------------------------------------- what it is built of
    @abstractmethod
    def robot(self, **params: Any) -> FloatingTorsoModel:
        """The robot catalog entry (``plants``) with keyword ``params`` (e.g. ``friction``):
        called once for the true plant and once for the controller's model."""

    @abstractmethod
    def template(self, config: C, variant: V, model: FloatingTorsoModel) -> TemplateController:
        """The template controller, built from the controller's ``model``."""

    @abstractmethod
    def initial_state(self, plant: FloatingTorsoModel, config: C, variant: V) -> HybridState:
        """The state the trial starts from, on the true ``plant``."""

    def simulation_options(self, config: C) -> plants.SimulationOptions:
        """Simulator settings: the config's loop, stop at the first liftoff."""
        return plants.SimulationOptions(
            t_final=config.t_final,
            control_rate=config.control_rate,
            substeps=config.substeps,
            contact_model=config.contact_model,
            stop_on=("liftoff",),
            **self.simulation_settings,
        )

    def template_reference(
        self, model: FloatingTorsoModel, state: HybridState, trajectory: Trajectory, config: C
    ) -> Rollout | None:
        """The template model rolled out from ``state`` (see :attr:`ScenarioRun.reference`);
        None by default."""
        return None

    def target_velocity(self, config: C) -> tuple[float, float] | None:
        """The liftoff velocity target [m/s], None by default."""
        return None

    def metrics(self, run: ScenarioRun) -> dict[str, float]:
        """Summary columns the scenario adds to the common ones ({} by default)."""
        return {}

    def claims(self, config: StudyConfig) -> dict[str, Any]:
        """Numbers for the paper-vs-study table that are not trial rows ({} by default)."""
        return {}

    def draws(self, config: C, variant: V, rng: np.random.Generator) -> tuple[dict[str, Any], ...]:
        """The starting conditions a variant runs from, as overrides of ``config``'s fields
        (drawn from ``rng``, seeded by the study): one, the config itself, by default."""
        return ({},)

    # ---------------------------------------------------------------- variants
    @property
    def default_variants(self) -> tuple[str, ...]:
        """The variants ``compare`` runs by default."""
        return tuple(v.name for v in self.variants if v.default)

    @property
    def has_variants(self) -> bool:
        """Whether the scenario has named variants (then its config section has the key
        ``variants``: which of them ``compare`` runs)."""
        return any(v.name for v in self.variants)

    def variant(self, name: str | None = None) -> V:
        """The variant ``name`` (None: the first default one); raises
        :class:`ParameterError` with a close match if unknown."""
        chosen = self.default_variants[0] if name is None else name
        by_name = {v.name: v for v in self.variants}
        return by_name[check_choice("variant", chosen, by_name)]

    # ---------------------------------------------------------------- one trial
    def control_stack(
        self,
        config: C,
        variant: V,
        model: FloatingTorsoModel,
        backend: str,
        options: Mapping[str, Any],
    ) -> ControlStack:
        """The variant's template controller and ``backend`` (built with ``options``) on
        the controller's ``model``, at the config's control period and pitch gains, with the
        variant's or the config's compute delay (a :class:`DelayedStack`; none: a plain
        :class:`ControlStack`)."""
        delay = config.compute_delay_model(variant.compute_delay)
        stack = ControlStack if delay is None else partial(DelayedStack, delay=delay)
        return stack(
            model,
            self.template(config, variant, model),
            make_backend(backend, **options),
            control_period=config.control_period,
            pitch_gains=config.pitch_gains,
        )

    def run(
        self,
        config: C | None = None,
        backend: str = "decoupled",
        solver: str | None = None,
        *,
        variant: str | None = None,
        backend_options: Mapping[str, Any] | None = None,
        plant: FloatingTorsoModel | None = None,
        controller_model: FloatingTorsoModel | None = None,
        observe: Callable[[HybridState], HybridState] | None = None,
    ) -> ScenarioRun:
        """Simulate one trial.

        Parameters
        ----------
        config : Config, optional
            The scenario's config (defaults if None).
        backend, solver : str
            The anchoring backend and its solver (None: the backend's default).
        variant : str, optional
            One of :attr:`variants` (None: the first default).
        backend_options : mapping, optional
            Backend options (the config's backend section); the variant's own options go on
            top (:class:`Variant`).
        plant, controller_model : FloatingTorsoModel, optional
            The true plant and the controller's model (:meth:`robot` each by default; sweeps
            make them differ).
        observe : callable, optional
            Maps the true state to the measured one (noise, delay, estimate errors).

        Notes
        -----
        With a ``measured`` compute delay the trial is simulated twice in this process and
        the first run (without ``observe``) discarded: its computations pay the one-time
        costs (imports, caches, solver set-up, compilation) that a controller running on a
        robot has paid before it starts, so the measured delays are those of the warm path.

        Raises
        ------
        UnsupportedPairing
            The variant does not run with ``backend``.
        """
        cfg = config if config is not None else self.default_config()
        var = self.variant(variant)
        reason = var.refusal(backend)
        if reason:
            raise UnsupportedPairing(reason)
        true = plant if plant is not None else self.robot()
        own = controller_model if controller_model is not None else self.robot()
        options = {**(backend_options or {}), **var.options(cfg, backend)}
        if solver is not None:
            options["solver"] = solver
        state = self.initial_state(true, cfg, var)
        simulate = cfg.simulator()
        delay = cfg.compute_delay_model(var.compute_delay)
        if delay is not None and delay.mode == "measured":  # warm-up, discarded (Notes)
            warm = self.control_stack(cfg, var, own, backend, options)
            simulate(true, state, warm, self.simulation_options(cfg))
        stack = self.control_stack(cfg, var, own, backend, options)
        traj = simulate(true, state, stack, self.simulation_options(cfg), observe=observe)
        return ScenarioRun(
            scenario=self.name,
            backend=backend,
            solver=solver or "",
            variant=var.name,
            trajectory=traj,
            plant=true,
            controller_model=own,
            phi_target=cfg.phi_target,
            target_velocity=self.target_velocity(cfg),
            template=stack.template.template,
            capabilities=stack.backend.capabilities,
            contact_model=cfg.contact_model,
            reference=self.template_reference(own, state, traj, cfg),
            horizons=tuple(stack.backend.predicted_horizons()),
        )

    # ---------------------------------------------------------------- the oracle
    def oracle_task(self, config: C, variant: V, model: FloatingTorsoModel) -> OracleTask | None:
        """What the trajectory-optimization oracle optimizes for this scenario (None: no
        oracle): the same target, limits and release geometry any controller faces."""
        return None

    def oracle_task_with(self, config: C, **limits: float) -> OracleTask:
        """The oracle task of this scenario's target (:meth:`target_velocity`, ``phi_target``)
        on the config's control grid, with the scenario's geometric ``limits``
        (:class:`~controllers.oracle.OracleTask` fields)."""
        from controllers.oracle import OracleTask

        return OracleTask(
            target_velocity=self.target_velocity(config),
            phi_target=config.phi_target,
            control_period=config.control_period,
            substeps=config.substeps,
            **limits,  # type: ignore[arg-type]
        )

    def run_oracle(
        self,
        config: C | None = None,
        *,
        variant: str | None = None,
        plant: FloatingTorsoModel | None = None,
        controller_model: FloatingTorsoModel | None = None,
    ) -> ScenarioRun:
        """The oracle's row (``backend = "oracle"``, ``solver = "ipopt"``): not a feedback
        controller. From the same initial state as every backend (in flight, the template
        places the leg exactly as for them), at the first control instant of the stance it
        optimizes the held efforts of the whole stance on the controller's model
        (:func:`controllers.oracle.solve_oracle`) and the plant replays them open loop.

        Raises
        ------
        UnsupportedPairing
            The scenario defines no oracle task.
        """
        from controllers.oracle import solve_oracle

        cfg = config if config is not None else self.default_config()
        var = self.variant(variant)
        true = plant if plant is not None else self.robot()
        own = controller_model if controller_model is not None else self.robot()
        task = self.oracle_task(cfg, var, own)
        if task is None:
            raise UnsupportedPairing(f"{self.name} defines no oracle task")
        template = self.template(cfg, var, own)
        state = self.initial_state(true, cfg, var)
        start = _first_stance_instant(true, state, template, own, self.simulation_options(cfg))
        plan = solve_oracle(own, start, task)
        controller = _OracleController(template, own, plan)
        traj = cfg.simulator()(true, state, controller, self.simulation_options(cfg))
        return ScenarioRun(
            scenario=self.name,
            backend=ORACLE,
            solver="ipopt",
            variant=var.name,
            trajectory=traj,
            plant=true,
            controller_model=own,
            phi_target=cfg.phi_target,
            target_velocity=self.target_velocity(cfg),
            template=template.template,
            capabilities=Capabilities(frozenset({self.template_class}), own.k, False, False),
            contact_model=cfg.contact_model,
            reference=self.template_reference(own, state, traj, cfg),
        )


#: The backend column of the oracle's rows.
ORACLE = "oracle"


class _OracleController:
    """In flight the template's leg placement (as every backend has it), in stance the
    oracle's plan replayed open loop (:class:`controllers.oracle.OpenLoopReplay`)."""

    def __init__(self, template: TemplateController, model: FloatingTorsoModel, plan) -> None:
        from controllers.oracle import OpenLoopReplay

        self.template, self.model = template, model
        self.replay = OpenLoopReplay(plan)

    def __call__(self, state: HybridState) -> plants.Actuation:
        if state.stance_legs:
            return self.replay(state)
        return _flight(self.template, self.model, state)


def _flight(
    template: TemplateController, model: FloatingTorsoModel, state: HybridState
) -> plants.Actuation:
    """The template's flight command: no effort, the legs placed for touchdown."""
    cmd = template.flight(model, state)
    return plants.Actuation(tau=np.zeros(model.m), flight_joints=cmd.flight_joints)


def _first_stance_instant(
    plant: FloatingTorsoModel,
    state: HybridState,
    template: TemplateController,
    model: FloatingTorsoModel,
    options: plants.SimulationOptions,
) -> HybridState:
    """The state at the first control instant in stance, reached with the flight the
    backends see (``state`` itself if it already is in stance)."""
    if state.stance_legs:
        return state

    def hold(s: HybridState) -> plants.Actuation:
        if s.stance_legs:
            return plants.Actuation(tau=np.zeros(model.m))
        return _flight(template, model, s)

    touch = plants.simulate(plant, state, hold, replace(options, stop_on=("touchdown",)))
    events = touch.events_named("touchdown")
    if not events:
        raise UnsupportedPairing(f"no touchdown before t = {options.t_final:g} s")
    periods = math.ceil((events[0].t - state.t) * options.control_rate - 1e-9)
    t_final = periods / options.control_rate
    reached = plants.simulate(plant, state, hold, replace(options, t_final=t_final, stop_on=()))
    return reached.final_state


def target_metrics(run: ScenarioRun) -> dict[str, float]:
    """The columns of a leap with a liftoff velocity target: ``target_vx``, ``target_vz``
    [m/s] and, after a liftoff, ``liftoff_velocity_error`` |v - v*| [m/s]."""
    if run.target_velocity is None:
        return {}
    vx, vz = run.target_velocity
    out = {"target_vx": vx, "target_vz": vz}
    lo = run.liftoff
    if lo is not None and lo.x is not None and lo.xdot is not None:
        out["liftoff_velocity_error"] = math.hypot(lo.xdot[0] - vx, lo.xdot[1] - vz)
    return out
