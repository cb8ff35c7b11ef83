"""The ray caster: nearest hit among the scene's objects, then that object's radiance."""

from __future__ import annotations

import numpy as np

from .scene import Scene


class Tracer:
    """Casts rays into a :class:`Scene`. ``max_depth`` bounds mirror recursion.

    ``footprint`` (2, 3), optional: how a camera ray's direction changes from one sample cell to
    the next along the image's u and v axes (world frame, for the un-normalised directions the
    renderer traces). Objects use it through :meth:`hit_differentials` to integrate their texture
    over a sample's cell analytically (anti-aliasing without sampling noise).
    """

    def __init__(self, scene: Scene, max_depth: int = 4, footprint: np.ndarray | None = None) -> None:
        self.scene = scene
        self.max_depth = max_depth
        self.footprint = None if footprint is None else np.asarray(footprint, float)

    def hit_differentials(
        self, d: np.ndarray, s: np.ndarray, obj, depth: int
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """How the hit point on ``obj`` moves, in the object's plane (N, 2) mm, when the camera
        ray moves by one sample cell along u and along v. None for reflected rays (depth > 0) or
        without a footprint. Camera rays share their origin, so only the direction changes:
        ``dX = s dD - (n . s dD) / (n . D) D`` keeps the point on the plane."""
        if self.footprint is None or depth > 0:
            return None
        n = obj.R_world_obj[:, 2]
        D = d.astype(float)
        nD = D @ n
        out = []
        for dD in self.footprint:
            sdD = s[:, None].astype(float) * dD[None, :]
            dX = sdD - ((sdD @ n) / nD)[:, None] * D
            out.append((dX @ obj.R_world_obj)[:, :2])
        return out[0], out[1]

    def trace(
        self, o: np.ndarray, d: np.ndarray, depth: int = 0, ids: np.ndarray | None = None
    ) -> np.ndarray:
        """Radiance (N,) seen along rays with directions ``d`` (N, 3) from origins ``o`` ((N, 3), or
        (3,) when all rays leave one point, as camera rays do), world frame. If ``ids`` (N,) int
        is given it receives the index of the object each ray hit first (-1: none)."""
        n = len(d)
        out = np.full(n, self.scene.background, np.float32)
        if n == 0 or depth > self.max_depth:
            return out
        best = np.full(n, np.inf, np.float32)
        who = np.full(n, -1, np.int16)
        hits = []
        for k, obj in enumerate(self.scene.objects):
            s, xy = obj.intersect(o, d)
            closer = s < best
            best[closer] = s[closer]
            who[closer] = k
            hits.append(xy)
        if ids is not None:
            ids[:] = who
        for k, obj in enumerate(self.scene.objects):
            idx = np.flatnonzero(who == k)
            if idx.size:
                oi = o if o.ndim == 1 else o[idx]
                out[idx] = obj.radiance(self, oi, d[idx], best[idx], hits[k][idx], depth)
        return out
