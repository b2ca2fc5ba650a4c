"""The writers behind ``frames.save_frame``: the PNG trio (or a manifest) and the KGN demo layout."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np

from kgn_viz.types import FrameError, RGBDFrame

# ----------------------------------------------------------------------------------- writers
def save_trio(frame: RGBDFrame, color: Path, depth_p: Path, json_p: Path, depth_scale: float,
               jpeg_quality: int, manifest: bool) -> None:
    if not (math.isfinite(depth_scale) and depth_scale > 0):
        raise FrameError(f"depth_scale must be a positive number of metres per unit, got {depth_scale}")
    units = np.rint(frame.depth.astype(np.float64) / depth_scale)
    if units.max() > np.iinfo(np.uint16).max:
        raise FrameError(
            f"{depth_p.name}: depth up to {frame.depth.max():.3f} m does not fit a 16-bit PNG at depth_scale "
            f"{depth_scale} (max {65535 * depth_scale:.3f} m); use a larger depth_scale"
        )
    color.parent.mkdir(parents=True, exist_ok=True)
    bgr = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if color.suffix.lower() in (".jpg", ".jpeg") else []
    if not cv2.imwrite(str(color), bgr, params):
        raise FrameError(f"{color.name}: OpenCV could not write the colour image")
    if not cv2.imwrite(str(depth_p), units.astype(np.uint16)):
        raise FrameError(f"{depth_p.name}: OpenCV could not write the depth image")
    K = frame.K
    spec = {"fx": float(K[0, 0]), "fy": float(K[1, 1]), "cx": float(K[0, 2]), "cy": float(K[1, 2]),
            "K": K.tolist(), "width": frame.size[0], "height": frame.size[1], "depth_scale": depth_scale}
    if manifest:
        spec = {"color": color.name, "depth": depth_p.name, **spec}
    json_p.write_text(json.dumps(spec, indent=2) + "\n")



def save_demo(frame: RGBDFrame, folder: Path, i: int) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    color = folder / f"color_img_{i}.png"
    if not cv2.imwrite(str(color), cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR)):
        raise FrameError(f"{color.name}: OpenCV could not write the colour image")
    np.save(folder / f"depth_raw_{i}.npy", frame.depth.astype(np.float64))
    arrays = {"intrinsic": frame.K.astype(np.float64)}
    for k, v in (frame.reference or {}).items():
        if k != "intrinsic":
            arrays[k] = np.asarray(v)
    np.savez(folder / f"poses_{i}.npz", **arrays)
    return color
