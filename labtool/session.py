"""The session store: one folder per session, the source of truth of every run.

Layout::

    SESSION/
      session.json       recipe (copied), device profile name, package versions, seed,
                         timestamps, the state of every step and its outputs
      recipe.toml        the recipe as run (verbatim copy)
      frames/            every captured frame, PNG, written atomically before anything reads it
      features/          per frame: detected features (JSON)
      results/           camera model JSON, OpenCV YAML export, ...
      recording.rrd      the Rerun view of the store (regenerated from it at any time)

``session.json`` is rewritten atomically after each change, so a killed run leaves a consistent
store; frames on disk that the JSON does not list yet (killed between the two writes) are adopted
on resume. Nothing here knows about devices or algorithms.
"""

from __future__ import annotations

import json
import platform
import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError, SessionError
from .imageio import atomic_write_bytes, read_image, write_image_atomic

SESSION_FILE = "session.json"
FORMAT_VERSION = 1


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (see :func:`labtool.imageio.atomic_write_bytes`)."""
    atomic_write_bytes(path, text.encode("utf-8"))


def package_versions() -> dict[str, str]:
    """Versions of labtool and the packages its results depend on."""
    from importlib import metadata

    out = {"python": platform.python_version()}
    for name in ("labtool", "numpy", "scipy", "opencv-python-headless", "rerun-sdk", "textual", "pyserial"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    return obj


@dataclass
class FrameRecord:
    """One captured frame: ``index`` (0-based within its step), file name under ``frames/``,
    capture time (Unix s), the rig position (axis -> deg or mm) and free metadata."""

    step: str
    index: int
    file: str
    time: float
    rig: dict[str, float]
    meta: dict[str, Any]


class Session:
    """A session folder. Create with :meth:`create`, reopen with :meth:`open`."""

    def __init__(self, root: Path, data: dict[str, Any]) -> None:
        self.root = Path(root)
        self.data = data

    # -- creation --------------------------------------------------------------------------
    @classmethod
    def create(
        cls,
        parent: Path,
        recipe_path: Path,
        recipe_text: str,
        recipe_name: str,
        *,
        profile: str,
        seed: int,
        command: str = "",
        name: str | None = None,
    ) -> Session:
        """A new session folder ``parent/<name>`` (default: recipe name and a timestamp)."""
        stamp = time.strftime("%Y%m%d-%H%M%S")
        root = Path(parent) / (name or f"{recipe_name}-{stamp}")
        n = 1
        base = root
        while root.exists():
            n += 1
            root = base.with_name(f"{base.name}-{n}")
        try:
            for sub in ("frames", "features", "results"):
                (root / sub).mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(
                f"{root}: cannot create the session folder ({exc.strerror})",
                advice="choose a writable --session-dir",
            ) from None
        atomic_write_text(root / "recipe.toml", recipe_text)
        data = {
            "format": FORMAT_VERSION,
            "recipe": {"name": recipe_name, "source": str(recipe_path)},
            "profile": profile,
            "seed": seed,
            "versions": package_versions(),
            "command": command,
            "created": time.time(),
            "updated": time.time(),
            "status": "running",
            "steps": {},
            "frames": [],
            "results": {},
            "warnings": [],
        }
        s = cls(root, data)
        s.save()
        return s

    @classmethod
    def open(cls, root: str | Path) -> Session:
        """Reopen a session folder; raises :class:`SessionError` if it is not one."""
        root = Path(root)
        f = root / SESSION_FILE
        if not f.is_file():
            raise SessionError(
                f"{root}: not a labtool session (no {SESSION_FILE})",
                advice="give the folder that `labtool run` created",
            )
        try:
            data = json.loads(f.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise SessionError(f"{f}: unreadable ({exc.msg} at line {exc.lineno})") from exc
        except (OSError, UnicodeDecodeError) as exc:
            raise SessionError(f"{f}: unreadable ({exc.__class__.__name__})") from exc
        if not isinstance(data, dict):
            raise SessionError(f"{f}: not a session record (a JSON object was expected)")
        if data.get("format") != FORMAT_VERSION:
            raise SessionError(
                f"{f}: session format {data.get('format')!r}, this labtool reads {FORMAT_VERSION}"
            )
        kinds = {"recipe": dict, "profile": str, "seed": int, "steps": dict, "frames": list, "results": dict}
        for key, kind in kinds.items():
            if not isinstance(data.get(key), kind):
                raise SessionError(f"{f}: damaged: {key!r} is missing or not a {kind.__name__}")
        data.setdefault("warnings", [])
        data.setdefault("versions", {})
        return cls(root, data)

    # -- state -----------------------------------------------------------------------------
    def save(self) -> None:
        self.data["updated"] = time.time()
        atomic_write_text(self.root / SESSION_FILE, json.dumps(_jsonable(self.data), indent=1))

    @property
    def recipe_text(self) -> str:
        try:
            return (self.root / "recipe.toml").read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise SessionError(f"{self.root}: the session's recipe.toml is missing or unreadable") from exc

    @property
    def seed(self) -> int:
        return int(self.data["seed"])

    def step_state(self, step_id: str) -> dict[str, Any]:
        """The stored state of a step (``{"state": "pending"}`` if never started)."""
        return self.data["steps"].get(step_id, {"state": "pending"})

    def set_step(self, step_id: str, state: str, **info: Any) -> None:
        """Record a step's state (``running``, ``done``, ``failed``, ``cancelled``) and outputs."""
        entry = self.data["steps"].setdefault(step_id, {})
        entry.update(_jsonable(info))
        entry["state"] = state
        entry[f"{state}_at"] = time.time()
        self.save()

    def set_status(self, status: str, reason: str = "") -> None:
        self.data["status"] = status
        self.data["reason"] = reason
        self.save()

    def warn(self, message: str) -> None:
        self.data["warnings"].append({"time": time.time(), "message": message})
        self.save()

    # -- frames ----------------------------------------------------------------------------
    def frames(self, step: str | None = None) -> list[FrameRecord]:
        """Recorded frames (of one step), in capture order."""
        recs = [FrameRecord(**f) for f in self.data["frames"]]
        return [r for r in recs if step is None or r.step == step]

    def frame_path(self, rec: FrameRecord) -> Path:
        return self.root / "frames" / rec.file

    @staticmethod
    def frame_name(step: str, index: int) -> str:
        return f"{step}_{index:04d}.png"

    def add_frame(
        self,
        step: str,
        index: int,
        image: np.ndarray,
        *,
        rig: dict[str, float] | None = None,
        meta: dict[str, Any] | None = None,
    ) -> FrameRecord:
        """Write a frame atomically to ``frames/``, then record it in ``session.json``."""
        name = self.frame_name(step, index)
        write_image_atomic(self.root / "frames" / name, image)
        rec = FrameRecord(step, index, name, time.time(), dict(rig or {}), _jsonable(meta or {}))
        self.data["frames"] = [
            f for f in self.data["frames"] if not (f["step"] == step and f["index"] == index)
        ]
        self.data["frames"].append(_jsonable(rec.__dict__))
        self.data["frames"].sort(key=lambda f: (f["step"], f["index"]))
        self.save()
        return rec

    def adopt_orphan_frames(self, step: str) -> list[FrameRecord]:
        """Record frames of ``step`` present in ``frames/`` but missing from the JSON (a run killed
        between writing a frame and recording it); returns the adopted records."""
        known = {f.file for f in self.frames(step)}
        adopted = []
        pattern = re.compile(rf"^{re.escape(step)}_(\d+)\.png$")  # not another step's "<step>_x_0001"
        for p in sorted((self.root / "frames").iterdir()):
            m = pattern.match(p.name)
            if m is None or p.name in known:
                continue
            index = int(m.group(1))
            rec = FrameRecord(step, index, p.name, p.stat().st_mtime, {}, {"adopted": True})
            self.data["frames"].append(_jsonable(rec.__dict__))
            adopted.append(rec)
        if adopted:
            self.data["frames"].sort(key=lambda f: (f["step"], f["index"]))
            self.save()
        return adopted

    def forget_missing_frames(self, step: str) -> list[FrameRecord]:
        """Drop the records of ``step`` whose file is gone (e.g. lost in a power cut after the
        JSON was written), so a resumed capture takes them again; returns the dropped records."""
        lost = [r for r in self.frames(step) if not self.frame_path(r).is_file()]
        if lost:
            names = {r.file for r in lost}
            self.data["frames"] = [f for f in self.data["frames"] if f["file"] not in names]
            self.save()
        return lost

    def read_frame(self, rec: FrameRecord) -> np.ndarray:
        return read_image(self.frame_path(rec))

    # -- features and results --------------------------------------------------------------
    def write_features(self, rec: FrameRecord, features: dict[str, Any]) -> Path:
        p = self.root / "features" / (Path(rec.file).stem + ".json")
        atomic_write_text(p, json.dumps(_jsonable(features)))
        return p

    def read_features(self, rec: FrameRecord) -> dict[str, Any] | None:
        p = self.root / "features" / (Path(rec.file).stem + ".json")
        if not p.is_file():
            return None
        try:
            return json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise SessionError(f"{p}: damaged features file", advice="`labtool resolve` re-detects") from exc

    def write_result(self, name: str, data: dict[str, Any] | str) -> Path:
        """Write ``results/<name>`` (a dict becomes JSON) and list it in ``session.json``."""
        p = self.root / "results" / name
        atomic_write_text(p, data if isinstance(data, str) else json.dumps(_jsonable(data), indent=2))
        self.data["results"][name] = str(p.relative_to(self.root))
        self.save()
        return p

    def read_result(self, name: str) -> dict[str, Any]:
        p = self.root / "results" / name
        if not p.is_file():
            raise SessionError(f"{self.root}: no result {name!r} (was the solve step run?)")
        try:
            return json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise SessionError(f"{p}: damaged result file") from exc
