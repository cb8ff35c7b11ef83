"""Helpers shared by the test modules (a module with a unique name: ``conftest`` names clash)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np

BENCH_DIR = Path(__file__).resolve().parents[1] / "bench"

# The noise levels (grey levels) of the dodecagon issue's acceptance set: exposures[0] is 2.
ACCEPTANCE_NOISE = (2.0, 0.5, 4.0)


def match_cyclic(truth: np.ndarray, found: np.ndarray) -> np.ndarray:
    """Per-vertex distances (n,) after the best cyclic shift of ``truth`` onto ``found``."""
    n = len(truth)
    errs = [np.linalg.norm(np.roll(truth, -k, axis=0) - found, axis=1) for k in range(n)]
    return min(errs, key=lambda e: e.sum())


def load_bench(script: str) -> ModuleType:
    """A benchmark script of ``bench/`` imported as a module (once per process), so that a test
    computes its cells with the benchmark's own code."""
    name = "labtool_bench_" + Path(script).stem
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, BENCH_DIR / script)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod  # dataclasses look the module up
        spec.loader.exec_module(mod)
    return sys.modules[name]
