"""Control affordance of a contact mode: Props. 1-3 and the template class of Fig. 2.

This is the "mode-reactive template selection": given a model in contact at ``toes``, decide

* Prop. 1 (input-decoupled anchoring): A_theta^T c_phi in Im B;
* Prop. 3 (feedback-linearizing anchoring): B^T A_theta^dagger c_phi != 0;
* Prop. 2's template class, from the dimension of the CoM forces the remaining inputs reach.

Prop. 2 is stated through sufficient conditions (m = 1; A_theta^T e_c in Im B; A_theta^T E_f
in Im B). We compute the same classification directly: the stacked toe forces the actuators can
produce form F = Im(A_theta^{dagger T} B); the template inputs are v~ in F with c_phi . v~ = 0
(14); the virtual CoM feels I_bar v~ (13). The template class is the rank of I_bar restricted
to F /\\ c_phi^perp: 0 -> UA, 1 -> CFA (the force is along e_c, a central force), 2 -> FA.
The paper's literal CFA test (A_theta^T e_c in Im B) is reported beside it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from plants.model import FloatingTorsoModel

__all__ = ["Affordance", "affordance"]

TemplateClass = Literal["UA", "CFA", "FA"]


@dataclass(frozen=True)
class Affordance:
    """Result of :func:`affordance`.

    Attributes
    ----------
    prop1 : bool
        Prop. 1's condition A_theta^T c_phi in Im B holds.
    prop1_residual : float
        |(I - B B^+) A_theta^T c_phi| / |A_theta^T c_phi| [-]; 0 when Prop. 1 holds.
    prop3 : bool
        Prop. 3's condition B^T A_theta^dagger c_phi != 0 holds.
    prop3_norm : float
        |B^T A_theta^dagger c_phi| / |A_theta^dagger c_phi| [-].
    template : {"UA", "CFA", "FA"} or None
        Prop. 2's template class; None when Prop. 1 fails (no input-decoupled template).
    template_rank : int
        Dimension of the virtual-CoM force space reached by the template inputs.
    central_force_condition : bool
        The paper's literal CFA condition A_theta^T e_c in Im B.
    reason : str
        One sentence explaining the classification.
    """

    prop1: bool
    prop1_residual: float
    prop3: bool
    prop3_norm: float
    template: TemplateClass | None
    template_rank: int
    central_force_condition: bool
    reason: str


def _out_of_image(b: np.ndarray, v: np.ndarray) -> float:
    """Relative norm of the part of ``v`` outside Im(b)."""
    nv = float(np.linalg.norm(v))
    if nv == 0.0:
        return 0.0
    if b.shape[1] == 0:
        return 1.0
    proj = b @ np.linalg.lstsq(b, v, rcond=None)[0]
    return float(np.linalg.norm(v - proj)) / nv


def _basis(a: np.ndarray, tol: float) -> np.ndarray:
    """Orthonormal basis of Im(a)."""
    if a.size == 0:
        return np.zeros((a.shape[0], 0))
    u, s, _ = np.linalg.svd(a, full_matrices=False)
    return u[:, s > tol * max(1.0, s[0] if s.size else 0.0)]


def affordance(
    model: FloatingTorsoModel, x: np.ndarray, toes: np.ndarray, tol: float = 1e-9
) -> Affordance:
    """Classify the contact mode of ``model`` with every leg pinned at ``toes``.

    Parameters
    ----------
    model : FloatingTorsoModel
        Model whose legs are all in contact (use ``model.restrict`` for a subset).
    x : ndarray, shape (3,)
        Body configuration (p_x, p_z, phi).
    toes : ndarray, shape (k, 2)
        Toe positions [m].
    tol : float
        Relative tolerance of the rank and membership tests.
    """
    a_theta = model.A_theta(x, toes)
    a_dag_t = model.A_theta_dagger_T(x, toes)
    b = model.B
    c = model.c_phi(x, toes)
    e_c = model.e_c(x, toes)

    prop1_res = _out_of_image(b, a_theta.T @ c)
    prop1 = prop1_res <= tol
    a_dag_c = a_dag_t.T @ c
    prop3_norm = float(np.linalg.norm(b.T @ a_dag_c)) / max(float(np.linalg.norm(a_dag_c)), 1e-300)
    prop3 = prop3_norm > tol
    cfa_literal = bool(np.linalg.norm(e_c) > 0) and _out_of_image(b, a_theta.T @ e_c) <= tol

    reachable = _basis(a_dag_t @ b, tol)  # F = Im(A_theta^{dagger T} B), toe-force space
    c_hat = c / np.linalg.norm(c)
    template_space = _basis(reachable - np.outer(c_hat, c_hat @ reachable), tol)
    i_bar = np.tile(np.eye(2), (1, model.k))
    rank = 0
    if template_space.shape[1]:
        rank = int(np.linalg.matrix_rank(i_bar @ template_space, tol=tol * np.sqrt(model.k)))

    template: TemplateClass | None
    if not prop1:
        template = None
        reason = (
            f"Prop. 1 fails: {prop1_res:.3g} of A_theta^T c_phi lies outside Im B "
            f"(the actuators cannot steady pitch without also pushing the CoM)"
        )
    else:
        template, reason = (
            ("UA", "Prop. 1 holds and no input is left for the CoM: unactuated template"),
            ("CFA", "Prop. 1 holds and one input is left, a central force along e_c"),
            ("FA", "Prop. 1 holds and two CoM force directions are left: fully actuated"),
        )[rank]
    return Affordance(
        prop1=prop1,
        prop1_residual=prop1_res,
        prop3=prop3,
        prop3_norm=prop3_norm,
        template=template,
        template_rank=rank,
        central_force_condition=cfa_literal,
        reason=reason,
    )
