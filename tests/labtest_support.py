"""Helpers shared by the test modules (a module with a unique name: ``conftest`` names clash)."""

from __future__ import annotations

import numpy as np

# The noise levels (grey levels) of the dodecagon issue's acceptance set: exposures[0] is 2.
ACCEPTANCE_NOISE = (2.0, 0.5, 4.0)


def match_cyclic(truth: np.ndarray, found: np.ndarray) -> np.ndarray:
    """Per-vertex distances (n,) after the best cyclic shift of ``truth`` onto ``found``."""
    n = len(truth)
    errs = [np.linalg.norm(np.roll(truth, -k, axis=0) - found, axis=1) for k in range(n)]
    return min(errs, key=lambda e: e.sum())
