"""Training targets from ground-truth grasps, and the KGN losses.

Pipeline (vectorised over grasps):
ground-truth poses (camera frame) -> ``flip_left_right`` (left finger image-left)
-> project centers and the keypoints of all three types with the network-input
intrinsics, divided by the output stride -> orientation class from p1->p2
-> keep grasps whose center falls in the output grid and whose keypoints are in front
of the camera -> one grasp per (pixel, class) -> gaussian peaks on the class heatmap
(CenterNet radius from the keypoints' box), subpixel ``reg``, keypoint offsets
relative to the integer center (output pixels), widths, and (given the depth image) the
grasp center's depth behind the observed surface ``dz`` with its own mask (no valid depth
there, no dz loss); ``ind``/``cls``/``mask`` for the L1 losses at ground-truth centers.

Coordinates: OpenCV pixel-index convention everywhere (a pixel's center is an integer).
Output pixel (x, y) stands for network-input pixel (4x, 4y).
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from kgn_viz.conventions import project_points, transform_points
from kgn_viz.keypoints import KEYPOINT_TYPES, NUM_CLASSES, flip_left_right, keypoints_3d, orientation_class
from kgn_viz.conventions import WINDOW_INPUT_PX, surface_depth

MAX_GRASPS = 384  # padded target rows per image (a multi-object training view has ~300)
LOSS_WEIGHTS = {"hm": 1.0, "reg": 1.0, "kpt": 1.0, "w": 10.0, "dz": 10.0}  # paper (+ dz, metres like w)


def gaussian_radius(h: np.ndarray, w: np.ndarray, min_overlap: float = 0.7) -> np.ndarray:
    """CenterNet's radius for a box of size (h, w), vectorised."""
    a1, b1 = 1.0, h + w
    c1 = w * h * (1 - min_overlap) / (1 + min_overlap)
    r1 = (b1 + np.sqrt(b1**2 - 4 * a1 * c1)) / 2
    a2, b2 = 4.0, 2 * (h + w)
    c2 = (1 - min_overlap) * w * h
    r2 = (b2 + np.sqrt(b2**2 - 4 * a2 * c2)) / 2
    a3, b3 = 4 * min_overlap, -2 * min_overlap * (h + w)
    c3 = (min_overlap - 1) * w * h
    r3 = (b3 + np.sqrt(b3**2 - 4 * a3 * c3)) / 2
    return np.minimum(np.minimum(r1, r2), r3)


def draw_gaussians(hm: np.ndarray, cls: np.ndarray, cx: np.ndarray, cy: np.ndarray, radius: np.ndarray) -> None:
    """Max-splat gaussians (sigma = (2r+1)/6, CenterNet) into hm (M, h, w) in place."""
    if len(cls) == 0:
        return
    M, H, W = hm.shape
    R = int(radius.max())
    d = np.arange(-R, R + 1)
    dy, dx = np.meshgrid(d, d, indexing="ij")  # (S, S)
    sigma = (2 * radius + 1) / 6.0
    g = np.exp(-(dx[None] ** 2 + dy[None] ** 2) / (2 * sigma[:, None, None] ** 2))
    inside = (np.abs(dx)[None] <= radius[:, None, None]) & (np.abs(dy)[None] <= radius[:, None, None])
    X = cx[:, None, None] + dx[None]
    Y = cy[:, None, None] + dy[None]
    ok = inside & (X >= 0) & (X < W) & (Y >= 0) & (Y < H) & (g > np.finfo(np.float32).eps)
    n = np.broadcast_to(cls[:, None, None], ok.shape)
    flat = (n[ok] * H + Y[ok]) * W + X[ok]
    np.maximum.at(hm.reshape(-1), flat, g[ok].astype(hm.dtype))


def encode_targets(
    poses: np.ndarray,
    widths: np.ndarray,
    K: np.ndarray,
    out_size: tuple[int, int],
    stride: int = 4,
    max_grasps: int = MAX_GRASPS,
    rng: np.random.Generator | None = None,
    depth: np.ndarray | None = None,
    depth_radius: int = WINDOW_INPUT_PX,
) -> dict[str, np.ndarray]:
    """Targets for one image.

    poses (N,4,4) camera frame, widths (N,), K the intrinsics of the image the network
    sees (network-input pixels), out_size (w, h) of the output grid. ``rng`` shuffles which
    grasp survives at a (pixel, class) collision and which rows are kept beyond
    ``max_grasps``; without it the first one wins. ``depth`` (the image K belongs to, metres)
    gives the ``dz`` targets, read with a window of ``depth_radius`` pixels as decoding does.

    Returns hm (M,h,w) float32, ind (G,) int64 flat y*w+x, cls (G,), mask (G,) float32,
    reg (G,2), kpt (G,T,8) offsets for KEYPOINT_TYPES order, wid (G,), dz (G,) and dz_mask
    (G,) (zero without depth), and ``count``.
    """
    ow, oh = out_size
    G = max_grasps
    T = len(KEYPOINT_TYPES)
    out = {
        "hm": np.zeros((NUM_CLASSES, oh, ow), np.float32),
        "ind": np.zeros(G, np.int64),
        "cls": np.zeros(G, np.int64),
        "mask": np.zeros(G, np.float32),
        "reg": np.zeros((G, 2), np.float32),
        "kpt": np.zeros((G, T, 8), np.float32),
        "wid": np.zeros(G, np.float32),
        "dz": np.zeros(G, np.float32),
        "dz_mask": np.zeros(G, np.float32),
    }
    poses = np.asarray(poses, np.float64).reshape(-1, 4, 4)
    widths = np.asarray(widths, np.float64).reshape(-1)
    if len(poses) == 0:
        out["count"] = np.int64(0)
        return out
    poses = flip_left_right(poses, K)
    # one projection for the center and all 3 x 4 keypoints
    pts = np.concatenate([np.zeros((1, 3))] + [keypoints_3d(t) for t in KEYPOINT_TYPES], 0)  # (13, 3)
    cam = transform_points(poses, pts)  # (N, 13, 3)
    z = cam[..., 2]
    front = np.all(z > 1e-3, axis=1)
    # grasps behind the camera are dropped below (front); keep their division finite
    uv = project_points(np.concatenate([cam[..., :2], np.where(z > 1e-3, z, 1.0)[..., None]], -1), K) / stride
    c = uv[:, 0]
    kp = uv[:, 1:].reshape(-1, T, 4, 2)
    ci = np.floor(c).astype(np.int64)
    keep = front & (ci[:, 0] >= 0) & (ci[:, 0] < ow) & (ci[:, 1] >= 0) & (ci[:, 1] < oh)
    idx = np.nonzero(keep)[0]
    if rng is not None:
        idx = rng.permutation(idx)
    cls_all = orientation_class(kp[:, 0])
    key = (cls_all[idx] * oh + ci[idx, 1]) * ow + ci[idx, 0]
    _, first = np.unique(key, return_index=True)  # one grasp per (pixel, class)
    idx = idx[np.sort(first)][:G]
    n = len(idx)
    ci_k, c_k, kp_k = ci[idx], c[idx], kp[idx]
    cls = cls_all[idx]
    # heatmap radius from the box keypoints' extent (with the center), CenterNet style
    box = np.concatenate([kp_k[:, 0], c_k[:, None]], 1)
    ext = box.max(1) - box.min(1)
    radius = np.maximum(0, np.floor(gaussian_radius(np.ceil(ext[:, 1]), np.ceil(ext[:, 0])))).astype(np.int64)
    draw_gaussians(out["hm"], cls, ci_k[:, 0], ci_k[:, 1], radius)
    out["ind"][:n] = ci_k[:, 1] * ow + ci_k[:, 0]
    out["cls"][:n] = cls
    out["mask"][:n] = 1.0
    out["reg"][:n] = c_k - ci_k
    out["kpt"][:n] = (kp_k - ci_k[:, None, None, :]).reshape(n, T, 8)
    out["wid"][:n] = widths[idx]
    if depth is not None and n:
        D = surface_depth(depth, c_k * stride, depth_radius)
        out["dz"][:n] = np.where(D > 0, z[idx, 0] - D, 0.0)
        out["dz_mask"][:n] = (D > 0).astype(np.float32)
    out["count"] = np.int64(n)
    return out


def collate(samples: list[dict[str, np.ndarray]]) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(np.stack([s[k] for s in samples])) for k in samples[0]}


# ----------------------------------------------------------------------------- losses


def focal_loss(logits: torch.Tensor, gt: torch.Tensor, alpha: float = 2.0, beta: float = 4.0) -> torch.Tensor:
    """Penalty-reduced pixel-wise focal loss (CenterNet), normalised by the number of peaks."""
    pred = torch.sigmoid(logits.float()).clamp(1e-4, 1 - 1e-4)
    pos = gt.eq(1).float()
    neg = 1.0 - pos
    pos_loss = torch.log(pred) * (1 - pred) ** alpha * pos
    neg_loss = torch.log(1 - pred) * pred**alpha * (1 - gt) ** beta * neg
    num_pos = pos.sum()
    return -(pos_loss.sum() + neg_loss.sum()) / num_pos.clamp(min=1.0)


def _gather_pixels(x: torch.Tensor, ind: torch.Tensor) -> torch.Tensor:
    """x (B, C, h, w), ind (B, G) -> (B, G, C)."""
    B, C = x.shape[:2]
    x = x.reshape(B, C, -1)
    return x.gather(2, ind[:, None, :].expand(B, C, ind.shape[1])).permute(0, 2, 1)


def _gather_class(x: torch.Tensor, ind: torch.Tensor, cls: torch.Tensor, per: int) -> torch.Tensor:
    """x (B, M*per, h, w): channels of class cls at ind -> (B, G, per)."""
    g = _gather_pixels(x, ind)  # (B, G, M*per)
    B, G = ind.shape
    g = g.reshape(B, G, -1, per)
    return g.gather(2, cls[:, :, None, None].expand(B, G, 1, per)).squeeze(2)


def _masked_l1(pred: torch.Tensor, gt: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    m = mask[..., None] if pred.dim() == 3 else mask
    m = m.expand_as(pred)
    return (torch.abs(pred - gt) * m).sum() / m.sum().clamp(min=1.0)


def kgn_loss(out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, dict[str, float]]:
    """Weighted sum of the four losses (weights 1, 1, 1, 10); kpt averages the three types."""
    ind, cls, mask = batch["ind"], batch["cls"], batch["mask"]
    l_hm = focal_loss(out["hm"], batch["hm"])
    l_reg = _masked_l1(_gather_pixels(out["reg"], ind), batch["reg"], mask)
    l_w = _masked_l1(_gather_class(out["w"], ind, cls, 1).squeeze(-1), batch["wid"], mask)
    l_kpt = 0.0
    for i, t in enumerate(KEYPOINT_TYPES):
        l_kpt = l_kpt + _masked_l1(_gather_class(out[f"kpt_{t}"], ind, cls, 8), batch["kpt"][:, :, i], mask)
    l_kpt = l_kpt / len(KEYPOINT_TYPES)
    w = LOSS_WEIGHTS
    total = w["hm"] * l_hm + w["reg"] * l_reg + w["kpt"] * l_kpt + w["w"] * l_w
    parts = [("hm", l_hm), ("reg", l_reg), ("kpt", l_kpt), ("w", l_w)]
    if "dz" in out and "dz" in batch:
        l_dz = _masked_l1(_gather_class(out["dz"], ind, cls, 1).squeeze(-1), batch["dz"], mask * batch["dz_mask"])
        total = total + w["dz"] * l_dz
        parts.append(("dz", l_dz))
    stats = {k: float(v.detach()) for k, v in [("loss", total)] + parts}
    return total, stats
