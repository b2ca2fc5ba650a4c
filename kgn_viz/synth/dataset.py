"""Dataset layout written by ``kgn-viz generate --out DIR``.

    DIR/split.json          {"train": [scene names], "test": [scene names], "meta": {...}}
    DIR/<scene>/view_<i>.npz  one RGBDFrame per camera (kgn_viz.io.npz format), ground truth
                              in the OpenCV camera frame at the split's density
                              (train 5 x 11, test 10 x 30); seg = object index, -1 background
    DIR/<scene>/scene.json  shape parameters, settled poses, cameras (SceneDesc): rebuild
                              ground truth at any density with
                              kgn_viz.synth.scene.scene_ground_truth(desc, view, density)

split.json is written first (the split is fixed by the seed) and scene.json last, so a
scene directory with a scene.json is complete: ``list_views`` can be used while a
dataset is still being generated.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from kgn_viz.synth.grasp_families import TEST_DENSITY, TRAIN_DENSITY
from kgn_viz.io.npz import save_npz
from kgn_viz.synth.scene import SceneDesc
from kgn_viz.types import RGBDFrame

SPLIT_FILE = "split.json"
SCENE_FILE = "scene.json"
SPLITS = ("train", "test", "all")


def scene_name(index: int) -> str:
    return f"scene_{index:05d}"


def make_split(n_scenes: int, test_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """Deterministic (seed) train/test scene indices; round(n * fraction) test scenes."""
    if not 0.0 <= test_fraction <= 1.0:
        raise ValueError(f"test fraction must be in [0, 1], got {test_fraction}")
    n_test = int(round(n_scenes * test_fraction))
    perm = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5917])).permutation(n_scenes)
    test = sorted(int(i) for i in perm[:n_test])
    train = sorted(int(i) for i in perm[n_test:])
    return train, test


def density_for(split: str, train_density: tuple[int, int] | None = None) -> tuple[int, int]:
    """Grasp-family density (translations x rotations) labelled for a split's scenes."""
    return TEST_DENSITY if split == "test" else tuple(train_density or TRAIN_DENSITY)


def parse_density(text: str) -> tuple[int, int]:
    """'10x30' -> (10, 30); a clear message for anything else."""
    try:
        n_t, n_r = (int(v) for v in str(text).lower().split("x"))
    except ValueError as e:
        raise ValueError(f"density must look like 10x30 (translations x rotations), got {text!r}") from e
    if n_t < 1 or n_r < 1:
        raise ValueError(f"density must be >= 1x1, got {text!r}")
    return n_t, n_r


def write_split(root: str | Path, train: list[str], test: list[str], meta: dict) -> Path:
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    path = root / SPLIT_FILE
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"train": train, "test": test, "meta": meta}, indent=1))
    tmp.replace(path)
    return path


def read_split(root: str | Path) -> dict:
    path = Path(root) / SPLIT_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no split.json; is {root} a dataset written by `kgn-viz generate`?")
    return json.loads(path.read_text())


def write_scene(root: str | Path, desc, frames: list[RGBDFrame]) -> Path:
    """Write one scene's views, then its scene.json (the completion marker)."""
    d = Path(root) / desc.name
    d.mkdir(parents=True, exist_ok=True)
    for i, f in enumerate(frames):
        save_npz(f, d / f"view_{i}.npz")
    tmp = d / (SCENE_FILE + ".tmp")
    desc.save(tmp)
    tmp.replace(d / SCENE_FILE)
    return d


def scene_complete(root: str | Path, name: str) -> bool:
    return (Path(root) / name / SCENE_FILE).is_file()


def list_scenes(root: str | Path, split: str = "train") -> list[str]:
    """Names of the complete scenes of a split ("train", "test" or "all")."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    s = read_split(root)
    names = s["train"] + s["test"] if split == "all" else s[split]
    return [n for n in names if scene_complete(root, n)]


def list_views(root: str | Path, split: str = "train") -> list[Path]:
    """Paths of every view .npz of the complete scenes of a split, in scene then view order."""
    root = Path(root)
    out: list[Path] = []
    for n in list_scenes(root, split):
        views = sorted((root / n).glob("view_*.npz"), key=lambda p: int(p.stem.split("_")[1]))
        out.extend(views)
    return out


def load_scene_desc(root: str | Path, name: str):
    return SceneDesc.load(Path(root) / name / SCENE_FILE)
