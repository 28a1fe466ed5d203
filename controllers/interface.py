"""The one interface between template controllers and anchoring backends.

A template controller turns the measured state into a :class:`TemplateCommand` (what the
CoM should do and the pitch target); an :class:`AnchoringBackend` turns (state, command)
into actuator efforts and a :class:`ControlResult` (how the body does it).

Template force convention
-------------------------
The template force ``force`` is the leg force the template asks the ground to apply to the
(virtual) CoM, F_T [N], world frame, gravity excluded: the template dynamics are
m_b rddot = -m_b g e_z + F_T. For the CFA template F_T = u_c * rhat with u_c [N] positive
pushing the CoM away from the toe (so k_v in (30) is in N s/m); the paper's v^des of (27) is
the same vector (v^des := m_b rddot + G_p). Under Prop. 1 the anchoring realises it as
-I_bar v~ = F_T with c_phi . v~ = 0 (13), (14).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from enum import StrEnum
from types import MappingProxyType
from typing import Any, ClassVar, Literal, NamedTuple

import numpy as np

from controllers.errors import ControllerError, check_option_range
from plants import FloatingTorsoModel, HybridState

__all__ = [
    "BACKEND_POINTWISE",
    "BACKEND_TRACTION_QP",
    "PROBLEM_COLUMNS",
    "TEMPLATE_FA_SERVO",
    "TEMPLATE_IMPROVED_LEAP",
    "TEMPLATE_PAPER_LEAP",
    "AnchoringBackend",
    "AnchoringTask",
    "Capabilities",
    "ControlResult",
    "FusedPart",
    "PredictedHorizon",
    "ProblemSize",
    "Status",
    "Support",
    "TemplateCommand",
    "TemplateController",
    "TemplateReference",
    "TemplateState",
    "prop1_structural",
    "prop3_structural",
]

TemplateClass = Literal["UA", "CFA", "FA"]


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


# shared read-only defaults of the hot-path records below (NamedTuples: cheap to build)
_ZERO2 = _frozen(np.zeros(2))
_ZERO0 = _frozen(np.zeros(0))
_ZERO02 = _frozen(np.zeros((0, 2)))
_EMPTY: Mapping[str, float] = MappingProxyType({})


class Status(StrEnum):
    """Outcome of one backend call, in our own vocabulary (solver codes map onto it)."""

    OK = "ok"
    INACCURATE = "inaccurate"
    INFEASIBLE = "infeasible"
    TIME_LIMIT = "time_limit"
    ERROR = "error"


@dataclass(frozen=True)
class TemplateReference:
    """What a horizon backend can track (App. D's y*).

    Attributes
    ----------
    target : ndarray, shape (6,)
        A constant target body state y* = (p_x, p_z, phi, pdot_x, pdot_z, phidot) for the
        current mode; entries the mode does not care about carry zero weight.
    rollout_fn : callable, optional
        ``rollout_fn(y0, N, dt) -> (N + 1, 6)``: the template's own rollout over a horizon
        from the body state y0, evaluated only when a horizon backend re-plans.
    """

    target: np.ndarray
    rollout_fn: Callable[[np.ndarray, int, float], np.ndarray] | None = None


class TemplateCommand(NamedTuple):
    """Output of the template layer for one control step.

    Attributes
    ----------
    mode : str
        Template mode: ``flight``, ``wait``, ``push``, ``servo``, ``passive``.
    phi_target : float
        Pitch target the anchoring's pitch law (15) uses at this step [rad]: phi*, or a
        template's planned pitch reference that ends at phi* (the improved leap shapes it so
        that the pitch input stays within the actuator limits).
    template : {"UA", "CFA", "FA"}
        Template class the command is written for (Prop. 2).
    force : ndarray, shape (2,)
        Template force F_T on the (virtual) CoM [N], world frame (module docstring).
    u_c : float
        Central-force magnitude [N] for CFA (NaN otherwise).
    chi : float
        Soft wait -> push switch chi_p of (30) in [0, 1] (NaN when not used).
    reference : TemplateReference, optional
        Reference for horizon backends.
    release : bool
        Request liftoff of every stance leg now.
    flight_joints : ndarray, shape (k, 2), optional
        Leg poses to hold while in flight.
    diagnostics : mapping of str to float
        Scalars to log (alpha, psi, rho, ...).
    """

    mode: str
    phi_target: float
    template: TemplateClass
    force: np.ndarray = _ZERO2
    u_c: float = math.nan
    chi: float = math.nan
    reference: TemplateReference | None = None
    release: bool = False
    flight_joints: np.ndarray | None = None
    diagnostics: Mapping[str, float] = _EMPTY


@dataclass(frozen=True)
class ProblemSize:
    """Size of an optimization problem (NaN-free ints; nnz counts stored nonzeros).

    Attributes
    ----------
    variables, constraints : int
        Decision variables and constraint rows (equalities included).
    nnz_objective : int
        Nonzeros of the upper triangle of the Hessian.
    nnz_constraints : int
        Nonzeros of the constraint matrix.
    nnz_paper : int
        The paper's count where it defines one (Sec. IV-B2.b): for the Sec. III-B QP the
        objective's upper triangle plus the orthogonality row (28).
    """

    variables: int
    constraints: int
    nnz_objective: int
    nnz_constraints: int
    nnz_paper: int


#: Trajectory diagnostics columns of a :class:`ProblemSize`, in field order.
PROBLEM_COLUMNS = (
    "problem_variables",
    "problem_constraints",
    "problem_nnz_objective",
    "problem_nnz_constraints",
    "problem_nnz_paper",
)


def problem_columns(size: ProblemSize) -> dict[str, float]:
    """``size`` as per-step diagnostics (:data:`PROBLEM_COLUMNS`)."""
    return {  # attribute by attribute: dataclasses.astuple costs ~10 us on the 1 kHz path
        "problem_variables": float(size.variables),
        "problem_constraints": float(size.constraints),
        "problem_nnz_objective": float(size.nnz_objective),
        "problem_nnz_constraints": float(size.nnz_constraints),
        "problem_nnz_paper": float(size.nnz_paper),
    }


def problem_from_columns(diagnostics: Mapping[str, np.ndarray]) -> ProblemSize | None:
    """The last problem size logged in a trajectory's diagnostics (None if never logged)."""
    columns = [diagnostics.get(c) for c in PROBLEM_COLUMNS]
    if any(c is None for c in columns):
        return None
    logged = np.flatnonzero(np.isfinite(columns[0]))  # type: ignore[arg-type]
    if not logged.size:
        return None
    i = int(logged[-1])
    return ProblemSize(*(int(c[i]) for c in columns))  # type: ignore[index]


class ControlResult(NamedTuple):
    """Everything one backend call produced.

    Attributes
    ----------
    tau : ndarray, shape (m,)
        Actuator efforts [N or N m] for the controller's model.
    status : Status
        Outcome; anything but OK means ``fallback`` says what was done instead.
    build_time_s, solve_time_s, total_time_s : float
        Time to assemble the problem, to solve it (0 without a solver) and the whole call [s].
    u_phi : float
        Pitch-steadying input u_phi (15) [N m] (NaN when the backend has none).
    u_T : ndarray
        Template input v~ = E_T u_T (stacked, 2k) [N] when defined.
    toe_forces : ndarray, shape (k, 2)
        Predicted force of the ground on each stance toe [N] (controller's model).
    problem : ProblemSize, optional
        Size of the solved problem.
    iterations : int
        Solver iterations (0 without a solver).
    fallback : str
        What was done instead when status is not OK ('' otherwise).
    extras : mapping of str to float
        Backend-specific scalars.
    """

    tau: np.ndarray
    status: Status = Status.OK
    build_time_s: float = 0.0
    solve_time_s: float = 0.0
    total_time_s: float = 0.0
    u_phi: float = math.nan
    u_T: np.ndarray = _ZERO0
    toe_forces: np.ndarray = _ZERO02
    problem: ProblemSize | None = None
    iterations: int = 0
    fallback: str = ""
    extras: Mapping[str, float] = _EMPTY


#: ``FusedPart.code`` of the template laws and the backends the fused step runs
#: (:mod:`controllers.fused`).
TEMPLATE_IMPROVED_LEAP, TEMPLATE_PAPER_LEAP, TEMPLATE_FA_SERVO = 1, 2, 3
BACKEND_POINTWISE, BACKEND_TRACTION_QP = 1, 2


class FusedPart(NamedTuple):
    """One layer's share of the fused control step (:mod:`controllers.fused`, which
    describes the capability): what a template controller
    (:meth:`TemplateController.fused_stance`) or a backend
    (:meth:`AnchoringBackend.fused_anchoring`) hands the stack for one stance.

    Attributes
    ----------
    code : int
        Which law the fused kernel runs for this layer (:data:`TEMPLATE_IMPROVED_LEAP`,
        :data:`BACKEND_POINTWISE`, ...).
    params : ndarray
        The layer's per-stance constants, packed flat (a template's block also carries its
        mutable per-stance memory, which the kernel updates in place).
    keys : tuple of str
        Diagnostics the kernel writes every step, in the kernel's order.
    constants : mapping of str to float
        Diagnostics constant over the stance.
    sync : callable, optional
        A template's: ``sync(params)`` writes the memory the kernel updated back onto the
        controller (before its Python path takes over mid-stance).
    qp : (callable, callable, ndarray, ndarray), optional
        A solver-based backend's (update, solve, f, A): what the fused step calls between
        its two kernels, ``update()`` (hands the solver the linear term ``f`` and the
        constraint matrix ``A`` the first kernel wrote in place) and ``solve()`` (a
        :class:`~controllers.solvers.QPSolution`).
    """

    code: int
    params: np.ndarray
    keys: tuple[str, ...]
    constants: Mapping[str, float] = _EMPTY
    sync: Callable[[np.ndarray], None] | None = None
    qp: tuple[Callable[[], None], Callable[[], Any], np.ndarray, np.ndarray] | None = None


@dataclass(frozen=True)
class AnchoringTask:
    """What a backend is told at the start of every stance (:meth:`AnchoringBackend.reset`).

    Attributes
    ----------
    legs : tuple of int
        Stance legs of this stance (indices into the model's legs), at least one.
    control_period : float
        The loop's zero-order-hold period 1 / control_rate [s], > 0.
    pitch_gains : tuple of float
        (k_p [N m/rad], k_d [N m s/rad]) of the pitch-steadying law (15), both >= 0, chosen
        by the scenario. Pointwise backends use them; the MPC has its own weights.
    """

    legs: tuple[int, ...]
    control_period: float
    pitch_gains: tuple[float, float]

    def __post_init__(self) -> None:
        legs = tuple(self.legs)
        if not legs or not all(isinstance(j, int) and j >= 0 for j in legs):
            raise ControllerError(f"legs = {self.legs!r}; allowed: one or more leg indices >= 0")
        object.__setattr__(self, "legs", legs)
        period = check_option_range("control_period", self.control_period, low=0.0, unit="s")
        object.__setattr__(self, "control_period", period)
        gains = tuple(self.pitch_gains)
        if len(gains) != 2:
            raise ControllerError(f"pitch_gains = {gains!r}; allowed: (kp, kd)")
        kp = check_option_range(
            "pitch_gains: kp", gains[0], low=0.0, low_inclusive=True, unit="N m/rad"
        )
        kd = check_option_range(
            "pitch_gains: kd", gains[1], low=0.0, low_inclusive=True, unit="N m s/rad"
        )
        object.__setattr__(self, "pitch_gains", (kp, kd))


@dataclass(frozen=True)
class Capabilities:
    """What a backend can run; :meth:`AnchoringBackend.supports` refuses from these alone.

    Attributes
    ----------
    templates : frozenset of str
        Template classes it accepts.
    max_contacts : int
        Largest number of simultaneous stance legs.
    needs_prop1 : bool
        Requires Prop. 1's condition (input-decoupled anchoring): refuses a stance whose
        legs fail it structurally (:func:`prop1_structural`).
    needs_prop3 : bool
        Requires Prop. 3's condition: refuses a stance without any actuator
        (:func:`prop3_structural`).
    needs_full_actuation : bool
        Applies arbitrary toe forces: refuses a stance leg without both joints actuated.
    horizon : bool
        Uses ``TemplateCommand.reference`` over a horizon.
    template_coordinates : {"virtual", "physical"}
        Which CoM the template controller must be fed: the virtual CoM r (12) for
        input-decoupled anchoring, the physical CoM p for the classical approaches.
    """

    templates: frozenset[str]
    max_contacts: int
    needs_prop1: bool = False
    needs_prop3: bool = False
    needs_full_actuation: bool = False
    horizon: bool = False
    template_coordinates: Literal["virtual", "physical"] = "virtual"


@dataclass(frozen=True)
class Support:
    """Answer of :meth:`AnchoringBackend.supports`: ``ok`` or the reason it is refused."""

    ok: bool
    reason: str = ""

    def __bool__(self) -> bool:
        return self.ok


_SUPPORTED = Support(True)


def prop1_structural(model: FloatingTorsoModel, legs: tuple[int, ...]) -> Support:
    """Prop. 1 for RP-like legs without evaluating a configuration.

    Fully actuated legs always satisfy it; a hip-only leg does iff its hip is at the CoM
    (d = 0, (21)); a shank-only leg never does.
    """
    for j in legs:
        leg = model.legs[j]
        if all(leg.actuated):
            continue
        if leg.actuated == (False, True) and leg.hip_offset == (0.0, 0.0):
            continue
        return Support(
            False,
            f"Prop. 1 fails: leg {j} has actuated joints {list(leg.actuated)} and hip offset "
            f"{list(leg.hip_offset)} m, so A_theta^T c_phi is not in Im B (eq. 21)",
        )
    return _SUPPORTED


def prop3_structural(model: FloatingTorsoModel, legs: tuple[int, ...]) -> Support:
    """Prop. 3 needs B^T A_theta^dagger c_phi != 0, impossible without any stance actuator."""
    if not any(any(model.legs[j].actuated) for j in legs):
        return Support(False, "Prop. 3 fails: no stance leg has an actuator")
    return _SUPPORTED


class PredictedHorizon(NamedTuple):
    """What a horizon backend predicted at one re-plan (the report draws it against the
    realized trajectory).

    Attributes
    ----------
    t_plan : float
        Time of the re-plan [s].
    t : ndarray, shape (N + 1,)
        Time of each predicted state [s].
    states : ndarray, shape (N + 1, 6)
        Predicted (p_x [m], p_z [m], phi [rad], pdot_x [m/s], pdot_z [m/s], phidot [rad/s]).
    """

    t_plan: float
    t: np.ndarray
    states: np.ndarray


class AnchoringBackend(ABC):
    """Turns (state, template command) into efforts, from the controller's *own* model.

    Lifecycle: construct with options (``cls(cls.Options(...))``), :meth:`reset` once per
    stance with an :class:`AnchoringTask`, :meth:`compute` each control step (optionally a
    compiled part of the stack's fused step instead after the stance's first step:
    :meth:`fused_anchoring`, :mod:`controllers.fused`).

    Class attributes every backend declares
    ---------------------------------------
    name : str
        Registered name.
    capabilities : Capabilities
        What it runs; :meth:`supports` derives its refusals from them.
    Options : type
        Frozen dataclass of its options (defined in the backend's module): every field has
        a default, a documented unit and is validated in ``__post_init__``.
    solvers : tuple of str
        Accepted values of its ``solver`` option (``()`` without a solver).
    study_solvers : tuple of str
        The solvers the comparison runs by default.
    """

    name: ClassVar[str]
    capabilities: ClassVar[Capabilities]
    Options: ClassVar[type[Any]]
    solvers: ClassVar[tuple[str, ...]] = ()
    study_solvers: ClassVar[tuple[str, ...]] = ()

    def __init__(self, options: Any = None) -> None:
        if options is None:
            options = self.Options()
        elif not isinstance(options, self.Options):
            raise ControllerError(
                f"options = {options!r}; allowed: a {self.Options.__qualname__} or None"
            )
        self.options = options

    def supports(self, model: FloatingTorsoModel, legs: tuple[int, ...], template: str) -> Support:
        """Whether this backend can anchor ``template`` on ``model`` in contact with ``legs``
        (from :attr:`capabilities` only; the reason says why not)."""
        caps = self.capabilities
        if template not in caps.templates:
            allowed = ", ".join(sorted(caps.templates))
            return Support(False, f"{self.name} anchors {allowed} templates, not {template}")
        if not 1 <= len(legs) <= caps.max_contacts:
            return Support(
                False, f"{self.name} handles 1..{caps.max_contacts} stance legs, not {len(legs)}"
            )
        if caps.needs_full_actuation:
            for j in legs:
                if not all(model.legs[j].actuated):
                    return Support(
                        False,
                        f"{self.name} applies arbitrary toe forces: stance leg {j} needs both "
                        "joints actuated",
                    )
        if caps.needs_prop1:
            prop1 = prop1_structural(model, legs)
            if not prop1:
                return prop1
        if caps.needs_prop3:
            return prop3_structural(model, legs)
        return _SUPPORTED

    @abstractmethod
    def reset(self, model: FloatingTorsoModel, task: AnchoringTask) -> None:
        """Start a stance: ``model`` is the controller's model, ``task`` the stance legs,
        the control period and the pitch gains."""

    @abstractmethod
    def compute(self, t: float, state: HybridState, command: TemplateCommand) -> ControlResult:
        """Efforts for the whole model (entries of flight legs are zero) and diagnostics."""

    def fused_anchoring(self) -> FusedPart | None:
        """This stance's share of the fused control step (:mod:`controllers.fused`), asked
        after :meth:`reset` and the stance's first :meth:`compute`; None (the default): the
        stack calls :meth:`compute` every step."""
        return None

    def predicted_horizons(self) -> list[PredictedHorizon]:
        """What the backend predicted at each re-plan since it was built, oldest first (a
        horizon backend's; [] for a pointwise one)."""
        return []


class TemplateState(NamedTuple):
    """Template state of one stance, relative to the toe centroid abar.

    Attributes
    ----------
    r, rdot : tuple of float
        Template CoM (virtual r of (12), or the physical p - abar) [m, m/s], (x, z).
    rho, rho_dot : float
        |r| [m] and its rate [m/s].
    psi, psi_dot : float
        Angle of r from +x [rad] and its rate [rad/s].
    alpha : float
        Angular momentum about the (virtual) toe per unit mass, (31) [m^2/s].
    ell : float
        Total angular momentum of the body about abar per unit mass,
        (p - abar) x pdot + kappa phidot [m^2/s]; only gravity changes it for one toe.
    rho_phys, rho_dot_phys, psi_phys : float
        The same polar coordinates for the physical CoM p - abar.
    coordinates : {"virtual", "physical"}
        Which CoM ``r`` describes.
    """

    r: tuple[float, float]
    rdot: tuple[float, float]
    rho: float
    rho_dot: float
    psi: float
    psi_dot: float
    alpha: float
    ell: float
    rho_phys: float
    rho_dot_phys: float
    psi_phys: float
    coordinates: str


class TemplateController(ABC):
    """What the CoM should do: flight leg placement, and per stance step a command.

    Lifecycle (driven by :class:`~controllers.stack.ControlStack`): :meth:`flight` every
    flight step; on the first step of every stance :meth:`touchdown`, then :meth:`stance`
    every stance step (optionally a compiled part of the stack's fused step instead after
    the stance's first step: :meth:`fused_stance`, :mod:`controllers.fused`).

    Horizon reference: a backend that tracks ``TemplateCommand.reference`` over a horizon
    (``Capabilities.horizon``) needs the template's y*, which costs time to build and that
    no pointwise backend reads. The stack therefore asks for it explicitly, every step:
    ``stance(..., reference=True)`` returns the command with ``reference`` set (a controller
    that has none leaves it None, and a horizon backend refuses the command);
    ``reference=False`` may leave it None. The template holds no flag that others set.
    """

    #: Template class the controller is written for (Prop. 2).
    template: ClassVar[str]
    #: Pitch target phi* [rad].
    phi_target: float
    #: Whether :meth:`stance` reads the template coordinates (``r``, ``rdot``, ``alpha``...)
    #: of ``TemplateState``; a controller that only reads the physical ones (``*_phys``,
    #: ``ell``) sets False and the stack skips the virtual-CoM map every step.
    uses_template_coordinates: bool = True

    @abstractmethod
    def flight(self, model: FloatingTorsoModel, state: HybridState) -> TemplateCommand:
        """Command in flight (its ``flight_joints`` places the legs)."""

    def touchdown(self, model: FloatingTorsoModel, state: HybridState, ts: TemplateState) -> None:
        """Called on the first step of every stance (plan here); default does nothing."""
        return None

    @abstractmethod
    def stance(
        self,
        model: FloatingTorsoModel,
        state: HybridState,
        ts: TemplateState,
        *,
        reference: bool = False,
    ) -> TemplateCommand:
        """Command for one stance step; with ``reference`` it carries the horizon reference."""

    def fused_stance(
        self, model: FloatingTorsoModel, state: HybridState, coordinates: str, method: str
    ) -> FusedPart | None:
        """This stance's share of the fused control step (:mod:`controllers.fused`), asked
        after the stance's first :meth:`stance` for the template state in ``coordinates``
        ("virtual" or "physical") computed with the virtual-CoM ``method``; None (the
        default): the stack calls :meth:`stance` every step."""
        return None
