"""Contact modes and named guards (witness functions with a direction and a reset map).

A hybrid state carries, per leg, whether the toe is in contact. Each guard is a scalar
*witness* w(t) of the continuous state that crosses zero in a stated direction when its event
happens (as Drake's witness functions); the simulator locates the crossing with a bracketing
root finder and applies the guard's reset map:

========================  ===========================  =========  =================================
guard                     witness                      crossing   reset / effect
========================  ===========================  =========  =================================
``touchdown`` (leg j)     toe height above the ground  falling    pin the toe where it touched
``liftoff`` (leg j)       f_z + delta                  falling    release the toe (unilateral)
``slip`` (leg j)          mu (1+eps) (f_z + 2 delta)   falling    end the trial (unilateral)
                          - |f_x|
``fall``                  p_z - fall_height,           falling,   end the trial
                          |phi| - fall_pitch           rising
========================  ===========================  =========  =================================

Under the ``pinned`` contact model (the paper's simulations) toes are bilateral and sticking:
the ``liftoff`` and ``slip`` witnesses still fire, but as recorded violations
(``unilateral_violation``, ``cone_violation``) that change nothing. Commanded release
(the controller's ``release`` flag) is a ``liftoff`` event under both models.

eps is :data:`CONTACT_TOLERANCE`, the one contact tolerance of the project, and
delta = eps m_b g. A force on the cone boundary does not slip; one 1 % outside does once
f_z > 200 delta. The slip test's cone has its apex at f_z = -2 delta, below the liftoff
threshold -delta: a toe force that shrinks to zero from inside the cone (a leg unloading at
an angle) therefore always reaches liftoff first and lifts off instead of "slipping". The
simulator's
guards use it, the study's metrics judge contact with it, and a controller that wants a
margin plans with mu_ctrl = (1 - margin) mu (a backend option), never with a different eps.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Literal

__all__ = [
    "ARMING_BAND",
    "CONTACT_TOLERANCE",
    "ContactModel",
    "Event",
    "Guard",
    "contact_witnesses",
    "mode_name",
]

#: Relative contact tolerance eps [-]: a toe pulls on the ground when f_z < -eps m_b g and
#: slips when |f_x| > mu (1 + eps) (f_z + 2 eps m_b g) (module docstring). Why 1e-5: a
#: force a controller puts on the cone boundary (an active friction bound of a QP) lands
#: there up to round-off and solver tolerance (1e-9 to 1e-6 relative), which must not count
#: as a slip; anything physical is far larger (mu itself is known to a few per cent), so
#: 1e-5 moves no real verdict.
CONTACT_TOLERANCE = 1e-5

#: Default arming band (witness units: m or rad; force guards use 1e-6 m_b g, see below).
#: A guard that starts (after a reset or at t = 0) with its witness within its band of zero
#: is disarmed until the witness leaves the band on the pre-crossing side. It keeps a toe that
#: just lifted off (at ground height) from touching down again at once, and a leg that lands
#: at exactly zero force from lifting off at once; a witness that starts beyond the band on
#: the far side fires at once (e.g. a toe force that is already negative at t = 0).
ARMING_BAND = 1e-9


class ContactModel(StrEnum):
    """How the simulator treats toe contacts."""

    PINNED = "pinned"
    UNILATERAL = "unilateral"


@dataclass(frozen=True)
class Guard:
    """A named guard: which witness, which crossing direction, what happens.

    Attributes
    ----------
    name : str
        Event name recorded when it fires.
    leg : int or None
        The leg it watches; None for whole-body guards.
    direction : {"falling", "rising"}
        The witness crosses zero downward (``falling``) or upward (``rising``).
    terminal : bool
        Whether the event ends the simulation.
    witness : str
        Which witness function: ``toe_height``, ``normal_force``, ``friction_margin``,
        ``height``, ``pitch``.
    band : float
        Arming band of the witness (see :data:`ARMING_BAND`).
    """

    name: str
    leg: int | None
    direction: Literal["falling", "rising"]
    terminal: bool
    witness: str
    band: float = ARMING_BAND

    def crossed(self, before: float, after: float) -> bool:
        """True if the witness crossed zero in this guard's direction between two values."""
        return self.past(after) and not self.past(before)

    def past(self, value: float) -> bool:
        """True if a witness value is on the far side of zero (the event has happened)."""
        return value <= 0.0 if self.direction == "falling" else value >= 0.0

    def clear_of_band(self, value: float) -> bool:
        """True if a witness value is on the pre-crossing side, beyond the arming band."""
        return value > self.band if self.direction == "falling" else value < -self.band


@dataclass(frozen=True)
class Event:
    """One hybrid event located in time.

    Attributes
    ----------
    name : str
        ``touchdown``, ``liftoff``, ``slip``, ``fall``, ``unilateral_violation``,
        ``cone_violation``, ``singular`` or ``invalid_input``.
    t : float
        Event time [s].
    leg : int or None
        Leg involved, if any.
    cause : str
        Why it happened (e.g. ``normal force crossed zero``, ``commanded``).
    terminal : bool
        Whether it ended the simulation.
    x, xdot : tuple of float
        Body state at the event (after nothing changed: the body state is continuous).
    """

    name: str
    t: float
    leg: int | None
    cause: str
    terminal: bool = False
    x: tuple[float, float, float] | None = None
    xdot: tuple[float, float, float] | None = None


def contact_witnesses(fx: float, fz: float, mu: float, weight: float) -> tuple[float, float]:
    """(liftoff, slip) witnesses of one toe force (module table): the toe holds while both
    are > 0.

    Parameters
    ----------
    fx, fz : float
        Force of the ground on the toe [N] (world frame, z up).
    mu : float
        Coulomb friction coefficient [-].
    weight : float
        m_b g [N], the scale of delta = eps m_b g.
    """
    delta = CONTACT_TOLERANCE * weight
    return fz + delta, mu * (1.0 + CONTACT_TOLERANCE) * (fz + 2.0 * delta) - abs(fx)


def mode_name(contact: tuple[bool, ...]) -> str:
    """``flight`` with no contact, ``stance`` with every leg down, else ``stance[j,...]``."""
    down = [j for j, c in enumerate(contact) if c]
    if not down:
        return "flight"
    if len(down) == len(contact):
        return "stance"
    return "stance[" + ",".join(map(str, down)) + "]"
