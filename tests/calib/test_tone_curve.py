"""A camera whose tone curve is not a power law is refused, not calibrated wrongly.

An S-shaped tone curve (toe and shoulder, as webcams and phones apply for "contrast") moves every
edge of the printed pattern by a fraction of its blur width, and no power law undoes it: the
edges stay asymmetric after linearising. On 12 views this put the focal length 0.18 % and the
principal point 1.2 px off with standard deviations of 0.3 px, so the calibration refuses with
advice (exit 3), unless the operator accepts the bias, and then it warns.
"""

from __future__ import annotations

import numpy as np
import pytest

from labtool.calib.dodecagon import TONE_CURVE_LIMIT_PX, calibrate_dodecagon_images
from labtool.calib.refine import RefineOptions
from labtool.detect.polygon import detect_polygons
from labtool.errors import ToneCurveError
from labtool.patterns.dodecagon import dodecagon_layout
from labtool.sim.datasets import default_camera
from labtool.sim.imaging import render_views


@pytest.fixture(scope="module")
def scurve_views():
    camera = default_camera(0.0)
    return render_views(dodecagon_layout(80.0), camera, 6, seed=3, conditions="scurve")


def test_edges_stay_asymmetric_under_an_s_curve_and_not_under_srgb(scurve_views):
    camera = default_camera(0.0)
    srgb = render_views(dodecagon_layout(80.0), camera, 4, seed=3, conditions="srgb")
    s_asym = [d.edge_asymmetry_px for d in detect_polygons([f.image for f in scurve_views])]
    srgb_dets = detect_polygons([f.image for f in srgb])
    print("s-curve", np.round(s_asym, 3), "srgb", np.round([d.edge_asymmetry_px for d in srgb_dets], 3))
    assert np.median(s_asym) > 2 * TONE_CURVE_LIMIT_PX
    assert all(abs(d.edge_asymmetry_px) < 0.5 * TONE_CURVE_LIMIT_PX for d in srgb_dets)
    assert srgb_dets[0].response_gamma > 1.8  # the sRGB encoding was found and undone


def test_an_s_curve_camera_is_refused_with_advice(scurve_views):
    images = [f.image for f in scurve_views]
    with pytest.raises(ToneCurveError, match="linear") as err:
        calibrate_dodecagon_images(images, [f"v{i}" for i in range(len(images))], circumradius_mm=80.0)
    assert err.value.exit_code == 3
    assert "--accept-tone-curve" in str(err.value)


def test_the_operator_can_accept_the_bias_and_is_warned(scurve_views):
    images = [f.image for f in scurve_views]
    res = calibrate_dodecagon_images(
        images,
        [f"v{i}" for i in range(len(images))],
        circumradius_mm=80.0,
        options=RefineOptions(dist_model="k1"),
        accept_tone_curve=True,
    )
    assert any("tone curve" in w for w in res.warnings)
    assert np.isfinite(res.camera.K).all()
