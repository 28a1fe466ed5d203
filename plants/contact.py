"""Contact modes and named guards (witness functions with a direction and a reset map).

A hybrid state carries, per leg, whether the toe is in contact. Each guard is a scalar
*witness* w(t) of the continuous state that crosses zero in a stated direction when its event
happens (as Drake's witness functions); the simulator locates the crossing with a bracketing
root finder and applies the guard's reset map:

========================  ===========================  =========  =================================
guard                     witness                      crossing   reset / effect
========================  ===========================  =========  =================================
``touchdown`` (leg j)     toe height above the ground  falling    pin the toe where it touched
``liftoff`` (leg j)       normal force f_z             falling    release the toe (unilateral)
``slip`` (leg j)          mu f_z - |f_x|               falling    end the trial (unilateral)
``fall``                  p_z - fall_height,           falling,   end the trial
                          |phi| - fall_pitch           rising
========================  ===========================  =========  =================================

Under the ``pinned`` contact model (the paper's simulations) toes are bilateral and sticking:
the ``liftoff`` and ``slip`` witnesses still fire, but as recorded violations
(``unilateral_violation``, ``cone_violation``) that change nothing. Commanded release
(the controller's ``release`` flag) is a ``liftoff`` event under both models.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Literal

__all__ = ["HYSTERESIS", "ContactModel", "Event", "Guard", "mode_name"]

#: A guard is armed only once its witness is this far on the pre-crossing side (witness
#: units: m or N). It keeps a guard that sits exactly at zero after a reset (a toe that just
#: lifted off is at ground height) from firing again at once.
HYSTERESIS = 1e-12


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
    """

    name: str
    leg: int | None
    direction: Literal["falling", "rising"]
    terminal: bool
    witness: str

    def crossed(self, before: float, after: float) -> bool:
        """True if the witness crossed zero in this guard's direction between two values."""
        if self.direction == "falling":
            return before > HYSTERESIS and after <= 0.0
        return before < -HYSTERESIS and after >= 0.0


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


def mode_name(contact: tuple[bool, ...]) -> str:
    """``flight`` with no contact, ``stance`` with every leg down, else ``stance[j,...]``."""
    down = [j for j, c in enumerate(contact) if c]
    if not down:
        return "flight"
    if len(down) == len(contact):
        return "stance"
    return "stance[" + ",".join(map(str, down)) + "]"
