"""Our own RGB-D file format: one ``.npz`` per view.

Keys (ground truth and segmentation optional):
  rgb (H,W,3) uint8, depth (H,W) float32 metres (0 = missing), K (3,3) float64,
  gt_poses (N,4,4) camera frame, gt_widths (N,), gt_object_ids (N,), gt_object_types (M,) str,
  seg (H,W) int32, name () str, meta_json () str,
  ref_<key> arrays: frame.reference (e.g. the KGN demo's stored predictions), one per key.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from kgn_viz.types import FrameError, GroundTruth, RGBDFrame

REQUIRED_KEYS = ("rgb", "depth", "K")


def save_npz(frame: RGBDFrame, path: str | Path, compress: bool = True) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    d = {"rgb": frame.rgb, "depth": frame.depth.astype(np.float32), "K": frame.K, "name": np.array(frame.name)}
    if frame.gt is not None:
        d.update(
            gt_poses=frame.gt.poses,
            gt_widths=frame.gt.widths,
            gt_object_ids=frame.gt.object_ids,
            gt_object_types=np.array(frame.gt.object_types, dtype=str),
        )
    if frame.seg is not None:
        d["seg"] = frame.seg.astype(np.int32)
    if frame.meta:
        d["meta_json"] = np.array(json.dumps(frame.meta))
    for k, v in (frame.reference or {}).items():
        d[f"ref_{k}"] = np.asarray(v)
    _write_npz(path, d, compress)
    return path


# np.savez stamps every member with the current time; a fixed stamp makes the same frame the
# same bytes (datasets from any backend or worker count compare byte for byte).
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)


def _write_npz(path: Path, arrays: dict, compress: bool) -> None:
    """np.savez's layout (one ``<key>.npy`` member per array, zip64) with fixed timestamps."""
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(path, "w", compression=method, allowZip64=True) as zf:
        for key, val in arrays.items():
            info = zipfile.ZipInfo(f"{key}.npy", date_time=_ZIP_TIME)
            info.compress_type = method
            with zf.open(info, "w", force_zip64=True) as fid:
                np.lib.format.write_array(fid, np.asanyarray(val), allow_pickle=False)


def load_npz(path: str | Path) -> RGBDFrame:
    path = Path(path)
    if not zipfile.is_zipfile(path):  # np.load would try it as a pickle and say so
        raise FrameError(f"{path.name}: not a readable .npz file (a .npz is a zip archive of .npy arrays; "
                         "this file is not a zip archive)")
    try:
        z = np.load(path, allow_pickle=False)
    except Exception as e:  # zipfile/pickle errors -> one clear message
        raise FrameError(f"{path.name}: not a readable .npz file ({e})") from e
    try:
        with z:
            return _frame_from(z, path)
    except FrameError:
        raise
    except Exception as e:  # a corrupt member only fails when it is read (CRC, truncated data, pickled object)
        raise FrameError(f"{path.name}: corrupt .npz file ({type(e).__name__}: {e})") from e


def _frame_from(z, path: Path) -> RGBDFrame:
    missing = [k for k in REQUIRED_KEYS if k not in z.files]
    if missing:
        raise FrameError(f"{path.name}: missing key(s) {missing}; an RGB-D .npz needs {list(REQUIRED_KEYS)}")
    gt = None
    try:
        if "gt_poses" in z.files:
            for k in ("gt_widths", "gt_object_ids", "gt_object_types"):
                if k not in z.files:
                    raise FrameError(f"has gt_poses but is missing key {k!r}")
            gt = GroundTruth(z["gt_poses"], z["gt_widths"], z["gt_object_ids"], list(z["gt_object_types"]))
        return RGBDFrame(
            rgb=z["rgb"],
            depth=z["depth"],
            K=z["K"],
            gt=gt,
            seg=z["seg"] if "seg" in z.files else None,
            name=str(z["name"]) if "name" in z.files else path.stem,
            meta=json.loads(str(z["meta_json"])) if "meta_json" in z.files else {},
            reference={k[4:]: z[k] for k in z.files if k.startswith("ref_")} or None,
        )
    except FrameError as e:  # name the file in validation messages
        raise FrameError(f"{path.name}: {e}") from None
