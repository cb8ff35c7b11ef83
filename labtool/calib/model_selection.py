"""Choosing the lens-distortion model by how well it predicts views it was not fitted to.

A richer distortion model always lowers the residual of the views it is fitted to, and with
thousands of correlated edge points even a spurious term (tangential distortion fitted to a
lens that has none, say) looks significant, while it moves the principal point. Here the views
are split into folds; each candidate model is fitted to the other folds, then only the poses of
the held-out views are fitted with that camera held, and their RMS residual scores the model.
Every candidate is scored; the simplest one is kept unless the best one predicts the held-out
views better by a clear margin (:data:`MIN_GAIN` of the RMS and one standard error of the
per-view gains, or :data:`CLEAR_GAIN`). Tangential terms are not a refinement of ``k2`` (a lens
can need ``p1, p2`` and no ``k2``), so the search does not stop at the first model that brings
nothing.

Model names follow OpenCV's coefficient order: ``k1``, ``k1k2``, ``k1k2p1p2``, ``k1k2k3p1p2``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ..models.camera import CameraModel
from .refine import PlanarTarget, RefineOptions, RefineResult, TargetObservation, refine_planar

# name -> (radial terms, tangential, k3), in order of complexity
DIST_MODELS: dict[str, tuple[int, bool, bool]] = {
    "k1": (1, False, False),
    "k1k2": (2, False, False),
    "k1k2p1p2": (2, True, False),
    "k1k2k3p1p2": (2, True, True),
}
# A richer model must lower the held-out RMS by at least this fraction, and by more than one
# standard error of the per-view gains unless the gain exceeds CLEAR_GAIN.
MIN_GAIN = 0.01
CLEAR_GAIN = 0.05


def camera_for_model(camera: CameraModel, model: str) -> CameraModel:
    """``camera`` with the distortion terms that ``model`` does not estimate set to 0 (they are
    held at their starting values by the refinement)."""
    radial, tangential, k3 = DIST_MODELS[model]
    d = np.array(camera.dist, float)
    d[radial:2] = 0.0
    if not tangential:
        d[2:4] = 0.0
    if not k3:
        d[4] = 0.0
    return CameraModel(camera.K, d, camera.image_size)


def options_for_model(options: RefineOptions, model: str) -> RefineOptions:
    """``options`` with the distortion terms of ``model`` (one of :data:`DIST_MODELS`)."""
    if model not in DIST_MODELS:
        raise ValueError(f"unknown distortion model {model!r}: use one of {', '.join(DIST_MODELS)} or auto")
    radial, tangential, k3 = DIST_MODELS[model]
    return replace(options, radial_terms=radial, tangential=tangential, k3=k3)


@dataclass
class ModelChoice:
    """The outcome of :func:`select_distortion_model`.

    model: the chosen name. scores: held-out RMS (px) per candidate tried. reason: one sentence
    for the report (why this model and not the next).
    """

    model: str
    scores: dict[str, float] = field(default_factory=dict)
    reason: str = ""

    def to_dict(self) -> dict:
        return {"model": self.model, "held_out_rms_px": self.scores, "reason": self.reason}


def _folds(n_views: int, n_folds: int) -> list[np.ndarray]:
    """Held-out view indices per fold, interleaved (views are often captured in a sweep)."""
    return [np.arange(f, n_views, n_folds) for f in range(n_folds)]


def _thin(obs: TargetObservation, every: int) -> TargetObservation:
    """Every ``every``-th edge point (neighbouring edge points are correlated anyway)."""
    return TargetObservation(
        obs.points,
        [e[::every] for e in obs.edge_points],
        [c[::every] for c in obs.circle_points],
        [s[::every] for s in obs.edge_sigma],
        [s[::every] for s in obs.circle_sigma],
    )


def held_out_scores(
    fit: RefineResult,
    target: PlanarTarget,
    observations: Sequence[TargetObservation],
    options: RefineOptions,
    n_folds: int = 3,
    every: int = 5,
) -> np.ndarray:
    """Per view, the RMS residual (px) when the view is held out: the model of ``options`` is
    refitted to the other folds (starting from ``fit``, the fit to all views), then the held-out
    view's pose alone is fitted with that camera."""
    n = len(observations)
    thin = [_thin(o, every) for o in observations]
    quick = replace(options, outer_iterations=1, max_nfev=30)
    scores = np.full(n, np.nan)
    for test in _folds(n, n_folds):
        train = np.setdiff1d(np.arange(n), test)
        part = refine_planar(
            fit.camera, [fit.poses[i] for i in train], target, [thin[i] for i in train], quick
        )
        kappa = float(np.mean(part.kappa)) if len(part.kappa) else 0.0
        held = refine_planar(
            part.camera,
            [fit.poses[i] for i in test],
            target,
            [thin[i] for i in test],
            quick,
            hold_camera=(kappa, part.ink_mm),
        )
        scores[test] = held.view_rms_px
    return scores


def select_distortion_model(
    fit_model: Callable[[str], tuple[RefineResult, list[TargetObservation]]],
    target: PlanarTarget,
    options: RefineOptions,
    candidates: Sequence[str] = ("k1", "k1k2", "k1k2p1p2"),
    progress: Callable[[str], None] | None = None,
) -> tuple[ModelChoice, RefineResult]:
    """The simplest of ``candidates`` (ordered simple to rich) that predicts held-out views as
    well as the best of them; see the module docstring.

    ``fit_model(name)`` fits the model to all views and returns the fit and the observations it
    used (the same views for every model). Returns the choice and the chosen model's fit.
    Fewer than 6 views: no views to spare, the first candidate richer than ``k1`` is taken
    (``k1k2``, OpenCV's habit without tangential terms).
    """
    fits: dict[str, RefineResult] = {}
    scores: dict[str, np.ndarray] = {}
    first, obs = fit_model(candidates[0])
    fits[candidates[0]] = first
    if len(obs) < 6:
        name = "k1k2" if "k1k2" in candidates else candidates[0]
        if name not in fits:
            fits[name] = fit_model(name)[0]
        return ModelChoice(name, {}, f"{len(obs)} views: too few to hold any out, {name} taken"), fits[name]

    def score(name: str) -> np.ndarray:
        if name not in fits:
            fits[name] = fit_model(name)[0]
        if progress is not None:
            progress(f"scoring the {name} lens model on held-out views")
        scores[name] = held_out_scores(fits[name], target, obs, options_for_model(options, name))
        return scores[name]

    for name in candidates:
        score(name)
    mean = {k: float(np.nanmean(v)) for k, v in scores.items()}
    best = min(mean, key=mean.get)
    chosen, reason = best, f"{best}: predicts held-out views best"
    for name in candidates:
        if name == best:
            break
        loss = scores[name] - scores[best]  # per view, positive when the richer model is better
        ok = np.isfinite(loss)
        se = float(np.std(loss[ok]) / np.sqrt(max(1, ok.sum() - 1)))
        rel = float(np.mean(loss[ok])) / max(mean[best], 1e-9)
        if rel <= MIN_GAIN or (np.mean(loss[ok]) <= se and rel <= CLEAR_GAIN):
            chosen = name
            reason = (
                f"{name}: {best} predicts held-out views only {100 * rel:+.1f} % better "
                f"(needs {100 * MIN_GAIN:.0f} % and a standard error, or {100 * CLEAR_GAIN:.0f} %)"
            )
            break
    table = {k: float(np.sqrt(np.nanmean(v**2))) for k, v in scores.items()}
    return ModelChoice(chosen, table, reason), fits[chosen]


def refine_choosing_model(
    camera: CameraModel,
    poses: list,
    used: list[int],
    observe: Callable[[int], TargetObservation],
    target: PlanarTarget,
    reports: list,
    options: RefineOptions,
    *,
    outlier_factor: float,
    min_views: int,
    progress: Callable[[int, float], None] | None = None,
) -> tuple[RefineResult, ModelChoice]:
    """:func:`labtool.calib.refine.refine_dropping_outliers` with the distortion model of
    ``options.dist_model``; ``"auto"`` settles the views with ``k1k2``, then chooses among
    ``k1``, ``k1k2``, ``k1k2p1p2`` (and ``k1k2k3p1p2`` with ``options.k3``) by
    :func:`select_distortion_model`."""
    from .refine import refine_dropping_outliers

    model = options.dist_model
    if model != "auto":
        opts = options_for_model(options, model)
        res = refine_dropping_outliers(
            camera,
            poses,
            used,
            observe,
            target,
            reports,
            opts,
            outlier_factor=outlier_factor,
            min_views=min_views,
            progress=progress,
        )
        return res, ModelChoice(model, {}, f"{model}: chosen by the operator")
    base = refine_dropping_outliers(
        camera,
        poses,
        used,
        observe,
        target,
        reports,
        options_for_model(options, "k1k2"),
        outlier_factor=outlier_factor,
        min_views=min_views,
        progress=progress,
    )
    obs = [observe(i) for i in used]

    def fit_model(name: str) -> tuple[RefineResult, list[TargetObservation]]:
        if name == "k1k2":
            return base, obs
        start = camera_for_model(base.camera, name)
        return refine_planar(start, base.poses, target, obs, options_for_model(options, name)), obs

    candidates = ["k1", "k1k2", "k1k2p1p2"] + (["k1k2k3p1p2"] if options.k3 else [])
    choice, res = select_distortion_model(fit_model, target, options, candidates)
    return res, choice
