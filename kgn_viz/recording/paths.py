"""Where a recording goes: the ``--rrd PATH|off`` option and default ``recordings/<time>_<source>.rrd`` names."""

from __future__ import annotations

import re
from datetime import datetime
from pathlib import Path

from kgn_viz.settings import recordings_dir

OFF_VALUES = frozenset({"off", "none", "no", "false", "0", "disable", "disabled"})
# ------------------------------------------------------------------------------ paths / CLI
def slug(text: str, limit: int = 40) -> str:
    s = re.sub(r"[^A-Za-z0-9._-]+", "-", str(text)).strip("-._")
    return (s or "run")[:limit]



def default_rrd_path(source: str, directory: str | Path | None = None, when: datetime | None = None) -> Path:
    """``recordings/<YYYYmmdd-HHMMSS>_<source>.rrd`` under the working directory
    (:func:`kgn_viz.settings.recordings_dir`; a numeric suffix keeps names unique)."""
    d = Path(directory) if directory is not None else recordings_dir()
    src = Path(str(source)).stem if ("/" in str(source) or "\\" in str(source)) else str(source)
    base = f"{(when or datetime.now()).strftime('%Y%m%d-%H%M%S')}_{slug(src)}"
    path = d / f"{base}.rrd"
    i = 1
    while path.exists():
        path = d / f"{base}-{i}.rrd"
        i += 1
    return path


def resolve_rrd_option(rrd_option: str | Path | None, source: str) -> Path | None:
    """``--rrd`` value -> file path, or None for "off". None/"" /"auto" -> the default path;
    an existing directory -> a default-named file inside it."""
    if rrd_option is None:
        return default_rrd_path(source)
    opt = str(rrd_option).strip()
    if opt.lower() in OFF_VALUES:
        return None
    if opt == "" or opt.lower() in ("auto", "default", "on"):
        return default_rrd_path(source)
    p = Path(opt).expanduser()
    if p.is_dir() or opt.endswith(("/", "\\")):
        return default_rrd_path(source, directory=p)
    if p.suffix.lower() != ".rrd":
        p = p.with_name(p.name + ".rrd")
    return p
