"""``labtool run``, ``labtool resolve``: recipes through the engine, headless."""

from __future__ import annotations

import json
import sys
import threading
import tomllib
from pathlib import Path

import typer

from ..errors import InputError, SessionError
from ._common import reports_errors

DEFAULT_SESSION_DIR = Path("sessions")


def _load_answers(path: Path | None) -> dict:
    if path is None:
        return {}
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"{path}: no such answers file") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: TOML syntax error: {exc}") from None


def _run_engine(engine) -> object:
    """Run the engine in a worker thread so Ctrl-C can cancel it cleanly (the rig is stopped)."""
    out: dict = {}
    t = threading.Thread(target=lambda: out.setdefault("stop", engine.run()), name="labtool engine")
    t.start()
    try:
        while t.is_alive():
            t.join(0.2)
    except KeyboardInterrupt:
        print("labtool: interrupted, stopping (the session stays resumable)", file=sys.stderr)
        engine.cancel.set()
        t.join()
    return out["stop"]


def run(
    recipe: Path | None = typer.Argument(
        None, help="Recipe file (TOML), e.g. recipes/dodecagon-intrinsics.toml."
    ),
    headless: bool = typer.Option(
        False, "--headless", help="Run without the TUI, answering prompts from --answers."
    ),
    devices: str = typer.Option(
        "sim", "--devices", help="Device profile name or TOML file (default: the simulated lab)."
    ),
    answers: Path | None = typer.Option(
        None, "--answers", help="TOML answers for prompts: [step] key = value."
    ),
    session_dir: Path = typer.Option(
        DEFAULT_SESSION_DIR, "--session-dir", help="Parent folder of session folders."
    ),
    resume: Path | None = typer.Option(None, "--resume", help="Continue this interrupted session."),
    seed: int = typer.Option(0, "--seed", help="Seed of the simulated devices (stored in the session)."),
    name: str | None = typer.Option(None, "--name", help="Session folder name (default: recipe and time)."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON on stdout."),
    no_record: bool = typer.Option(False, "--no-record", help="Do not write recording.rrd."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="Only errors and the summary."),
) -> None:
    """Run a recipe through the engine: print pattern, capture, solve, save.

    Every captured frame is written to the session folder before it is processed; an interrupted
    run continues with `labtool run --resume SESSION`. Exit codes: 0 success, 2 bad recipe or
    input, 3 calibration failed, 4 device error, 130 interrupted.
    """
    reports_errors(_run)(
        recipe, headless, devices, answers, session_dir, resume, seed, name, as_json, no_record, quiet
    )


def _run(
    recipe, headless, devices, answers, session_dir, resume, seed, name, as_json, no_record, quiet
) -> None:
    from devices.factory import build_devices

    from ..recipe import Engine, HeadlessAnswerer, load_recipe, parse_recipe
    from ..session import Session
    from .printer import HeadlessPrinter

    if not headless:
        raise InputError("the terminal UI is not part of this build yet", advice="add --headless")
    if resume is not None:
        session = Session.open(resume)
        rec = parse_recipe(session.recipe_text, str(resume / "recipe.toml"))
        profile_name = session.data["profile"]
        if session.data.get("status") == "done":
            raise SessionError(
                f"{resume}: the session is already complete", advice="use `labtool resolve` to re-solve"
            )
    else:
        if recipe is None:
            raise InputError("give a recipe file or --resume SESSION")
        rec, text = load_recipe(recipe)
        profile_name = devices
        session = Session.create(
            session_dir,
            recipe,
            text,
            rec.recipe.name,
            profile=profile_name,
            seed=seed,
            command=" ".join(sys.argv),
            name=name,
        )
    printer = HeadlessPrinter(quiet=quiet)
    devs = build_devices(profile_name)
    cam = devs.camera
    if cam is not None and hasattr(cam, "seed"):
        cam.seed = session.seed
    with devs:
        engine = Engine(
            rec,
            session,
            devs,
            answerer=HeadlessAnswerer(_load_answers(answers)),
            subscribers=[printer],
            resumed=resume is not None,
        )
        stop = _run_engine(engine)
    if not no_record:
        _record(session.root, printer)
    printer.summary(stop)
    if as_json:
        out = {"status": stop.exit_status, "reason": stop.reason, "session": str(session.root)}
        if printer.result:
            out["calibration"] = printer.result
        typer.echo(json.dumps(out, indent=2))
    if stop.exit_status == "abort":
        raise typer.Exit(130)
    if stop.exit_status == "fail":
        raise engine.error  # reported as one line with its exit code


def _record(root: Path, printer) -> None:
    try:
        from ..record import write_recording
    except ImportError:  # pragma: no cover - record.py is part of the package
        return
    path = write_recording(root)
    printer.console.print(f"recording: {path}", highlight=False)


def resolve(
    session: Path = typer.Argument(..., help="A session folder written by `labtool run`."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON on stdout."),
) -> None:
    """Re-run the solve of a session from its stored frames (bit-identical to the original)."""
    reports_errors(_resolve)(session, as_json)


def _resolve(session_path: Path, as_json: bool) -> None:
    from ..recipe import parse_recipe
    from ..recipe.context import HeadlessAnswerer, RunContext
    from ..recipe.steps import run_solve
    from ..session import Session

    s = Session.open(session_path)
    rec = parse_recipe(s.recipe_text, str(session_path / "recipe.toml"))
    solves = [st for st in rec.steps if st.kind == "solve"]
    if not solves:
        raise SessionError(f"{session_path}: the recipe has no solve step")
    before = s.data["results"].get("calibration.json")
    old = s.read_result("calibration.json") if before else None
    ctx = RunContext(
        session=s, devices=None, run_uid="resolve", emit=lambda e: None, answerer=HeadlessAnswerer()
    )
    for st in solves:
        ctx.step_id = st.id
        run_solve(ctx, st)
    new = s.read_result("calibration.json")
    same = old is not None and json.dumps(old, sort_keys=True) == json.dumps(new, sort_keys=True)
    if as_json:
        typer.echo(json.dumps({"session": str(s.root), "identical": same, "calibration": new}, indent=2))
        return
    K = new["K"]
    typer.echo(
        f"re-solved {s.root.name}: fx {K[0][0]:.4f} fy {K[1][1]:.4f} cx {K[0][2]:.4f} cy {K[1][2]:.4f} "
        f"k1 {new['dist'][0]:.6f} rms {new['rms_px']:.4f} px"
    )
    if old is not None:
        typer.echo("identical to the stored result" if same else "differs from the stored result")


def register(app: typer.Typer) -> None:
    app.command("run")(run)
    app.command("resolve")(resolve)
