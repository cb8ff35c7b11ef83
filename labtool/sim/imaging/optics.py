"""Point-spread functions applied to a linear-radiance image.

Kernels are built on a grid of ``step`` px per sample (``step = 1/ss`` on a supersampled
grid, 1 at pixel scale), have odd sizes, are centred on their middle sample and sum to 1. The
pixel's own box (area integration) is *not* in these kernels: the renderer gets it by averaging
the ``ss x ss`` sub-samples of each pixel. Lengths are in output pixels, angles in degrees
(image frame: x right, y down, so a positive angle turns from +x towards +y).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.special import erf

PSF_KINDS = ("none", "gaussian", "defocus", "motion", "lens")


@dataclass(frozen=True)
class PSF:
    """A point-spread function.

    kind: one of ``none`` (pixel box only), ``gaussian`` (``sigma_px``), ``defocus`` (uniform
        disc of ``radius_px``), ``motion`` (uniform line of ``length_px`` at ``angle_deg``),
        ``lens`` (elliptical Gaussian of mean sigma ``sigma_px`` with a coma-like tail, shaped
        by ``asymmetry`` in [0, 0.8], oriented by ``angle_deg``).
    """

    kind: str = "none"
    sigma_px: float = 0.0
    radius_px: float = 0.0
    length_px: float = 0.0
    angle_deg: float = 0.0
    asymmetry: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in PSF_KINDS:
            raise ValueError(f"unknown PSF kind {self.kind!r}; use one of {', '.join(PSF_KINDS)}")

    def kernel(self, step: float = 1.0) -> np.ndarray | None:
        """The kernel sampled every ``step`` px (None for ``none`` or a zero-size PSF)."""
        if self.kind == "gaussian" and self.sigma_px > 0:
            return gaussian_kernel(self.sigma_px, step)
        if self.kind == "defocus" and self.radius_px > 0:
            return defocus_kernel(self.radius_px, step)
        if self.kind == "motion" and self.length_px > 0:
            return motion_kernel(self.length_px, self.angle_deg, step)
        if self.kind == "lens" and self.sigma_px > 0:
            return lens_kernel(self.sigma_px, self.asymmetry, self.angle_deg, step)
        return None


def _half(extent_px: float, step: float) -> int:
    return int(np.ceil(extent_px / step)) + 1


def _normalised(k: np.ndarray, trim: float = 1e-6) -> np.ndarray:
    """``k / sum(k)`` as float32, with outer rings of total weight below ``trim`` removed (the
    kernel stays square, odd-sized and centred)."""
    k = np.asarray(k, np.float64)
    k = k / k.sum()
    while k.ndim == 2 and k.shape[0] > 3:
        ring = k.sum() - k[1:-1, 1:-1].sum()
        if ring >= trim:
            break
        k = k[1:-1, 1:-1]
    return (k / k.sum()).astype(np.float32)


def gaussian_1d(sigma_px: float, step: float = 1.0) -> np.ndarray:
    """1-D Gaussian of variance ``sigma_px ** 2`` (truncated at 4 sigma): each sample is the
    integral over its cell (error functions) of a Gaussian narrowed by the cell's own variance
    ``step^2 / 12``, so the discrete kernel has the requested variance and stays well-behaved for
    small sigma."""
    n = _half(4 * sigma_px, step)
    s = np.sqrt(max(sigma_px**2 - step**2 / 12, 0.25 * sigma_px**2))
    edges = (np.arange(-n, n + 2) - 0.5) * step / (np.sqrt(2) * s)
    return _normalised(np.diff(erf(edges)))


def gaussian_kernel(sigma_px: float, step: float = 1.0) -> np.ndarray:
    """Isotropic 2-D Gaussian of ``sigma_px``: the outer product of :func:`gaussian_1d`."""
    g = gaussian_1d(sigma_px, step).astype(np.float64)
    return _normalised(np.outer(g, g))


def _grid(n: int, step: float, sub: int) -> tuple[np.ndarray, np.ndarray]:
    """Sub-sample positions (px) of a (2n+1)^2 kernel with ``sub x sub`` points per cell:
    arrays (2n+1, 2n+1, sub*sub)."""
    o = (np.arange(sub) + 0.5) / sub - 0.5
    c = np.arange(-n, n + 1)
    x = (c[:, None] + o[None, :]).ravel() * step
    X, Y = np.meshgrid(x, x)
    m = 2 * n + 1
    X = X.reshape(m, sub, m, sub).transpose(0, 2, 1, 3).reshape(m, m, -1)
    Y = Y.reshape(m, sub, m, sub).transpose(0, 2, 1, 3).reshape(m, m, -1)
    return X, Y


def defocus_kernel(radius_px: float, step: float = 1.0, sub: int = 8) -> np.ndarray:
    """Uniform disc (pillbox) of ``radius_px``, each cell its covered area (``sub^2`` samples)."""
    n = _half(radius_px, step)
    X, Y = _grid(n, step, sub)
    return _normalised((radius_px**2 >= X * X + Y * Y).mean(axis=2))


def motion_kernel(length_px: float, angle_deg: float, step: float = 1.0) -> np.ndarray:
    """Uniform line of ``length_px`` centred on the origin at ``angle_deg``, anti-aliased by
    splatting many points along it bilinearly into the cells."""
    a = np.radians(angle_deg)
    n = _half(0.5 * length_px, step) + 1
    m = 2 * n + 1
    s = np.linspace(-0.5, 0.5, max(int(64 * length_px / step), 16))
    x, y = s * length_px * np.cos(a) / step + n, s * length_px * np.sin(a) / step + n
    k = np.zeros((m, m))
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    corners = ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy))
    for dx, dy, w in corners:
        np.add.at(k, (y0 + dy, x0 + dx), w)
    return _normalised(k)


def lens_kernel(sigma_px: float, asymmetry: float, angle_deg: float = 0.0, step: float = 1.0) -> np.ndarray:
    """A lens-like blur: an elliptical Gaussian (sigmas ``sigma (1 +- asymmetry/2)``) plus a
    coma-like flare, a wider lobe of ``asymmetry/2`` of the energy displaced along the major
    axis. The kernel is then shifted (bilinearly) so that its centroid is at the origin: the
    PSF's mean position is the geometric image point, while its skew biases edge detectors."""
    a = np.radians(angle_deg)
    s_major, s_minor = sigma_px * (1 + 0.5 * asymmetry), sigma_px * max(1 - 0.5 * asymmetry, 0.2)
    n = _half(4 * s_major + 2 * asymmetry * sigma_px, step)
    X, Y = _grid(n, step, 3)
    u, v = X * np.cos(a) + Y * np.sin(a), -X * np.sin(a) + Y * np.cos(a)
    core = np.exp(-0.5 * ((u / s_major) ** 2 + (v / s_minor) ** 2)).mean(axis=2)
    shift, wide = 1.5 * asymmetry * sigma_px, 1.6 * s_major
    flare = np.exp(-0.5 * (((u - shift) / wide) ** 2 + (v / (0.8 * wide)) ** 2)).mean(axis=2)
    k = core / core.sum() + 0.5 * asymmetry * flare / flare.sum()
    k /= k.sum()
    c = np.arange(-n, n + 1)
    mx, my = float((k.sum(axis=0) * c).sum()), float((k.sum(axis=1) * c).sum())
    M = np.float32([[1, 0, -mx], [0, 1, -my]])
    k = cv2.warpAffine(k.astype(np.float32), M, k.shape[::-1], flags=cv2.INTER_LINEAR)
    return _normalised(k)


def apply_psf(image: np.ndarray, psf: PSF, step: float = 1.0) -> np.ndarray:
    """Convolve a float32 image with ``psf`` sampled at ``step`` px (reflected borders)."""
    if psf.kind == "gaussian" and psf.sigma_px > 0:
        g = gaussian_1d(psf.sigma_px, step)
        return cv2.sepFilter2D(image, -1, g, g, borderType=cv2.BORDER_REFLECT)
    k = psf.kernel(step)
    if k is None:
        return image
    return cv2.filter2D(image, -1, k, borderType=cv2.BORDER_REFLECT)


def kernel_moments(k: np.ndarray, step: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Mean (2,) ``(x, y)`` and covariance (2, 2) of a kernel, in px."""
    n = k.shape[0] // 2
    c = (np.arange(k.shape[0]) - n) * step
    X, Y = np.meshgrid(c, c)
    w = k / k.sum()
    mean = np.array([(w * X).sum(), (w * Y).sum()])
    dx, dy = X - mean[0], Y - mean[1]
    cov = np.array([[(w * dx * dx).sum(), (w * dx * dy).sum()], [(w * dx * dy).sum(), (w * dy * dy).sum()]])
    return mean, cov
