"""Shape guards for the public boundary of pure functions.

``check_shape(x, ("N", 2), "points")`` accepts symbolic dimensions (strings, which must agree
across one call), literal integers and a leading ``"*"`` for any number of batch dimensions.
It raises :class:`labtool.errors.ShapeError` naming the argument, the expected and the actual shape.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .errors import ShapeError


def check_shape(x: np.ndarray, expected: Sequence[int | str], name: str) -> dict[str, int]:
    """Check ``x.shape`` against ``expected``; return the bound symbolic dimensions.

    >>> check_shape(np.zeros((5, 2)), ("N", 2), "points")
    {'N': 5}
    """
    shape = np.shape(x)
    exp = list(expected)
    if exp and exp[0] == "*":
        exp = exp[1:]
        if len(shape) < len(exp):
            raise ShapeError(f"{name}: expected shape (*, {_fmt(exp)}), got {tuple(shape)}")
        shape = shape[len(shape) - len(exp) :]
    if len(shape) != len(exp):
        raise ShapeError(f"{name}: expected shape ({_fmt(exp)}), got {tuple(np.shape(x))}")
    bound: dict[str, int] = {}
    for dim, want in zip(shape, exp, strict=True):
        if isinstance(want, str):
            if want in bound and bound[want] != dim:
                raise ShapeError(
                    f"{name}: expected shape ({_fmt(exp)}) with equal '{want}' dimensions, "
                    f"got {tuple(np.shape(x))}"
                )
            bound[want] = dim
        elif dim != want:
            raise ShapeError(f"{name}: expected shape ({_fmt(exp)}), got {tuple(np.shape(x))}")
    return bound


def _fmt(dims: Sequence[int | str]) -> str:
    return ", ".join(str(d) for d in dims)
