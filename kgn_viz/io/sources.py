"""Where openable frames are: the recordings folder, the KGN demo frames, any folder (by name; nothing is read)."""

from __future__ import annotations

import os
from pathlib import Path

from kgn_viz.io.frames import _DEMO_RE, scan_frames
from kgn_viz.settings import REPO_ROOT, recordings_dir as recordings_dir_default

DEMO_ENV = "KGN_VIZ_DEMO_DIR"
DEMO_DIR = REPO_ROOT / "assets" / "kgn_demo"  # two frames of the original KGN demo (see its NOTICE.md)



def list_sources(recordings_dir: str | Path | None = None, demo_dir: str | Path | None = None) -> list[tuple[str, Path]]:
    """Openable frames: files in ``recordings/`` (newest first) and the KGN demo frames.

    ``recordings/`` is :func:`kgn_viz.settings.recordings_dir` (under the working directory) by
    default. The demo folder is ``$KGN_VIZ_DEMO_DIR`` if set, else the two frames shipped in
    ``<repo>/assets/kgn_demo``. Missing folders give no entries. Labels are for a dropdown.
    """
    rec = Path(recordings_dir) if recordings_dir is not None else recordings_dir_default()
    out = [(f"recordings/{p.relative_to(rec).as_posix()}", p) for p in _newest_first(scan_frames(rec))]
    demo = Path(demo_dir) if demo_dir is not None else find_demo_dir()
    if demo is not None and demo.resolve() != rec.resolve():
        out += [(_demo_label(p, demo), p) for p in scan_frames(demo)]
    return out


def find_frames(root: str | Path) -> list[Path]:
    """Every openable frame under a folder (any supported format; a KGN demo frame once, as its colour image)."""
    return scan_frames(Path(root))


def _newest_first(paths: list[Path]) -> list[Path]:
    def mtime(p: Path) -> float:
        try:
            return p.stat().st_mtime
        except OSError:
            return 0.0
    return sorted(paths, key=lambda p: (-mtime(p), p.as_posix()))


def _demo_label(p: Path, root: Path) -> str:
    m = _DEMO_RE.match(p.name)
    sub = p.parent.relative_to(root).as_posix()
    where = "" if sub == "." else f" ({sub})"
    return f"KGN demo frame {m.group(2)}{where}" if m else f"KGN demo: {p.relative_to(root).as_posix()}"


def find_demo_dir() -> Path | None:
    """``$KGN_VIZ_DEMO_DIR``, else the repository's ``assets/kgn_demo``; None if it is not a folder."""
    env = os.environ.get(DEMO_ENV)
    d = Path(env).expanduser() if env else DEMO_DIR
    return d if d.is_dir() else None



