"""How far depth is out of register with colour: colour edges against depth discontinuities.

Both edge maps are band-passed and cross-correlated over a window of shifts; the peak, its
height above the rest of the surface (robust z) and its distinctness say whether there is a
match at all (hole-filled depth or edges in one direction only give none).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

# registration
REG_WIDTH = 640  # the estimate runs on a copy at most this wide
REG_RADIUS = 32  # search window, +- pixels at that width (5 % of the width)
REG_EDGE = (0.02, 0.05)  # relative depth jump over 2 px: soft depth-edge weight from 0 (lo) to 1 (hi)
REG_GAP = 24  # px: missing runs up to this long are filled with their far side (sensor shadows)
REG_BLUR = (1.5, 6.0)  # band-pass (difference of Gaussians) on both edge maps
REG_DISTINCT_PX = 5  # (one orientation of edges only, or a repeating texture, gives a ridge: no match)
# ------------------------------------------------------------------------------------ registration
def _fill_shadows(d: np.ndarray, gap: int) -> np.ndarray:
    """Missing runs along rows no longer than ``gap`` filled with the farther of their two ends.

    A stereo shadow lies between a near object and the far background; filling it with the
    background puts the depth discontinuity on the object's silhouette, where the colour edge is.
    """
    H, W = d.shape
    valid = d > 0
    cols = np.arange(W)[None, :]
    left = np.maximum.accumulate(np.where(valid, cols, -1), axis=1)
    right = np.minimum.accumulate(np.where(valid, cols, W)[:, ::-1], axis=1)[:, ::-1]
    rows = np.arange(H)[:, None]
    lv = np.where(left >= 0, d[rows, np.clip(left, 0, W - 1)], 0)
    rv = np.where(right < W, d[rows, np.clip(right, 0, W - 1)], 0)
    ok = ~valid & (lv > 0) & (rv > 0) & (right - left <= gap)
    return np.where(ok, np.maximum(lv, rv), d)



def relative_noise(depth: np.ndarray) -> float:
    """Robust pixel-to-pixel depth noise over depth (against the 5x5 mean, where the window is all valid)."""
    d = np.ascontiguousarray(depth, np.float32)
    full = cv2.erode((d > 0).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool)
    if full.sum() < 100:
        return 0.0
    r = ((d - cv2.blur(d, (5, 5)))[full] / d[full])[::7]
    return robust_sigma(r)


def edge_maps(rgb: np.ndarray, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(colour edges, depth discontinuities), both (H, W) float32 in [0, 1]."""
    g = cv2.GaussianBlur(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32), (0, 0), 1.0)
    G = cv2.magnitude(cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3))
    G = np.minimum(G / (np.percentile(G, 99) + 1e-6), 1.0)
    lo, hi = REG_EDGE
    noise = relative_noise(depth)
    if 6 * noise > lo:  # noisy depth: only jumps well above the noise are discontinuities
        lo, hi = 6 * noise, 6 * noise + (hi - lo)
    D = np.zeros(depth.shape, np.float32)
    for axis in (1, 0):
        a = _fill_shadows(depth if axis == 1 else depth.T, REG_GAP)
        b = np.zeros_like(a)
        b[:, :-2] = a[:, 2:]
        ok = (a > 0) & (b > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            j = np.abs(a - b) / np.minimum(a, b)
        e = np.where(ok, np.clip((j - lo) / (hi - lo), 0, 1), 0).astype(np.float32)
        e = np.roll(e, 1, axis=1)  # the jump between u and u+2 sits at u+1
        D = np.maximum(D, e if axis == 1 else e.T)
    return G, D


def edge_correlation(G: np.ndarray, D: np.ndarray, radius: int = REG_RADIUS) -> np.ndarray:
    """(2r+1, 2r+1) normalised correlation of the band-passed maps; entry [r+dy, r+dx] compares D moved by
    (-dx, -dy) with G, i.e. scores "depth displaced by (dx, dy) from the colour"."""
    s1, s2 = REG_BLUR
    Gb = cv2.GaussianBlur(G, (0, 0), s1) - cv2.GaussianBlur(G, (0, 0), s2)
    Db = cv2.GaussianBlur(D, (0, 0), s1) - cv2.GaussianBlur(D, (0, 0), s2)
    H, W = G.shape
    shape = (cv2.getOptimalDFTSize(H + radius), cv2.getOptimalDFTSize(W + radius))
    C = np.fft.irfft2(np.fft.rfft2(Db, shape) * np.conj(np.fft.rfft2(Gb, shape)), shape)
    C = np.roll(C, (radius, radius), axis=(0, 1))[: 2 * radius + 1, : 2 * radius + 1]
    return C / (float(np.linalg.norm(Gb)) * float(np.linalg.norm(Db)) + 1e-12)


def _subpixel(c_m: float, c_0: float, c_p: float) -> float:
    den = c_m - 2 * c_0 + c_p
    return 0.0 if den >= 0 else float(np.clip(0.5 * (c_m - c_p) / den, -0.5, 0.5))


def estimate_shift(rgb: np.ndarray, depth: np.ndarray) -> dict:
    """Where the depth discontinuities sit relative to the colour edges.

    Returns ``shift_px`` [dx, dy] (depth displaced right/down from the colour, full-resolution
    pixels), ``peak`` (normalised correlation at the best shift), ``z`` (its robust z-score over the
    search window), ``edge_share`` (share of pixels on a depth discontinuity) and ``scale``
    (full-resolution pixels per pixel of the estimate).
    """
    H, W = depth.shape
    k = max(1, math.ceil(W / REG_WIDTH))
    if k > 1:
        size = (W // k, H // k)
        rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
        depth = cv2.resize(depth, size, interpolation=cv2.INTER_NEAREST)
    G, D = edge_maps(rgb, depth)
    r = min(REG_RADIUS, min(G.shape) // 4)
    C = edge_correlation(G, D, r)
    i, j = np.unravel_index(int(np.argmax(C)), C.shape)
    peak = float(C[i, j])
    med = float(np.median(C))
    mad = 1.4826 * float(np.median(np.abs(C - med))) + 1e-12
    yy, xx = np.mgrid[-i:2 * r + 1 - i, -j:2 * r + 1 - j]
    away = C[np.hypot(yy, xx) > REG_DISTINCT_PX]
    distinct = (peak - float(away.max())) / (peak - med) if away.size and peak > med else 0.0
    fy = _subpixel(C[i - 1, j], C[i, j], C[i + 1, j]) if 0 < i < 2 * r else 0.0
    fx = _subpixel(C[i, j - 1], C[i, j], C[i, j + 1]) if 0 < j < 2 * r else 0.0
    return {"shift_px": [(j - r + fx) * k, (i - r + fy) * k], "peak": peak, "z": (peak - med) / mad,
            "distinct": distinct, "edge_share": float((D > 0.5).mean()), "scale": k, "radius_px": r * k,
            "on_window_edge": bool(i in (0, 2 * r) or j in (0, 2 * r))}

# ------------------------------------------------------------------------------------ noise
def robust_sigma(x: np.ndarray) -> float:
    med = np.median(x)
    return 1.4826 * float(np.median(np.abs(x - med)))

