"""The camera's response exponent from a Gray-code frame set (the display's complementary patterns).

The rims of the mirror are edges between the black mirror (it reflects the black display) and
the bright board, and a compressive camera response (sRGB, gamma 1.8-2.4) moves their mid-level
crossing towards the mirror by a fraction of the blur width (:mod:`labtool.mirror.rims`). The
edge-symmetry estimate of :func:`labtool.detect.subpixel.estimate_response_gamma` that serves the
printed patterns is ill-conditioned on these edges: with one side at black, the 10/50/90 %
asymmetry of an encoded profile is small and changes sign with the exponent the other way round
(on the rims of two simulated-lab poses at 640x480 it returned 0.68 and 1.0 for a gamma-2.2
camera, 1.39 and 2.39 for an sRGB one).

The frame set itself fixes the response much better. Each Gray-code pattern is shown with its
inverse, and the display's pixels are either off or fully on, so in linear light every camera
pixel obeys, whatever the blur, the pixel's coverage of the stripes, the mirror's reflectivity or
the ambient light::

    L(pattern) + L(inverse) = L(white) + L(black)

A camera response ``e = L ** (1 / gamma)`` (0-1 scale) breaks this for the encoded values unless
they are raised to ``gamma`` first: pixels on stripe edges (partly lit in both patterns) pin
``gamma`` down. :func:`estimate_response_from_frames` solves for it on those pixels.

Frames on the 0-255 scale of :func:`labtool.detect.polygon.to_grey` (any bit depth or float), black
at 0; the linearised image is ``255 (grey / 255) ** gamma``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..detect.polygon import to_grey


@dataclass
class ResponseEstimate:
    """Outcome of :func:`estimate_response_from_frames`.

    gamma: the exponent that linearises the frames (``L = (grey / 255) ** gamma``); 1.0 when
        not estimated. n_pixels: the partly lit pixel samples used (over all pattern pairs).
    residual: the median absolute complement mismatch left at ``gamma``,
        ``|L_k + L~_k - L_white - L_black| / (L_white - L_black)`` (0 for a power-law response
        and no noise; a clearly larger value means a tone curve that is not a power law).
    reason: why ``gamma`` was not estimated (empty when it was).
    """

    gamma: float = 1.0
    n_pixels: int = 0
    residual: float = float("nan")
    reason: str = ""


def _raw(frame: np.ndarray) -> np.ndarray:
    """(H, W) float64 grey values of ``frame`` in its own units (colour channels averaged)."""
    f = np.asarray(frame)
    return f[..., :3].mean(axis=2, dtype=np.float64) if f.ndim == 3 else f.astype(np.float64)


def _mismatch(a: np.ndarray, b: np.ndarray, w: np.ndarray, z: np.ndarray, gamma: float) -> np.ndarray:
    """Complement mismatch (N,) of encoded values on a 0-1 scale after raising them to ``gamma``."""
    wg, zg = w**gamma, z**gamma
    return (a**gamma + b**gamma - wg - zg) / (wg - zg)


def estimate_response_from_frames(
    frames: Sequence[np.ndarray],
    *,
    mask: np.ndarray | None = None,
    bounds: tuple[float, float] = (0.5, 4.0),
    min_contrast: float = 0.1,
    partial: float = 0.2,
    saturation: float = 250.0,
    max_samples: int = 40000,
) -> ResponseEstimate:
    """The camera response exponent from a Gray-code frame set (see the module doc).

    Parameters
    ----------
    frames : black, white, then pattern/inverse pairs (the :mod:`labtool.structured.graycode`
        order), (H, W) each, any dtype (:func:`~labtool.detect.polygon.to_grey`).
    mask : optional (H, W) bool: use only these pixels (e.g. the mirror annulus); by default every
        pixel where the display shows.
    bounds : the range searched for ``gamma``.
    min_contrast : a pixel is used when white - black is at least this fraction of the image's
        largest white - black (relative: any bit depth).
    partial : a pattern pair's pixel is used when both its values lie at least this fraction of
        white - black above black (in encoded values): a pixel on a stripe edge, partly lit in
        both patterns. Fully lit or dark pixels satisfy the identity for any ``gamma``.
    saturation : pixels whose white value reaches this (0-255 scale) are clipped and not used.
    max_samples : at most this many samples, spread evenly over the pattern pairs.

    Returns a :class:`ResponseEstimate`: ``gamma`` is the root, over ``bounds``, of the median
    complement mismatch of the samples (it falls through zero at the response's exponent), found
    by bisection; 1.0 with a ``reason`` when fewer than 200 samples qualify or the mismatch does
    not change sign over ``bounds``. A linear camera gives ``gamma`` near 1.
    """
    if len(frames) < 4:
        return ResponseEstimate(reason="no pattern pairs in the frame set")
    # one scale for every frame, the white frame's (to_grey scales each frame by the bit depth its
    # own largest value needs, which a dim frame could get wrong)
    w_img = to_grey(frames[1])
    raw_top = float(_raw(frames[1]).max())
    scale = float(w_img.max()) / raw_top if raw_top > 0 else 1.0

    def grey(frame: np.ndarray) -> np.ndarray:
        return _raw(frame) * scale

    z_img = grey(frames[0])
    c_img = w_img - z_img
    top = float(np.percentile(c_img, 99.9))
    use = (c_img >= min_contrast * top) & (w_img < saturation) & (c_img > 0)
    if mask is not None:
        use &= np.asarray(mask, bool)
    idx = np.flatnonzero(use)
    if top <= 0 or idx.size < 50:
        return ResponseEstimate(reason="the display does not show in the frames")
    z, w = z_img.ravel()[idx], w_img.ravel()[idx]
    pairs = range(2, len(frames) - 1, 2)
    per_pair = max(max_samples // max(len(pairs), 1), 1)
    A, B, W, Z = [], [], [], []
    for k in pairs:
        a = grey(frames[k]).ravel()[idx]
        b = grey(frames[k + 1]).ravel()[idx]
        lo = z + partial * (w - z)
        sel = np.flatnonzero((a >= lo) & (b >= lo))
        if sel.size > per_pair:
            sel = sel[np.linspace(0, sel.size - 1, per_pair).astype(np.intp)]
        A.append(a[sel])
        B.append(b[sel])
        W.append(w[sel])
        Z.append(z[sel])
    a, b, w, z = (np.clip(np.concatenate(v), 0.0, None) / 255.0 for v in (A, B, W, Z))
    n = int(a.size)
    if n < 200:
        return ResponseEstimate(n_pixels=n, reason=f"only {n} pixels on stripe edges")

    def med(gamma: float) -> float:
        return float(np.median(_mismatch(a, b, w, z, gamma)))

    lo_g, hi_g = bounds
    m_lo, m_hi = med(lo_g), med(hi_g)
    if not (m_lo > 0 > m_hi):
        return ResponseEstimate(
            n_pixels=n,
            residual=float(np.median(np.abs(_mismatch(a, b, w, z, 1.0)))),
            reason=f"the complement mismatch does not change sign over gamma {lo_g:g}-{hi_g:g}",
        )
    for _ in range(30):
        mid = 0.5 * (lo_g + hi_g)
        if med(mid) > 0:
            lo_g = mid
        else:
            hi_g = mid
    gamma = 0.5 * (lo_g + hi_g)
    return ResponseEstimate(gamma, n, float(np.median(np.abs(_mismatch(a, b, w, z, gamma)))))


def linearise(grey: np.ndarray, gamma: float) -> np.ndarray:
    """``255 (grey / 255) ** gamma`` (H, W) float64: a 0-255 grey image in linear light (negative
    values clipped to 0); ``grey`` itself when ``gamma`` is 1."""
    if gamma == 1.0:
        return grey
    return 255.0 * (np.clip(grey, 0.0, None) / 255.0) ** gamma
