"""Device profiles: shipped profiles, the user folder, and errors that name the file and the key."""

from __future__ import annotations

import os

import numpy as np
import pytest

from devices.camera_sim import SimCamera
from devices.factory import build_devices
from devices.profiles import DEFAULT_PROFILE, list_profiles, load_profile, user_dir
from devices.projector_sim import SimProjector
from devices.rig_sim import SimRig
from devices.sweep import sweep_positions
from labtool.errors import DeviceError, InputError

MINIMAL = """
name = "mini"
[camera]
backend = "sim"
[rig]
backend = "sim"
[[rig.axes]]
name = "X"
kind = "rotary"
role = "pan"
min = -10.0
max = 10.0
max_feed = 600.0
"""


def test_shipped_profiles_load():
    sim = load_profile()
    assert DEFAULT_PROFILE == "sim" and sim.name == "sim" and sim.uses_sim
    assert (sim.sim.camera.width, sim.sim.camera.height, sim.sim.camera.fx) == (1280, 960, 1100.0)
    assert sim.sim.camera.dist[0] == -0.1 and sim.sim.target.circumradius_mm == 80.0
    assert [(a.name, a.kind, a.role) for a in sim.rig.axes] == [
        ("X", "rotary", "pan"),
        ("Y", "rotary", "tilt"),
    ]
    lab = load_profile("lab-example")
    assert (lab.camera.backend, lab.projector.backend, lab.rig.backend) == ("opencv", "window", "grbl")
    assert not lab.uses_sim and len(lab.sweep.positions) == 12


def test_sim_profile_builds_sim_devices():
    devs = build_devices("sim")
    assert isinstance(devs.camera, SimCamera) and isinstance(devs.projector, SimProjector)
    assert isinstance(devs.rig, SimRig) and devs.camera.lab is devs.rig.lab is devs.projector.lab


def test_user_profiles_shadow_shipped_ones(tmp_path):
    folder = user_dir()
    assert str(folder).startswith(os.environ["XDG_CONFIG_HOME"])
    folder.mkdir(parents=True)
    (folder / "sim.toml").write_text(MINIMAL.replace('"mini"', '"my-sim"'))
    (folder / "mine.toml").write_text(MINIMAL)
    infos = {i.name: i for i in list_profiles()}
    assert infos["sim"].source == "user" and infos["mine"].source == "user"
    assert infos["lab-example"].source == "shipped"
    assert load_profile("sim").name == "my-sim"
    path = tmp_path / "elsewhere.toml"
    path.write_text(MINIMAL)
    assert load_profile(str(path)).path == str(path)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda t: t.replace("max = 10.0", 'max = "ten"'),
            r"rig\.axes\[0\]\.max: Input should be a valid number",
        ),
        (
            lambda t: t.replace("max = 10.0", "max = -20.0"),
            r"rig\.axes\[0\]: min \(-10\) must be below max \(-20\)",
        ),
        (
            lambda t: t.replace('backend = "sim"\n[rig]', 'backend = "sim"\nexposure = 3\n[rig]'),
            r"camera\.exposure",
        ),
        (
            lambda t: t.replace('backend = "sim"\n[rig]', 'backend = "gige"\n[rig]'),
            r"camera: Input tag 'gige'",
        ),
        (lambda t: t.replace('role = "pan"\n', ""), r"every axis of a sim rig needs a role"),
        (lambda t: t.replace('name = "X"', 'name = "A"'), r"rig\.axes\[0\]\.name"),
        (lambda t: t + "[sweep]\npositions = [[1.0, 2.0]]\n", r"sweep\.positions must list 1 value"),
        (lambda t: t.replace("[rig]", "[rig"), r"is not valid TOML"),
    ],
)
def test_errors_name_the_file_and_the_key(tmp_path, edit, message):
    path = tmp_path / "bad.toml"
    path.write_text(edit(MINIMAL))
    with pytest.raises(InputError, match=message) as info:
        load_profile(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_unknown_profiles():
    with pytest.raises(InputError, match=r"no device profile named 'nope'.*known profiles: lab-example, sim"):
        load_profile("nope")
    with pytest.raises(InputError, match="does not exist"):
        load_profile("/nonexistent/x.toml")


def test_a_device_set_opens_all_or_nothing(tmp_path):
    path = tmp_path / "half.toml"
    path.write_text(
        '[camera]\nbackend = "sim"\n[rig]\nbackend = "grbl"\nport = "/dev/ttyNONE"\n'
        '[[rig.axes]]\nname = "X"\nkind = "linear"\nmin = 0.0\nmax = 100.0\nmax_feed = 600.0\n'
    )
    devs = build_devices(str(path))
    with pytest.raises(DeviceError, match="/dev/ttyNONE"):
        devs.open()
    assert not devs.camera.is_open and not devs.rig.is_open


@pytest.mark.slow
def test_the_sim_profile_renders_its_full_size_view():
    """One 1280x960 frame of the default profile at the first sweep position (about 2 s)."""
    with build_devices("sim") as devs:
        devs.rig.home()
        prof = devs.profile
        first = sweep_positions(devs.rig, prof.sweep.count, tilt_deg=prof.sweep.tilt_deg)[0]
        devs.rig.move_to(first)
        frame = devs.camera.grab()
    assert frame.image.shape == (960, 1280) and frame.image.dtype == np.uint8
    uv = frame.metadata["truth"].features["target/vertices"]
    centre = np.round(uv.mean(0)).astype(int)
    inside = frame.image[centre[1] - 20 : centre[1] + 20, centre[0] - 20 : centre[0] + 20]
    assert inside.mean() < 40  # black ink
    corner = np.round(uv[np.argmin(uv[:, 0])]).astype(int) - (12, 0)  # paper left of the leftmost vertex
    assert frame.image[corner[1], corner[0]] > 150
