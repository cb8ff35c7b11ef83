"""Reading and writing images: the one place where image files are decoded or encoded.

Frames are written atomically (a temporary file in the same folder, then ``os.replace``), so a
crash never leaves a half-written frame under its final name.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from .errors import ImageReadError, InputError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".pgm", ".ppm", ".pnm")


def read_image(path: str | Path) -> np.ndarray:
    """Decode an image file to a numpy array ((H, W) grey or (H, W, 3) BGR; 8 or 16 bit).

    Raises :class:`ImageReadError` naming the file if it is missing or cannot be decoded.
    """
    import cv2

    p = Path(path)
    if not p.is_file():
        raise ImageReadError(f"{p}: no such file")
    data = np.fromfile(p, dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if img is None:
        raise ImageReadError(
            f"{p}: not an image (cannot be decoded)", advice=f"give image files ({', '.join(IMAGE_SUFFIXES)})"
        )
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[..., :3]
    return img


def list_images(paths: Iterable[str | Path]) -> list[Path]:
    """Expand files and folders into a sorted list of image files.

    A folder contributes its files with an image suffix (not recursing); a file named explicitly
    is taken whatever its suffix (and fails later if it does not decode). Raises
    :class:`InputError` for a missing path or when no image is found.
    """
    out: list[Path] = []
    for raw in paths:
        p = Path(raw)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.is_file() and q.suffix.lower() in IMAGE_SUFFIXES)
            if not found:
                raise InputError(f"{p}: the folder holds no images ({', '.join(IMAGE_SUFFIXES)})")
            out.extend(found)
        elif p.is_file():
            out.append(p)
        else:
            raise InputError(f"{p}: no such file or folder")
    if not out:
        raise InputError("no images given")
    return out


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically and durably: a temporary file in the same folder,
    flushed and synced, moved into place with ``os.replace``, then the folder synced too (so
    the new name survives a power cut). A crash leaves the old file or the new, never a part.
    Raises :class:`InputError` naming the path when it cannot be written."""
    p = Path(path)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    except OSError as exc:
        raise InputError(f"{p}: cannot write here ({exc.strerror})") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    with contextlib.suppress(OSError):  # not every filesystem lets a folder be synced
        dfd = os.open(p.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def write_image_atomic(path: str | Path, image: np.ndarray) -> Path:
    """Encode ``image`` by the suffix of ``path`` (PNG recommended) and move it into place atomically."""
    import cv2

    p = Path(path)
    ok, buf = cv2.imencode(p.suffix or ".png", np.ascontiguousarray(image))
    if not ok:
        raise InputError(f"{p}: cannot encode an image of shape {image.shape} and type {image.dtype}")
    atomic_write_bytes(p, buf.tobytes())
    return p
