"""``labtool review SESSION`` and ``labtool record SESSION``: look at a session in Rerun.

``review`` opens the native Rerun viewer on ``SESSION/recording.rrd`` where there is a display
(``DISPLAY`` or ``WAYLAND_DISPLAY`` set, or macOS/Windows). Without one it prints a summary of the
recording read back from the file and the exact commands to view it elsewhere. ``--web`` serves the
web viewer bound to 127.0.0.1 instead (runs until Ctrl-C). ``record`` regenerates the recording
from the store. Register both on the main app with :func:`register`.

rerun and the recording code are imported inside the command bodies, so ``labtool --help`` stays
fast. Every rerun process started here binds to 127.0.0.1 (rerun's own default is 0.0.0.0).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Annotated

import typer

from ._common import reports_errors

VIEWER_START_CHECK_S = 3.0
"""How long ``review`` watches a freshly started native viewer for an immediate failure (s)."""

SessionArg = Annotated[
    Path, typer.Argument(help="A session folder (created by `labtool run`).", show_default=False)
]


def _rerun_executable() -> Path:
    """The ``rerun`` viewer of rerun-sdk, next to this Python (the venv's ``bin``).

    Not looked up on PATH: PyPI's unrelated ``rerun`` package installs a command of the same name.
    """
    return Path(sys.executable).parent / ("rerun.exe" if os.name == "nt" else "rerun")


def has_display() -> bool:
    """True if a native window can be opened: X11 or Wayland on Linux, always on macOS/Windows."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _ensure_recording(session: Path) -> tuple[Path, bool]:
    """The session's recording, written first if missing; returns ``(path, regenerated)``.

    Raises :class:`labtool.errors.SessionError` if ``session`` is not a session folder.
    """
    from ..record import RECORDING_FILE
    from ..runner import record_session
    from ..session import Session

    root = Session.open(session).root.resolve()
    rrd = root / RECORDING_FILE
    if rrd.is_file():
        return rrd, False
    return record_session(root), True


def view_instructions(
    rrd: Path,
    port: int = 9090,
    *,
    reason: str = "no display here (neither DISPLAY nor WAYLAND_DISPLAY is set)",
) -> str:
    """How to view ``rrd`` without a local viewer window (printed by ``review``)."""
    grpc = port + 1
    return "\n".join(
        [
            f"The viewer was not opened: {reason}. To view the recording:",
            "  * in a browser, served from this machine (bound to 127.0.0.1 only):",
            f"      labtool review {rrd.parent} --web --port {port}",
            "    which runs",
            f"      rerun --serve-web --bind 127.0.0.1 --web-viewer-port {port} --port {grpc} {rrd}",
            f"    then open http://127.0.0.1:{port} (rerun prints the exact URL). "
            "Over SSH, forward both ports:",
            f"      ssh -L {port}:127.0.0.1:{port} -L {grpc}:127.0.0.1:{grpc} THIS-HOST",
            "  * or copy the file to a machine with a display and run (pip install rerun-sdk==0.41.0):",
            f"      rerun {rrd.name}",
            "  (the Rerun viewer sends anonymous usage analytics; `rerun analytics disable` turns them off)",
        ]
    )


def _print_summary(rrd: Path) -> None:
    """Read the recording back and print its summary."""
    from ..record import format_summary, summarize_recording

    typer.echo(format_summary(summarize_recording(rrd)))


def _open_native_viewer(rrd: Path) -> str | None:
    """Start the native viewer on ``rrd`` in its own session (the terminal stays free).

    Returns None if it is running after :data:`VIEWER_START_CHECK_S`, else the reason it failed
    (its last stderr line), so the caller can fall back to the summary.
    """
    exe = _rerun_executable()
    if not exe.is_file():
        return f"{exe} not found (is rerun-sdk installed in this environment?)"
    with tempfile.TemporaryFile() as err:
        proc = subprocess.Popen(
            [str(exe), "--bind", "127.0.0.1", str(rrd)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=err,
            start_new_session=True,
        )
        try:
            code = proc.wait(timeout=VIEWER_START_CHECK_S)
        except subprocess.TimeoutExpired:
            typer.echo(f"opened the Rerun viewer on {rrd} (pid {proc.pid})")
            return None
        err.seek(0)
        lines = [ln for ln in err.read().decode("utf-8", "replace").splitlines() if ln.strip()]
    if code == 0:
        return None
    return f"the viewer exited with code {code}" + (f": {lines[-1].strip()}" if lines else "")


def _serve_web(rrd: Path, port: int) -> None:
    """Serve ``rrd`` to a browser on http://127.0.0.1:PORT (gRPC on PORT+1) until Ctrl-C."""
    exe = _rerun_executable()
    if not exe.is_file():
        from ..errors import InputError

        raise InputError(f"{exe} not found", advice="install rerun-sdk==0.41.0 in this environment")
    cmd = [
        str(exe),
        "--serve-web",
        "--bind",
        "127.0.0.1",
        "--web-viewer-port",
        str(port),
        "--port",
        str(port + 1),
        str(rrd),
    ]
    typer.echo(f"serving {rrd} on http://127.0.0.1:{port} (Ctrl-C to stop)\n  {' '.join(cmd)}")
    try:
        subprocess.run(cmd, check=False)
    except KeyboardInterrupt:
        typer.echo("stopped")


@reports_errors
def review(
    session: SessionArg,
    web: Annotated[
        bool,
        typer.Option(
            "--web",
            help="Serve the web viewer on http://127.0.0.1:PORT (gRPC on PORT+1), bound to 127.0.0.1 "
            "only; runs until Ctrl-C. Forward the ports over SSH to view remotely.",
        ),
    ] = False,
    port: Annotated[int, typer.Option(help="HTTP port of the web viewer (--web).", min=1, max=65534)] = 9090,
) -> None:
    """Review a session in Rerun: the viewer if there is a display, else a summary and how to view it.

    Writes SESSION/recording.rrd first if it is missing (`labtool record` rewrites it).
    """
    rrd, regenerated = _ensure_recording(session)
    if regenerated:
        typer.echo(f"wrote {rrd} ({rrd.stat().st_size / 1e6:.1f} MB) from the session store")
    elif (rrd.parent / "session.json").stat().st_mtime > rrd.stat().st_mtime:
        typer.echo(
            f"note: {rrd.name} is older than session.json; `labtool record {rrd.parent}` rewrites it",
            err=True,
        )
    if web:
        _serve_web(rrd, port)
        return
    reason = None
    if has_display():
        failure = _open_native_viewer(rrd)
        if failure is None:
            return
        reason = f"the native viewer failed to start ({failure})"
    _print_summary(rrd)
    typer.echo("")
    kwargs = {} if reason is None else {"reason": reason}
    typer.echo(view_instructions(rrd, port, **kwargs))


@reports_errors
def record(session: SessionArg) -> None:
    """Regenerate SESSION/recording.rrd (the Rerun view) from the session store.

    A session whose steps all ran but whose recording failed is marked done once it is written.
    Example: `labtool record sessions/dodecagon-intrinsics-20261212-105552`.
    """
    from ..runner import record_session

    rrd = record_session(session)
    typer.echo(f"{rrd} ({rrd.stat().st_size / 1e6:.1f} MB)")


def register(app: typer.Typer) -> None:
    """Add ``review`` and ``record`` to a typer app (the main ``labtool`` app, or a test's)."""
    app.command("review")(review)
    app.command("record")(record)
