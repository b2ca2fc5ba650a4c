"""A stereo / structured-light depth sensor model: clean rendered depth -> the depth a
RealSense- or Kinect-like camera would return.

Every effect is one field of ``DepthSensorParams`` (0 / None switches it off) and the
output is a pure function of (clean depth, rgb, K, params, seed):

- ``max_range`` / ``min_range``: beyond or nearer than these the sensor returns nothing.
- occlusion shadows: the second imager (or projector) sits ``baseline`` metres from the
  depth camera along image x (``baseline_side`` +1: to the right, as the RealSense D4xx
  right imager; -1: to the left). A pixel whose surface point that imager cannot see, because
  a nearer surface covers it on the epipolar line, is invalid. With the imager to the right the
  shadow falls on the *left* of a foreground object. The invalid band at the image border on
  the same side (points the second imager sees outside its image) follows from the same rule
  (``border_band``).
- flying pixels: at depth jumps above ``flying_jump`` a share ``flying_prob`` of the edge
  pixels take a depth between the near and the far side.
- holes on dark surfaces (luminance below ``dark_threshold``, probability ``dark_hole_prob``)
  and on specular highlights (luminance above ``shiny_threshold``), grown into blobs.
- random dropout: isolated pixels (``dropout``) and low-frequency blobs (``blob_holes``).
- noise: gaussian with sigma = ``noise_base + noise_z2 * z^2`` (stereo error grows with the
  square of the range), part of it spatially smooth (``noise_smooth``).
- quantisation to ``quantum`` metres (1 mm: the z16 format of RealSense / Kinect).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class DepthSensorParams:
    max_range: float | None = 4.0  # metres; None = unlimited
    min_range: float = 0.17  # metres (D435 minimum at 640 x 480 is ~0.17-0.28 m)
    baseline: float = 0.05  # metres between depth camera and second imager/projector; 0 = no shadows
    baseline_side: int = 1  # +1: second imager to the right (+x), shadows left of objects; -1: mirrored
    border_band: bool = True  # invalid band at the border where the second imager sees outside its image
    noise_base: float = 0.0005  # metres
    noise_z2: float = 0.002  # metres per m^2: sigma(z) = noise_base + noise_z2 * z^2
    noise_smooth: float = 0.5  # share of the noise variance that is spatially smooth
    quantum: float = 0.001  # metres; 0 = no quantisation
    flying_jump: float = 0.03  # metres: a 3x3 depth range above this is an edge
    flying_prob: float = 0.3
    dark_threshold: float = 0.12  # luminance in [0, 1]
    dark_hole_prob: float = 0.5
    shiny_threshold: float = 0.99
    shiny_hole_prob: float = 0.7
    dropout: float = 0.005  # share of isolated missing pixels
    blob_holes: float = 0.01  # share of the image lost to low-frequency blobs

    def to_json(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_json(d: dict) -> "DepthSensorParams":
        return DepthSensorParams(**d)


CLEAN = DepthSensorParams(
    max_range=None, min_range=0.0, baseline=0.0, border_band=False, noise_base=0.0, noise_z2=0.0, quantum=0.0,
    flying_prob=0.0, dark_hole_prob=0.0, shiny_hole_prob=0.0, dropout=0.0, blob_holes=0.0,
)


def sample_params(rng: np.random.Generator) -> DepthSensorParams:
    """A random sensor in the range of common RGB-D cameras (RealSense D4xx, Kinect, Primesense)."""
    u = rng.uniform
    return DepthSensorParams(
        max_range=float(u(1.5, 6.0)) if rng.random() < 0.9 else None,
        min_range=float(u(0.1, 0.3)),
        baseline=float(u(0.03, 0.09)),
        baseline_side=int(1 if rng.random() < 0.75 else -1),
        border_band=bool(rng.random() < 0.7),
        noise_base=float(u(0.0, 0.001)),
        noise_z2=float(u(0.0005, 0.005)),
        noise_smooth=float(u(0.2, 0.8)),
        quantum=0.001,
        flying_jump=0.03,
        flying_prob=float(u(0.0, 0.6)),
        dark_threshold=float(u(0.03, 0.12)),
        dark_hole_prob=float(u(0.0, 0.6)),
        shiny_threshold=float(u(0.985, 0.999)),  # specular highlights only, not white paint
        shiny_hole_prob=float(u(0.0, 0.4)),
        dropout=float(u(0.0, 0.02)),
        blob_holes=float(u(0.0, 0.03)),
    )


# --------------------------------------------------------------------------- effects
def stereo_shadow(depth: np.ndarray, fx: float, baseline: float, side: int = 1, border: bool = True) -> np.ndarray:
    """(H, W) True where the second imager, ``baseline`` m along ``side`` * x, cannot see the point.

    With the imager to the right (side +1) it sees pixel u of depth z at u' = u - fx b / z on
    the same row. Pixel p is hidden when some pixel q right of p lands at or left of it
    (u'_q <= u'_p: a nearer surface covers p's ray), found with a reverse running minimum
    along each row; with ``border`` also when u'_p falls outside the image. Side -1 is the
    mirror image.
    """
    if side < 0:
        return stereo_shadow(depth[:, ::-1], fx, baseline, 1, border)[:, ::-1]
    H, W = depth.shape
    valid = depth > 0
    if baseline <= 0:
        return np.zeros((H, W), bool)
    u = np.arange(W, dtype=np.float32)[None]
    up = u - np.float32(fx * baseline) / np.where(valid, depth, np.float32(1.0)).astype(np.float32)
    up[~valid] = np.inf  # missing pixels occlude nothing
    rev = np.minimum.accumulate(up[:, ::-1], axis=1)[:, ::-1]  # min over q >= p
    after = np.concatenate([rev[:, 1:], np.full((H, 1), np.inf, np.float32)], axis=1)  # min over q > p
    hidden = valid & (after <= up)
    if border:
        hidden |= valid & (up < -0.5)
    return hidden


def _smooth_field(rng: np.random.Generator, shape: tuple[int, int], cell: int) -> np.ndarray:
    """Unit-variance-ish smooth random field: coarse gaussian noise, bicubic upsampled."""
    H, W = shape
    gh, gw = max(2, H // cell + 2), max(2, W // cell + 2)
    g = rng.standard_normal((gh, gw), dtype=np.float32)
    f = cv2.resize(g, (W, H), interpolation=cv2.INTER_CUBIC)
    return f / max(1e-6, float(f.std()))


def _luminance(rgb: np.ndarray) -> np.ndarray:
    return (rgb.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)) / 255.0


def apply(depth: np.ndarray, rgb: np.ndarray | None, K: np.ndarray, params: DepthSensorParams, seed: int) -> np.ndarray:
    """Sensor depth (float32 metres, 0 = missing) from a clean planar depth image."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xD3]))
    p = params
    z = np.asarray(depth, np.float32).copy()
    H, W = z.shape
    valid = z > 0
    invalid = ~valid
    # Geometry first (on the clean surface), then the sensor's own noise.
    invalid |= stereo_shadow(z, float(K[0, 0]), p.baseline, p.baseline_side, p.border_band)
    if p.flying_prob > 0:
        zf = np.where(valid, z, 0).astype(np.float32)
        k = np.ones((3, 3), np.uint8)
        hi = cv2.dilate(zf, k)
        lo = cv2.erode(np.where(valid, z, np.float32(1e6)).astype(np.float32), k)
        edge = valid & (hi - lo > p.flying_jump) & (lo < 1e5)
        ys, xs = np.nonzero(edge)
        pick = rng.random(len(ys), dtype=np.float32) < p.flying_prob
        ys, xs = ys[pick], xs[pick]
        t = rng.random(len(ys), dtype=np.float32)
        z[ys, xs] = lo[ys, xs] + t * (hi[ys, xs] - lo[ys, xs])
    if rgb is not None and (p.dark_hole_prob > 0 or p.shiny_hole_prob > 0):
        lum = _luminance(rgb)
        blob = _smooth_field(rng, (H, W), 8)  # holes come in patches, not salt and pepper
        hole = ((lum < p.dark_threshold) & (blob < _gauss_quantile(p.dark_hole_prob)))
        hole |= ((lum > p.shiny_threshold) & (blob < _gauss_quantile(p.shiny_hole_prob)))
        invalid |= hole
    if p.blob_holes > 0:
        invalid |= _smooth_field(rng, (H, W), 24) > _gauss_quantile(1.0 - p.blob_holes)
    if p.dropout > 0:
        invalid |= rng.random((H, W), dtype=np.float32) < p.dropout
    if p.noise_base > 0 or p.noise_z2 > 0:
        sigma = np.float32(p.noise_base) + np.float32(p.noise_z2) * z * z
        a = np.float32(np.sqrt(np.clip(p.noise_smooth, 0, 1)))
        n = a * _smooth_field(rng, (H, W), 6) + np.float32(np.sqrt(1 - a * a)) * rng.standard_normal((H, W), dtype=np.float32)
        z = z + sigma * n
    if p.quantum > 0:
        z = np.round(z / np.float32(p.quantum)) * np.float32(p.quantum)
    if p.max_range is not None:
        invalid |= z > p.max_range
    invalid |= z < max(p.min_range, 1e-6)
    z[invalid] = 0.0
    return z.astype(np.float32)


def _gauss_quantile(q: float) -> float:
    """Standard normal quantile (so a threshold on a unit field keeps share ``q``)."""
    from scipy.special import ndtri

    q = float(np.clip(q, 1e-6, 1 - 1e-6))
    return float(ndtri(q))
