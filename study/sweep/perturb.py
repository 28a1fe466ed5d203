"""What a sweep trial perturbs: the true plant against the controller's model, and the
measurement model between them (toe estimate error, seeded white noise, delay)."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from study.sweep.spec import NOISE_CHANNELS

__all__ = ["MeasurementModel", "perturbed_models"]


class MeasurementModel:
    """Measurement model: toe estimate error, seeded white noise, whole-period delay."""

    def __init__(self, toe_x: float, noise: dict[str, float], delay: int, seed: int) -> None:
        self.toe_x = toe_x
        self.std = np.array([noise.get(c, 0.0) for c in NOISE_CHANNELS])
        self.delay = delay
        self.rng = np.random.default_rng(seed)
        self.buffer: list = []

    def __call__(self, state):
        x, xdot = state.x, state.xdot
        if self.std.any():
            n = self.rng.normal(0.0, 1.0, 6) * self.std
            x, xdot = x + n[:3], xdot + n[3:]
        toes = state.toes
        if self.toe_x:
            toes = toes.copy()
            toes[:, 0] += self.toe_x
        seen = state._replace(x=x, xdot=xdot, toes=toes)
        self.buffer.append(seen)
        if len(self.buffer) > self.delay + 1:
            self.buffer.pop(0)
        old = self.buffer[0]
        # contact is known at once (the toe switch); the continuous state comes late
        return old._replace(t=state.t, contact=state.contact, toes=seen.toes)


def perturbed_models(scenario: str, special: dict[str, Any]):
    """(true plant, controller model) of ``scenario`` with the ``mismatch.*`` and
    ``env.friction`` values of ``special`` applied to the true plant."""
    import plants
    from study.scenarios import get_scenario

    factory = get_scenario(scenario).robot
    nominal = factory()
    friction = special.get("env.friction")
    own = factory() if friction is None else factory(friction=float(friction))
    legs = tuple(
        replace(
            leg,
            hip_offset=(
                leg.hip_offset[0] + special.get("mismatch.hip_offset_x", 0.0),
                leg.hip_offset[1] + special.get("mismatch.hip_offset_z", 0.0),
            ),
            rest_length=leg.rest_length * (1 + special.get("mismatch.rest_length", 0.0)),
        )
        for leg in own.legs
    )
    true = plants.FloatingTorsoModel(
        mass=nominal.mass * (1 + special.get("mismatch.mass", 0.0)),
        inertia=nominal.inertia * (1 + special.get("mismatch.inertia", 0.0)),
        legs=legs,
        gravity=nominal.gravity,
        friction=own.friction,
        name=nominal.name,
    )
    return true, own
