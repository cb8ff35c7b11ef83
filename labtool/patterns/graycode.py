"""Gray-code display patterns: the images a structured-light scan shows (pure data).

The frame set is ``2 + 2 (B_x + B_y)`` images: black, white, then for the columns and then the
rows each bit of ``G(m) = m ^ (m >> 1)`` from the most significant, each followed by its inverse
(see :mod:`labtool.structured.graycode`, which decodes them). ``m`` is the 0-based column (row).
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError


def n_bits(size: int) -> int:
    """Number of Gray-code bits for ``size`` columns (or rows): ``ceil(log2 size)``, at least 1."""
    if size < 1:
        raise InputError(f"a display axis needs at least one pixel, got {size}")
    return max(1, int(np.ceil(np.log2(size))))


def gray_encode(v: np.ndarray) -> np.ndarray:
    """Gray code ``v ^ (v >> 1)`` of non-negative integers (any shape)."""
    v = np.asarray(v)
    return v ^ (v >> 1)


def gray_decode(g: np.ndarray) -> np.ndarray:
    """Inverse of :func:`gray_encode` (any shape, integers below 2**32)."""
    g = np.asarray(g).copy()
    shift = 1
    while shift < 32:
        g ^= g >> shift
        shift *= 2
    return g


def frame_count(width: int, height: int) -> int:
    """Frames in the set for a ``width`` x ``height`` display: ``2 + 2 (B_x + B_y)``."""
    return 2 + 2 * (n_bits(width) + n_bits(height))


def bit_pattern(size: int, bit: int) -> np.ndarray:
    """(size,) uint8: 255 where bit ``bit`` of ``G(index)`` is set, else 0."""
    return np.where((gray_encode(np.arange(size)) >> bit) & 1, 255, 0).astype(np.uint8)


def patterns(width: int, height: int) -> list[np.ndarray]:
    """The full frame set (see the module doc) as (height, width) uint8 display images."""
    out = [np.zeros((height, width), np.uint8), np.full((height, width), 255, np.uint8)]
    for axis, size in ((0, width), (1, height)):
        for k in range(n_bits(size) - 1, -1, -1):
            p = bit_pattern(size, k)
            img = np.broadcast_to(p[None, :] if axis == 0 else p[:, None], (height, width))
            out.append(np.ascontiguousarray(img))
            out.append(255 - out[-1])
    return out
