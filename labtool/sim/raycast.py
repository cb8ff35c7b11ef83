"""The ray caster: nearest hit among the scene's objects, then that object's radiance."""

from __future__ import annotations

import numpy as np

from .scene import Scene


class Tracer:
    """Casts rays into a :class:`Scene`. ``max_depth`` bounds mirror recursion."""

    def __init__(self, scene: Scene, max_depth: int = 4) -> None:
        self.scene = scene
        self.max_depth = max_depth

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
