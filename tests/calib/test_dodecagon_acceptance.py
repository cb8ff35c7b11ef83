"""Dodecagon calibration on rendered images against the simulated lab's ground truth.

The acceptance protocol of the dodecagon issue: 1280x960 images, f about 1100 px, 10 views tilted
20-60 degrees, blur 0.7 px, noise 2 grey levels, k1 = -0.1, cluttered background. Refined focal
lengths within 0.1 %, principal point within 0.5 px, k1 within 0.01; the book's linear solution
alone (no refinement, no distortion in the render) within 1 %.
"""

from __future__ import annotations

import numpy as np
import pytest

from labtool.calib.dodecagon import calibrate_dodecagon_images
from labtool.errors import DegenerateInputError

TOL = {
    "focal_rel": 1e-3,
    "pp_px": 0.5,
    "k1": 0.01,
    "linear_focal_rel": 1e-2,
    # at 4 grey levels of noise (twice the acceptance level) the bounds are relaxed by 2x
    "noise_factor": {0.5: 1.0, 2.0: 1.0, 4.0: 2.0},
}


def _calibrate(frames, **kw):
    return calibrate_dodecagon_images(
        [f.image for f in frames], [f"view{i}" for i in range(len(frames))], **kw
    )


def _errors(result, truth):
    K, Kt = result.camera.K, truth.K
    return (
        abs(K[0, 0] / Kt[0, 0] - 1),
        abs(K[1, 1] / Kt[1, 1] - 1),
        float(np.hypot(*(K[:2, 2] - Kt[:2, 2]))),
        abs(result.camera.dist[0] - truth.dist[0]),
    )


@pytest.mark.parametrize("level", [0, 1, 2], ids=["noise2", "noise0.5", "noise4"])
def test_refined_calibration_meets_acceptance(acceptance_views, level):
    from labtest_support import ACCEPTANCE_NOISE

    noise = ACCEPTANCE_NOISE[level]
    result = _calibrate(acceptance_views.exposures[level])
    efx, efy, epp, ek1 = _errors(result, acceptance_views.camera)
    print(
        f"noise {noise}: fx {efx * 100:.4f} %, fy {efy * 100:.4f} %, pp {epp:.3f} px, k1 {ek1:.5f}, "
        f"rms {result.rms_px:.4f} px"
    )
    f = TOL["noise_factor"][noise]
    assert all(v.used for v in result.views)
    assert efx < f * TOL["focal_rel"] and efy < f * TOL["focal_rel"]
    assert epp < f * TOL["pp_px"]
    assert ek1 < f * TOL["k1"]
    # the refinement explains the data to the detector's noise level
    assert result.rms_px < 0.1 * f
    # the lens model chosen on held-out views is the true one (radial k1 only)
    assert result.lens_model["model"] == "k1", result.lens_model
    # reported uncertainties are finite and positive for every estimated parameter
    assert set(result.std) >= {"fx", "fy", "cx", "cy", "k1"}
    assert all(0 < s < 10 for s in result.std.values())


def test_linear_solution_alone_on_undistorted_renders(undistorted_views):
    result = _calibrate(undistorted_views.frames, refine=False)
    K, Kt = result.K_linear, undistorted_views.camera.K
    rel = np.abs(np.array([K[0, 0] / Kt[0, 0], K[1, 1] / Kt[1, 1]]) - 1)
    pp = np.hypot(*(K[:2, 2] - Kt[:2, 2]))
    print(f"linear: fx {rel[0] * 100:.3f} %, fy {rel[1] * 100:.3f} %, pp {pp:.2f} px")
    assert np.all(rel < TOL["linear_focal_rel"])
    assert np.hypot(*(K[:2, 2] - Kt[:2, 2])) < 0.01 * Kt[0, 0]


def test_poses_recovered(acceptance_views):
    result = _calibrate(acceptance_views.frames)
    for pose, f in zip(result.poses, acceptance_views.frames, strict=True):
        R, t = pose
        Rt, tt = f.truth.poses["target"]
        # the dodecagon's 12-fold symmetry leaves the in-plane rotation open by 30 degree steps:
        # compare the plane normal and the position of the centre instead
        assert np.degrees(np.arccos(np.clip(R[:, 2] @ Rt[:, 2], -1, 1))) < 0.1
        assert np.linalg.norm(t - tt) < 0.002 * np.linalg.norm(tt)


def test_one_usable_view_is_degenerate(acceptance_views):
    with pytest.raises(DegenerateInputError, match="need at least 2"):
        _calibrate(acceptance_views.frames[:1])
