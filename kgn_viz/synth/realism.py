"""Domain randomisation of generator scenes: what a real tabletop capture looks like around
the objects (``kgn-viz generate`` uses it by default; ``--clean`` renders today's plain scenes).

A ``Realism`` record holds every random choice of one scene, so scene.json re-renders it
exactly (``to_json`` / ``from_json``):

- the table: size, thickness, offset from the objects (so its edge is often in view) and a
  procedural texture (dark cloth, wood, bright foam, laminate, checked cloth; plain or
  textured, random colours), made at runtime as a small PNG and given to pybullet's
  ``loadTexture`` (no files are downloaded);
- surroundings: a floor below the table, walls and furniture-like boxes 1-4 m away, and
  smaller boxes beyond the table edge, kept out of the cameras' line of sight;
- per view: TinyRenderer light (direction, colour, ambient / diffuse / specular
  coefficients, shadows on or off) and a depth-sensor model (``kgn_viz.synth.depth_sensor``) with
  its seed;
- cameras (sampled in ``sample_cameras``): distance 0.4-1.2 m, elevation 30-90 degrees, a
  jittered look-at target and a small roll, and a common sensor's resolution and intrinsics.

Grasp labels do not depend on any of it: objects still rest on the plane z = 0 at the
world origin's table, and the table filter of the labels is unchanged.
"""

from __future__ import annotations

import colorsys
import hashlib
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from kgn_viz.synth import depth_sensor
from kgn_viz.conventions import matrix_to_quat_wxyz, rotation_from_axis_angle, wxyz_to_xyzw

# (name, width, height, fx, fy) of common RGB-D sensors; cx, cy near the image centre.
SENSORS = (
    ("realsense_d435_640x480", 640, 480, 615.0, 615.0),
    ("realsense_d435_1280x720", 1280, 720, 920.0, 920.0),
    ("realsense_d435_848x480", 848, 480, 610.0, 610.0),
    ("realsense_640x360", 640, 360, 460.0, 460.0),
    ("primesense_kinect1_640x480", 640, 480, 525.0, 525.0),
    ("phoxi_s_516x386", 516, 386, 552.5, 552.5),
    ("azure_kinect_nfov_640x576", 640, 576, 504.0, 504.0),
    ("kinect2_512x424", 512, 424, 365.0, 365.0),
)
# 640 x 480 sensors most often; the 1280 x 720 one costs ~3x to render.
SENSOR_WEIGHTS = np.array([0.32, 0.06, 0.10, 0.09, 0.20, 0.08, 0.07, 0.08])
CAM_DISTANCE = (0.4, 1.2)
CAM_ELEVATION_DEG = (30.0, 90.0)
TARGET_JITTER = 0.06  # m, look-at point around the table center
ROLL_DEG = 8.0
TEX_SIZE = 96  # procedural textures are small; pybullet maps them over a whole face
TABLE_KINDS = ("dark_cloth", "wood", "foam", "laminate", "checked")


@dataclass
class TextureSpec:
    kind: str  # noise | wood | checked | plain
    color: tuple[float, float, float]
    color2: tuple[float, float, float]
    scale: float  # feature size in texture pixels
    seed: int

    def image(self) -> np.ndarray:
        """(TEX_SIZE, TEX_SIZE, 3) uint8 RGB."""
        rng = np.random.default_rng(self.seed)
        n = TEX_SIZE
        c1, c2 = np.array(self.color, np.float32), np.array(self.color2, np.float32)
        if self.kind == "plain":
            t = np.zeros((n, n), np.float32)
        elif self.kind == "noise":
            g = rng.random((max(2, int(n / self.scale)),) * 2).astype(np.float32)
            t = cv2.resize(g, (n, n), interpolation=cv2.INTER_CUBIC) * 0.7 + 0.3 * rng.random((n, n)).astype(np.float32)
        elif self.kind == "wood":
            y = np.arange(n, dtype=np.float32)[:, None]
            warp = cv2.resize(rng.random((4, 4)).astype(np.float32), (n, n), interpolation=cv2.INTER_CUBIC)
            t = 0.5 + 0.5 * np.sin((y + 12 * warp) * 2 * np.pi / max(2.0, self.scale))
            t = t * 0.8 + 0.2 * rng.random((n, n)).astype(np.float32)
        elif self.kind == "checked":
            k = max(2, int(self.scale))
            yy, xx = np.mgrid[:n, :n]
            t = (((yy // k) + (xx // k)) % 2).astype(np.float32)
        else:
            raise ValueError(f"unknown texture kind {self.kind!r}")
        t = np.clip(t, 0, 1)[..., None]
        img = (c1 * (1 - t) + c2 * t) * 255
        return np.clip(img, 0, 255).astype(np.uint8)


@dataclass
class BoxSpec:
    """A static box: half extents, center, yaw about z, colour (+ optional texture)."""

    half: tuple[float, float, float]
    center: tuple[float, float, float]
    yaw: float
    color: tuple[float, float, float]
    texture: TextureSpec | None = None


@dataclass
class LightSpec:
    direction: tuple[float, float, float]
    color: tuple[float, float, float]
    distance: float
    ambient: float
    diffuse: float
    specular: float
    shadow: bool

    def camera_image_kwargs(self) -> dict:
        return {
            "lightDirection": list(self.direction), "lightColor": list(self.color),
            "lightDistance": self.distance, "lightAmbientCoeff": self.ambient,
            "lightDiffuseCoeff": self.diffuse, "lightSpecularCoeff": self.specular, "shadow": int(self.shadow),
        }


@dataclass
class Realism:
    table: BoxSpec
    surroundings: list[BoxSpec]
    lights: list[LightSpec]  # one per view
    sensors: list[depth_sensor.DepthSensorParams]  # one per view
    sensor_seeds: list[int]
    sensor_names: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        return {
            "table": _box_json(self.table), "surroundings": [_box_json(b) for b in self.surroundings],
            "lights": [asdict(li) for li in self.lights], "sensors": [s.to_json() for s in self.sensors],
            "sensor_seeds": [int(s) for s in self.sensor_seeds], "sensor_names": list(self.sensor_names),
        }

    @staticmethod
    def from_json(d: dict) -> "Realism":
        return Realism(
            _box_from_json(d["table"]), [_box_from_json(b) for b in d["surroundings"]],
            [LightSpec(**{k: tuple(v) if isinstance(v, list) else v for k, v in li.items()}) for li in d["lights"]],
            [depth_sensor.DepthSensorParams.from_json(s) for s in d["sensors"]],
            [int(s) for s in d["sensor_seeds"]], list(d.get("sensor_names", [])),
        )


def _box_json(b: BoxSpec) -> dict:
    return asdict(b)


def _box_from_json(d: dict) -> BoxSpec:
    tex = d.get("texture")
    tex = TextureSpec(tex["kind"], tuple(tex["color"]), tuple(tex["color2"]), float(tex["scale"]), int(tex["seed"])) if tex else None
    return BoxSpec(tuple(d["half"]), tuple(d["center"]), float(d["yaw"]), tuple(d["color"]), tex)


# --------------------------------------------------------------------------- sampling
def _hsv(h, s, v) -> tuple[float, float, float]:
    return tuple(float(c) for c in colorsys.hsv_to_rgb(h % 1.0, s, v))


def _jitter(c, rng, a=0.08) -> tuple[float, float, float]:
    return tuple(float(x) for x in np.clip(np.asarray(c) * (1 + rng.uniform(-a, a, 3)), 0, 1))


def sample_table_texture(rng: np.random.Generator) -> TextureSpec:
    kind = TABLE_KINDS[rng.integers(len(TABLE_KINDS))]
    u = rng.uniform
    seed = int(rng.integers(2**31))
    if kind == "dark_cloth":
        c = _hsv(u(0, 1), u(0, 0.5), u(0.03, 0.25))
        return TextureSpec("noise" if rng.random() < 0.7 else "plain", c, _jitter(c, rng, 0.3), u(2, 8), seed)
    if kind == "wood":
        c = _hsv(u(0.05, 0.12), u(0.35, 0.75), u(0.3, 0.8))
        return TextureSpec("wood", c, _hsv(u(0.05, 0.12), u(0.4, 0.8), u(0.2, 0.6)), u(6, 20), seed)
    if kind == "foam":  # bright saturated boards (green, blue, yellow, white ...)
        c = _hsv(u(0, 1), u(0.0, 1.0) if rng.random() < 0.7 else 0.0, u(0.7, 1.0))
        return TextureSpec("noise" if rng.random() < 0.4 else "plain", c, _jitter(c, rng, 0.1), u(2, 6), seed)
    if kind == "laminate":
        c = _hsv(u(0, 1), u(0, 0.25), u(0.35, 0.95))
        return TextureSpec("noise" if rng.random() < 0.5 else "plain", c, _jitter(c, rng, 0.15), u(3, 12), seed)
    c = _hsv(u(0, 1), u(0.3, 0.9), u(0.4, 0.9))
    return TextureSpec("checked", c, _hsv(u(0, 1), u(0, 0.2), u(0.8, 1.0)), u(2, 6), seed)


def _plain_or_noise(rng, color) -> TextureSpec | None:
    if rng.random() < 0.5:
        return None
    return TextureSpec("noise", color, _jitter(color, rng, 0.25), float(rng.uniform(3, 12)), int(rng.integers(2**31)))


def sample_table(rng: np.random.Generator, object_radius: float) -> BoxSpec:
    """Table top at z = 0 covering the objects (within ``object_radius`` of the origin) + a margin."""
    u = rng.uniform
    need = object_radius + 0.08
    hx, hy = u(max(0.3, need), 0.8), u(max(0.25, need), 0.6)
    # Offset the table so the objects sit anywhere from its middle to near an edge.
    ox, oy = u(-1, 1) * max(0.0, hx - need), u(-1, 1) * max(0.0, hy - need)
    th = u(0.02, 0.06)
    tex = sample_table_texture(rng)
    return BoxSpec((hx, hy, th / 2), (ox, oy, -th / 2), float(u(0, 2 * np.pi)), (1.0, 1.0, 1.0), tex)


def _azimuth_clear(az: float, cam_az: list[float], margin: float) -> bool:
    d = np.abs((np.asarray(cam_az) - az + np.pi) % (2 * np.pi) - np.pi)
    return bool(np.all(d > margin))


def sample_surroundings(rng: np.random.Generator, table: BoxSpec, cam_positions: np.ndarray) -> list[BoxSpec]:
    """Floor, walls and clutter boxes 1-4 m from the table, none between a camera and the table."""
    u = rng.uniform
    floor_z = -u(0.55, 0.9)
    out = []
    fc = _hsv(u(0, 1), u(0, 0.5), u(0.2, 0.85))
    floor_tex = TextureSpec(["noise", "wood", "checked", "plain"][rng.integers(4)], fc, _jitter(fc, rng, 0.3), u(4, 16),
                            int(rng.integers(2**31)))
    out.append(BoxSpec((5.0, 5.0, 0.01), (0.0, 0.0, floor_z - 0.01), 0.0, (1.0, 1.0, 1.0), floor_tex))
    cam_az = [float(np.arctan2(c[1], c[0])) for c in cam_positions]
    cam_r = max(float(np.hypot(c[0], c[1])) for c in cam_positions)
    for _ in range(rng.integers(1, 4)):  # walls
        az = u(0, 2 * np.pi)
        r = u(max(1.5, cam_r + 0.5), 4.0)
        wc = _hsv(u(0, 1), u(0, 0.35), u(0.45, 0.95))
        out.append(BoxSpec((0.03, u(2.0, 4.0), 1.4), (r * np.cos(az), r * np.sin(az), floor_z + 1.4), float(az), wc,
                           _plain_or_noise(rng, wc)))
    for _ in range(rng.integers(2, 8)):  # furniture-like boxes on the floor
        for _try in range(10):
            az, r = u(0, 2 * np.pi), u(1.0, 4.0)
            if r > cam_r + 0.6 or _azimuth_clear(az, cam_az, np.radians(50)):
                break
        else:
            continue
        h = u(0.2, 1.5) / 2
        c = _hsv(u(0, 1), u(0, 0.8), u(0.1, 0.9))
        out.append(BoxSpec((u(0.1, 0.6), u(0.1, 0.6), h), (r * np.cos(az), r * np.sin(az), floor_z + h), float(u(0, np.pi)), c,
                           _plain_or_noise(rng, c)))
    # Small clutter beyond the table edge (lower than the table top, or on a second surface).
    hx, hy = table.half[0], table.half[1]
    for _ in range(rng.integers(0, 4)):
        az = u(0, 2 * np.pi)
        r = np.hypot(hx, hy) + u(0.15, 0.8)
        if not _azimuth_clear(az, cam_az, np.radians(60)):
            continue
        h = u(0.03, 0.25)
        base = floor_z if rng.random() < 0.5 else u(-0.3, 0.05)
        c = _hsv(u(0, 1), u(0.2, 1.0), u(0.2, 1.0))
        cx, cy = table.center[0] + r * np.cos(az), table.center[1] + r * np.sin(az)
        if base > floor_z + 0.05:  # a second surface (shelf / side table) under it
            s = u(0.2, 0.5)
            st = _hsv(u(0, 1), u(0, 0.6), u(0.2, 0.9))
            out.append(BoxSpec((s, s, (base - floor_z) / 2), (cx, cy, (base + floor_z) / 2), float(u(0, np.pi)), st,
                               _plain_or_noise(rng, st)))
        out.append(BoxSpec((u(0.02, 0.12), u(0.02, 0.12), h / 2), (cx, cy, base + h / 2), float(u(0, np.pi)), c))
    return out


def sample_light(rng: np.random.Generator) -> LightSpec:
    u = rng.uniform
    el, az = np.radians(u(25, 90)), u(0, 2 * np.pi)
    d = (float(np.cos(el) * np.cos(az)), float(np.cos(el) * np.sin(az)), float(np.sin(el)))
    tint = _hsv(u(0.05, 0.65), u(0, 0.25), 1.0)
    return LightSpec(d, tint, float(u(1.5, 4.0)), float(u(0.3, 0.8)), float(u(0.3, 0.8)), float(u(0.0, 0.5)),
                     bool(rng.random() < 0.25))  # shadows cost a second pass (~+60 ms at 640 x 480)


def sample_sensor(rng: np.random.Generator) -> tuple[str, np.ndarray, int, int]:
    """(name, K, width, height): a common sensor, focal length +-4 %, principal point jittered."""
    name, W, H, fx, fy = SENSORS[rng.choice(len(SENSORS), p=SENSOR_WEIGHTS / SENSOR_WEIGHTS.sum())]
    f = rng.uniform(0.96, 1.04)
    cx = (W - 1) / 2 + rng.uniform(-0.02, 0.02) * W
    cy = (H - 1) / 2 + rng.uniform(-0.02, 0.02) * H
    K = np.array([[fx * f, 0.0, cx], [0.0, fy * f, cy], [0.0, 0.0, 1.0]])
    return name, K, W, H


# --------------------------------------------------------------------------- pybullet
_TEX_DIR: Path | None = None


def texture_file(spec: TextureSpec) -> str:
    """PNG of a texture in this process's temporary folder (written once per spec)."""
    global _TEX_DIR
    if _TEX_DIR is None:
        _TEX_DIR = Path(tempfile.mkdtemp(prefix="kgn_tex_"))
    key = hashlib.sha1(repr(asdict(spec)).encode()).hexdigest()[:20]
    path = _TEX_DIR / f"{key}.png"
    if not path.is_file():
        cv2.imwrite(str(path), spec.image()[..., ::-1])
    return str(path)


def add_box(p, cid: int, box: BoxSpec, collision: bool = False) -> int:
    """Create a static box body (with its texture, if any); returns the body id."""
    col = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(box.half), physicsClientId=cid) if collision else -1
    vis = p.createVisualShape(p.GEOM_BOX, halfExtents=list(box.half), rgbaColor=[*box.color, 1], physicsClientId=cid)
    R = rotation_from_axis_angle(np.array([0.0, 0.0, 1.0]), np.array(box.yaw))
    b = p.createMultiBody(0, col, vis, list(box.center), wxyz_to_xyzw(matrix_to_quat_wxyz(R)).tolist(), physicsClientId=cid)
    if box.texture is not None:
        tex = p.loadTexture(texture_file(box.texture), physicsClientId=cid)
        p.changeVisualShape(b, -1, textureUniqueId=tex, physicsClientId=cid)
    return b


def sensor_depth(depth: np.ndarray, rgb: np.ndarray, K: np.ndarray, realism: "Realism", view: int) -> np.ndarray:
    return depth_sensor.apply(depth, rgb, K, realism.sensors[view], realism.sensor_seeds[view])
