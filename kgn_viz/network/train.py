"""Training KGN: one readable loop (nanoGPT style).

Data loading is cheap by design: the dataset's compressed per-view ``.npz`` files are
decoded once into a cache file holding every view already resized to the network input
(rgb uint8, depth float16, input intrinsics, ground-truth poses and widths). Each step then
only warps a crop, jitters colours, adds depth noise and encodes targets (~1 ms a sample).

Augmentation works on the geometry, not the pixels' labels:
- random scale + crop: an affine image map A; the labels come from projecting the ground
  truth with K' = A K.
- horizontal flip: mirrors the world through the camera's x axis. A mirrored gripper pose is
  S R with det -1; S R D_y (D_y mirrors the gripper's plane normal y, a symmetry of the
  gripper) is a proper rotation with the same box keypoints, and K gets cx' = W - 1 - cx.
  Targets are then re-encoded with ``flip_left_right``, so p1 stays image-left.
- colour jitter (brightness, contrast, saturation +-40 % as the original KGN) and PCA
  lighting noise (AlexNet's RGB eigenvectors), depth noise and dropout.

Views of any size go through ``prepare_frame`` (the Predictor's resize and depth working
range) and are then placed on one fixed canvas (``fit_canvas``: the input size of a
640 x 480 frame, 320 x 240 for ``compact``), padded with missing pixels or center-cropped,
K shifted to match; so 1280 x 720, 516 x 386 or 640 x 576 views train side by side.

Runs as one process or under ``torchrun --nproc_per_node=2`` (DDP over gloo on CPU, a
DistributedSampler per epoch); rank 0 logs and writes checkpoints.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
import torch
from tqdm import tqdm

from kgn_viz.synth.dataset import list_views
from kgn_viz.io.npz import load_npz
from kgn_viz.network.model import KGN, OUTPUT_STRIDE, ModelConfig, get_config, input_size, prepare_frame
from kgn_viz.network.targets import MAX_GRASPS, collate, encode_targets, kgn_loss

CACHE_VERSION = 2  # 2: depth working range + fixed canvas for any view size
MIRROR_X = np.diag([-1.0, 1.0, 1.0, 1.0])  # camera x mirror
MIRROR_Y = np.diag([1.0, -1.0, 1.0, 1.0])  # gripper plane-normal mirror (gripper symmetry)
# ImageNet RGB covariance eigen-decomposition (AlexNet / CenterNet PCA lighting).
PCA_EIGVAL = np.array([0.2175, 0.0188, 0.0045])
PCA_EIGVEC = np.array([[-0.5675, 0.7192, 0.4009], [-0.5808, -0.0045, -0.8140], [-0.5836, -0.6948, 0.4203]])


# ----------------------------------------------------------------------------- cache


def canvas_size(config: ModelConfig) -> tuple[int, int]:
    """The cache's fixed (width, height): the network input of a 640 x 480 frame."""
    w, h, _ = input_size((640, 480), config)
    return w, h


def fit_canvas(rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, size: tuple[int, int]):
    """Center an input-resolution view on a (W, H) canvas: pad with black / missing depth or
    crop; returns (rgb, depth, K) with K's principal point shifted by the same offset."""
    W, H = size
    h, w = depth.shape
    oy, ox = (H - h) // 2, (W - w) // 2
    out_rgb = np.zeros((H, W, 3), np.uint8)
    out_d = np.zeros((H, W), np.float32)
    sy, sx = slice(max(0, -oy), max(0, -oy) + min(h, H)), slice(max(0, -ox), max(0, -ox) + min(w, W))
    dy, dx = slice(max(0, oy), max(0, oy) + min(h, H)), slice(max(0, ox), max(0, ox) + min(w, W))
    out_rgb[dy, dx] = rgb[sy, sx]
    out_d[dy, dx] = depth[sy, sx]
    K2 = np.asarray(K, np.float64).copy()
    K2[0, 2] += ox
    K2[1, 2] += oy
    return out_rgb, out_d, K2


def build_cache(views: list[Path], config: ModelConfig, path: Path, progress: bool = True) -> Path:
    """Decode views once into one uncompressed .npz at network-input resolution."""
    rgbs, depths, Ks, poses, widths, offsets, names = [], [], [], [], [], [0], []
    for v in tqdm(views, desc="cache", disable=not progress, mininterval=5):
        f = load_npz(v)
        rgb, depth, K, _ = prepare_frame(f.rgb, f.depth, f.K, config)
        rgb, depth, K = fit_canvas(rgb, depth, K, canvas_size(config))
        rgbs.append(rgb)
        depths.append(depth.astype(np.float16))
        Ks.append(K)
        p = f.gt.poses if f.gt is not None else np.zeros((0, 4, 4))
        w = f.gt.widths if f.gt is not None else np.zeros(0)
        poses.append(p.astype(np.float32))
        widths.append(w.astype(np.float32))
        offsets.append(offsets[-1] + len(p))
        names.append(str(Path(v).parent.name) + "/" + Path(v).stem)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(
        path,
        version=np.int64(CACHE_VERSION),
        config=np.array(json.dumps(config.to_dict())),
        rgb=np.stack(rgbs),
        depth=np.stack(depths),
        K=np.stack(Ks),
        poses=np.concatenate(poses) if poses else np.zeros((0, 4, 4), np.float32),
        widths=np.concatenate(widths) if widths else np.zeros(0, np.float32),
        offsets=np.asarray(offsets, np.int64),
        names=np.array(names),
    )
    return path


def load_cache(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


# ----------------------------------------------------------------------------- augmentation


@dataclass
class AugConfig:
    crop: tuple[int, int] | None = (192, 144)  # (w, h) training crop at input resolution; None = full
    scale: tuple[float, float] = (0.6, 1.3)  # the original KGN's random scale range
    shift: float = 0.12  # crop-center jitter, fraction of the image size
    flip: float = 0.5
    color: float = 0.4  # brightness / contrast / saturation jitter amplitude (original: +-40 %)
    pca_light: float = 0.1  # std of AlexNet-style PCA lighting noise (0 = off)
    depth_noise: float = 0.003  # metres, gaussian
    depth_dropout: float = 0.01  # fraction of pixels set missing


def mirror_poses(poses: np.ndarray) -> np.ndarray:
    """Grasp poses seen in the horizontally mirrored camera: S P D_y (proper rotations)."""
    return MIRROR_X @ np.asarray(poses, np.float64) @ MIRROR_Y


def mirror_K(K: np.ndarray, width: int) -> np.ndarray:
    K2 = np.asarray(K, np.float64).copy()
    K2[0, 2] = width - 1 - K2[0, 2]
    return K2


def augment(rgb, depth, K, poses, aug: AugConfig | None, rng: np.random.Generator):
    """One training view -> (rgb, depth, K, poses) after crop/scale/flip/jitter/noise."""
    depth = depth.astype(np.float32)
    if aug is None:
        return rgb, depth, K, poses
    H, W = depth.shape
    cw, ch = aug.crop if aug.crop is not None else (W, H)
    a = rng.uniform(*aug.scale)
    sx = W / 2 + rng.uniform(-1, 1) * aug.shift * W
    sy = H / 2 + rng.uniform(-1, 1) * aug.shift * H
    A = np.array([[a, 0, cw / 2 - a * sx], [0, a, ch / 2 - a * sy]])
    rgb = cv2.warpAffine(rgb, A, (cw, ch), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    depth = cv2.warpAffine(depth, A, (cw, ch), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT)
    K = np.vstack([A, [0, 0, 1]]) @ K
    if rng.random() < aug.flip:
        rgb = np.ascontiguousarray(rgb[:, ::-1])
        depth = np.ascontiguousarray(depth[:, ::-1])
        K = mirror_K(K, cw)
        poses = mirror_poses(poses)
    if aug.color > 0:
        x = rgb.astype(np.float32)
        gray = x.mean(2, keepdims=True)
        x = gray + (x - gray) * (1 + rng.uniform(-aug.color, aug.color))  # saturation
        m = x.mean()
        x = m + (x - m) * (1 + rng.uniform(-aug.color, aug.color))  # contrast
        x = x * (1 + rng.uniform(-aug.color, aug.color))  # brightness
        if aug.pca_light > 0:
            x = x + 255.0 * (PCA_EIGVEC @ (rng.normal(0, aug.pca_light, 3) * PCA_EIGVAL)).astype(np.float32)
        rgb = np.clip(x, 0, 255).astype(np.uint8)
    if aug.depth_noise > 0 or aug.depth_dropout > 0:
        valid = depth > 0
        depth = depth + rng.normal(0, aug.depth_noise, depth.shape).astype(np.float32) * valid
        if aug.depth_dropout > 0:
            depth[rng.random(depth.shape) < aug.depth_dropout] = 0
        depth = np.maximum(depth, 0)
    return rgb, depth, K, poses


class CachedViews(torch.utils.data.Dataset):
    """Training samples from a cache: augmented input + encoded targets."""

    def __init__(self, cache: dict[str, np.ndarray], aug: AugConfig | None, seed: int = 0):
        self.c = cache
        self.aug = aug
        self.seed = seed
        self.epoch = 0

    def __len__(self) -> int:
        return len(self.c["rgb"])

    def __getitem__(self, i: int) -> dict[str, np.ndarray]:
        rng = np.random.default_rng((self.seed, self.epoch, i))
        o = self.c["offsets"]
        poses = self.c["poses"][o[i] : o[i + 1]].astype(np.float64)
        widths = self.c["widths"][o[i] : o[i + 1]]
        rgb, depth, K, poses = augment(self.c["rgb"][i], self.c["depth"][i], self.c["K"][i], poses, self.aug, rng)
        h, w = depth.shape
        t = encode_targets(poses, widths, K, (w // OUTPUT_STRIDE, h // OUTPUT_STRIDE), OUTPUT_STRIDE, MAX_GRASPS, rng,
                           depth=depth)
        t["rgb"] = np.ascontiguousarray(rgb.transpose(2, 0, 1))
        t["depth"] = depth[None].astype(np.float32)
        return t


# ----------------------------------------------------------------------------- loop


@dataclass
class TrainConfig:
    data: str = ""
    out: str = "runs/kgn"
    model: str = "compact"
    input_width: int | None = None  # override the model config's input width (small tests)
    epochs: int = 20
    batch_size: int = 16
    lr: float = 1e-3
    min_lr_frac: float = 0.05  # cosine decay to lr * this
    warmup_steps: int = 100
    weight_decay: float = 0.0
    grad_clip: float = 10.0
    seed: int = 0
    resume: str | None = None
    init: str | None = None  # start from these weights (heads it lacks, e.g. dz, start fresh); new schedule
    ckpt_every: int = 200  # steps
    log_every: int = 20
    threads: int = 2
    max_views: int | None = None  # use only the first N training views (smoke tests)
    max_steps: int | None = None  # stop early (smoke tests)
    time_budget_min: float | None = None  # cosine over wall-clock time; stop when it is spent
    restart_schedule: bool = False  # on resume: warmup + cosine again over the new run (a warm restart)
    split: str = "train"
    aug: AugConfig = field(default_factory=AugConfig)
    progress: bool = True


def lr_at(step: int, total: int, cfg: TrainConfig, time_frac: float = 0.0) -> float:
    """Linear warmup, then cosine to lr * min_lr_frac over the steps or the time budget
    (whichever runs out first: on a shared CPU the step rate is not known in advance)."""
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    p = min(1.0, max(time_frac, (step - cfg.warmup_steps) / max(1, total - cfg.warmup_steps)))
    return cfg.lr * (cfg.min_lr_frac + (1 - cfg.min_lr_frac) * 0.5 * (1 + math.cos(math.pi * p)))


def save_checkpoint(path: Path, model: KGN, optimizer=None, **extra) -> Path:
    """Checkpoint: weights + model config (+ optimizer state and progress for resume)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {"model": model.state_dict(), "config": model.config.to_dict(), "format": "kgn-viz/1"}
    if optimizer is not None:
        state["optimizer"] = optimizer.state_dict()
    state.update(extra)
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)  # atomic: a reader never sees half a file
    return path


def export_weights(src: Path, dst: Path) -> Path:
    """Copy a training checkpoint without the optimizer state (what ships in assets/)."""
    ck = torch.load(src, map_location="cpu", weights_only=True)  # a checkpoint must not be able to run code
    ck.pop("optimizer", None)
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_suffix(dst.suffix + ".tmp")
    torch.save(ck, tmp)
    os.replace(tmp, dst)
    return dst


def train(cfg: TrainConfig) -> dict:
    """Train and return a summary (final losses, wall time, checkpoint paths)."""
    # --- distributed setup (torchrun sets these); gloo works on CPU
    ddp = int(os.environ.get("WORLD_SIZE", "1")) > 1
    rank, world = 0, 1
    if ddp:
        torch.distributed.init_process_group("gloo")
        rank, world = torch.distributed.get_rank(), torch.distributed.get_world_size()
    master = rank == 0
    torch.set_num_threads(max(1, cfg.threads // world))
    torch.manual_seed(cfg.seed + rank)
    out = Path(cfg.out)
    if master:
        out.mkdir(parents=True, exist_ok=True)
    log_path = out / "train.log"

    def log(msg: str) -> None:
        if master:
            line = f"{time.strftime('%H:%M:%S')} {msg}"
            print(line, flush=True)
            with open(log_path, "a") as fh:
                fh.write(line + "\n")

    mcfg = get_config(cfg.model)
    if cfg.input_width:
        mcfg = replace(mcfg, input_width=int(cfg.input_width))
    model = KGN(mcfg)

    # --- data: cache once (rank 0 writes, the others wait)
    views = list_views(Path(cfg.data), cfg.split)
    if cfg.max_views:
        views = views[: cfg.max_views]
    if not views:
        raise FileNotFoundError(f"no {cfg.split} views under {cfg.data}")
    cache_path = Path(cfg.data) / f".cache_v{CACHE_VERSION}_{cfg.split}_{mcfg.name}_{mcfg.input_width}_{len(views)}.npz"
    if master and not cache_path.exists():
        log(f"building cache {cache_path} from {len(views)} views")
        build_cache(views, mcfg, cache_path, progress=cfg.progress)
    if ddp:
        torch.distributed.barrier()
    cache = load_cache(cache_path)
    ds = CachedViews(cache, cfg.aug, cfg.seed)
    sampler = torch.utils.data.DistributedSampler(ds, world, rank, shuffle=True, seed=cfg.seed) if ddp else None
    per_rank_bs = max(1, cfg.batch_size // world)
    steps_per_epoch = math.ceil(len(ds) / (per_rank_bs * world))
    total_steps = cfg.epochs * steps_per_epoch
    if cfg.max_steps:
        total_steps = min(total_steps, cfg.max_steps)

    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    step, epoch0, history = 0, 0, []
    if cfg.resume:
        ck = torch.load(cfg.resume, map_location="cpu", weights_only=True)  # a checkpoint must not be able to run code
        model.load_state_dict(ck["model"])
        if "optimizer" in ck:
            optimizer.load_state_dict(ck["optimizer"])
        step, epoch0, history = ck.get("step", 0), ck.get("epoch", 0), ck.get("history", [])
        log(f"resumed {cfg.resume} at step {step} epoch {epoch0}")
    if cfg.init and not cfg.resume:
        ck0 = torch.load(cfg.init, map_location="cpu", weights_only=True)  # a checkpoint must not be able to run code
        if ck0["config"].get("name") != mcfg.name:
            raise ValueError(f"--init {cfg.init} is a {ck0['config'].get('name')!r} model, not {mcfg.name!r}")
        missing, unexpected = model.load_state_dict(ck0["model"], strict=False)
        log(f"initialised from {cfg.init}; fresh: {sorted({k.split('.')[1] for k in missing}) or 'none'}"
            + (f"; ignored: {len(unexpected)} tensors" if unexpected else ""))
    raw_model = model
    if ddp:
        model = torch.nn.parallel.DistributedDataParallel(model)
    log(
        f"model {mcfg.name} params {sum(p.numel() for p in raw_model.parameters())/1e6:.2f}M | "
        f"{len(ds)} views, batch {per_rank_bs}x{world}, {steps_per_epoch} steps/epoch, "
        f"{total_steps} steps, lr {cfg.lr} cosine, seed {cfg.seed}"
    )

    def checkpoint(name: str, epoch: int) -> None:
        if master:
            save_checkpoint(
                out / name, raw_model, optimizer, step=step, epoch=epoch, history=history,
                train_config=_jsonable(asdict(cfg)), wall_s=time.time() - t0 + prior_wall,
            )

    t0 = time.time()
    prior_wall = float(ck.get("wall_s", 0.0)) if cfg.resume else 0.0
    step0 = step if cfg.restart_schedule else 0  # schedule origin
    budget_wall = 0.0 if cfg.restart_schedule else prior_wall
    model.train()
    run: dict[str, float] = {}
    nrun = 0
    done = step >= total_steps
    epoch = epoch0
    bar = tqdm(total=total_steps, initial=step, disable=not (master and cfg.progress), mininterval=10, desc="train")
    while not done:
        ds.epoch = epoch
        if sampler is not None:
            sampler.set_epoch(epoch)
            order = list(iter(sampler))
        else:
            order = np.random.default_rng((cfg.seed, epoch)).permutation(len(ds)).tolist()
        skip = step - epoch * steps_per_epoch  # batches of this epoch already done (resume)
        ep_stats, ep_n = {}, 0
        for b in range(max(0, skip), steps_per_epoch):
            idx = order[b * per_rank_bs : (b + 1) * per_rank_bs]
            if not idx:
                break
            batch = collate([ds[i] for i in idx])
            tf = (time.time() - t0 + budget_wall) / (60 * cfg.time_budget_min) if cfg.time_budget_min else 0.0
            for g in optimizer.param_groups:
                g["lr"] = lr_at(step - step0, total_steps - step0, cfg, tf)
            x = raw_model.normalise(batch.pop("rgb"), batch.pop("depth"))
            outputs = model(x)
            loss, stats = kgn_loss(outputs, batch)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if cfg.grad_clip:
                torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            optimizer.step()
            step += 1
            for k, v in stats.items():
                run[k] = run.get(k, 0.0) + v
                ep_stats[k] = ep_stats.get(k, 0.0) + v
            nrun += 1
            ep_n += 1
            bar.update(1)
            if step % cfg.log_every == 0:
                avg = {k: v / nrun for k, v in run.items()}
                bar.set_postfix(loss=f"{avg['loss']:.3f}")
                log(
                    f"step {step}/{total_steps} ep {epoch} lr {g['lr']:.2e} "
                    + " ".join(f"{k} {v:.4f}" for k, v in avg.items())
                    + f" ({(time.time() - t0) / 60:.1f} min)"
                )
                run = {}
                nrun = 0
            if step % cfg.ckpt_every == 0:
                checkpoint("ckpt_latest.pt", epoch)
            if step >= total_steps or tf >= 1.0:
                done = True
                break
        if ep_n:
            history.append({"epoch": epoch, "step": step, **{k: v / ep_n for k, v in ep_stats.items()},
                            "wall_s": time.time() - t0 + prior_wall})
            log(f"epoch {epoch} done: " + " ".join(f"{k} {v / ep_n:.4f}" for k, v in ep_stats.items()))
        epoch += 1
        checkpoint("ckpt_latest.pt", epoch)
        if epoch % 5 == 0:
            checkpoint(f"ckpt_epoch{epoch:03d}.pt", epoch)
    bar.close()
    wall = time.time() - t0 + prior_wall
    summary = {"steps": step, "epochs": epoch, "wall_s": wall, "final": history[-1] if history else None,
               "checkpoint": str(out / "ckpt_latest.pt"), "views": len(ds)}
    if master:
        checkpoint("ckpt_latest.pt", epoch)
        (out / "summary.json").write_text(json.dumps(summary, indent=2))
        log(f"done: {step} steps, {epoch} epochs, {wall / 60:.1f} min")
    if ddp:
        torch.distributed.barrier()
        torch.distributed.destroy_process_group()
    return summary


def _jsonable(d):
    return json.loads(json.dumps(d, default=str))
