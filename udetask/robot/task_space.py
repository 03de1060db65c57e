"""Nominal dynamics and task-space terms at one state: what plant and controller share.

Task space.  The task output is y = p[axes] - origin, where p is the end-effector frame's world
position and ``axes`` a subset of (x, y, z).  For m task axes and n joints the terms are the
dynamically consistent operational-space ones (Khatib):

    Λ   = (J M⁻¹ Jᵀ)⁻¹                       task inertia        (M_x of eq. 5)
    J̄ᵀ  = Λ J M⁻¹                            maps joint torque to task force (J^{+T} of eq. 5)
    μ   = J̄ᵀ C q̇ - Λ J̇ q̇                      task Coriolis force (C_x x2 of eq. 5)
    g_x = J̄ᵀ G                               task gravity        (G_x of eq. 5)

so that Λ ẍ + μ + g_x = J̄ᵀ (τ + D) for τ = Jᵀ F + Nᵀ τ0, with Nᵀ = I - Jᵀ J̄ᵀ.  When J is
square these are exactly eq. (5)'s J^{-T} M J^{-1}, J^{-T}(C - M J^{-1} J̇) J^{-1} ẋ and J^{-T} G.
The UDE also needs Λ̇ ẋ, computed from Ṁ = C + Cᵀ (Pinocchio's C satisfies Property 2):

    Λ̇ ẋ = -Λ (J̇ u + J M⁻¹ (J̇ᵀ p - (C + Cᵀ) u)),   p = Λ ẋ,  u = M⁻¹ Jᵀ p.

Near a singularity (σ_min(J) below a threshold) Λ⁻¹ is damped: the run records that it was.

The engine computes them (``src/engine/terms.hpp``, :meth:`udetask.robot.model.Robot.evaluate`);
:class:`TaskTerms` is what Python code (a plugin law or plant) reads them from.
"""

from __future__ import annotations

import numpy as np


class TaskTerms:
    """Nominal dynamics and task-space terms at one state, shared by plant and controller.

    Arrays: n = model.nv joints, m task axes.  The simulation reuses one instance for every
    stage (:meth:`Robot.evaluate` with ``out``), so copy what must outlive the stage.

    Attributes: q (nq), v = q̇ (n); M = M0, M_inv, C = C0 (Ṁ - 2C skew), Cv = C0 q̇, g = G0;
    J (m, n) of eq. (4), J_dot, J_dot_v = J̇ q̇; x = y = x1, x_dot = x2 = J q̇;
    task_inertia Λ = M_x, task_inertia_inv = Λ⁻¹, force_map J̄ᵀ = Λ J M⁻¹ (J^{+T} when
    square), task_coriolis μ = C_x x2, task_gravity G_x, lamdot_xdot = Λ̇ ẋ; sigma_min (of J)
    and damped (the damped inverse was used); frame_jacobian (6 x n: linear rows, then the
    angular rows, world-aligned) and rotation of the end-effector frame.
    """

    __slots__ = ("C", "Cv", "J", "J_dot", "J_dot_v", "M", "M_inv", "damped", "force_map",
                 "frame_jacobian", "g", "lamdot_xdot", "q", "rotation", "sigma_min",
                 "task_coriolis", "task_gravity", "task_inertia", "task_inertia_inv", "v", "vec",
                 "x", "x_dot")

    def __init__(self, n: int, m: int, nq: int | None = None) -> None:
        self.q = np.zeros(n if nq is None else nq)
        self.v = np.zeros(n)
        self.M = np.zeros((n, n))
        self.M_inv = np.zeros((n, n))
        self.C = np.zeros((n, n))
        self.Cv = np.zeros(n)
        self.g = np.zeros(n)
        self.J = np.zeros((m, n))
        self.J_dot = np.zeros((m, n))
        self.x = np.zeros(m)
        self.task_inertia = np.zeros((m, m))
        self.task_inertia_inv = np.zeros((m, m))
        self.force_map = np.zeros((m, n))
        self.vec = np.zeros((5, m))
        self.J_dot_v, self.x_dot, self.task_coriolis, self.task_gravity, self.lamdot_xdot = (
            self.vec[0], self.vec[1], self.vec[2], self.vec[3], self.vec[4])
        self.sigma_min = 0.0
        self.damped = False
        self.frame_jacobian = np.zeros((6, n))   # the end-effector frame's, world-aligned
        self.rotation = np.eye(3)                # its orientation in the world

    @property
    def task_momentum(self) -> np.ndarray:
        """p = Λ ẋ (the UDE's filtered quantity)."""
        return self.task_inertia @ self.x_dot

    def joint_torque(self, task_force: np.ndarray, posture_torque: np.ndarray | None = None
                     ) -> np.ndarray:
        """τ = Jᵀ F + Nᵀ τ0 with Nᵀ = I - Jᵀ J̄ᵀ (Nᵀ τ0 leaves the task acceleration alone): a
        plugin law's last line, as the built-in laws end (``joint_torque`` of terms.hpp)."""
        J = self.J
        tau = J.T @ task_force
        if posture_torque is not None:
            tau = tau + posture_torque - J.T @ (self.force_map @ posture_torque)
        return tau


def _plain_terms(values: dict) -> TaskTerms:
    """A :class:`TaskTerms` with these attribute values (what a copied HeldTerms becomes)."""
    plain = TaskTerms.__new__(TaskTerms)
    for name, value in values.items():
        object.__setattr__(plain, name, value)
    return plain


#: what an engine-held TaskTerms lets a plugin set (everything else is written in place)
_SETTABLE = frozenset({"sigma_min", "damped"})


class HeldTerms(TaskTerms):
    """A :class:`TaskTerms` whose arrays the compiled loop holds and fills at every stage
    (:mod:`udetask.sim.plugins`): binding an attribute to another array is refused at once
    (the engine would go on filling the old one), writing into the arrays is allowed."""

    __slots__ = ("_held",)

    def __init__(self, n: int, m: int, nq: int | None = None) -> None:
        super().__init__(n, m, nq)
        object.__setattr__(self, "_held", True)

    def __reduce__(self) -> tuple:
        """Copying or pickling held terms gives a plain :class:`TaskTerms` (the copy is not
        the engine's: a plugin may rebind its attributes)."""
        return _plain_terms, ({name: getattr(self, name) for name in TaskTerms.__slots__},)

    def __reduce_ex__(self, protocol: int) -> tuple:
        return self.__reduce__()

    def __setattr__(self, name: str, value: object) -> None:
        if name not in _SETTABLE and getattr(self, "_held", False):
            raise ValueError(f"a Python plugin rebound TaskTerms.{name}, which the compiled "
                             "loop fills: write into it instead (terms."
                             f"{name}[...] = ...)")
        object.__setattr__(self, name, value)
