"""The camera response estimated from the symmetry of blurred edges (labtool.detect.subpixel)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import erf

from labtool.detect.subpixel import edge_crossings, estimate_response_gamma, profile_asymmetry


def _edge_image(angle_deg: float, sigma: float, encode, rng, size: int = 160, noise: float = 0.5):
    """A dark half-plane (ink 0.06) on paper (0.85) through the image centre, Gaussian-blurred
    by ``sigma`` px in linear light, encoded by ``encode``, on a 0-255 scale. Returns the image,
    points on the true edge and the dark-to-bright normals."""
    a = np.radians(angle_deg)
    n = np.array([np.cos(a), np.sin(a)])  # dark to bright
    c = (size - 1) / 2
    y, x = np.mgrid[0:size, 0:size].astype(float)
    d = (x - c) * n[0] + (y - c) * n[1]
    lin = 0.06 + 0.79 * 0.5 * (1 + erf(d / (np.sqrt(2) * sigma)))
    img = 255 * encode(lin) + rng.normal(0, noise, lin.shape)
    s = np.linspace(-50, 50, 120)
    pts = c + s[:, None] * np.array([-n[1], n[0]])
    return img, pts, np.broadcast_to(n, pts.shape)


def _gamma(g):
    return lambda lin: lin ** (1 / g)


@pytest.mark.parametrize("sigma", [1.0, 1.5, 2.5])
def test_linear_response_is_left_alone(sigma):
    rng = np.random.default_rng(1)
    img, pts, nrm = _edge_image(20.0, sigma, lambda v: v, rng)
    assert estimate_response_gamma(img, pts, nrm) == 1.0


@pytest.mark.parametrize("g", [1.8, 2.2, 2.4])
def test_gamma_is_recovered_and_removes_the_edge_shift(g):
    rng = np.random.default_rng(2)
    img, pts, nrm = _edge_image(35.0, 1.5, _gamma(g), rng)
    est = estimate_response_gamma(img, pts, nrm)
    assert abs(est - g) < 0.25 * g, est
    off_raw, ok_raw = edge_crossings(img, pts, nrm)
    lin = 255.0 * (np.clip(img, 0, None) / 255.0) ** est
    off_lin, ok_lin = edge_crossings(lin, pts, nrm)
    shift_raw = abs(np.mean(off_raw[ok_raw]))
    shift_lin = abs(np.mean(off_lin[ok_lin]))
    print(f"gamma {g}: estimated {est:.3f}, edge shift {shift_raw:.3f} px -> {shift_lin:.3f} px")
    assert shift_raw > 0.3  # the mid-level crossing of the encoded image is well off the edge
    assert shift_lin < 0.06


def test_asymmetry_is_zero_for_symmetric_profiles_and_positive_when_compressed():
    ts = np.arange(-6, 6.001, 0.25)
    lin = 0.1 + 0.8 * 0.5 * (1 + erf(ts / (np.sqrt(2) * 1.5)))
    prof = np.vstack([lin, lin ** (1 / 2.2)])
    a = profile_asymmetry(prof, ts)
    assert abs(a[0]) < 1e-3
    assert a[1] > 0.05


def test_one_response_for_all_views_scatters_less_than_each_views_own():
    """Noisy views (3 grey levels, sharp 1 px edges): each view's own exponent scatters; the
    pooled estimate of :func:`estimate_shared_response_gamma` is the camera's."""
    from labtool.detect.subpixel import estimate_shared_response_gamma

    rng = np.random.default_rng(5)
    views = [_edge_image(a, 1.0, _gamma(2.2), rng, noise=3.0) for a in (5.0, 25.0, 50.0, 70.0, 100.0, 130.0)]
    own = np.array([estimate_response_gamma(*v) for v in views])
    shared = estimate_shared_response_gamma(views)
    print(f"own exponents {np.round(own, 2)}, shared {shared:.3f}")
    assert abs(shared - 2.2) < 0.15
    assert abs(shared - 2.2) < np.max(np.abs(own - 2.2))
    linear = [_edge_image(a, 1.0, lambda v: v, rng) for a in (10.0, 60.0)]
    assert estimate_shared_response_gamma(linear) == 1.0


def _srgb(lin):
    lin = np.clip(lin, 0.0, 1.0)
    return np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055)


def test_srgb_exponent_does_not_jump_with_the_noise_and_puts_the_edges_back():
    """sRGB is not a power law: the asymmetry of sharp edges linearised by a power law wobbles
    about zero beyond the best exponent (two minima, at 2.3 and 3.1, were found on rendered
    views, chosen by the noise). The root is taken where the asymmetry first comes down."""
    from labtool.detect.subpixel import estimate_shared_response_gamma

    estimates, shifts, raw = [], [], []
    for seed in range(8):
        rng = np.random.default_rng(100 + seed)
        # 12 edges of 120 profiles: fewer than one 640x480 view set of the dodecagon (about 2600)
        views = [_edge_image(a, 0.9, _srgb, rng, noise=1.5) for a in np.arange(5.0, 180.0, 15.0)]
        g = estimate_shared_response_gamma(views)
        estimates.append(g)
        for img, pts, nrm in views:
            off, ok = edge_crossings(255.0 * (np.clip(img, 0, None) / 255.0) ** g, pts, nrm)
            shifts.append(np.mean(off[ok]))
            off, ok = edge_crossings(img, pts, nrm)
            raw.append(np.mean(off[ok]))
    print(f"estimates {np.round(estimates, 3)}, edge shift {np.mean(raw):+.3f} -> {np.mean(shifts):+.3f} px")
    assert np.ptp(estimates) < 0.6  # measured 0.48 (2.11-2.59): a flat root, but no jump to 3.1
    assert 1.9 < np.mean(estimates) < 2.6
    assert abs(np.mean(raw)) > 0.2  # the encoded image's mid-level crossing is well off the edge
    assert abs(np.mean(shifts)) < 0.05
