"""Rerun recordings of kgn-viz runs (.rrd): frames, heatmaps, keypoints, grasps, metrics.

One :class:`Recorder` owns one ``rerun.RecordingStream`` (never the global one), so the app,
the CLI commands and the tests can record side by side. The entity tree and the default
layout live in :mod:`kgn_viz.blueprint`.

    rec = Recorder("recordings/run.rrd", source="generator")      # or recorder_for(opt, src)
    rec.log_frame(frame, raw, frame_index=0)                       # slow path, once per frame
    rec.log_decode(frame, grasps, params, metrics, step=None)      # each decode change
    rec.close()                                                    # finalises the file footer

Depth is logged as float32 metres and RGB as a raw image, so :func:`kgn_viz.io.rrd.load_rrd`
rebuilds the frame exactly (K also travels as float64 next to the float32 Pinhole).
"""

from __future__ import annotations

import threading
import uuid
from dataclasses import asdict
from datetime import datetime
from pathlib import Path

import numpy as np
import pyarrow as pa
import rerun as rr
from rerun.components.annotation_context import AnnotationContextBatch

from kgn_viz import blueprint as bp
from kgn_viz.keypoints import project_keypoints
from kgn_viz.recording.paths import default_rrd_path, resolve_rrd_option, slug
from kgn_viz.settings import REPO_ROOT, free_port
from kgn_viz.rates import tolerance_label
from kgn_viz.evaluate.reference import reference_grasps
from kgn_viz.style import (
    GT_COLOR, KEYPOINT_COLORS, KEYPOINT_EDGES, KEYPOINT_LABELS, PRED_SHAPE, REF_COLOR, grasp_colors, gt_colors,
    heatmap_rgba,
)
from kgn_viz.gripper import PANDA_MAX_WIDTH, light_gripper_lines
from kgn_viz.types import DecodeParams, Grasps, RawOutputs, RGBDFrame

EXAMPLE_DIR = REPO_ROOT / "recordings"  # the shipped example recording (a repository file)
APPLICATION_ID = "kgn-viz"

# Names of the exact (float64 / integer) side channels logged as AnyValues; io_rrd reads them.
ANY_K = "kgn_K"
ANY_GT_POSES = "kgn_gt_poses"
ANY_GT_WIDTHS = "kgn_gt_widths"
ANY_GT_OBJECT_IDS = "kgn_gt_object_ids"
ANY_GT_OBJECT_TYPES = "kgn_gt_object_types"
ANY_FRAME_NAME = "kgn_frame_name"

# Colours, keypoint shapes and the heatmap colouring are kgn_viz.style's (the app's too):
# predictions by match status (the app's "match" colours) when metrics exist, else by score
# (the app's default); ground truth by coverage.



def recorder_for(rrd_option: str | Path | None, source: str, serve_web: bool = False) -> "Recorder | None":
    """The Recorder a CLI command's ``--rrd PATH|off`` option asks for (None when off)."""
    path = resolve_rrd_option(rrd_option, source)
    if path is None:
        return None
    return Recorder(path, source=source, serve_web=serve_web)


# ----------------------------------------------------------------------------------- helpers
def _rgba_u32(c) -> int:
    a = c[3] if len(c) > 3 else 255
    return (int(c[0]) << 24) | (int(c[1]) << 16) | (int(c[2]) << 8) | int(a)


_CONTEXT_CACHE: dict[tuple, object] = {}


def _annotation_context(role: str, kpt_type: str, capacity: int, color):
    """AnnotationContext with one class per detection (ids 1..capacity).

    rerun joins keypoints of the same class id within an entity, so each detection needs its
    own class id for its shape to be drawn; built straight as Arrow (6 ms for 2048 classes,
    the Python dataclasses take ~0.3 ms per class) and cached.
    """
    key = (role, kpt_type, capacity, tuple(color))
    ctx = _CONTEXT_CACHE.get(key)
    if ctx is not None:
        return ctx

    kpa = [{"id": k, "label": KEYPOINT_LABELS[k], "color": _rgba_u32(KEYPOINT_COLORS[k])} for k in range(4)]
    con = [{"keypoint0": a, "keypoint1": b} for a, b in KEYPOINT_EDGES[kpt_type]]
    col = _rgba_u32(color)
    rows = [
        {
            "class_id": i,
            "class_description": {
                "info": {"id": i, "label": f"{role} {i - 1} ({kpt_type})", "color": col},
                "keypoint_annotations": kpa,
                "keypoint_connections": con,
            },
        }
        for i in range(1, capacity + 1)
    ]
    arr = pa.array([rows], type=AnnotationContextBatch._ARROW_DATATYPE)
    ctx = rr.AnnotationContext.from_fields(context=arr)
    if len(_CONTEXT_CACHE) > 32:
        _CONTEXT_CACHE.clear()
    _CONTEXT_CACHE[key] = ctx
    return ctx


def _capacity(n: int) -> int:
    """Round class capacity up to a power of two (>= 128) so the context is rarely re-sent."""
    return max(128, 1 << max(0, int(n) - 1).bit_length())


_GRIPPER_AFFINE: tuple[np.ndarray, np.ndarray] | None = None


def _gripper_affine() -> tuple[np.ndarray, np.ndarray] | None:
    """light_gripper_lines(w) == L0 + w * dL when the skeleton is affine in the width (it is:
    fingers at +-w/2), which lets a whole batch of widths be built in one numpy expression."""
    global _GRIPPER_AFFINE
    if _GRIPPER_AFFINE is None:
        L0 = light_gripper_lines(0.0)
        dL = (light_gripper_lines(PANDA_MAX_WIDTH) - L0) / PANDA_MAX_WIDTH
        ok = np.allclose(light_gripper_lines(0.031), L0 + 0.031 * dL, atol=1e-12)
        _GRIPPER_AFFINE = (L0, dL) if ok else (L0, None)
    return _GRIPPER_AFFINE


def gripper_segments(poses: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """(N*S, 2, 3) float32 light-gripper line segments of N camera-frame grasps."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 4, 4)
    widths = np.asarray(widths, dtype=np.float64).reshape(-1)
    if len(poses) == 0:
        return np.zeros((0, 2, 3), np.float32)
    L0, dL = _gripper_affine()
    w = np.clip(np.nan_to_num(widths, nan=0.0), 0.0, None)
    if dL is not None:
        seg = L0[None] + w[:, None, None, None] * dL[None]  # (N, S, 2, 3)
    else:  # not affine: fall back to one call per grasp

        seg = np.stack([light_gripper_lines(x) for x in w])
    out = np.einsum("nij,nspj->nspi", poses[:, :3, :3], seg) + poses[:, None, None, :3, 3]
    return out.reshape(-1, 2, 3).astype(np.float32)


def _fmt(v) -> str:
    if isinstance(v, float):
        return "nan" if not np.isfinite(v) else f"{v:.4g}"
    return str(v)


# ------------------------------------------------------------------------------------ Recorder
class _Streams:
    """Several RecordingStreams behind one: each call goes to all (the file, and the live
    stream while the web viewer is on)."""

    def __init__(self, *streams) -> None:
        self.streams = list(streams)

    def __getattr__(self, name):
        def call(*a, **kw):
            out = None
            for s in self.streams:
                out = getattr(s, name)(*a, **kw)
            return out
        return call


class Recorder:
    """Writes one kgn-viz session to ``path`` (an .rrd file) and optionally streams it live.

    ``path=None`` picks ``recordings/<YYYYmmdd-HHMMSS>_<source>.rrd``. RGB is lossless unless
    ``rgb_jpeg_quality`` is set; depth is always float32 metres. ``max_bytes`` caps the file:
    once it is reached the file is finalised and :attr:`capped` is set (later logs are
    dropped). :attr:`paused` drops logs without closing the file (the app's Record toggle).
    With ``serve_web=True`` (or :meth:`start_web`) the same data is also streamed over gRPC
    and shown by rerun's web viewer, both listening on ``web_host`` (127.0.0.1); :attr:`web_url`
    is the link to open, :meth:`stop_web` stops both. Thread-safe (viser calls back from
    worker threads).
    """

    def __init__(
        self,
        path: str | Path | None = None,
        source: str = "kgn-viz",
        serve_web: bool = False,
        *,
        blueprint: bool = True,
        web_port: int | None = None,
        grpc_port: int | None = None,
        heatmap_stack: bool = True,
        rgb_jpeg_quality: int | None = None,
        max_bytes: int | None = None,
        web_host: str = "127.0.0.1",
    ) -> None:
        self.source = str(source)
        self.max_bytes = max_bytes
        self.web_host = web_host
        self.paused = False
        self.capped = False
        self._logs_since_flush = 0
        self._web_port, self._grpc_port = web_port, grpc_port
        self._web = None  # (gRPC stream, WebViewer) while serving
        self.path = Path(path) if path is not None else default_rrd_path(self.source)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.heatmap_stack = heatmap_stack
        self.rgb_jpeg_quality = rgb_jpeg_quality  # None: lossless RGB; else JPEG (long sessions)
        self.recording_id = str(uuid.uuid4())
        self._file = self._stream(rr.FileSink(str(self.path)), blueprint)
        self.rec = _Streams(self._file)
        self.grpc_url: str | None = None
        self.web_url: str | None = None
        self._blueprint = blueprint
        self._raw: RawOutputs | None = None
        self._last_decode: tuple | None = None  # log_decode's arguments, replayed to a new live stream

        self._lock = threading.Lock()
        self._closed = False
        self._frame: RGBDFrame | None = None  # the last logged frame (identity, not equality)
        self._frame_index = -1
        self._step = -1  # last decode step used
        self._frame_decode_time = 0
        self._gt_kpt_type: str | None = None  # keypoint type the current GT keypoints were drawn in
        self._heat_peak: float | None = None  # the current frame's heatmap maximum
        self._ctx_sent: dict[str, tuple] = {}  # entity -> (kpt_type, capacity) last sent
        if serve_web:
            self.start_web()

    def _stream(self, sink, blueprint: bool):
        import rerun as rr

        rec = rr.RecordingStream(APPLICATION_ID, recording_id=self.recording_id)
        rec.set_sinks(sink)
        if blueprint:
            # Sent as data of its own so it lands in the .rrd file and on the live stream.
            rec.send_blueprint(bp.default_blueprint(), make_active=True, make_default=True)
        rec.send_recording_name(f"{self.source} {datetime.now():%Y-%m-%d %H:%M:%S}")
        return rec

    # -------------------------------------------------------------------- live web viewer
    def start_web(self) -> str:
        """Stream to a gRPC server and start rerun's web viewer, both on ``web_host``; the
        current frame and decode are replayed so the viewer opens on them. Returns the URL."""
        import rerun as rr

        from kgn_viz.recording.web import WebViewer

        with self._lock:
            if self._web is not None:
                return self.web_url
            sink = rr.GrpcServerSink(bind_ip=self.web_host, port=self._grpc_port or free_port(),
                                     server_memory_limit="256MiB")
            live = self._stream(sink, self._blueprint)
            viewer = WebViewer(sink.uri, host=self.web_host, port=self._web_port).start()
            self._web = (live, viewer)
            self.grpc_url, self.web_url = sink.uri, viewer.url
            if self._frame is not None and self._active():
                file_only, self.rec = self.rec, _Streams(live)
                try:  # the live stream only: the file already has them
                    sent, self._ctx_sent, gt_type = self._ctx_sent, {}, self._gt_kpt_type
                    fi, step, fdt, last = self._frame_index, self._step, self._frame_decode_time, self._last_decode
                    self._log_frame(self._frame, self._raw, fi)
                    if last is not None:
                        self._set_time(fi, step)
                        self._log_decode(*last)
                    self._frame_index, self._step, self._gt_kpt_type = fi, step, gt_type
                    self._frame_decode_time, self._last_decode = fdt, last
                    self._ctx_sent = {k: v for k, v in sent.items() if self._ctx_sent.get(k) == v}
                finally:
                    self.rec = file_only
            self.rec = _Streams(self._file, live)
            return self.web_url

    def stop_web(self) -> None:
        """Stop the live stream's gRPC server and the web viewer process (the file goes on)."""
        with self._lock:
            web, self._web = self._web, None
            self.rec = _Streams(self._file)
            self.grpc_url = self.web_url = None
        if web is not None:
            live, viewer = web
            viewer.stop()
            live.disconnect()

    @property
    def web_viewer(self):
        return None if self._web is None else self._web[1]

    def _active(self) -> bool:
        return not (self._closed or self.paused or self.capped)

    def _check_cap(self) -> None:
        """Finalise the file once it reaches ``max_bytes`` (it may overshoot by what one log adds)."""
        if self.max_bytes is None or self.capped:
            return
        try:
            size = self.path.stat().st_size
            self._logs_since_flush += 1
            # rerun writes in the background: near the cap (or every 16 logs) flush first so the
            # size on disk is the real one and the cap is not overshot by the buffered data.
            if size >= self.max_bytes // 2 or self._logs_since_flush >= 16:
                self._file.flush(timeout_sec=10.0)
                self._logs_since_flush = 0
                size = self.path.stat().st_size
        except OSError:
            return
        if size >= self.max_bytes:
            self.capped = True
            self._file.flush(timeout_sec=10.0)
            self._file.disconnect()
            self.rec = _Streams(*([] if self._web is None else [self._web[0]]))

    # -------------------------------------------------------------------- context / lifecycle
    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def frame_index(self) -> int:
        return self._frame_index

    @property
    def step(self) -> int:
        """The last decode step logged (-1 before the first)."""
        return self._step

    def flush(self) -> None:
        if not self._closed and not self.capped:
            self._file.flush(timeout_sec=10.0)

    def bytes_written(self) -> int:
        """Size of the .rrd file so far (flushes first)."""
        self.flush()
        return self.path.stat().st_size if self.path.exists() else 0

    def close(self) -> None:
        """Flush and finalise the file (writes the footer); stops the live stream and viewer."""
        self.stop_web()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if self.capped:
                return  # finalised when the cap was reached
            try:
                self._file.flush(timeout_sec=10.0)
            finally:
                self._file.disconnect()

    def log_note(self, text: str) -> None:
        """A static markdown note about the session (what produced it, how to read it)."""
        with self._lock:
            if self._active():
                self.rec.log(bp.NOTES, rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN), static=True)
                self._check_cap()

    def log_trial(self, result, desc, label: str = "") -> None:
        """A pybullet trial (kgn_viz.trials.world.TrialResult in ``desc``'s scene) on the ``trial`` timeline."""
        from kgn_viz.recording.trial_timeline import log_trial

        with self._lock:
            if not self._closed:
                log_trial(self.rec, result, desc, label)

    def _set_time(self, frame_index: int, decode_step: int) -> None:
        self.rec.set_time(bp.FRAME_TIMELINE, sequence=int(frame_index))
        self.rec.set_time(bp.DECODE_TIMELINE, sequence=int(decode_step))

    # --------------------------------------------------------------------------------- frames
    def log_frame(self, frame: RGBDFrame, raw: RawOutputs | None = None, frame_index: int | None = None) -> None:
        """Log a new frame (camera, RGB, depth, GT grasps and, given ``raw``, the heatmaps).

        ``frame_index`` is the ``frame`` timeline value (default: previous + 1). The frame's data
        is stamped on the ``decode`` timeline at the next decode step so it shows there too.
        """
        with self._lock:
            if not self._active():
                return
            self._log_frame(frame, raw, frame_index)
            self._check_cap()

    def _log_frame(self, frame: RGBDFrame, raw: RawOutputs | None, frame_index: int | None) -> None:
        fi = self._frame_index + 1 if frame_index is None else int(frame_index)
        self._frame_index = fi
        self._frame = frame
        self._raw = raw
        self._last_decode = None
        self._frame_decode_time = self._step + 1
        self._gt_kpt_type = None
        self._set_time(fi, self._frame_decode_time)
        rec = self.rec
        W, H = frame.size
        T = frame.camera_pose
        # With a known camera pose (generator frames) world is the table frame, z up;
        # otherwise the camera frame itself is the world (OpenCV, y down).
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP if T is not None else rr.ViewCoordinates.RDF)
        T = np.eye(4) if T is None else T
        tf = rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3])
        rec.log(
            bp.CAMERA,
            tf,
            rr.Pinhole(image_from_camera=frame.K, resolution=[W, H], camera_xyz=rr.ViewCoordinates.RDF,
                       image_plane_distance=0.2),
            rr.AnyValues(**{ANY_K: frame.K.reshape(-1).astype(np.float64), ANY_FRAME_NAME: [str(frame.name)]}),
        )
        img = rr.Image(frame.rgb, color_model="RGB", draw_order=0.0)
        rec.log(bp.RGB, img if self.rgb_jpeg_quality is None else img.compress(jpeg_quality=int(self.rgb_jpeg_quality)))
        rec.log(bp.DEPTH, rr.DepthImage(frame.depth.astype(np.float32, copy=False), meter=1.0))
        rec.log(bp.GRASPS, tf)
        # A new frame: the previous frame's predictions no longer apply. Empty batches rather
        # than Clear, which would also wipe the keypoint entities' AnnotationContexts.
        no_points = np.zeros((0, 2), np.float32)
        for ent in (bp.KPTS_PRED, bp.CENTERS_PRED, bp.KPTS_GT):
            rec.log(ent, rr.Points2D(no_points))
        rec.log(bp.GRASPS_PRED, rr.LineStrips3D(np.zeros((0, 2, 3), np.float32)))
        gt = frame.gt
        if gt is not None and len(gt):
            rec.log(
                bp.GRASPS_GT,
                rr.LineStrips3D(gripper_segments(gt.poses, gt.widths), colors=GT_COLOR, radii=0.0008),
                rr.AnyValues(**{
                    ANY_GT_POSES: gt.poses.reshape(-1),
                    ANY_GT_WIDTHS: gt.widths,
                    ANY_GT_OBJECT_IDS: gt.object_ids,
                    ANY_GT_OBJECT_TYPES: list(gt.object_types) or [""],
                }),
            )
        else:
            rec.log(bp.GRASPS_GT, rr.Clear(recursive=False))
        ref = reference_grasps(frame)  # the KGN demo's own stored predictions
        if ref is not None and len(ref):
            rec.log(bp.GRASPS_REF, rr.LineStrips3D(gripper_segments(ref.poses, ref.widths), colors=REF_COLOR, radii=0.001))
        else:
            rec.log(bp.GRASPS_REF, rr.Clear(recursive=False))
        self._heat_peak = float(np.nanmax(raw.hm)) if raw is not None and np.size(raw.hm) else None
        if raw is not None:
            # Max over classes; colours span 0..peak so a weak network's structure shows (the
            # absolute scores are in the stack and the peak in the parameter text).
            peak = np.asarray(raw.hm, dtype=np.float32).max(axis=0)
            rec.log(bp.HEATMAP, rr.Image(heatmap_rgba(peak, (W, H), normalize=True, smooth=False), color_model="RGBA", draw_order=1.0))
            if self.heatmap_stack:
                # float16: hover precision of 1e-3 is plenty and halves the bytes.
                rec.log(bp.HEATMAP_STACK, rr.Tensor(np.asarray(raw.hm, dtype=np.float16),
                                                    dim_names=("class", "height", "width")))
        else:
            rec.log(bp.HEATMAP, rr.Clear(recursive=False))
            rec.log(bp.HEATMAP_STACK, rr.Clear(recursive=False))

    # -------------------------------------------------------------------------------- decodes
    def log_decode(
        self,
        frame: RGBDFrame,
        grasps: Grasps,
        params: DecodeParams,
        metrics=None,
        step: int | None = None,
        *,
        tolerance: tuple[float, float] | None = None,
    ) -> int:
        """Log one decode result: 2D keypoints, 3D grasps, metrics, counts, parameters.

        ``step`` is the ``decode`` timeline value (default: previous + 1); keep it increasing
        over the session. A frame not yet logged is logged first (without heatmaps).
        ``metrics`` is a :class:`kgn_viz.evaluate.metrics.Metrics` (or None); ``tolerance`` (d, theta)
        is only written into the parameter text. Returns the step used.
        """
        with self._lock:
            if not self._active():
                return self._step
            if self._frame is not frame:
                self._log_frame(frame, None, None)
            s = self._step + 1 if step is None else int(step)
            self._step = max(self._step, s)
            self._set_time(self._frame_index, s)
            self._log_decode(frame, grasps, params, metrics, tolerance)
            self._last_decode = (frame, grasps, params, metrics, tolerance)
            self._check_cap()
            return s

    def _send_context(self, entity: str, role: str, kpt_type: str, n: int, color) -> None:
        cap = _capacity(n)
        sent = self._ctx_sent.get(entity)
        if sent is not None and sent[0] == kpt_type and sent[1] >= n:
            return
        self.rec.log(entity, _annotation_context(role, kpt_type, cap, color))
        self._ctx_sent[entity] = (kpt_type, cap)

    def _log_keypoints(self, entity: str, role: str, kpts: np.ndarray, kpt_type: str, color) -> None:
        kpts = np.asarray(kpts, dtype=np.float32).reshape(-1, 4, 2)
        n = len(kpts)
        self._send_context(entity, role, kpt_type, n, color)
        self.rec.log(
            entity,
            rr.Points2D(
                kpts.reshape(-1, 2),
                class_ids=np.repeat(np.arange(1, n + 1, dtype=np.uint16), 4),
                keypoint_ids=np.tile(np.arange(4, dtype=np.uint16), n),
                radii=2.5,
                draw_order=3.0,
            ),
        )

    def _log_decode(self, frame: RGBDFrame, grasps: Grasps, params: DecodeParams, metrics, tolerance) -> None:
        rec = self.rec
        kpt_type = params.keypoint_type
        n = len(grasps)
        finite = np.isfinite(grasps.poses.reshape(n, -1)).all(axis=1) if n else np.zeros(0, bool)

        pm = getattr(metrics, "pred_matched", None)
        if pm is not None and len(pm) == n:
            pred_cols = grasp_colors("match", grasps.scores, grasps.classes, pm)
        else:
            pred_cols = grasp_colors("score", grasps.scores, grasps.classes, lo=params.threshold)

        self._log_keypoints(bp.KPTS_PRED, "pred", grasps.keypoints, kpt_type, PRED_SHAPE)
        rec.log(bp.CENTERS_PRED, rr.Points2D(np.asarray(grasps.centers, np.float32).reshape(-1, 2),
                                             colors=pred_cols, radii=3.0, draw_order=4.0))
        seg = gripper_segments(grasps.poses[finite], grasps.widths[finite])
        S = len(seg) // max(1, int(finite.sum())) if len(seg) else 0
        rec.log(bp.GRASPS_PRED, rr.LineStrips3D(seg, colors=np.repeat(pred_cols[finite], S, axis=0), radii=0.001))

        gt = frame.gt
        if gt is not None and len(gt):
            if self._gt_kpt_type != kpt_type:
                self._log_keypoints(bp.KPTS_GT, "gt", project_keypoints(gt.poses, frame.K, kpt_type),
                                    kpt_type, GT_COLOR)
                self._gt_kpt_type = kpt_type
            gm = getattr(metrics, "gt_matched", None)
            if gm is not None and len(gm) == len(gt):
                # Only the colours change with the decode: a partial update, not the strips.
                S = len(_gripper_affine()[0])
                cols = gt_colors(gm)
                rec.log(bp.GRASPS_GT, rr.LineStrips3D.from_fields(colors=np.repeat(cols, S, axis=0)))

        if tolerance is None and getattr(metrics, "d", 0.0):
            tolerance = (float(metrics.d), float(metrics.theta_deg))
        values: dict[str, float] = {}
        if metrics is not None:
            for name in ("gsr", "gcr", "osr"):
                v = float(getattr(metrics, name))
                values[name] = v
                rec.log(f"{bp.METRICS}/{name}", rr.Scalars(v))
        counts = {k: int(v) for k, v in (grasps.counts or {}).items()}
        counts.setdefault("shown", n)
        if gt is not None:
            counts["n_gt"] = len(gt)
        for k, v in counts.items():
            rec.log(f"{bp.COUNTS}/{slug(k)}", rr.Scalars(float(v)))
        rec.log(bp.PARAMS, rr.TextDocument(self._params_markdown(frame, params, values, counts, tolerance),
                                           media_type=rr.MediaType.MARKDOWN))

    def _params_markdown(self, frame, params, values, counts, tolerance) -> str:
        lines = [f"### {self.source}: frame {self._frame_index} `{frame.name}`, decode step {self._step}", "",
                 "| parameter | value |", "|---|---|"]
        lines += [f"| {k} | {_fmt(v)} |" for k, v in asdict(params).items()]
        if tolerance is not None:
            lines.append(f"| tolerance | {tolerance_label(*tolerance, 'text')} |")
        if self._heat_peak is not None:
            lines.append(f"| heatmap peak | {self._heat_peak:.3f} (overlay colours span 0..peak) |")
        if values:
            lines += ["", "| metric | value |", "|---|---|"] + [f"| {k.upper()} | {_fmt(v)} |" for k, v in values.items()]
        if counts:
            lines += ["", "| count | value |", "|---|---|"] + [f"| {k} | {v} |" for k, v in counts.items()]
        return "\n".join(lines) + "\n"


def save_rrd(frame: RGBDFrame, path: str | Path) -> Path:
    """Write one frame as a small recording that :func:`kgn_viz.io.rrd.load_rrd` reads back exactly."""
    with Recorder(path, source=frame.name) as rec:
        rec.log_frame(frame, None, frame_index=0)
    return Path(path)
