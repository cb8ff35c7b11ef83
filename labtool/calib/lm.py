"""Levenberg-Marquardt for calibration problems: shared parameters plus one block per view.

The Jacobian of a planar-target calibration is block-sparse: every residual depends on the
shared parameters (intrinsics, distortion, ...) and on the pose of its own view only. The normal
equations ``J^T W J`` are therefore assembled block by block (cost ``m (n_g + n_v)^2`` for ``m``
residuals) and solved densely (they are at most a few hundred unknowns), instead of factorising
the whole ``m x n`` Jacobian at every step as a general trust-region solver does.

Robust losses by iteratively reweighted least squares: ``"linear"``, ``"huber"`` and
``"cauchy"`` with scale ``f_scale`` (the residual size where down-weighting starts). Each step
is accepted only if it lowers the robust cost, so the iteration descends on it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass
class BlockJacobian:
    """``J`` (m, n_global + n_views * per_view) in blocks.

    globals_: (m, n_global) derivatives by the shared parameters; views: (m, per_view)
    derivatives of each row by its own view's parameters; view_of_row: (m,) the view of each row.
    """

    globals_: np.ndarray
    views: np.ndarray
    view_of_row: np.ndarray

    def normal_equations(self, w: np.ndarray, r: np.ndarray, n_views: int) -> tuple[np.ndarray, np.ndarray]:
        """``(J^T W J, J^T W r)`` for row weights ``w`` (m,) and residuals ``r`` (m,)."""
        ng = self.globals_.shape[1]
        pv = self.views.shape[1]
        n = ng + pv * n_views
        A = np.zeros((n, n))
        b = np.zeros(n)
        Gw = self.globals_ * w[:, None]
        A[:ng, :ng] = Gw.T @ self.globals_
        b[:ng] = Gw.T @ r
        order = np.argsort(self.view_of_row, kind="stable")
        bounds = np.searchsorted(self.view_of_row[order], np.arange(n_views + 1))
        for v in range(n_views):
            rows = order[bounds[v] : bounds[v + 1]]
            if len(rows) == 0:
                continue
            c = slice(ng + pv * v, ng + pv * (v + 1))
            Jv = self.views[rows]
            Jvw = Jv * w[rows, None]
            A[c, c] = Jvw.T @ Jv
            A[:ng, c] = Gw[rows].T @ Jv
            A[c, :ng] = A[:ng, c].T
            b[c] = Jvw.T @ r[rows]
        return A, b


def robust_weights(r: np.ndarray, loss: str, f_scale: float) -> np.ndarray:
    """IRLS weights (m,): 1 for ``"linear"``; Huber ``min(1, s/|r|)``; Cauchy ``1/(1+(r/s)^2)``."""
    if loss == "linear":
        return np.ones_like(r)
    a = np.abs(r) / f_scale
    if loss == "huber":
        return np.where(a <= 1.0, 1.0, 1.0 / np.maximum(a, 1e-300))
    if loss == "cauchy":
        return 1.0 / (1.0 + a * a)
    raise ValueError(f"unknown loss {loss!r}: use linear, huber or cauchy")


def robust_cost(r: np.ndarray, loss: str, f_scale: float) -> float:
    """Half the sum of the robust loss of the residuals (px^2), as scipy's ``least_squares``."""
    if loss == "linear":
        return 0.5 * float(r @ r)
    s2 = f_scale * f_scale
    z = (r * r) / s2
    if loss == "huber":
        rho = np.where(z <= 1.0, z, 2.0 * np.sqrt(z) - 1.0)
    elif loss == "cauchy":
        rho = np.log1p(z)
    else:
        raise ValueError(f"unknown loss {loss!r}: use linear, huber or cauchy")
    return 0.5 * s2 * float(np.sum(rho))


@dataclass
class LMResult:
    """Outcome of :func:`levenberg_marquardt`: the parameters, the final residuals, the final
    Jacobian blocks and weights (for the covariance), the robust cost and the iteration count."""

    x: np.ndarray
    r: np.ndarray
    jac: BlockJacobian
    weights: np.ndarray
    cost: float
    iterations: int

    def information(self, n_views: int) -> np.ndarray:
        """``J^T W J`` at the solution (the inverse covariance up to the residual variance)."""
        return self.jac.normal_equations(self.weights, self.r, n_views)[0]


def levenberg_marquardt(
    fun: Callable[[np.ndarray], np.ndarray],
    jac: Callable[[np.ndarray], BlockJacobian],
    x0: np.ndarray,
    n_views: int,
    *,
    loss: str = "linear",
    f_scale: float = 1.0,
    max_iterations: int = 100,
    ftol: float = 1e-8,
    xtol: float = 1e-10,
    callback: Callable[[int, float], None] | None = None,
) -> LMResult:
    """Minimise ``sum rho(fun(x))`` from ``x0``; ``jac(x)`` gives the block Jacobian.

    Marquardt's scaling (the diagonal of ``J^T W J``) makes the damping unit-free. Stops when
    a step lowers the cost by less than ``ftol`` relatively, when the step is below ``xtol``
    relative to ``x``, or after ``max_iterations`` Jacobians. ``callback(iteration, cost)``
    after each accepted step.
    """
    x = np.asarray(x0, float).copy()
    r = fun(x)
    cost = robust_cost(r, loss, f_scale)
    lam = 1e-3
    J = jac(x)
    w = robust_weights(r, loss, f_scale)
    it = 0
    while it < max_iterations:
        it += 1
        A, b = J.normal_equations(w, r, n_views)
        d = np.maximum(np.diag(A), 1e-12 * max(1.0, float(np.max(np.diag(A)))))
        improved = False
        for _ in range(12):
            try:
                step = -np.linalg.solve(A + lam * np.diag(d), b)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            x_new = x + step
            r_new = fun(x_new)
            cost_new = robust_cost(r_new, loss, f_scale) if np.all(np.isfinite(r_new)) else np.inf
            if cost_new < cost:
                improved = True
                break
            lam *= 4.0
        if not improved:
            break
        rel_drop = (cost - cost_new) / max(cost, 1e-300)
        small_step = np.max(np.abs(step) / np.maximum(np.abs(x), 1e-8)) < xtol
        x, r, cost = x_new, r_new, cost_new
        lam = max(lam / 3.0, 1e-12)
        if callback is not None:
            callback(it, cost)
        J = jac(x)
        w = robust_weights(r, loss, f_scale)
        if rel_drop < ftol or small_step:
            break
    return LMResult(x, r, J, robust_weights(r, loss, f_scale), cost, it)
