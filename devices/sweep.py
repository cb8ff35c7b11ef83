"""Capture modes that synchronise devices: ``rig_sweep`` (move, settle, capture; repeat) and
``capture_pattern`` (show a projector image, capture a frame that saw only it).

Synchronisation rule: after the scene changes at time ``t`` (a move reached ``Idle`` and settled,
or :meth:`Projector.show` returned), a frame is accepted only if it was grabbed after ``t`` and
after ``camera.stale_frames`` frames were discarded (frames the driver buffered before ``t``).
The sim camera also stamps its frames with the projector counter, which is checked.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from labtool.errors import Cancelled, DeviceError, LabtoolError

from .base import Camera, CameraFrame, Projector, Rig


@dataclass
class SweepFrame:
    """One view of a sweep: ``commanded`` and ``reached`` rig positions (axis units) and the
    frame; ``truth`` is the sim ground truth (:class:`labtool.sim.FrameTruth`) or None."""

    index: int
    commanded: dict[str, float]
    reached: dict[str, float]
    frame: CameraFrame

    @property
    def truth(self):
        return self.frame.metadata.get("truth")


Progress = Callable[[int, int, SweepFrame], None]


def gimbal_positions(
    count: int, tilt_deg: tuple[float, float], pan_axis: str = "X", tilt_axis: str = "Y"
) -> list[dict[str, float]]:
    """``count`` pan/tilt positions (degrees, rounded to 0.001) whose board normals are tilted by
    angles spread over ``tilt_deg`` about axes spread around the optical axis.

    With the sim lab's kinematics the normal is ``Ry(pan) Rx(tilt) e_z``; for a tilt ``theta``
    about the in-plane direction ``phi`` this gives ``sin(tilt) = -sin(theta) sin(phi)`` and
    ``tan(pan) = tan(theta) cos(phi)``.
    """
    lo, hi = tilt_deg
    out = []
    for k in range(count):
        phi = 2 * np.pi * (k + 0.5) / count
        theta = np.deg2rad(lo + (hi - lo) * ((k * 0.6180339887) % 1.0))
        tilt = np.arcsin(-np.sin(theta) * np.sin(phi))
        pan = np.arctan2(np.sin(theta) * np.cos(phi), np.cos(theta))
        out.append({pan_axis: round(float(np.degrees(pan)), 3), tilt_axis: round(float(np.degrees(tilt)), 3)})
    return out


def sweep_positions(rig: Rig, count: int, *, tilt_deg=(25.0, 50.0), positions=None) -> list[dict[str, float]]:
    """The positions of a sweep: ``positions`` (one list of values per position, in the order of
    ``rig.axes``) if given; for a pan/tilt gimbal :func:`gimbal_positions`; else ``count``
    positions evenly spread over the middle 80 % of each axis' range."""
    names = [a.name for a in rig.axes]
    if positions is not None:
        return [dict(zip(names, map(float, p), strict=True)) for p in positions]
    roles = {a.role: a.name for a in rig.axes}
    if "pan" in roles and "tilt" in roles:
        return gimbal_positions(count, tilt_deg, roles["pan"], roles["tilt"])
    fr = np.linspace(0.1, 0.9, count) if count > 1 else np.array([0.5])
    return [{a.name: round(a.min + f * (a.max - a.min), 3) for a in rig.axes} for f in fr]


def grab_fresh(camera: Camera, since: float, *, max_frames: int = 20) -> CameraFrame:
    """The first frame grabbed after ``since`` (monotonic s), discarding ``camera.stale_frames``."""
    for _ in range(camera.stale_frames):
        camera.grab()
    for _ in range(max_frames):
        frame = camera.grab()
        if frame.timestamp >= since:
            return frame
    raise DeviceError(f"camera {camera.name}: no frame newer than the scene change in {max_frames} grabs")


def capture_pattern(camera: Camera, projector: Projector, image: np.ndarray) -> CameraFrame:
    """Show ``image``, then capture a frame that saw it and nothing else. The frame's metadata gets
    ``projector_frame`` (the counter returned by :meth:`Projector.show`)."""
    n = projector.show(image)
    frame = grab_fresh(camera, projector.shown_at or 0.0)
    seen = frame.metadata.get("projector_frame", n)
    if seen != n:
        raise DeviceError(f"camera {camera.name} saw projector frame {seen}, expected {n}")
    frame.metadata["projector_frame"] = n
    return frame


def rig_sweep(
    rig: Rig,
    camera: Camera,
    positions: Sequence[Mapping[str, float]],
    *,
    settle_s: float = 0.05,
    progress: Progress | None = None,
    cancel: threading.Event | None = None,
    feed: float | None = None,
) -> list[SweepFrame]:
    """Move ``rig`` through ``positions`` (axis units), capturing one frame at each.

    Every position is checked against the soft limits before the first move
    (:class:`LimitViolation`). The rig is homed first if it is not. At each position the rig
    waits for ``Idle``, then ``settle_s``, then a fresh frame is grabbed; ``progress(i, n,
    sweep_frame)`` is called after each capture. Setting ``cancel`` stops the rig at once (also in
    the middle of a move) and raises :class:`Cancelled`; frames captured so far have already been
    passed to ``progress``.
    """
    targets = [rig.check_target(p) for p in positions]
    cancel = cancel or threading.Event()
    done = threading.Event()
    watcher = threading.Thread(target=_watch, args=(cancel, done, rig), name="rig_sweep cancel", daemon=True)
    watcher.start()
    frames: list[SweepFrame] = []
    try:
        if not rig.homed:
            rig.home()
        for i, target in enumerate(targets):
            if cancel.is_set():
                raise Cancelled(f"rig sweep cancelled after {i} of {len(targets)} positions")
            try:
                reached = rig.move_to(target, feed=feed)
            except Cancelled:
                raise Cancelled(f"rig sweep cancelled during the move to position {i + 1}") from None
            time.sleep(settle_s)
            if cancel.is_set():
                raise Cancelled(f"rig sweep cancelled at position {i + 1} of {len(targets)}")
            sf = SweepFrame(i, dict(target), reached, grab_fresh(camera, time.monotonic()))
            frames.append(sf)
            if progress is not None:
                progress(i, len(targets), sf)
        return frames
    except LabtoolError as exc:
        if cancel.is_set() and not isinstance(exc, Cancelled):  # e.g. homing interrupted by the stop
            raise Cancelled(f"rig sweep cancelled after {len(frames)} of {len(targets)} positions") from exc
        raise
    finally:
        done.set()
        watcher.join()


def _watch(cancel: threading.Event, done: threading.Event, rig: Rig) -> None:
    while not done.is_set():
        if cancel.wait(0.02):
            if not done.is_set():
                rig.stop()
            return
