"""Gray-code structured light: display patterns, per-pixel decoding and correspondences.

The frame set (the order labtool's scans write and ``labtool calibrate display-mirror`` reads):

- frame 0: black; frame 1: white;
- then the column bits, most significant first, each pattern followed by its inverse;
- then the row bits the same way.

That is ``2 + 2 (B_x + B_y)`` frames, ``B_x = ceil(log2 W)`` and ``B_y = ceil(log2 H)`` (44 for
1366x768 and 1280x1024). Pattern ``k`` of an axis is white where bit ``k`` of ``G(m) = m ^ (m >> 1)``
is set, ``m`` the column (or row) index, 0-based; the inverse is ``255 - P_k``.

Decoding (per camera pixel, vectorised, spec display-mirror-calibration §5.5): the bit is
``I_k > I~_k`` and it is reliable if ``|I_k - I~_k| >= tau``. When the camera resolves the display
pixels every bit is used; when it does not (a display pixel smaller than about 1.5 camera
pixels, or blur) the lowest bits have no contrast, so each axis is decoded down to the lowest bit
``L`` that is reliable on most pixels. A pixel then knows the display *block* ``q = m >> L`` of
``2^L`` pixels, and :func:`correspondences` pairs the centroid of the camera pixels that decode
to one block with the block's centre: a sub-pixel display coordinate. For ``L = 0`` this is the
centroid of the camera pixels seeing one display pixel (spec §5.6).

Image coordinates: pixel centres at integers, ``(u, v) = (column, row)``. Display coordinates:
``(m, n)`` = (column, row) in display pixels, 0-based.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..patterns.graycode import bit_pattern, frame_count, gray_decode, gray_encode, n_bits, patterns

__all__ = [
    "AxisDecode",
    "Correspondences",
    "GrayDecode",
    "bit_pattern",
    "correspondences",
    "decode",
    "frame_count",
    "gray_decode",
    "gray_encode",
    "n_bits",
    "patterns",
]


@dataclass
class AxisDecode:
    """Decoding of one axis.

    block: (H, W) int32 block index ``q = m >> lowest_bit`` per camera pixel, -1 where invalid.
    lowest_bit: ``L``, the lowest bit used (0: full resolution).
    reliable_fraction: (B,) for each bit ``k`` (index k), the fraction of lit pixels whose bits
        ``B-1 .. k`` are all reliable (measured on a quarter of the rows).
    """

    block: np.ndarray
    lowest_bit: int
    size: int
    reliable_fraction: np.ndarray

    def block_centre(self, q: np.ndarray) -> np.ndarray:
        """Centre (display px, 0-based) of the blocks ``q``: the mean of its pixel indices."""
        s = 1 << self.lowest_bit
        start = np.asarray(q, float) * s
        end = np.minimum(start + s, self.size) - 1
        return 0.5 * (start + end)


@dataclass
class GrayDecode:
    """Result of :func:`decode`.

    columns, rows: the two :class:`AxisDecode`.
    valid: (H, W) bool, both axes decoded, lit and inside the mask.
    contrast: (H, W) float32 white minus black (frame units).
    margin: (H, W) float32 the smallest ``|I_k - I~_k|`` over the bits used.
    bit_errors: (H, W) uint8 number of unreliable bits among those used (both axes).
    threshold: the reliability threshold ``tau`` used (frame units).
    lit: (H, W) bool, pixels with display contrast (white - black above threshold).
    """

    columns: AxisDecode
    rows: AxisDecode
    valid: np.ndarray
    contrast: np.ndarray
    margin: np.ndarray
    bit_errors: np.ndarray
    threshold: float
    lit: np.ndarray

    @property
    def n_valid(self) -> int:
        return int(self.valid.sum())


def _grey(frame: np.ndarray) -> np.ndarray:
    f = np.asarray(frame)
    return f.mean(axis=2).astype(np.float32) if f.ndim == 3 else f


def _margin(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if a.dtype.kind == "u":
        return np.maximum(a, b) - np.minimum(a, b)  # no overflow in unsigned types
    return np.abs(a.astype(np.float32) - b)


def decode(
    frames: Sequence[np.ndarray] | np.ndarray,
    width: int,
    height: int,
    *,
    mask: np.ndarray | None = None,
    threshold: float | None = None,
    min_threshold: float | None = None,
    lowest_bit: tuple[int, int] | None = None,
    min_reliable_fraction: float = 0.6,
) -> GrayDecode:
    """Decode a captured frame set (see the module doc) into display blocks per camera pixel.

    Parameters
    ----------
    frames : ``frame_count(width, height)`` camera images (H, W), grey (colour is averaged),
        uint8, uint16 or float on the 8-bit scale, in the frame-set order.
    width, height : the display resolution (pixels).
    mask : optional (H, W) bool: decode only there (e.g. the mirror annulus).
    threshold : ``tau``; default ``max(min_threshold, 0.15 x median MSB margin of lit pixels)``
        (the median taken over every 4th pixel).
    min_threshold : floor of ``tau``; default 5 grey levels (``5 * 257`` for uint16 frames).
    lowest_bit : ``(L_x, L_y)`` to force; default per axis the lowest bit whose
        ``reliable_fraction`` is at least ``min_reliable_fraction`` times that of the MSB.

    Returns
    -------
    GrayDecode
        Display blocks per camera pixel (columns, rows), validity, contrast, margin and
        bit-error maps. Raises :class:`InputError` for a frame set of the wrong length or size.
    """
    nx, ny = n_bits(width), n_bits(height)
    need = 2 + 2 * (nx + ny)
    if len(frames) != need:
        raise InputError(
            f"a {width}x{height} Gray-code scan has {need} frames, got {len(frames)}",
            advice="black, white, then each column and row bit (MSB first) followed by its inverse",
        )
    fr = [_grey(f) for f in frames]
    shape = fr[0].shape
    if any(f.shape != shape for f in fr):
        raise InputError("the Gray-code frames differ in size")
    unit = 257.0 if fr[0].dtype == np.uint16 else 1.0
    floor = 5.0 * unit if min_threshold is None else float(min_threshold)
    contrast = np.subtract(fr[1], fr[0], dtype=np.float32)
    region = np.ones(shape, bool) if mask is None else np.asarray(mask, bool)
    if threshold is None:
        sub = (slice(None, None, 2), slice(None, None, 2))  # every 4th pixel is plenty for a median
        msb = _margin(fr[2][sub], fr[3][sub])
        threshold = max(floor, 0.15 * _median(msb[region[sub] & (contrast[sub] > floor)]))
    tau = float(threshold)
    lit = region & (contrast >= tau)
    kind = fr[0].dtype
    # |I - I~| >= tau in the frames' own type (tau rounded up for integers)
    tau_cmp = kind.type(min(np.ceil(tau), np.iinfo(kind).max)) if kind.kind in "ui" else np.float32(tau)
    # Work on bands of rows small enough to stay in the CPU cache: every frame is then read from
    # memory once per pass, and the per-bit temporaries never leave the cache.
    band = max(1, (1 << 17) // max(shape[1], 1))
    bands = [slice(r, min(r + band, shape[0])) for r in range(0, shape[0], band)]
    valid = lit.copy()
    errors = np.zeros(shape, np.uint8)
    margin = np.full(shape, np.inf, np.float32)
    axes = []
    for ai, (size, nb, first) in enumerate(((width, nx, 2), (height, ny, 2 + 2 * nx))):
        pairs = [(fr[first + 2 * j], fr[first + 2 * j + 1]) for j in range(nb)]  # MSB first
        # The lowest usable bit, from the reliability on a quarter of the rows (8 consecutive
        # rows out of every 32, so that the sample sees every phase of the row stripes).
        lit_s = _sample_rows(lit)
        ok = lit_s.copy()
        frac = np.zeros(nb)  # frac[k]: bits B-1 .. k all reliable, as a fraction of lit pixels
        for j, (a, i_) in enumerate(pairs):
            ok &= _margin(_sample_rows(a), _sample_rows(i_)) >= tau_cmp
            frac[nb - 1 - j] = np.count_nonzero(ok) / max(int(np.count_nonzero(lit_s)), 1)
        if lowest_bit is not None:
            L = int(lowest_bit[ai])
            if not 0 <= L < nb:
                raise InputError(f"lowest_bit {L} is outside 0..{nb - 1} for a {size}-pixel axis")
        else:
            good = np.flatnonzero(frac >= min_reliable_fraction * max(frac[-1], 1e-12))
            L = int(good.min()) if good.size else nb - 1
        used = nb - L
        # One pass over the bits used: binary code, reliability, bit errors, smallest margin.
        code = np.zeros(shape, np.uint16 if size <= 1 << 16 else np.uint32)
        okf = np.ones(shape, bool)
        for rs in bands:
            c, ok, mg = code[rs], okf[rs], margin[rs]
            n_ok = np.zeros(c.shape, np.uint8)
            for a, i_ in pairs[:used]:
                a, i_ = a[rs], i_[rs]
                c <<= 1
                c |= a > i_  # the Gray code; converted to binary below
                m = _margin(a, i_)
                rel = m >= tau_cmp
                ok &= rel
                n_ok += rel
                np.minimum(mg, m, out=mg)
            errors[rs] += used - n_ok
            shift = 1
            while shift < used:  # Gray to binary: prefix XOR of the bits
                c ^= c >> shift
                shift *= 2
        q = code.astype(np.int32)
        valid &= okf & (q < -(-size >> L))  # the block starts on the display: q 2^L < size
        axes.append((q, L, size, frac))
    cols = AxisDecode(np.where(valid, axes[0][0], -1), axes[0][1], width, axes[0][3])
    rows = AxisDecode(np.where(valid, axes[1][0], -1), axes[1][1], height, axes[1][3])
    return GrayDecode(cols, rows, valid, contrast, margin, errors, tau, lit)


def _sample_rows(x: np.ndarray) -> np.ndarray:
    """A view of 8 consecutive rows out of every 32 of ``x`` (H, W) (all rows if H < 32)."""
    h = x.shape[0] - x.shape[0] % 32
    return x if h == 0 else x[:h].reshape(h // 32, 32, *x.shape[1:])[:, :8]


def _median(x: np.ndarray) -> float:
    """Median of a 1-D array (a histogram for 8- and 16-bit data: no sort)."""
    if x.size == 0:
        return 0.0
    if x.dtype.kind in "ui" and int(x.max()) < (1 << 16) and int(x.min()) >= 0:
        c = np.cumsum(np.bincount(x))
        return float(np.searchsorted(c, 0.5 * c[-1]))
    return float(np.median(x))


@dataclass
class Correspondences:
    """Display-camera correspondences.

    display_px: (N, 2) sub-pixel display coordinates (m, n), 0-based display pixels.
    image_px: (N, 2) camera pixel coordinates (u, v) of the group centroids.
    count: (N,) camera pixels per group.
    """

    display_px: np.ndarray
    image_px: np.ndarray
    count: np.ndarray

    def __len__(self) -> int:
        return len(self.count)


def correspondences(
    dec: GrayDecode,
    *,
    min_count_fraction: float = 0.6,
    max_spread_factor: float = 2.0,
    max_groups: int = 5000,
) -> Correspondences:
    """Group the valid camera pixels by their decoded display block (vectorised, bincount).

    Each group gives the centroid of its camera pixels and the block centre on the display.
    Groups with fewer than ``min_count_fraction`` x the median pixel count are dropped (blocks cut
    by the mask or the display edge would bias the centroid), and so are groups whose spread
    exceeds ``max_spread_factor`` x the median spread plus one pixel (a far pixel with a flipped
    high bit joined the group). At most ``max_groups`` groups are kept, evenly over the display.
    """
    w = dec.valid.shape[1]
    flat = np.flatnonzero(dec.valid)  # row-major camera pixel index
    if flat.size == 0:
        z = np.zeros((0, 2))
        return Correspondences(z, z.copy(), np.zeros(0, int))
    qc = dec.columns.block.ravel()[flat]
    qr = dec.rows.block.ravel()[flat]
    ncb = int(qc.max()) + 1
    key = qr.astype(np.int64) * ncb + qc
    codes = None
    if int(key.max()) + 1 > 4 * key.size + 1024:  # sparse codes: renumber them (a sort)
        codes, key = np.unique(key, return_inverse=True)
    cnt_all = np.bincount(key)
    uniq = np.flatnonzero(cnt_all)
    cand = uniq[cnt_all[uniq] >= min_count_fraction * _median(cnt_all[uniq])]
    # statistics only for up to twice the groups kept, spread evenly over the display (the key
    # order is row-major over the display blocks)
    if len(cand) > 2 * max_groups:
        cand = cand[np.linspace(0, len(cand) - 1, 2 * max_groups).round().astype(int)]
    lut = np.full(len(cnt_all), -1, np.int64)
    lut[cand] = np.arange(len(cand))
    g = lut[key]
    take = g >= 0
    g = g[take]
    vv, uu = np.divmod(flat[take], w)
    uf, vf = uu.astype(float), vv.astype(float)
    n = len(cand)
    cnt = np.bincount(g, minlength=n)
    cu = np.bincount(g, uf, minlength=n) / cnt
    cv = np.bincount(g, vf, minlength=n) / cnt
    var = (np.bincount(g, uf * uf, minlength=n) / cnt - cu**2) + (
        np.bincount(g, vf * vf, minlength=n) / cnt - cv**2
    )
    spread = np.sqrt(np.maximum(var, 0.0))
    keep = spread <= max_spread_factor * np.median(spread) + 1.0
    idx = np.flatnonzero(keep)
    if len(idx) > max_groups:
        idx = idx[np.linspace(0, len(idx) - 1, max_groups).round().astype(int)]
    q = cand[idx] if codes is None else codes[cand[idx]]
    disp = np.c_[dec.columns.block_centre(q % ncb), dec.rows.block_centre(q // ncb)]
    return Correspondences(disp, np.c_[cu[idx], cv[idx]], cnt[idx])
