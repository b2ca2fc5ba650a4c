"""Where frames come from: the primitive-shape generator or an RGB-D file (path or upload)."""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

from kgn_viz.synth.grasp_families import TEST_DENSITY
from kgn_viz.io.sources import list_sources
from kgn_viz.io.uploads import load_bytes, upload_name
from kgn_viz.io.frames import load_frame
from kgn_viz.synth.cameras import NUM_VIEWS
from kgn_viz.synth.scene import SceneDesc, generate_scene
from kgn_viz.types import FrameError, RGBDFrame

MODES = ("single", "multi")


@dataclass(frozen=True)
class GeneratorSpec:
    mode: str = "single"
    seed: int = 0
    view: int = 0

    def label(self) -> str:
        return f"generator {self.mode} seed {self.seed} view {self.view}"


def parse_scene_arg(s: str | None) -> GeneratorSpec | Path:
    """``--scene``: a file path, or ``single[:SEED[:VIEW]]`` / ``multi[:SEED[:VIEW]]``."""
    if s is None or s == "":
        return GeneratorSpec()
    head = s.split(":")[0]
    if head in MODES:
        parts = s.split(":")
        try:
            seed = int(parts[1]) if len(parts) > 1 else 0
            view = int(parts[2]) if len(parts) > 2 else 0
        except ValueError as e:
            raise FrameError(f"--scene {s!r}: expected MODE[:SEED[:VIEW]] with integers") from e
        if not 0 <= view < NUM_VIEWS:
            raise FrameError(f"--scene {s!r}: view must be 0..{NUM_VIEWS - 1}")
        return GeneratorSpec(head, seed, view)
    p = Path(s)
    if not p.exists():
        raise FrameError(f"--scene {s!r}: no such file, and not single[:SEED[:VIEW]] or multi[:SEED[:VIEW]]")
    return p


def _generate_views(mode: str, seed: int):
    """(SceneDesc, all camera views) of one generated scene, with test-density ground truth (10 x 30)."""
    desc, frames = generate_scene(seed=int(seed), index=0, mode=mode, density=TEST_DENSITY, name=f"{mode}_seed{seed}")
    return desc, list(frames)


class SceneSources:
    """Opens frames; generated scenes are cached per (mode, seed) so switching view is instant."""

    def __init__(self, cache_size: int = 4, generate_fn=None) -> None:
        self._cache: OrderedDict[tuple[str, int], list[RGBDFrame]] = OrderedDict()
        self._cache_size = cache_size
        self._lock = threading.Lock()
        self._generate = generate_fn or _generate_views
        self._scenes: dict[int, object] = {}  # id(frame) -> SceneDesc of the cached generated frames
        self._file_scene: tuple | None = None  # (frame, SceneDesc) of the last opened dataset view

    def generated(self, spec: GeneratorSpec) -> RGBDFrame:
        if spec.mode not in MODES:
            raise FrameError(f"generator mode must be one of {MODES}, got {spec.mode!r}")
        key = (spec.mode, int(spec.seed))
        with self._lock:
            views = self._cache.get(key)
            if views is None:
                out = self._generate(spec.mode, int(spec.seed))
                desc, views = out if isinstance(out, tuple) else (None, out)  # test generators give frames only
                self._cache[key] = views
                if desc is not None:
                    self._scenes.update({id(f): desc for f in views})
                while len(self._cache) > self._cache_size:
                    for f in self._cache.popitem(last=False)[1]:
                        self._scenes.pop(id(f), None)
            self._cache.move_to_end(key)
        if not 0 <= spec.view < len(views):
            raise FrameError(f"view {spec.view} out of range: this scene has {len(views)} views")
        return views[spec.view]

    def open_path(self, path: str | Path, limits=None) -> RGBDFrame:
        frame = load_frame(Path(path), limits=limits)
        scene_json = Path(path).parent / "scene.json"  # a view of a generated dataset
        if frame.camera_pose is not None and scene_json.is_file():
            try:
                self._file_scene = (frame, SceneDesc.load(scene_json))
            except Exception:  # a broken scene.json only disables the simulation
                self._file_scene = None
        return frame

    def scene_of(self, frame: RGBDFrame):
        """The SceneDesc a frame was rendered from, or None (uploads, real and recorded frames)."""
        if self._file_scene is not None and self._file_scene[0] is frame:
            return self._file_scene[1]
        return self._scenes.get(id(frame))

    @staticmethod
    def open_bytes(name: str, content: bytes, limits=None) -> RGBDFrame:
        if not content:
            raise FrameError(f"{upload_name(name)[0]}: the uploaded file is empty")
        return load_bytes(name, content, limits=limits)

    @staticmethod
    def listed() -> dict[str, Path]:
        """label -> path of openable files in recordings/ and the demo folder (kgn_viz.io.frames)."""
        return {label: Path(p) for label, p in list_sources()}
