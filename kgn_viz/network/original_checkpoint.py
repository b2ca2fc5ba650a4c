"""Load checkpoints written by the original KGN code (ivalab/KGN): the released kgnv1.pth /
kgnv2.pth or anything trained with it.

Format (the original ``save_model``): ``torch.save({'epoch': int, 'state_dict': {...}[,
'optimizer': ...]})``; keys normally without a ``module.`` prefix (DataParallel is unwrapped
before saving), but a prefixed file is accepted too, and so is a bare state dict.

Everything about the variant is read from the file, never from a script's flags:

* input channels from ``base.base_layer.0.weight.shape[1]``: 3 -> RGD (what ``demo_kgnv1.sh``
  feeds), 4 -> RGBD (``train_kgnv1.sh`` and every KGNv2 script), 1 -> D;
* heads from the key names ``<head>.2.weight`` (output channels from their shape);
  ``hm_kpts`` + ``kpts_offset`` = keypoint-refinement heads (v1 demo option set), ``scales`` =
  the separate scale branch (v2).

Unlike the original ``load_model`` (which keeps random weights for every key that does not fit
and only prints a message), any missing, unexpected or mis-shaped key is an error that lists
them.  Files are always read with ``torch.load(weights_only=True)``: a pickle that would run
code is refused (:class:`UnsafeCheckpointError`).
"""
from __future__ import annotations

import hashlib
import pickle
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import torch

from kgn_viz.network.dla_dcn import HEAD_CONV, HEAD_ORDER, KGNOriginalNet

__all__ = ["OriginalSpec", "OriginalCheckpointError", "UnsafeCheckpointError", "CheckpointMismatchError",
           "load_original_checkpoint", "read_original_checkpoint", "spec_from_state_dict",
           "is_original_checkpoint", "strip_module_prefix", "safe_torch_load"]

FIRST_LAYER_KEY = "base.base_layer.0.weight"
INPUT_MODS = {3: "RGD", 4: "RGBD", 1: "D"}   # 3 channels: RGD in every released option set
REFINE_HEADS = ("hm_kpts", "kpts_offset")


class OriginalCheckpointError(ValueError):
    """A file that is not a usable original-format KGN checkpoint."""


class UnsafeCheckpointError(OriginalCheckpointError):
    """The file holds pickled objects that ``torch.load(weights_only=True)`` refuses (they could
    run code when loaded)."""


class CheckpointMismatchError(OriginalCheckpointError):
    """The state dict does not fit the network it describes; lists every offending key."""

    def __init__(self, source: str, missing=(), unexpected=(), mismatched=()):
        self.source = source
        self.missing = list(missing)
        self.unexpected = list(unexpected)
        self.mismatched = list(mismatched)   # (key, shape in file, expected shape)
        parts = []
        if self.missing:
            parts.append(f"{len(self.missing)} missing key(s): " + ", ".join(self.missing))
        if self.unexpected:
            parts.append(f"{len(self.unexpected)} unexpected key(s): " + ", ".join(self.unexpected))
        if self.mismatched:
            parts.append(f"{len(self.mismatched)} key(s) with the wrong shape: " + ", ".join(
                f"{k} {tuple(got)} (expected {tuple(exp)})" for k, got, exp in self.mismatched))
        super().__init__(f"{source}: the state dict does not fit the original KGN network; "
                         + "; ".join(parts) + ". Nothing was loaded.")


@dataclass(frozen=True)
class OriginalSpec:
    """What an original-format checkpoint is, read from its keys and shapes."""

    version: str                       # "v1" (no scale branch) or "v2" (has ``scales``)
    description: str                   # e.g. "KGNv2 option set: RGBD input, heads ..."
    in_channels: int                   # 3 or 4 (1: depth only)
    input_mod: str                     # "RGD" | "RGBD" | "D"
    heads: tuple[tuple[str, int], ...]  # (name, channels) in the original order
    ori_num: int                       # orientation classes (channels of ``hm``)
    has_kpts_refine: bool              # hm_kpts + kpts_offset present
    has_scales: bool                   # scales present (v2 scale branch)
    epoch: int | None                  # the file's 'epoch' (None for a bare state dict)
    source: str                        # file name (no folders)
    sha256: str                        # of the file's bytes ("" when not read from a file)
    module_prefix: bool = False        # the keys carried DataParallel's "module." prefix
    has_optimizer: bool = False        # the file also holds optimizer state (ignored)

    @property
    def head_channels(self) -> dict[str, int]:
        return dict(self.heads)


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def safe_torch_load(path: str | Path, mmap: bool = False):
    """``torch.load(path, map_location='cpu', weights_only=True)``; a file with pickled objects
    that could run code raises :class:`UnsafeCheckpointError` naming the file, one torch cannot
    read at all :class:`OriginalCheckpointError`."""
    path = Path(path)
    try:
        if mmap:
            try:
                return torch.load(path, map_location="cpu", weights_only=True, mmap=True)
            except RuntimeError as e:   # legacy (pre-zip) files cannot be memory-mapped
                if "mmap" not in str(e).lower() and "zip" not in str(e).lower():
                    raise
        return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        found = re.search(r"Unsupported global: GLOBAL (\S+)", str(e))
        why = f"it references {found.group(1)}" if found else "it is not a plain tensor file"
        raise UnsafeCheckpointError(
            f"{path.name}: refused to load: the file holds pickled objects that could run code when "
            f"loaded ({why}). Only tensors, numbers, strings and plain containers are accepted "
            f"(torch.load weights_only=True).") from None
    except (OSError, EOFError, RuntimeError, ValueError) as e:
        raise OriginalCheckpointError(f"{path.name}: not a readable PyTorch checkpoint ({e})") from e


def strip_module_prefix(sd: Mapping[str, object]) -> tuple[dict, bool]:
    """Drop DataParallel's ``module.`` prefix (as the original ``load_model`` does: keys starting
    with ``module`` but not ``module_list`` lose their first 7 characters)."""
    out, stripped = {}, False
    for k, v in sd.items():
        if k.startswith("module") and not k.startswith("module_list"):
            k, stripped = k[7:], True
        out[k] = v
    return out, stripped


def _unwrap(obj, source: str) -> tuple[dict, int | None, bool]:
    """(state dict, epoch, has optimizer) from what torch.load returned."""
    if not isinstance(obj, Mapping):
        raise OriginalCheckpointError(f"{source}: expected a dict, got {type(obj).__name__}")
    if "state_dict" in obj:
        sd = obj["state_dict"]
        if not isinstance(sd, Mapping):
            raise OriginalCheckpointError(f"{source}: 'state_dict' is a {type(sd).__name__}, not a dict")
        epoch = obj.get("epoch")
        if epoch is not None and not isinstance(epoch, int):
            try:
                epoch = int(epoch)
            except (TypeError, ValueError):
                raise OriginalCheckpointError(f"{source}: 'epoch' is {epoch!r}, not an integer") from None
        return dict(sd), epoch, "optimizer" in obj
    if obj and all(isinstance(v, torch.Tensor) for v in obj.values()):
        return dict(obj), None, False            # a bare state dict
    if "model" in obj and "config" in obj:
        raise OriginalCheckpointError(f"{source}: this is a kgn-viz checkpoint (keys 'model', 'config'), "
                                      "not one written by the original KGN code")
    raise OriginalCheckpointError(f"{source}: no 'state_dict' in the file (keys: {', '.join(map(str, obj))})")


def spec_from_state_dict(sd: Mapping[str, torch.Tensor], *, epoch: int | None = None, source: str = "",
                         sha256: str = "", module_prefix: bool = False,
                         has_optimizer: bool = False) -> OriginalSpec:
    """Read the variant (input channels, heads) from an unprefixed state dict's keys and shapes."""
    first = sd.get(FIRST_LAYER_KEY)
    if not isinstance(first, torch.Tensor) or first.dim() != 4:
        raise OriginalCheckpointError(f"{source or 'state dict'}: no {FIRST_LAYER_KEY} (4-D) -- not an "
                                      "original KGN (DLA-34) checkpoint")
    cin = int(first.shape[1])
    if cin not in INPUT_MODS:
        raise OriginalCheckpointError(f"{source or 'state dict'}: {FIRST_LAYER_KEY} has {cin} input "
                                      "channels; the original takes 3 (RGD), 4 (RGBD) or 1 (D)")
    # heads: the known names with a "<head>.2.weight"; an unknown name stays an unexpected key
    found = [k.split(".")[0] for k, v in sd.items()
             if k.count(".") == 2 and k.endswith(".2.weight") and k.split(".")[0] in HEAD_ORDER]
    if "hm" not in found:
        raise OriginalCheckpointError(f"{source or 'state dict'}: no 'hm' head (hm.2.weight) -- not an "
                                      "original KGN grasp_pose checkpoint")
    hm_w = sd["hm.2.weight"]
    ori_num = int(hm_w.shape[0]) if isinstance(hm_w, torch.Tensor) and hm_w.dim() == 4 else 0
    if ori_num < 1:
        raise OriginalCheckpointError(f"{source or 'state dict'}: hm.2.weight is not a 4-D tensor")
    if any(h in found for h in REFINE_HEADS):   # the two refinement heads come together
        found += [h for h in REFINE_HEADS if h not in found]
    # channels as the original sets them for ori_num classes; other shapes are reported as mismatches
    canonical = {"hm": ori_num, "w": ori_num, "kpts_center_offset": 2 * 4 * ori_num, "reg": 2,
                 "hm_kpts": 4, "kpts_offset": 2, "scales": ori_num}
    heads = [(h, canonical[h]) for h in HEAD_ORDER if h in found]
    names = [h for h, _ in heads]
    refine = all(h in names for h in REFINE_HEADS)
    scales = "scales" in names
    version = "v2" if scales else "v1"
    hd = ", ".join(f"{h} {c}" for h, c in heads)
    if version == "v2":
        what = "KGNv2 option set (separate scale branch)"
    elif refine:
        what = "KGNv1 demo option set (keypoint-refinement heads)"
    else:
        what = "KGNv1 train/test option set (no keypoint-refinement heads)"
    desc = f"{what}: {INPUT_MODS[cin]} input ({cin} channels), heads {hd}"
    return OriginalSpec(version=version, description=desc, in_channels=cin, input_mod=INPUT_MODS[cin],
                        heads=tuple(heads), ori_num=ori_num, has_kpts_refine=refine,
                        has_scales=scales, epoch=epoch, source=source, sha256=sha256,
                        module_prefix=module_prefix, has_optimizer=has_optimizer)


def read_original_checkpoint(path: str | Path) -> tuple[dict, OriginalSpec]:
    """(unprefixed state dict, spec) of an original-format file; nothing is built or checked yet."""
    path = Path(path)
    if not path.is_file():
        raise OriginalCheckpointError(f"no checkpoint at {path}")
    obj = safe_torch_load(path)
    sd, epoch, has_opt = _unwrap(obj, path.name)
    sd, prefixed = strip_module_prefix(sd)
    spec = spec_from_state_dict(sd, epoch=epoch, source=path.name, sha256=_sha256(path),
                                module_prefix=prefixed, has_optimizer=has_opt)
    return sd, spec


def build_model(spec: OriginalSpec) -> KGNOriginalNet:
    """The network a spec describes (fresh weights)."""
    return KGNOriginalNet(spec.head_channels, spec.in_channels, HEAD_CONV)


def check_state_dict(model: torch.nn.Module, sd: Mapping[str, torch.Tensor], source: str) -> None:
    """Raise :class:`CheckpointMismatchError` listing every missing, unexpected or mis-shaped key."""
    expected = model.state_dict()
    missing = [k for k in expected if k not in sd]
    unexpected = [k for k in sd if k not in expected]
    mismatched = []
    for k, v in sd.items():
        if k not in expected:
            continue
        if not isinstance(v, torch.Tensor):
            mismatched.append((k, (type(v).__name__,), tuple(expected[k].shape)))
        elif tuple(v.shape) != tuple(expected[k].shape):
            mismatched.append((k, tuple(v.shape), tuple(expected[k].shape)))
    if missing or unexpected or mismatched:
        raise CheckpointMismatchError(source, missing, unexpected, mismatched)


def load_original_checkpoint(path: str | Path, device: str | torch.device = "cpu"
                             ) -> tuple[KGNOriginalNet, OriginalSpec]:
    """Build the network an original-format checkpoint describes and load it exactly.

    Returns ``(model in eval mode, spec)``.  Raises :class:`UnsafeCheckpointError` for a file
    with code-running pickles, :class:`CheckpointMismatchError` (listing the keys) when any key
    is missing, unexpected or mis-shaped, :class:`OriginalCheckpointError` otherwise."""
    sd, spec = read_original_checkpoint(path)
    model = build_model(spec)
    check_state_dict(model, sd, spec.source)
    model.load_state_dict(sd, strict=True)
    return model.eval().to(device), spec


def _looks_original(obj) -> bool:
    if not isinstance(obj, Mapping):
        return False
    if "format" in obj or ("model" in obj and "config" in obj):
        return False                                    # a kgn-viz checkpoint
    sd = obj.get("state_dict", obj)
    if not isinstance(sd, Mapping):
        return False
    return any(isinstance(k, str) and (k == FIRST_LAYER_KEY or k == "module." + FIRST_LAYER_KEY) for k in sd)


def is_original_checkpoint(path_or_state) -> bool:
    """True for a checkpoint in the original KGN format (``{'epoch', 'state_dict'}``, a
    ``module.``-prefixed one, or a bare DLA-34 state dict); False for kgn-viz's own checkpoints
    (``{'model', 'config', 'format': 'kgn-viz/1', ...}``) and anything else.

    Accepts a path (read with ``weights_only=True``, memory-mapped where possible; an unreadable
    or unsafe file raises, as :func:`safe_torch_load` does) or an already loaded object."""
    if isinstance(path_or_state, (str, Path)):
        path_or_state = safe_torch_load(path_or_state, mmap=True)
    return _looks_original(path_or_state)
