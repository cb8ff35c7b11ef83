"""What the home screen lists, found on disk: recipes, recent sessions, device profiles and their
status. No Textual import here (frogmouth's ``data/`` layering), so it is tested without a UI."""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import LabtoolError


def user_recipe_dir() -> Path:
    """The user's recipe folder: ``$XDG_CONFIG_HOME/labtool/recipes`` (default ``~/.config``)."""
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base) / "labtool" / "recipes"


@dataclass(frozen=True)
class RecipeEntry:
    """A recipe file found on disk: ``source`` is ``shipped`` or ``user``; ``error`` is the
    one-line validation error of a recipe that does not load (it is listed, not run)."""

    path: Path
    source: str
    name: str
    title: str
    steps: int = 0
    error: str = ""


def find_recipes(user_dir: Path | None = None) -> list[RecipeEntry]:
    """The shipped recipes, then those in ``user_dir`` (default :func:`user_recipe_dir`)."""
    from recipes import shipped_recipes

    from ..recipe import load_recipe

    found: list[RecipeEntry] = []
    folders = [("shipped", shipped_recipes())]
    udir = user_recipe_dir() if user_dir is None else Path(user_dir)
    if udir.is_dir():
        folders.append(("user", sorted(udir.glob("*.toml"))))
    for source, paths in folders:
        for p in paths:
            try:
                rec, _ = load_recipe(p)
            except LabtoolError as exc:
                found.append(RecipeEntry(p, source, p.stem, "(invalid recipe)", 0, str(exc)))
                continue
            found.append(RecipeEntry(p, source, rec.recipe.name, rec.recipe.title, len(rec.steps)))
    return found


@dataclass(frozen=True)
class SessionEntry:
    """A session folder: its recipe, status (``done``, ``failed``, ``cancelled``, ``running``),
    creation time (Unix s), the RMS of its calibration (None if not solved) and the reason it
    stopped."""

    root: Path
    recipe: str
    status: str
    created: float
    rms_px: float | None = None
    reason: str = ""

    @property
    def resumable(self) -> bool:
        return self.status in ("failed", "cancelled", "running")

    @property
    def when(self) -> str:
        return time.strftime("%Y-%m-%d %H:%M", time.localtime(self.created))


def recent_sessions(session_dir: Path, limit: int = 50) -> list[SessionEntry]:
    """Session folders under ``session_dir``, newest first (unreadable ones are skipped)."""
    out: list[SessionEntry] = []
    if not Path(session_dir).is_dir():
        return out
    for f in Path(session_dir).glob("*/session.json"):
        try:
            data = json.loads(f.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            continue
        if not isinstance(data, dict):
            continue
        solve = next(
            (s for s in data.get("steps", {}).values() if isinstance(s, dict) and "rms_px" in s), None
        )
        out.append(
            SessionEntry(
                f.parent,
                str(data.get("recipe", {}).get("name", "?")),
                str(data.get("status", "?")),
                float(data.get("created", 0.0)),
                None if solve is None else float(solve["rms_px"]),
                str(data.get("reason", "")),
            )
        )
    out.sort(key=lambda e: (e.created, e.root.name), reverse=True)
    return out[:limit]


@dataclass(frozen=True)
class DeviceStatus:
    """One device of a profile: its role, backend and status (``simulated``, ``file``,
    ``connected``, ``not checked`` or ``error``) with a detail."""

    role: str
    backend: str
    status: str
    detail: str = ""


def profile_devices(profile: Any) -> list[DeviceStatus]:
    """The devices a profile configures, with the status known without opening them."""
    out = []
    for role in ("camera", "projector", "rig"):
        cfg = getattr(profile, role, None)
        if cfg is None:
            continue
        backend = cfg.backend
        if backend == "sim":
            detail = "GRBL emulator on a pty" if role == "rig" else "simulated lab"
            out.append(DeviceStatus(role, backend, "simulated", detail))
        elif backend in ("replay", "file"):
            target = Path(getattr(cfg, "path", None) or getattr(cfg, "folder", ""))
            ok = target.exists()
            out.append(DeviceStatus(role, backend, "file" if ok else "error", str(target)))
        else:
            out.append(DeviceStatus(role, backend, "not checked", _describe_hw(cfg)))
    return out


def _describe_hw(cfg: Any) -> str:
    for attr in ("port", "source", "monitor"):
        if hasattr(cfg, attr):
            return f"{attr} {getattr(cfg, attr)}"
    return ""


def check_device(profile: Any, role: str) -> DeviceStatus:
    """Open and close one hardware device of ``profile`` (blocking: call from a worker)."""
    from devices.factory import build_devices

    cfg = getattr(profile, role)
    try:
        devs = build_devices(profile)
        dev = dict(devs.devices())[role]
        with dev:
            pass
    except LabtoolError as exc:
        return DeviceStatus(role, cfg.backend, "error", str(exc))
    return DeviceStatus(role, cfg.backend, "connected", _describe_hw(cfg))


def frame_size(path: Path) -> tuple[int, int] | None:
    """``(width, height)`` of a stored frame from its PNG header (None if it is not a PNG)."""
    try:
        with open(path, "rb") as f:
            head = f.read(24)
    except OSError:
        return None
    if len(head) < 24 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


@dataclass(frozen=True)
class StoredView:
    """A view already in the store: its index, the detection verdict, vertices (N, 2) px (empty
    when rejected) and the reason of a rejection."""

    index: int
    ok: bool
    vertices: Any
    reason: str
    path: Path


def stored_views(session: Any) -> list[StoredView]:
    """The captured views of a session with their stored features (frames without features are
    skipped: they are detected again when the session resumes)."""
    import numpy as np

    out = []
    for rec in session.frames():
        feats = session.read_features(rec)
        if not feats:
            continue
        ok = bool(feats.get("ok"))
        verts = np.asarray(feats.get("vertices", []) if ok else [], float).reshape(-1, 2)
        out.append(
            StoredView(
                rec.index, ok, verts, "" if ok else str(feats.get("reason", "")), session.frame_path(rec)
            )
        )
    return out
