"""rig_sweep with the sim camera and the sim rig (a GRBL emulator on a pty)."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from devices_helpers import FAST, GIMBAL
from scipy.spatial.transform import Rotation

from devices.camera_sim import SimCamera
from devices.factory import build_lab, make_rig
from devices.profiles import load_profile
from devices.rig_sim import SimRig
from devices.sweep import gimbal_positions, rig_sweep, sweep_positions
from labtool.errors import Cancelled, LimitViolation


def commanded_rotation(pos: dict[str, float]) -> np.ndarray:
    """Stage rotation of the gimbal in the rig frame, built independently of devices.sim_lab:
    pan about the rig's vertical (y) axis, then tilt about its horizontal (x) axis."""
    return Rotation.from_euler("YX", [pos["X"], pos["Y"]], degrees=True).as_matrix()


@pytest.fixture
def sim_rig(lab):
    rig = SimRig(GIMBAL, lab=lab, speedup=50, **FAST)
    with rig:
        yield rig


def test_a_12_position_sweep_follows_the_commanded_rotations(lab, sim_rig):
    prof = load_profile("sim")
    positions = sweep_positions(sim_rig, 12, tilt_deg=prof.sweep.tilt_deg)
    seen = []
    with SimCamera(lab) as cam:
        frames = rig_sweep(
            sim_rig, cam, positions, settle_s=0.0, progress=lambda i, n, f: seen.append((i, n))
        )
    assert len(frames) == 12 and seen == [(i, 12) for i in range(12)]
    assert [f.commanded for f in frames] == positions
    assert [f.frame.index for f in frames] == list(range(12))
    R0 = frames[0].truth.poses["target"][0]
    A0 = commanded_rotation(frames[0].commanded)
    C = lab.R_cam_rig
    for f in frames:
        assert f.reached == pytest.approx(f.commanded, abs=1e-3)
        assert f.frame.metadata["rig_axes"] == f.commanded
        R, _ = f.truth.poses["target"]
        # the rotation between two views is the commanded rotation, seen from the camera
        expected = C @ commanded_rotation(f.commanded) @ A0.T @ C.T
        np.testing.assert_allclose(R @ R0.T, expected, atol=1e-9)
        tilt = np.degrees(np.arccos(-R[2, 2]))
        assert 20.0 <= tilt <= 60.0
        uv = f.truth.features["target/vertices"]
        assert (uv > 5).all() and (uv[:, 0] < 315).all() and (uv[:, 1] < 235).all()


def test_the_default_sweep_of_the_sim_profile_stays_inside_the_full_image():
    """At 1280x960, without rendering: every view sees the whole dodecagon, tilted 20-60 degrees
    about axes spread around the optical axis."""
    prof = load_profile("sim")
    lab = build_lab(prof)
    rig = make_rig(prof, lab)
    positions = sweep_positions(rig, prof.sweep.count, tilt_deg=prof.sweep.tilt_deg)
    assert len(positions) == 12 and all(rig.check_target(p) == p for p in positions)
    P = np.c_[lab.layout.features["vertices"], np.zeros(12)]
    azimuths = []
    for pos in positions:
        R, t = lab.target_pose(pos)
        uv = lab.camera.project(P, R, t)
        assert (uv > 30).all() and (uv[:, 0] < 1250).all() and (uv[:, 1] < 930).all()
        assert 450 <= t[2] <= 600
        n = R[:, 2]
        assert 20.0 <= np.degrees(np.arccos(-n[2])) <= 60.0
        azimuths.append(np.degrees(np.arctan2(n[1], n[0])) % 360)
    assert np.diff(np.sort(azimuths)).max() < 60  # tilt axes in every direction


def test_gimbal_positions_give_the_requested_tilts():
    for pos in gimbal_positions(12, (25.0, 50.0)):
        n = commanded_rotation(pos) @ [0, 0, 1]
        assert 24.99 <= np.degrees(np.arccos(n[2])) <= 50.01


def test_positions_are_all_checked_before_anything_moves(lab, sim_rig):
    with SimCamera(lab) as cam, pytest.raises(LimitViolation, match="Y = 70"):
        rig_sweep(sim_rig, cam, [{"X": 10.0, "Y": 0.0}, {"X": 0.0, "Y": 70.0}])
    assert sim_rig.emulator.targets == []


def test_cancel_between_positions(lab, sim_rig):
    cancel = threading.Event()
    got = []

    def progress(i, n, f):
        got.append(f)
        if i == 2:
            cancel.set()

    with SimCamera(lab) as cam, pytest.raises(Cancelled, match="after 3 of 6"):
        rig_sweep(sim_rig, cam, gimbal_positions(6, (25, 40)), settle_s=0.0, progress=progress, cancel=cancel)
    assert len(got) == 3
    assert sim_rig.status().state == "Idle"


def test_cancel_stops_the_rig_mid_move(lab, sim_rig):
    sim_rig.home()
    sim_rig.emulator.machine.speedup = 0.5  # 50 degrees take 1.7 s
    cancel = threading.Event()
    threading.Timer(0.3, cancel.set).start()
    with SimCamera(lab) as cam, pytest.raises(Cancelled, match="during the move to position 1"):
        rig_sweep(sim_rig, cam, [{"X": 50.0, "Y": 0.0}], cancel=cancel)
    assert sim_rig.emulator.lines()[-2:] == ["!", "<soft-reset>"]
    st = sim_rig.status()
    assert st.state == "Idle" and 0 < st.position["X"] < 50


def test_cancel_during_homing(lab, sim_rig):
    sim_rig.emulator.machine.speedup = 1.0  # homing takes 0.5 s
    cancel = threading.Event()
    threading.Timer(0.2, cancel.set).start()
    with SimCamera(lab) as cam, pytest.raises(Cancelled, match="after 0 of 1"):
        rig_sweep(sim_rig, cam, [{"X": 10.0, "Y": 0.0}], cancel=cancel)
    assert not sim_rig.homed and sim_rig.emulator.targets == []
