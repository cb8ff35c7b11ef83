"""``labtool devices list | check [PROFILE] | emulate-rig``: device profiles, hardware, GRBL emulator."""

from __future__ import annotations

import signal
import time
from pathlib import Path
from typing import Annotated

import typer

from ..errors import DeviceError, InputError, LabtoolError
from ._common import reports_errors

devices_app = typer.Typer(
    help="Cameras, projectors and serial rigs: list, check, emulate.", no_args_is_help=True
)


def _table(rows: list[list[str]]) -> None:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for r in rows:
        typer.echo("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip())


@devices_app.command("list")
@reports_errors
def list_devices() -> None:
    """Show the configured profiles (shipped and user) and the detected video devices and serial ports."""
    import serial.tools.list_ports

    from devices.profiles import list_profiles, load_profile, user_dir

    rows = [["PROFILE", "SOURCE", "DEVICES", "PATH"]]
    for info in list_profiles():
        try:
            prof = load_profile(info.path)
            kinds = [
                f"{k}:{getattr(prof, k).backend}" for k in ("camera", "projector", "rig") if getattr(prof, k)
            ]
            summary = " ".join(kinds) or "(none)"
        except InputError as err:
            summary = f"INVALID: {err}"
        rows.append([info.name, info.source, summary, str(info.path)])
    typer.echo(f"device profiles (user folder {user_dir()}):")
    _table(rows)
    videos = sorted(Path("/dev").glob("video*"))
    typer.echo("video devices:")
    if videos:
        _table([["DEVICE", "NAME"]] + [[str(v), _video_name(v)] for v in videos])
    else:
        typer.echo("  none")
    ports = sorted(serial.tools.list_ports.comports(), key=lambda p: p.device)
    typer.echo("serial ports:")
    if ports:
        _table([["PORT", "DESCRIPTION", "HARDWARE ID"]] + [[p.device, p.description, p.hwid] for p in ports])
    else:
        typer.echo("  none")


def _video_name(dev: Path) -> str:
    name = Path("/sys/class/video4linux") / dev.name / "name"
    try:
        return name.read_text().strip()
    except OSError:
        return "?"


@devices_app.command("check")
@reports_errors
def check(
    profile: Annotated[str, typer.Argument(help="Profile name or .toml path.")] = "sim",
) -> None:
    """Open every device of PROFILE, grab a frame, show a pattern, home and move the rig a little."""
    from devices.factory import build_devices

    devs = build_devices(profile)
    rows = [["DEVICE", "BACKEND", "RESULT", "DETAIL"]]
    failures: list[str] = []
    for role, dev in devs.devices():
        backend = getattr(devs.profile, role).backend
        t0 = time.monotonic()
        try:
            with dev:
                detail = _CHECKS[role](dev)
            rows.append([role, backend, "ok", f"{detail} ({time.monotonic() - t0:.1f} s)"])
        except LabtoolError as err:
            rows.append([role, backend, "FAILED", str(err)])
            failures.append(f"{role} ({backend}): {err}")
    typer.echo(f"profile {devs.profile.name} ({devs.profile.path}):")
    _table(rows)
    if not rows[1:]:
        typer.echo("  (the profile configures no devices)")
    if failures:
        more = f" (and {len(failures) - 1} more)" if len(failures) > 1 else ""
        raise DeviceError(f"device check failed: {failures[0]}{more}")


def _check_camera(cam) -> str:
    frame = cam.grab()
    w, h = cam.resolution
    return f"{w}x{h} {frame.image.dtype}, mean grey {frame.image.mean():.1f}"


def _check_projector(proj) -> str:
    import numpy as np

    w, h = proj.resolution
    yy, xx = np.mgrid[0:h, 0:w]
    proj.show((((xx // 40 + yy // 40) % 2) * 255).astype(np.uint8))
    n = proj.black()
    return f"{w}x{h}, {n} frames shown (checkerboard, black)"


def _check_rig(rig) -> str:
    home = rig.home()
    step = {a.name: min(a.max, home[a.name] + max(a.resolution, 0.02 * (a.max - a.min))) for a in rig.axes}
    rig.move_to(step)
    back = rig.move_to(home)
    moves = ", ".join(f"{a.name} {home[a.name]:g} -> {step[a.name]:g} {a.unit}" for a in rig.axes)
    return f"homed at {back}; moved {moves} and back"


_CHECKS = {"camera": _check_camera, "projector": _check_projector, "rig": _check_rig}


@devices_app.command("emulate-rig")
@reports_errors
def emulate_rig(
    axes: Annotated[
        str | None,
        typer.Option(help="NAME[:MIN:MAX[:MAX_FEED]],... e.g. X:-90:90,Y; default: the sim profile's axes."),
    ] = None,
    fault: Annotated[
        list[str] | None,
        typer.Option(help="KIND[:MATCH][@N][*TIMES], KIND in drop, garble, alarm, disconnect (repeatable)."),
    ] = None,
    speedup: Annotated[float, typer.Option(min=0.001, help="Simulated motion runs this much faster.")] = 1.0,
    homing: Annotated[bool, typer.Option(help="Start locked until $H or $X, as GRBL with $22=1.")] = True,
) -> None:
    """Serve the GRBL protocol on a pseudo-terminal (prints its path) until Ctrl-C."""
    from devices.grbl.emulator import Fault, GrblEmulator

    machine_axes = _parse_axes(axes)
    faults = [Fault.parse(f) for f in fault or []]
    # Ctrl-C (SIGINT) stops it even when started from a shell or test runner that ignores SIGINT
    # for its children (background jobs, pytest-xdist workers): the ignore is inherited over exec
    signal.signal(signal.SIGINT, signal.default_int_handler)
    emu = GrblEmulator(machine_axes, speedup=speedup, homing_required=homing, faults=faults)
    port = emu.start()
    desc = ", ".join(f"{a.name} [{a.min:g}, {a.max:g}] max {a.max_rate:g}/min" for a in machine_axes)
    typer.echo(f"GRBL emulator on {port}  axes: {desc}; Ctrl-C to stop", color=False)
    try:
        while emu.connected:
            time.sleep(0.1)
        typer.echo("the emulated controller disconnected (fault injection)")
    except KeyboardInterrupt:
        typer.echo("stopped")
    finally:
        emu.stop()


def _parse_axes(spec: str | None):
    from devices.factory import rig_axes
    from devices.grbl.machine import MachineAxis
    from devices.profiles import load_profile

    if spec is None:
        return [MachineAxis(a.name, a.min, a.max, a.max_feed, a.home) for a in rig_axes(load_profile("sim"))]
    out = []
    for item in spec.split(","):
        parts = item.strip().split(":")
        name = parts[0].upper()
        if name not in ("X", "Y", "Z") or len(parts) not in (1, 3, 4) or name in [a.name for a in out]:
            raise InputError(f"bad axis {item!r}", advice="use NAME[:MIN:MAX[:MAX_FEED]] with NAME X, Y or Z")
        try:
            lo, hi = (float(parts[1]), float(parts[2])) if len(parts) > 1 else (-180.0, 180.0)
            rate = float(parts[3]) if len(parts) == 4 else 3600.0
        except ValueError:
            raise InputError(f"bad number in the axis {item!r}") from None
        if not lo < hi or rate <= 0:
            raise InputError(f"axis {item!r}: need MIN < MAX and MAX_FEED > 0")
        out.append(MachineAxis(name, lo, hi, rate, min(max(0.0, lo), hi)))
    return out
