"""`kgn-viz generate`: layout, split, densities, determinism across worker counts, CLI."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from kgn_viz.commands.cli import app
from kgn_viz.commands.generate import generate_dataset
from kgn_viz.synth.dataset import list_scenes, list_views, load_scene_desc, make_split, read_split
from kgn_viz.io.npz import load_npz
from kgn_viz.synth.scene import scene_ground_truth

SMALL = dict(width=160, height=120, views=2, progress=False)


@pytest.fixture(scope="module")
def two_datasets(tmp_path_factory):
    a = tmp_path_factory.mktemp("a")
    b = tmp_path_factory.mktemp("b")
    generate_dataset(a, 4, "single", seed=9, workers=2, test_fraction=0.5, **SMALL)
    generate_dataset(b, 4, "single", seed=9, workers=1, test_fraction=0.5, **SMALL)
    return a, b


def test_layout_and_split(two_datasets):
    a, _ = two_datasets
    s = read_split(a)
    assert len(s["train"]) == 2 and len(s["test"]) == 2
    assert set(s["train"]).isdisjoint(s["test"])
    assert s["meta"]["complete"] and s["meta"]["density"] == {"train": [5, 11], "test": [10, 30]}
    for name in s["train"] + s["test"]:
        assert (a / name / "scene.json").is_file()
        assert sorted(p.name for p in (a / name).glob("view_*.npz")) == ["view_0.npz", "view_1.npz"]
    assert len(list_views(a, "train")) == 4 and len(list_views(a, "test")) == 4
    assert len(list_views(a, "all")) == 8
    assert list_scenes(a, "test") == s["test"]
    with pytest.raises(ValueError):
        list_views(a, "val")


def test_views_carry_ground_truth_at_the_split_density(two_datasets):
    a, _ = two_datasets
    s = read_split(a)
    for split, density in (("train", [5, 11]), ("test", [10, 30])):
        for path in list_views(a, split):
            f = load_npz(path)
            assert f.rgb.shape == (120, 160, 3) and f.depth.shape == (120, 160) and f.seg.shape == (120, 160)
            assert f.meta["density"] == density and f.meta["split"] == split
            assert f.gt is not None and len(f.gt) > 0
            assert f.gt.object_types[0] in ("cuboid", "cylinder", "ring", "stick", "sphere", "semi_sphere")
            assert set(np.unique(f.seg).tolist()) <= {-1, 0}
            assert (f.seg == 0).any()
            # scene.json rebuilds exactly the stored ground truth.
            desc = load_scene_desc(a, path.parent.name)
            view = int(path.stem.split("_")[1])
            gt = scene_ground_truth(desc, view, tuple(density))
            assert np.allclose(gt.poses, f.gt.poses) and np.allclose(gt.widths, f.gt.widths)
    assert json.loads((a / s["test"][0] / "scene.json").read_text())["meta"]["split"] == "test"


def test_same_seed_same_output_for_any_worker_count(two_datasets):
    a, b = two_datasets
    files = sorted(p.relative_to(a) for p in a.rglob("view_*.npz"))
    assert files == sorted(p.relative_to(b) for p in b.rglob("view_*.npz"))
    for rel in files:
        za, zb = np.load(a / rel), np.load(b / rel)
        assert za.files == zb.files
        for k in za.files:
            assert np.array_equal(za[k], zb[k]), f"{rel}: {k} differs"
    for name in read_split(a)["train"]:
        assert (a / name / "scene.json").read_text() == (b / name / "scene.json").read_text()


def test_split_is_deterministic_and_respects_fraction():
    assert make_split(10, 0.2, 1) == make_split(10, 0.2, 1)
    train, test = make_split(10, 0.2, 1)
    assert len(test) == 2 and sorted(train + test) == list(range(10))
    assert make_split(5, 1.0, 0) == ([], [0, 1, 2, 3, 4])
    with pytest.raises(ValueError):
        make_split(5, 1.5, 0)


def test_cli_generate_multi(tmp_path):
    out = tmp_path / "m"
    r = CliRunner().invoke(
        app,
        ["generate", "--out", str(out), "--scenes", "1", "--mode", "multi", "--seed", "3", "--workers", "1",
         "--test-fraction", "1.0", "--views", "1", "--width", "160", "--height", "120", "--no-progress",
         "--intrinsics", "150,151,90.5,55.25"],
    )
    assert r.exit_code == 0, r.output
    assert "wrote 1 multi scenes" in r.output
    (v,) = list_views(out, "test")
    f = load_npz(v)
    assert sorted(f.gt.object_types) == sorted(["cuboid", "cylinder", "ring", "stick", "sphere", "semi_sphere"])
    assert f.meta["density"] == [10, 30]
    assert np.allclose(f.K, [[150, 0, 90.5], [0, 151, 55.25], [0, 0, 1]])
    bad = CliRunner().invoke(app, ["generate", "--out", str(tmp_path / "x"), "--scenes", "1", "--mode", "pile"])
    assert bad.exit_code != 0 and "single, multi or mixed" in bad.output


def test_train_density_labels_training_scenes_as_densely_as_test_scenes(tmp_path):
    generate_dataset(tmp_path, 2, "single", seed=9, workers=1, test_fraction=0.5, train_density=(10, 30), **SMALL)
    s = read_split(tmp_path)
    assert s["meta"]["density"] == {"train": [10, 30], "test": [10, 30]}
    for path in list_views(tmp_path, "all"):
        assert load_npz(path).meta["density"] == [10, 30]
    # the same scene at the default density carries fewer labelled grasps
    sparse = tmp_path / "sparse"
    generate_dataset(sparse, 2, "single", seed=9, workers=1, test_fraction=0.5, **SMALL)
    name = s["train"][0]
    dense_n = len(load_npz(tmp_path / name / "view_0.npz").gt)
    sparse_n = len(load_npz(sparse / name / "view_0.npz").gt)
    assert dense_n > sparse_n > 0


def test_train_density_option_is_checked():
    r = CliRunner().invoke(app, ["generate", "--out", "unused", "--scenes", "1", "--train-density", "3y"])
    assert r.exit_code != 0 and "--train-density" in r.output and "10x30" in r.output
