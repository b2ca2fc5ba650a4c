"""Open a rerun recording (.rrd) as an :class:`RGBDFrame`, with rerun's own reader.

A recording qualifies when it holds an RGB ``Image`` (or a JPEG/PNG ``EncodedImage``), a
``DepthImage`` and a ``Pinhole`` -- such as the ones :class:`kgn_viz.recording.recorder.Recorder`
writes, but any tool's will do. When the file holds several frames the latest one on the
``frame`` timeline (or the first sequence timeline found, else log order) is taken; depth and
Pinhole are read at that time. Files written by kgn-viz also carry the exact float64 K and the
ground-truth grasps, which come back too.

A truncated, corrupt or unrelated file raises :class:`FrameError` naming what is missing.
"""

from __future__ import annotations

import io
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

from kgn_viz import blueprint as bp
from kgn_viz.limits import DEFAULT_LIMITS, Limits, check_pixels, image_header_size
from kgn_viz.types import FrameError, GroundTruth, RGBDFrame

# rerun.encodings.ChannelDatatype / ColorModel enum values (rerun 0.41).
_DTYPES = {6: np.uint8, 7: np.int8, 8: np.uint16, 9: np.int16, 10: np.uint32, 11: np.int32,
           12: np.uint64, 13: np.int64, 33: np.float16, 34: np.float32, 35: np.float64}
_CHANNELS = {1: 1, 2: 3, 3: 4, 4: 3, 5: 4}  # L, RGB, RGBA, BGR, BGRA
_COLOR_NAMES = {1: "L", 2: "RGB", 3: "RGBA", 4: "BGR", 5: "BGRA"}

_ROW_ID = "rerun.controls.RowId"
_COMPONENTS = (
    "Image:buffer", "Image:format", "EncodedImage:blob", "EncodedImage:media_type",
    "DepthImage:buffer", "DepthImage:format", "DepthImage:meter",
    "Pinhole:image_from_camera", "Pinhole:resolution", "Clear:is_recursive",
    "kgn_K", "kgn_frame_name", "kgn_gt_poses", "kgn_gt_widths", "kgn_gt_object_ids", "kgn_gt_object_types",
)
_NEG_INF = -(2**63)


@dataclass
class _Row:
    time: int  # value on the chosen timeline (static = -inf)
    order: bytes  # RowId, breaks ties in log order
    values: dict = field(default_factory=dict)  # component -> python/numpy value


def _cell(col, i):
    """One row of a list<...> component column: the list's elements as a pyarrow array."""
    v = col[i]
    if not v.is_valid:
        return None
    return v.values


def _read_store(path: Path) -> tuple[dict[str, list[tuple[dict, bytes, dict]]], set[str], bool]:
    """entity -> list of (times per timeline, row id, {component: arrow cell}); all timelines; whether the file
    lacks its footer (the reader warns: a file still being written, or one cut off between two messages)."""
    try:
        with warnings.catch_warnings(record=True) as caught:  # a file without a footer is read all the same
            warnings.simplefilter("always")
            reader = RrdReader(path)
            if not reader.recordings():
                raise FrameError(f"{path.name}: the .rrd file holds no recording "
                                 f"(only {len(reader.blueprints())} blueprint(s))")
            # Only the columns a frame is rebuilt from: a long session's heatmaps, keypoints and
            # scalars are never decoded.
            chunks = reader.stream().filter(components=list(_COMPONENTS)).to_chunks()
    except FrameError:
        raise
    except Exception as e:  # the reader's errors (truncated, not an rrd) -> one clear message
        raise FrameError(f"{path.name}: not a readable rerun recording, the file may be truncated or corrupt "
                         f"({type(e).__name__}: {e})") from None
    rows: dict[str, list] = {}
    timelines: set[str] = set()
    for ch in chunks:
        rb = ch.to_record_batch()
        names = rb.schema.names
        tl = [n for n in ch.timeline_names if n in names]
        timelines.update(tl)
        comps = [n for n in names if n != _ROW_ID and n not in ch.timeline_names]
        rid = rb.column(_ROW_ID) if _ROW_ID in names else None
        tcols = {n: rb.column(n).cast(pa.int64()).to_numpy(zero_copy_only=False) for n in tl}
        ccols = {n: rb.column(n) for n in comps}
        ent = rows.setdefault(ch.entity_path.lstrip("/"), [])
        for i in range(rb.num_rows):
            times = {n: int(c[i]) for n, c in tcols.items()}  # sequence numbers / ns timestamps
            vals = {n: _cell(c, i) for n, c in ccols.items()}
            vals = {n: v for n, v in vals.items() if v is not None}
            if vals:
                ent.append((times, rid[i].as_py() if rid is not None else b"", vals))
    return rows, timelines, any("footer" in str(w.message) for w in caught)


def _pick_timeline(timelines: set[str]) -> str | None:
    if bp.FRAME_TIMELINE in timelines:
        return bp.FRAME_TIMELINE
    for t in sorted(timelines):
        if t not in ("log_time", "log_tick"):
            return t
    return "log_time" if "log_time" in timelines else None


def _as_rows(raw_rows, timeline: str | None) -> list[_Row]:
    out = []
    for times, rid, vals in raw_rows:
        if times and timeline is not None and timeline not in times:
            continue  # temporal on other timelines only: not visible on ours
        out.append(_Row(_NEG_INF if not times else int(times[timeline]), rid, vals))
    out.sort(key=lambda r: (r.time, r.order))
    return out


def _latest(rows: list[_Row], component: str, at: int | None):
    """Latest row holding ``component`` at or before time ``at`` (None = anywhere), honouring Clear."""
    best = None
    for r in rows:
        if at is not None and r.time > at:
            break
        if "Clear:is_recursive" in r.values:
            best = None
        if component in r.values:
            best = r
    return best


def _find(rows_by_entity: dict[str, list[_Row]], component: str, prefer: str, at: int | None):
    """(entity, row) of the latest ``component``, on ``prefer`` when it has one, else anywhere."""
    if prefer in rows_by_entity:
        r = _latest(rows_by_entity[prefer], component, at)
        if r is not None:
            return prefer, r
    best = None
    for ent, rows in sorted(rows_by_entity.items()):
        r = _latest(rows, component, at)
        if r is not None and (best is None or (r.time, r.order) > (best[1].time, best[1].order)):
            best = (ent, r)
    return best


def _decode_image(buf, fmt: dict, what: str, name: str, lim: Limits) -> np.ndarray:
    if fmt.get("pixel_format") is not None:
        raise FrameError(f"{name}: the {what} uses a chroma-subsampled pixel format "
                         f"({fmt['pixel_format']}); log it as RGB or L")
    W, H = int(fmt["width"]), int(fmt["height"])
    check_pixels(W, H, f"{name} ({what})", lim)
    dt = _DTYPES.get(fmt.get("channel_datatype") if fmt.get("channel_datatype") is not None else 6)
    if dt is None:
        raise FrameError(f"{name}: the {what} has an unknown channel datatype {fmt.get('channel_datatype')}")
    ch = _CHANNELS.get(fmt.get("color_model"), 1) if fmt.get("color_model") is not None else 1
    data = np.frombuffer(memoryview(buf.to_numpy(zero_copy_only=False)), dtype=np.uint8)
    need = W * H * ch * np.dtype(dt).itemsize
    if data.size != need:
        raise FrameError(f"{name}: the {what} buffer has {data.size} bytes, expected {need} for {W}x{H}x{ch} {np.dtype(dt).name}")
    arr = data.view(dt).reshape(H, W, ch) if ch > 1 else data.view(dt).reshape(H, W)
    return arr.copy()


def _rgb_from(ent: str, row: _Row, name: str, lim: Limits) -> np.ndarray:
    if "Image:buffer" in row.values:
        fmt = row.values["Image:format"][0].as_py()
        img = _decode_image(row.values["Image:buffer"][0].values, fmt, f"image '{ent}'", name, lim)
        model = _COLOR_NAMES.get(fmt.get("color_model"), "L")
        if img.dtype != np.uint8:
            raise FrameError(f"{name}: the image '{ent}' is {img.dtype}; an RGB image must be uint8")
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        elif model in ("BGR", "BGRA"):
            img = img[..., 2::-1]
        return np.ascontiguousarray(img[..., :3])

    blob = np.frombuffer(memoryview(row.values["EncodedImage:blob"][0].values.to_numpy(zero_copy_only=False)), np.uint8)
    size = image_header_size(io.BytesIO(blob.tobytes()))  # the pixel limit before decoding
    if size is not None:
        check_pixels(size[0], size[1], f"{name} (encoded image '{ent}')", lim)
    bgr = cv2.imdecode(blob, cv2.IMREAD_COLOR)
    if bgr is None:
        raise FrameError(f"{name}: the encoded image '{ent}' could not be decoded")
    return np.ascontiguousarray(bgr[..., ::-1])


def _pinhole_K(row: _Row) -> np.ndarray:
    # rerun stores Mat3x3 column-major (the Python API takes row-major and transposes).
    return np.asarray(row.values["Pinhole:image_from_camera"][0].as_py(), dtype=np.float64).reshape(3, 3).T


def load_rrd(path: str | Path, frame_index: int | None = None, limits: Limits | None = None) -> RGBDFrame:
    """Rebuild the latest RGB-D frame of a recording (RGB Image + DepthImage + Pinhole).

    ``frame_index`` picks the frame at that value of the recording's timeline (``frame`` for
    ours) instead of the latest; the image logged at or before it is taken.
    """
    path = Path(path)
    name = path.name
    lim = DEFAULT_LIMITS if limits is None else limits
    if not path.is_file():
        raise FrameError(f"{name}: no such file")
    raw, timelines, footerless = _read_store(path)
    timeline = _pick_timeline(timelines)
    rows = {ent: _as_rows(r, timeline) for ent, r in raw.items()}

    def missing(what: str) -> FrameError:
        return FrameError(
            f"{name}: the recording has no {what}; an RGB-D .rrd needs an RGB Image, a DepthImage "
            f"and a Pinhole (entities with image or camera data: "
            f"{', '.join(sorted(e for e in rows if e and not e.startswith('__'))) or 'none'})"
            + ("; the file has no footer: it may be truncated, or still being written" if footerless else "")
        )

    images = {e: r for e, r in rows.items() if e != bp.HEATMAP}  # never our heatmap overlay
    if frame_index is not None and timeline in (None, "log_time"):
        raise FrameError(f"{name}: frame_index={frame_index} given, but the recording has no sequence timeline")
    pick = None if frame_index is None else int(frame_index)
    img = _find(images, "Image:buffer", bp.RGB, pick)
    enc = _find(images, "EncodedImage:blob", bp.RGB, pick)
    cand = [c for c in (img, enc) if c is not None]
    if not cand:
        raise missing("RGB Image" if pick is None else f"RGB Image at {timeline} <= {pick}")
    img_ent, img_row = max(cand, key=lambda c: (c[0] == bp.RGB, c[1].time, c[1].order))
    # Depth and Pinhole are read at the image's time; on wall-clock time only (no sequence
    # timeline) every log has its own stamp, so the latest one anywhere is taken instead.
    at = img_row.time if timeline not in (None, "log_time") else None
    rgb = _rgb_from(img_ent, img_row, name, lim)

    dep = _find(rows, "DepthImage:buffer", bp.DEPTH, at) or _find(rows, "DepthImage:buffer", bp.DEPTH, None)
    if dep is None:
        raise missing("DepthImage")
    dep_ent, dep_row = dep
    fmt = dep_row.values["DepthImage:format"][0].as_py()
    depth = _decode_image(dep_row.values["DepthImage:buffer"][0].values, fmt, f"depth image '{dep_ent}'", name, lim)
    if depth.ndim != 2:
        raise FrameError(f"{name}: the depth image '{dep_ent}' has {depth.shape[2]} channels, expected 1")
    meter = 1.0
    if "DepthImage:meter" in dep_row.values:
        meter = float(dep_row.values["DepthImage:meter"][0].as_py())
    if depth.dtype == np.float32 and meter == 1.0:
        depth_m = depth  # lossless: exactly the float32 metres that were logged
    else:
        depth_m = (depth.astype(np.float64) / meter).astype(np.float32)
    # NaN / infinite depth is refused by RGBDFrame, as in every other format (0 = missing).

    # The Pinhole governing the image: its closest ancestor that has one, else any.
    parts = img_ent.split("/")
    pin = None
    for k in range(len(parts), 0, -1):
        anc = "/".join(parts[:k])
        if anc in rows:
            r = _latest(rows[anc], "Pinhole:image_from_camera", at)
            if r is not None:
                pin = (anc, r)
                break
    if pin is None:
        pin = _find(rows, "Pinhole:image_from_camera", bp.CAMERA, at) or _find(
            rows, "Pinhole:image_from_camera", bp.CAMERA, None)
    if pin is None:
        raise missing("Pinhole (camera intrinsics)")
    pin_ent, pin_row = pin
    K = _pinhole_K(pin_row)
    exact = _latest(rows[pin_ent], "kgn_K", at)
    if exact is not None:
        Kx = exact.values["kgn_K"].to_numpy(zero_copy_only=False).astype(np.float64).reshape(3, 3)
        if np.allclose(Kx, K, rtol=1e-5, atol=1e-4):  # the float64 twin of this very Pinhole
            K = Kx
    if "Pinhole:resolution" in pin_row.values:
        res = pin_row.values["Pinhole:resolution"][0].as_py()
        if (int(round(res[0])), int(round(res[1]))) != (rgb.shape[1], rgb.shape[0]):
            raise FrameError(f"{name}: the Pinhole resolution {res[0]:g}x{res[1]:g} differs from the "
                             f"image {rgb.shape[1]}x{rgb.shape[0]}")
    if depth_m.shape != rgb.shape[:2]:
        raise FrameError(f"{name}: the image '{img_ent}' is {rgb.shape[1]}x{rgb.shape[0]} but the depth "
                         f"image '{dep_ent}' is {depth_m.shape[1]}x{depth_m.shape[0]}")

    gt = None
    g = _latest(rows.get(bp.GRASPS_GT, []), "kgn_gt_poses", at)
    if g is not None:
        v = g.values
        try:
            gt = GroundTruth(
                v["kgn_gt_poses"].to_numpy(zero_copy_only=False).reshape(-1, 4, 4),
                v["kgn_gt_widths"].to_numpy(zero_copy_only=False),
                v["kgn_gt_object_ids"].to_numpy(zero_copy_only=False),
                [s for s in v["kgn_gt_object_types"].to_pylist()],
            )
        except (KeyError, ValueError) as e:
            raise FrameError(f"{name}: the ground truth stored in '{bp.GRASPS_GT}' is incomplete ({e})") from None
    frame_name = path.stem
    fn = _latest(rows[pin_ent], "kgn_frame_name", at)
    if fn is not None:
        frame_name = str(fn.values["kgn_frame_name"][0].as_py())
    meta = {"rrd_entities": {"rgb": img_ent, "depth": dep_ent, "pinhole": pin_ent}}
    if timeline is not None and at is not None and at != _NEG_INF:
        meta["rrd_time"] = {timeline: int(at)}
    try:
        return RGBDFrame(rgb=rgb, depth=depth_m, K=K, gt=gt, name=frame_name, meta=meta)
    except FrameError as e:  # name the file in validation messages
        raise FrameError(f"{name}: {e}") from None
