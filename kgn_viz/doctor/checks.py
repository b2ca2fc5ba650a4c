"""The seven input checks, one function each (fixed names), and the model range they compare against.

Each check takes the frame and a shared :class:`Context` (the depth and K the depth-dependent
checks should use, the fitted table plane, the model's ``TrainedRange``) and returns exactly
one :class:`~kgn_viz.doctor.findings.Finding`; its ``evidence["cause"]`` names the verdict in one
word (tests and the app key on it). Everything is vectorised numpy / OpenCV on the full frame
(the registration estimate on a copy of at most 640 px width); the seven together take well
under a second on 640 x 480. Thresholds are the module constants below; docs/doctor.md lists
the severity rules.
"""

from __future__ import annotations

import builtins
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from kgn_viz.decode.workspace import RANSAC_TOL, fit_table_plane
from kgn_viz.doctor.registration import estimate_shift, robust_sigma
from kgn_viz.types import TablePlane
from kgn_viz.doctor.findings import Finding
from kgn_viz.doctor.fixes import scale_K
from kgn_viz.network.depth_range import WORKING_RANGE
from kgn_viz.types import RGBDFrame

_irange = builtins.range  # this module's ``range`` is the check of that name

# depth_units: the median valid depth of a tabletop view, metres
PLAUSIBLE_MEDIAN = (0.2, 2.5)  # nothing to say
SUSPECT_MEDIAN = (0.05, 10.0)  # outside PLAUSIBLE but inside this: warning; outside this: error (wrong units)
NOMINAL_DISTANCE = 0.8  # metres; the power-of-ten rescale aims the median here
# intrinsics
RESOLUTION_FACTOR_TOL = 0.2  # principal point at factor x the image centre on both axes, |factor - 1| beyond this
PRINCIPAL_WARN, PRINCIPAL_ERROR = 0.10, 0.25  # principal point offset from the centre, fraction of the image side
FOV_WARN = (25.0, 120.0)  # horizontal field of view, degrees
FOV_ERROR = (10.0, 150.0)
ASPECT_WARN, ASPECT_ERROR = 0.03, 0.10  # |fx / fy - 1|; sensors stay within ~1 %
SKEW_WARN = 0.01  # |s| / fx
REG_MIN_Z, REG_MIN_PEAK = 6.0, 0.06  # a peak this far above the correlation surface (robust z) and this high is a match
REG_MIN_DISTINCT = 0.25  # ... and this far above any other shift more than 5 px away, relative to its z height
REG_WARN_PX, REG_ERROR_PX = 4.0, 8.0  # shift magnitude at 640 px width
REG_UNMATCHED_WARN, REG_UNMATCHED_ERROR = 0.015, 0.03  # depth-edge share: no match despite this many depth edges
# missing_depth
MISSING_WARN = 0.5  # share without depth inside the border bands
MISSING_TOTAL_WARN, MISSING_ERROR = 0.75, 0.9  # share of all pixels without depth
BAND_ROW_MISSING = 0.8  # a border row/column with this share missing belongs to the border band
CELL_MISSING = 0.2  # a 3x3 grid cell with this share missing counts as "holey"
CENTRE_WARN = 0.3  # missing share in the central cell (where the objects usually are)
OBJECT_WARN, OBJECT_ERROR = 0.2, 0.5  # share of segmented object pixels without depth
# range
APPARENT_SIZE = (0.5, 2.0)  # focal length at the network input over training's: objects' apparent size
RANGE_INSIDE_ERROR, RANGE_INSIDE_WARN = 0.1, 0.5  # share of valid depth inside the trained depth range
# table
TABLE_DISTANCE = (0.2, 2.0)  # metres, perpendicular camera-to-plane distance outside this: warning
TABLE_GRAZING_DEG = 80.0  # tilt beyond this: warning (the camera grazes the table)
UPSIDE_DOWN_NY = 0.3  # plane normal's camera-y above this: the table faces down in the image
# noise
NOISE_WARN_REL = 0.01  # pixel-to-pixel noise on the table over the table's distance
FLYING_WARN = 0.75  # share of depth-edge pixels that fly (lie between the two surfaces)
FLYING_JUMP = (0.02, 0.03)  # an edge: 3x3 depth spread above max(2 cm, 3 % of depth)


@dataclass(frozen=True)
class TrainedRange:
    """What a model was trained on, for the ``range`` check (defaults: the shipped ``compact`` model)."""

    name: str = "compact"
    image_size: tuple[int, int] = (640, 480)  # (W, H) of the training frames
    input_width: int = 320  # the network input width (frames are resized to it, aspect kept)
    pad_multiple: int = 16  # input padded to a multiple of this
    depth_range: tuple[float, float] | None = WORKING_RANGE  # metres; outside is missing for the network
    focal_px: float | None = 616.3  # training focal length at image_size (D435 at 640 x 480); None: unknown

    @classmethod
    def from_config(cls, config, image_size: tuple[int, int] = (640, 480), focal_px: float | None = 616.3):
        """From a ``kgn_viz.network.model.ModelConfig`` (read by attribute; no torch import here)."""
        dr = getattr(config, "depth_range", None)
        return cls(name=str(getattr(config, "name", "model")), image_size=tuple(image_size),
                   input_width=int(config.input_width), pad_multiple=int(getattr(config, "pad_multiple", 1)),
                   depth_range=None if dr is None else (float(dr[0]), float(dr[1])), focal_px=focal_px)

    def input_size(self, size: tuple[int, int]) -> tuple[int, int, int, int]:
        """(resized W, H, padded W, H) of the network input for a frame of ``size`` (as ``network.model``)."""
        W, H = size
        iw, ih = self.input_width, int(round(H * self.input_width / W))
        m = max(1, self.pad_multiple)
        return iw, ih, -(-iw // m) * m, -(-ih // m) * m


@dataclass
class Context:
    """What the depth-dependent checks share: depth and K to use, the table plane (fitted once), the model range.

    ``assumed`` lists the fixes already applied to ``depth`` / ``K`` (``run_doctor`` applies a
    depth-unit or intrinsics fix before the later checks, so one cause gives one error).
    """

    depth: np.ndarray
    K: np.ndarray
    trained: TrainedRange = field(default_factory=TrainedRange)
    assumed: dict = field(default_factory=dict)
    _plane: object = field(default=False, repr=False)
    _heights: object = field(default=None, repr=False)

    @classmethod
    def of(cls, frame: RGBDFrame, trained: TrainedRange | None = None) -> "Context":
        return cls(frame.depth, frame.K, trained or TrainedRange())

    @property
    def max_range(self) -> float:
        dr = self.trained.depth_range
        return max(1.5, dr[1]) if dr else 1.5

    @property
    def plane(self) -> TablePlane | None:
        if self._plane is False:
            self._plane = fit_table_plane(self.depth, self.K, max_range=self.max_range)
        return self._plane

    def heights(self) -> np.ndarray:
        """Signed height of every pixel's point above the plane (metres; NaN without depth or plane)."""
        if self._heights is None:
            p = self.plane
            H, W = self.depth.shape
            z = self.depth.astype(np.float64)
            if p is None:
                self._heights = np.full((H, W), np.nan)
            else:
                K = self.K
                u = (np.arange(W) - K[0, 2]) / K[0, 0]
                v = (np.arange(H) - K[1, 2]) / K[1, 1]
                n = p.normal
                h = z * (n[0] * u[None, :] + n[1] * v[:, None] + n[2]) + p.d
                self._heights = np.where(z > 0, h, np.nan)
        return self._heights

    def table_mask(self) -> np.ndarray:
        """Pixels on the table plane (within RANSAC_TOL), inside the fit's range."""
        h = self.heights()
        with np.errstate(invalid="ignore"):
            return (np.abs(h) < RANSAC_TOL) & (self.depth > 0) & (self.depth <= self.max_range)


def _valid(depth: np.ndarray) -> np.ndarray:
    return depth[depth > 0]


def _tilt_deg(plane: TablePlane) -> float:
    """Angle between the optical axis and the table normal: 0 = looking straight down at the table."""
    return math.degrees(math.acos(min(1.0, max(-1.0, -float(plane.normal[2])))))


def _fmt_K(K: np.ndarray) -> str:
    return f"{K[0, 0]:.6g},{K[1, 1]:.6g},{K[0, 2]:.6g},{K[1, 2]:.6g}"


# ------------------------------------------------------------------------------------ depth_units
def power_of_ten_scale(median: float, target: float = NOMINAL_DISTANCE) -> float:
    """The power of ten s that puts ``median`` x s nearest ``target`` (log scale): 700 -> 0.001, 0.0007 -> 1000."""
    k = round(math.log10(target / median))
    return 10.0 ** k


def depth_units(frame: RGBDFrame, ctx: Context | None = None) -> Finding:
    """Median valid depth implausible as metres for a tabletop view; the scale that makes it plausible."""
    v = _valid(frame.depth).astype(np.float64)
    med = float(np.median(v))
    p5, p95 = np.percentile(v, [5, 95])
    ev = {"median": med, "p5": p5, "p95": p95, "valid_share": v.size / frame.depth.size}
    lo, hi = PLAUSIBLE_MEDIAN
    if lo <= med <= hi:
        return Finding("depth_units", "info", f"depth reads as metres (median {med:.3g} m)", {**ev, "cause": "metres"})
    if SUSPECT_MEDIAN[0] <= med <= SUSPECT_MEDIAN[1]:
        where = "far" if med > hi else "near"
        return Finding("depth_units", "warning",
                       f"median depth {med:.3g} m is {where} for a tabletop view (expected {lo:g}-{hi:g} m); "
                       f"if the depth is not in metres, rescale it", {**ev, "cause": where})
    s = power_of_ten_scale(med)
    unit = {1e-3: "millimetres", 1e-2: "centimetres", 1e-4: "0.1 mm units"}.get(s, "a wrong scale")
    return Finding(
        "depth_units", "error",
        f"median depth {med:.4g} is implausible as metres: looks like {unit}; x{s:g} puts it at {med * s:.3g} m",
        {**ev, "cause": "scale", "scale": s, "median_after": med * s},
        {"depth_scale": s, "cli": f"--depth-scale {s:g}"})


# ------------------------------------------------------------------------------------ intrinsics
def _nice_factor(f: float) -> float:
    """``f`` snapped to the nearest p/q (q <= 4) within 5 %, else ``f`` rounded to 3 digits."""
    best = min((abs(f - p / q) / f, p / q) for q in (1, 2, 3, 4) for p in _irange(1, 33))
    return best[1] if best[0] < 0.05 else round(f, 3)


def intrinsics(frame: RGBDFrame, ctx: Context | None = None) -> Finding:
    """K inconsistent with the image: another resolution's K, off-centre principal point, odd FOV, non-square pixels."""
    W, H = frame.size
    K = frame.K
    fx, fy, cx, cy, s = K[0, 0], K[1, 1], K[0, 2], K[1, 2], K[0, 1]
    ev = {"size": [W, H], "fx": fx, "fy": fy, "cx": cx, "cy": cy}
    problems: list[tuple[str, str, str]] = []  # (severity, cause, text)
    fix: dict = {}
    Kc = K
    # K of another resolution: the principal point sits at factor x the centre on both axes
    rx, ry = (cx + 0.5) / (W / 2), (cy + 0.5) / (H / 2)
    if abs(rx - 1) > RESOLUTION_FACTOR_TOL and abs(ry - 1) > RESOLUTION_FACTOR_TOL and rx > 0 and ry > 0:
        ax, ay = _nice_factor(rx), _nice_factor(ry)
        kw, kh = int(round(W * ax)), int(round(H * ay))
        Kc = scale_K(K, 1 / ax, 1 / ay)
        same = abs(ax - ay) < 1e-9
        ev.update(factor=ax if same else [ax, ay], K_size=[kw, kh])
        if same:
            text = (f"K is for a {kw}x{kh} image ({ax:g}x this {W}x{H} one): scale it by {1 / ax:g}")
            fix = {"K_scale": 1 / ax, "K": Kc, "cli": f"--intrinsics {_fmt_K(Kc)}"}
        else:
            text = (f"K is for a {kw}x{kh} image (another aspect ratio than this {W}x{H} one: another sensor mode); "
                    f"read the intrinsics of the {W}x{H} stream (scaling by {1 / ax:.3g} x {1 / ay:.3g} is approximate)")
            fix = {"K_scale": [1 / ax, 1 / ay], "K": Kc, "cli": f"--intrinsics {_fmt_K(Kc)}", "approximate": True}
        problems.append(("error", "resolution", text))
    else:
        off = max(abs(cx - (W - 1) / 2) / W, abs(cy - (H - 1) / 2) / H)
        ev["principal_offset"] = off
        if off >= PRINCIPAL_WARN:
            sev = "error" if off >= PRINCIPAL_ERROR else "warning"
            problems.append((sev, "principal_point",
                             f"principal point ({cx:.1f}, {cy:.1f}) is {off:.0%} of the image off its centre "
                             f"({(W - 1) / 2:.1f}, {(H - 1) / 2:.1f})"))
    hfov = math.degrees(2 * math.atan(W / (2 * Kc[0, 0])))
    vfov = math.degrees(2 * math.atan(H / (2 * Kc[1, 1])))
    ev.update(hfov_deg=hfov, vfov_deg=vfov)
    if not FOV_WARN[0] <= hfov <= FOV_WARN[1]:
        sev = "warning" if FOV_ERROR[0] <= hfov <= FOV_ERROR[1] else "error"
        problems.append((sev, "fov", f"horizontal field of view {hfov:.0f} deg is implausible for an RGB-D camera "
                                     f"(expected {FOV_WARN[0]:g}-{FOV_WARN[1]:g})"))
    aspect = fx / fy - 1
    ev["pixel_aspect"] = fx / fy
    if abs(aspect) > ASPECT_WARN:
        sev = "error" if abs(aspect) > ASPECT_ERROR else "warning"
        problems.append((sev, "non_square", f"fx / fy = {fx / fy:.3f}: pixels {abs(aspect):.0%} from square "
                                            f"(sensors stay within 1 %)"))
    if abs(s) > SKEW_WARN * fx:
        problems.append(("warning", "skew", f"K has skew {s:g} px (sensors have none)"))
    if not problems:
        return Finding("intrinsics", "info", f"K fits the {W}x{H} image (FOV {hfov:.0f} x {vfov:.0f} deg)",
                       {**ev, "cause": "ok"})
    order = {"error": 0, "warning": 1}
    problems.sort(key=lambda p: order[p[0]])
    ev["cause"] = problems[0][1]
    ev["problems"] = [p[1] for p in problems]
    return Finding("intrinsics", problems[0][0], "; ".join(p[2] for p in problems), ev, fix)



def registration(frame: RGBDFrame, ctx: Context | None = None) -> Finding:
    """Colour and depth out of register: colour edges against depth discontinuities, the shift in pixels."""
    W = frame.size[0]
    est = estimate_shift(frame.rgb, frame.depth)
    dx, dy = est["shift_px"]
    mag = math.hypot(dx, dy)
    per640 = mag * 640 / W
    ev = {"shift_px": [round(dx, 1), round(dy, 1)], "shift_magnitude_px": mag, "peak": est["peak"],
          "z": est["z"], "distinct": est["distinct"], "depth_edge_share": est["edge_share"], "search_radius_px": est["radius_px"]}
    matched = (est["z"] >= REG_MIN_Z and est["peak"] >= REG_MIN_PEAK and est["distinct"] >= REG_MIN_DISTINCT
               and not est["on_window_edge"])
    if matched:
        if per640 < REG_WARN_PX:
            return Finding("registration", "info",
                           f"colour and depth in register (depth edges {mag:.1f} px from the colour edges)",
                           {**ev, "cause": "aligned"})
        sev = "error" if per640 >= REG_ERROR_PX else "warning"
        fx, fy = -int(round(dx)), -int(round(dy))
        return Finding("registration", sev,
                       f"depth is displaced by ({dx:+.0f}, {dy:+.0f}) px from the colour image "
                       f"(depth edges vs colour edges): shift it by ({fx:+d}, {fy:+d})",
                       {**ev, "cause": "shifted"},
                       {"shift_depth_px": [fx, fy], "cli": f"--shift-depth {fx},{fy}"})
    es = est["edge_share"]
    if es < REG_UNMATCHED_WARN:
        return Finding("registration", "info",
                       "registration not measured: too few depth discontinuities that match colour edges",
                       {**ev, "cause": "unmeasurable"})
    sev = "error" if es >= REG_UNMATCHED_ERROR else "warning"
    return Finding("registration", sev,
                   f"depth does not match the colour image: its discontinuities ({es:.1%} of pixels) line up with "
                   f"no colour edges within {est['radius_px']} px (depth of another view, another camera, "
                   f"or not aligned to colour)", {**ev, "cause": "unmatched"})


# ------------------------------------------------------------------------------------ missing_depth
def _border_band(missing: np.ndarray) -> dict[str, int]:
    """Width in pixels of the band of mostly-missing rows/columns at each side."""
    out = {}
    cols, rows = missing.mean(0), missing.mean(1)
    for side, prof in (("left", cols), ("right", cols[::-1]), ("top", rows), ("bottom", rows[::-1])):
        bad = prof >= BAND_ROW_MISSING
        out[side] = int(np.argmin(bad)) if not bad.all() else len(prof)
    return out


def missing_depth(frame: RGBDFrame, ctx: Context | None = None) -> Finding:
    """Share of pixels without depth and where they are (border band, far top rows, centre, objects, everywhere)."""
    ctx = ctx or Context.of(frame)
    m = ctx.depth <= 0
    H, W = m.shape
    share = float(m.mean())
    band = _border_band(m)
    t, b, l, r = band["top"], H - band["bottom"], band["left"], W - band["right"]
    inner = m[t:b, l:r] if b > t and r > l else m[:0, :0]
    band_share = share - (float(inner.sum()) / m.size)
    inner_share = float(inner.mean()) if inner.size else 1.0
    where = []
    if band["top"] > 0.1 * H:
        where.append("far background (top rows)")
    if max(band["left"], band["right"], band["bottom"], min(band["top"], int(0.1 * H))) > 0:
        where.append("border band")
    cells = np.zeros((3, 3))
    frag = 0.0
    if inner.size:
        ys, xs = np.linspace(0, inner.shape[0], 4).astype(int), np.linspace(0, inner.shape[1], 4).astype(int)
        cells = np.array([[inner[ys[a]:ys[a + 1], xs[c]:xs[c + 1]].mean() if ys[a + 1] > ys[a] and xs[c + 1] > xs[c]
                           else 0.0 for c in _irange(3)] for a in _irange(3)])
        if inner.any():  # fragmentation: share of missing pixels with a valid 4-neighbour (speckle ~1, big holes ~0)
            er = cv2.erode(inner.astype(np.uint8), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
            frag = float((inner & ~er.astype(bool)).sum() / inner.sum())
    if cells[1, 1] > CELL_MISSING:
        where.append("centre")
    everywhere = (cells > CELL_MISSING).sum() >= 7 and frag > 0.3
    if everywhere:
        where.append("everywhere")
    ev = {"share": share, "border_band_px": band, "border_band_share": band_share, "inner_share": inner_share,
          "grid_3x3": cells.round(3), "fragmentation": frag, "where": where, "table_found": ctx.plane is not None}
    problems = []
    if frame.seg is not None and frame.seg.shape == m.shape and (frame.seg >= 0).any():
        obj = frame.seg >= 0
        ev["objects_missing_share"] = float(m[obj].mean())
        if ev["objects_missing_share"] >= OBJECT_WARN:
            where.append("objects")
            problems.append(("error" if ev["objects_missing_share"] >= OBJECT_ERROR else "warning", "objects",
                             f"{ev['objects_missing_share']:.0%} of the segmented objects have no depth"))
    if share >= MISSING_ERROR:
        problems.append(("error", "too_much", f"{share:.0%} of the pixels have no depth"))
    elif share >= MISSING_TOTAL_WARN or inner_share >= MISSING_WARN:
        problems.append(("warning", "too_much", f"{share:.0%} of the pixels have no depth "
                                                f"({inner_share:.0%} inside the border bands)"))
    if cells[1, 1] >= CENTRE_WARN:
        problems.append(("warning", "centre", f"{cells[1, 1]:.0%} of the image centre has no depth"))
    if everywhere:
        problems.append(("warning", "everywhere", "depth is missing in holes all over the image"))
    table = "table found" if ctx.plane is not None else "no table plane found"
    place = ", ".join(where) if where else "scattered"
    if not problems:
        return Finding("missing_depth", "info", f"{share:.1%} of the pixels have no depth ({place}); {table}",
                       {**ev, "cause": "ok"})
    problems.sort(key=lambda p: p[0] != "error")
    ev["cause"] = problems[0][1]
    return Finding("missing_depth", problems[0][0], "; ".join(p[2] for p in problems) + f" (where: {place}); {table}",
                   ev)


# ------------------------------------------------------------------------------------ range
def range(frame: RGBDFrame, ctx: Context | None = None) -> Finding:
    """The frame's size and depth against what the model was trained on, and what the model will do to it."""
    ctx = ctx or Context.of(frame)
    t = ctx.trained
    W, H = frame.size
    iw, ih, pw, ph = t.input_size((W, H))
    s = iw / W
    todo = f"{W}x{H} is resized by {s:.3g} to {iw}x{ih}" + (f" and padded to {pw}x{ph}" if (pw, ph) != (iw, ih) else "")
    tw, th = t.image_size
    ev = {"model": t.name, "size": [W, H], "trained_size": [tw, th], "input_size": [iw, ih], "padded_size": [pw, ph],
          "resize_factor": s}
    ev["aspect"], ev["trained_aspect"] = W / H, tw / th
    if abs(W / H - tw / th) > 0.01:
        todo += f" (aspect {W / H:.3g} vs {tw / th:.3g} in training)"
    problems: list[tuple[str, str, str]] = []  # (severity, cause, text)
    if t.focal_px:
        f_in, f_train = ctx.K[0, 0] * s, t.focal_px * t.input_width / tw
        rel = f_in / f_train
        ev["apparent_size_vs_training"] = rel
        if not APPARENT_SIZE[0] <= rel <= APPARENT_SIZE[1]:
            problems.append(("warning", "apparent_size",
                             f"objects appear {rel:.2g}x the size the network saw in training "
                             f"(focal {f_in:.0f} vs {f_train:.0f} px at the network input)"))
    v = _valid(ctx.depth)
    if t.depth_range is not None:
        lo, hi = t.depth_range
        inside = float(((v >= lo) & (v <= hi)).mean())
        ev.update(depth_range=[lo, hi], inside_share=inside, below_share=float((v < lo).mean()),
                  beyond_share=float((v > hi).mean()))
        tm = ctx.table_mask()
        if tm.any():
            ev["table_depth_m"] = float(np.median(ctx.depth[tm]))
        todo += f"; depth outside {lo:g}-{hi:g} m ({1 - inside:.0%} of the valid pixels) is set to missing"
        if inside < RANGE_INSIDE_ERROR:
            problems.append(("error", "depth", f"only {inside:.0%} of the depth lies in the trained range "
                                               f"{lo:g}-{hi:g} m: the network sees almost nothing"))
        elif inside < RANGE_INSIDE_WARN:
            problems.append(("warning", "depth",
                             f"{1 - inside:.0%} of the depth lies outside the trained range {lo:g}-{hi:g} m"))
        elif "table_depth_m" in ev and not lo <= ev["table_depth_m"] <= hi:
            problems.append(("warning", "table_depth", f"the table ({ev['table_depth_m']:.2f} m) is outside the "
                                                       f"trained range {lo:g}-{hi:g} m"))
    if not problems:
        return Finding("range", "info", f"{t.name}: {todo}", {**ev, "cause": "ok"})
    problems.sort(key=lambda p: p[0] != "error")
    ev["cause"] = problems[0][1]
    return Finding("range", problems[0][0], f"{t.name}: " + "; ".join(p[2] for p in problems) + f" ({todo})", ev)


# ------------------------------------------------------------------------------------ table
def table(frame: RGBDFrame, ctx: Context | None = None) -> Finding:
    """The table plane: found or not, its distance and tilt; a camera that looks the wrong way."""
    ctx = ctx or Context.of(frame)
    p = ctx.plane
    if p is None:
        return Finding("table", "warning",
                       f"no dominant plane within {ctx.max_range:g} m: no table in view (or wrong depth); "
                       f"the workspace filter and collision check lose their plane rules",
                       {"found": False, "cause": "not_found", "max_range_m": ctx.max_range})
    n = p.normal
    tilt = _tilt_deg(p)
    axis = float(-p.d / n[2]) if n[2] < -1e-6 else None
    ev = {"found": True, "normal": n, "distance_m": p.d, "axis_distance_m": axis, "tilt_deg": tilt,
          "inlier_fraction": p.inlier_fraction}
    T = frame.camera_pose
    if T is not None:
        ev["camera_z_world"] = T[:3, 2]
    problems = []
    if n[1] > UPSIDE_DOWN_NY:
        problems.append(("warning", "upside_down",
                         f"the table faces down in the image (normal y = {n[1]:+.2f}): the image is upside down or "
                         f"the camera frame is y-up (OpenGL); OpenCV frames are x right, y down, z forward"))
    if T is not None and T[2, 2] > 0.2:
        problems.append(("warning", "looking_up", f"the camera pose looks upward (camera z in the world "
                                                  f"{T[2, 2]:+.2f} up): a z-up pose of an OpenGL camera?"))
    if not TABLE_DISTANCE[0] <= p.d <= TABLE_DISTANCE[1]:
        problems.append(("warning", "distance", f"table plane {p.d:.2f} m from the camera "
                                                f"(expected {TABLE_DISTANCE[0]:g}-{TABLE_DISTANCE[1]:g} m)"))
    if tilt > TABLE_GRAZING_DEG:
        problems.append(("warning", "grazing", f"the camera grazes the table ({tilt:.0f} deg from looking down)"))
    desc = (f"table plane {p.d:.2f} m away, tilted {tilt:.0f} deg from the optical axis "
            f"({p.inlier_fraction:.0%} of the points on it)")
    if not problems:
        return Finding("table", "info", desc, {**ev, "cause": "ok"})
    ev["cause"] = problems[0][1]
    return Finding("table", "warning", "; ".join(q[2] for q in problems) + f"; {desc}", ev)


def behind_camera(depth: np.ndarray) -> Finding | None:
    """For raw depth before it becomes an ``RGBDFrame``: mostly negative values mean an OpenGL-style camera
    (looking down -z); a ``table`` error with the sign flip as its fix, else None."""
    d = np.asarray(depth, np.float64)
    fin = np.isfinite(d) & (d != 0)
    neg = float((d[fin] < 0).mean()) if fin.any() else 0.0
    if neg < 0.5:
        return None
    return Finding("table", "error",
                   f"{neg:.0%} of the depth is negative: the points lie behind the camera (an OpenGL-style frame "
                   f"looking down -z); negate the depth (OpenCV: z forward)",
                   {"found": False, "cause": "behind_camera", "negative_share": neg},
                   {"negate_depth": True, "cli": "--depth-scale -1"})



def flying_share(depth: np.ndarray, max_range: float = float("inf")) -> tuple[float, float]:
    """(share of pixels on a depth edge within ``max_range``, share of those that fly: strictly between the near
    and the far surface, as bilinear resampling or smoothing leaves them)."""
    d = depth.astype(np.float32)
    big = np.float32(1e9)
    kernel = np.ones((3, 3), np.uint8)
    mx = cv2.dilate(d, kernel)
    mn = cv2.erode(np.where(d > 0, d, big), kernel)
    spread = mx - mn
    edge = (d > 0) & (d <= max_range) & (mn < big) & (spread > np.maximum(FLYING_JUMP[0], FLYING_JUMP[1] * d))
    q = 0.2 * spread
    fly = edge & (d - mn > q) & (mx - d > q)
    n_edge = int(edge.sum())
    return n_edge / d.size, (float(fly.sum()) / n_edge if n_edge else 0.0)


def noise(frame: RGBDFrame, ctx: Context | None = None) -> Finding:
    """Depth noise on the table plane in mm (robust sigma, pixel to pixel: against the 5x5 mean, so a warped
    or cluttered table does not count as noise; the plane fit's residual is evidence too) and the share
    of flying pixels at depth edges."""
    ctx = ctx or Context.of(frame)
    d = ctx.depth
    edge_share, fly = flying_share(d, ctx.max_range)
    ev = {"edge_share": edge_share, "flying_share": fly}
    problems = []
    if fly > FLYING_WARN and edge_share > 0.001:
        problems.append(("flying", f"{fly:.0%} of the depth-edge pixels fly between the surfaces (interpolated "
                                   f"depth: resized bilinearly or smoothed?); they show as spikes in the cloud"))
    tm = ctx.table_mask()
    if ctx.plane is None or tm.sum() < 200:
        ev["cause"] = problems[0][0] if problems else "no_table"
        return Finding("noise", "warning" if problems else "info",
                       "; ".join([p[1] for p in problems] + ["no table plane: depth noise not measured"]), ev)
    z = float(np.median(d[tm]))
    plane_res = robust_sigma(ctx.heights()[tm])
    box = cv2.blur(d.astype(np.float32), (5, 5))
    full = cv2.erode((d > 0).astype(np.uint8), np.ones((5, 5), np.uint8)).astype(bool) & tm
    local = robust_sigma((d - box)[full]) * math.sqrt(25 / 24) if full.sum() > 100 else float("nan")
    ev.update(table_pixels=int(tm.sum()), table_depth_m=z, noise_mm=local * 1000, plane_residual_mm=plane_res * 1000,
              noise_rel=local / z)
    desc = (f"depth noise {local * 1000:.1f} mm pixel to pixel on the table at {z:.2f} m (plane residual "
            f"{plane_res * 1000:.1f} mm); {fly:.0%} of the depth-edge pixels fly")
    if local > NOISE_WARN_REL * z:
        problems.insert(0, ("noisy", f"depth noise {local * 1000:.1f} mm on the table ({local / z:.1%} of its "
                                     f"distance {z:.2f} m; sensors give under {NOISE_WARN_REL:.0%})"))
    if not problems:
        note = " (no noise at all: rendered or filtered depth?)" if plane_res < 1e-5 else ""
        return Finding("noise", "info", desc + note, {**ev, "cause": "ok"})
    ev["cause"] = problems[0][0]
    return Finding("noise", "warning", "; ".join(p[1] for p in problems) + f" ({desc})", ev)


CHECK_FUNCTIONS = {"depth_units": depth_units, "intrinsics": intrinsics, "registration": registration,
                   "missing_depth": missing_depth, "range": range, "table": table, "noise": noise}
