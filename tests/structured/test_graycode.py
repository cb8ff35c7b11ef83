"""Gray-code patterns, decoding and correspondences (labtool.structured.graycode)."""

from __future__ import annotations

import numpy as np
import pytest

from labtool.errors import InputError
from labtool.structured import graycode as gc


def _camera_frames(patterns, col_of, row_of, rng, gain=0.7, offset=40.0, noise=2.0):
    """Camera frames where camera pixel (v, u) sees display pixel (row_of, col_of) (-1: nothing),
    intensity ``offset + gain P + N(0, noise^2)`` (spec §9.2), uint8."""
    seen = (col_of >= 0) & (row_of >= 0)
    out = []
    for p in patterns:
        img = np.full(col_of.shape, offset)
        img[seen] += gain * p[row_of[seen], col_of[seen]]
        out.append(np.clip(np.rint(img + rng.normal(0, noise, img.shape)), 0, 255).astype(np.uint8))
    return out


def test_bit_counts_and_frame_order():
    assert gc.n_bits(1366) == 11 and gc.n_bits(768) == 10
    assert gc.n_bits(1280) == 11 and gc.n_bits(1024) == 10
    assert gc.n_bits(1) == 1 and gc.n_bits(2) == 1 and gc.n_bits(3) == 2
    # black + white + 2 (11 + 10): the spec's 43 frames plus the white reference
    assert gc.frame_count(1366, 768) == 44 == gc.frame_count(1280, 1024)
    P = gc.patterns(20, 9)
    assert len(P) == gc.frame_count(20, 9) == 2 + 2 * (5 + 4)
    assert all(p.shape == (9, 20) and p.dtype == np.uint8 for p in P)
    assert (P[0] == 0).all() and (P[1] == 255).all()
    cols = np.arange(20)
    # frame 2 is the column MSB (bit 4), frame 3 its inverse; frame 2 + 2*5 is the row MSB
    assert np.array_equal(P[2][0] > 0, ((cols ^ (cols >> 1)) >> 4) & 1 == 1)
    assert np.array_equal(P[3], 255 - P[2])
    assert np.array_equal(P[10][0] > 0, ((cols ^ (cols >> 1)) & 1) == 1)  # column LSB
    rows = np.arange(9)
    assert np.array_equal(P[12][:, 0] > 0, ((rows ^ (rows >> 1)) >> 3) & 1 == 1)
    assert (P[12] == P[12][:, :1]).all()  # row patterns are constant along rows


def test_gray_round_trip_and_unit_distance():
    v = np.arange(1 << 16)
    g = gc.gray_encode(v)
    assert np.array_equal(gc.gray_decode(g), v)
    flips = g[1:] ^ g[:-1]
    assert np.all((flips & (flips - 1)) == 0) and np.all(flips > 0)  # one bit per step


@pytest.mark.parametrize("size", [(1366, 768), (1280, 1024)])
def test_decode_display_itself_exactly(size):
    """DM-6: the patterns seen pixel for pixel decode to every display pixel exactly."""
    W, H = size
    dec = gc.decode(gc.patterns(W, H), W, H)
    mm, nn = np.meshgrid(np.arange(W), np.arange(H))
    assert dec.columns.lowest_bit == 0 and dec.rows.lowest_bit == 0
    assert dec.valid.all()
    assert np.array_equal(dec.columns.block, mm) and np.array_equal(dec.rows.block, nn)
    assert (dec.bit_errors == 0).all()
    assert np.allclose(dec.contrast, 255)


def test_decode_noisy_camera_finer_than_display():
    """A camera seeing each display pixel with ~3x3 pixels: exact decode, centroids at the
    images of the display pixels."""
    rng = np.random.default_rng(1)
    W, H = 100, 60
    P = gc.patterns(W, H)
    vv, uu = np.mgrid[0:240, 0:330]
    # display coordinate of each camera pixel centre: an affine map, 3 camera px per display px
    x = (uu - 10.0) / 3.1 + 0.02 * (vv - 120) / 3.1
    y = (vv - 20.0) / 3.05
    col, row = np.rint(x).astype(int), np.rint(y).astype(int)
    ok = (col >= 0) & (col < W) & (row >= 0) & (row < H)
    col[~ok] = row[~ok] = -1
    frames = _camera_frames(P, col, row, rng)
    dec = gc.decode(frames, W, H)
    assert dec.columns.lowest_bit == 0 and dec.rows.lowest_bit == 0
    assert np.array_equal(dec.valid, ok)
    assert np.array_equal(dec.columns.block[ok], col[ok]) and np.array_equal(dec.rows.block[ok], row[ok])
    assert (np.abs(dec.contrast[~ok]) < 20).all() and (dec.contrast[ok] > 150).all()
    corr = gc.correspondences(dec)
    # the true camera position of display pixel (m, n): invert the affine map
    m, n = corr.display_px[:, 0], corr.display_px[:, 1]
    v_true = 20.0 + 3.05 * n
    u_true = 10.0 + 3.1 * m - 0.02 * (v_true - 120)
    err = np.hypot(corr.image_px[:, 0] - u_true, corr.image_px[:, 1] - v_true)
    assert len(corr) > 0.8 * W * H
    # ~3 camera pixels per display pixel: the centroid of 3-4 pixel centres per axis is
    # quantised (RMS ~0.3 px) but unbiased
    assert np.sqrt(np.mean(err**2)) < 0.45
    assert np.all(np.abs(np.mean(corr.image_px - np.c_[u_true, v_true], axis=0)) < 0.02)
    assert corr.count.min() >= 0.6 * np.median(corr.count)


def test_decode_camera_coarser_than_display_uses_blocks():
    """Pixel integration (a camera pixel sees 2.5 display pixels per side) wipes out the lowest
    bits; the decoder drops them and the block centroids are still sub-pixel correspondences."""
    rng = np.random.default_rng(2)
    W, H = 512, 256
    P = gc.patterns(W, H)
    k = 4  # supersampling of each camera pixel
    hv, hu = np.mgrid[0 : 100 * k, 0 : 200 * k]
    x = ((hu + 0.5) / k - 0.5) * 2.5 + 3.0
    y = ((hv + 0.5) / k - 0.5) * 2.5 + 2.0
    col, row = np.floor(x + 0.5).astype(int), np.floor(y + 0.5).astype(int)
    frames = []
    for p in P:
        hi = 40.0 + 0.7 * p[np.clip(row, 0, H - 1), np.clip(col, 0, W - 1)]
        lo = hi.reshape(100, k, 200, k).mean(axis=(1, 3))
        frames.append(np.clip(np.rint(lo + rng.normal(0, 1.0, lo.shape)), 0, 255).astype(np.uint8))
    dec = gc.decode(frames, W, H)
    assert dec.columns.lowest_bit >= 1 and dec.rows.lowest_bit >= 1
    frac = dec.columns.reliable_fraction
    assert frac[0] < 0.6 * frac[-1]  # the LSB is unusable
    assert dec.n_valid > 0.5 * dec.valid.size
    corr = gc.correspondences(dec)
    u_true = (corr.display_px[:, 0] - 3.0) / 2.5
    v_true = (corr.display_px[:, 1] - 2.0) / 2.5
    err = np.hypot(corr.image_px[:, 0] - u_true, corr.image_px[:, 1] - v_true)
    assert len(corr) > 300
    assert np.sqrt(np.mean(err**2)) < 0.35
    # forcing full resolution leaves almost nothing valid
    assert gc.decode(frames, W, H, lowest_bit=(0, 0)).n_valid < 0.5 * dec.n_valid


def test_mask_threshold_and_diagnostic_maps():
    rng = np.random.default_rng(3)
    W, H = 64, 32
    P = gc.patterns(W, H)
    vv, uu = np.mgrid[0:64, 0:128]
    col, row = uu // 2, vv // 2
    frames = _camera_frames(P, col, row, rng, gain=0.5, noise=1.0)
    mask = np.zeros((64, 128), bool)
    mask[10:50, 20:100] = True
    dec = gc.decode(frames, W, H, mask=mask)
    assert not dec.valid[~mask].any() and dec.valid[mask].all()
    assert dec.threshold == pytest.approx(max(5.0, 0.15 * np.median(dec.margin[mask])), rel=0.05)
    # a pixel whose column MSB pair is swapped (an "MSB flip") decodes to the wrong half ...
    frames[2][30, 50], frames[3][30, 50] = frames[3][30, 50], frames[2][30, 50]
    dec2 = gc.decode(frames, W, H, mask=mask)
    assert dec2.columns.block[30, 50] != 25
    # ... and joins a far group, which the spread test rejects
    corr = gc.correspondences(dec2)
    wrong = (dec2.columns.block[30, 50], dec2.rows.block[30, 50])
    assert not np.any(np.all(corr.display_px == wrong, axis=1))
    assert np.any(np.all(corr.display_px == (25, 15), axis=1))  # its own group stays
    # an unreliable bit shows in the bit-error map and invalidates the pixel
    frames[5][40, 60] = frames[4][40, 60]
    dec3 = gc.decode(frames, W, H, mask=mask, threshold=dec.threshold)
    assert dec3.bit_errors[40, 60] == 1 and not dec3.valid[40, 60]
    assert dec3.margin[40, 60] == 0


def test_decode_rejects_wrong_frame_count_and_sizes():
    P = gc.patterns(16, 8)
    with pytest.raises(InputError, match="16x8 Gray-code scan has 16 frames, got 15"):
        gc.decode(P[:-1], 16, 8)
    bad = [*P[:-1], np.zeros((4, 4), np.uint8)]
    with pytest.raises(InputError, match="differ in size"):
        gc.decode(bad, 16, 8)


def test_uint16_frames_and_colour_frames():
    W, H = 32, 16
    P = gc.patterns(W, H)
    P16 = [p.astype(np.uint16) * 257 for p in P]
    dec = gc.decode(P16, W, H)
    assert dec.valid.all() and dec.threshold >= 5 * 257
    Pc = [np.dstack([p, p, p]) for p in P]
    assert gc.decode(Pc, W, H).valid.all()
