"""Browser uploads: a file name and its bytes -> ``RGBDFrame``, with the name made safe to store.

Messages name the uploaded file as the user named it, never a server path.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

from kgn_viz.io.frames import load_frame, scrub_temp_paths
from kgn_viz.limits import DEFAULT_LIMITS, ENV_PREFIX, Limits, size_text
from kgn_viz.types import FrameError, RGBDFrame

UPLOAD_NAME_CHARS = 100  # longest file name an upload is stored under



def upload_name(name: str) -> tuple[str, str]:
    """(name shown in messages, safe file name to store it under) for an uploaded file's name.

    The stored name keeps the extension (the format follows from it) and only
    ``[A-Za-z0-9._-]``, at most ``UPLOAD_NAME_CHARS`` long; ``..``, ``/`` and the like never
    reach the file system.
    """
    base = str(name).replace("\\", "/").rsplit("/", 1)[-1].strip()
    if base in ("", ".", ".."):
        base = "upload"
    shown = base if len(base) <= 60 else base[:40] + "..." + base[-16:]
    safe = re.sub(r"[^A-Za-z0-9._-]", "_", base).lstrip(".") or "upload"
    stem, dot, ext = safe.rpartition(".")
    if not dot or len(ext) > 16:
        stem, ext = safe, ""
    keep = UPLOAD_NAME_CHARS - len(ext) - 1
    safe = (stem[:keep] or "upload") + (f".{ext}" if ext else "")
    return shown, safe


def load_bytes(name: str, data: bytes, limits: Limits | None = None, **opts) -> RGBDFrame:
    """Load an uploaded file (browser upload: a filename and its bytes).

    A single ``.npz`` or ``.rrd`` is the main case; a ``.zip`` can carry a PNG trio or KGN demo
    files. Messages name the uploaded file, never a server path. The upload's size bound is
    ``limits.max_upload_bytes``; ``opts`` go to :func:`load_frame`.
    """
    lim = DEFAULT_LIMITS if limits is None else limits
    max_bytes = lim.max_upload_bytes
    shown, safe = upload_name(name)
    if len(data) > max_bytes:
        raise FrameError(
            f"{shown}: upload is {size_text(len(data))}, over the size limit of {size_text(max_bytes)} "
            f"(set {ENV_PREFIX}MAX_UPLOAD_BYTES to raise it)"
        )
    with tempfile.TemporaryDirectory(prefix="kgn_upload_") as tmp:
        p = Path(tmp) / safe
        try:
            p.write_bytes(data)
            # inside, files obey the file limit and archives the unpacked-size limit
            frame = load_frame(p, limits=lim.with_(max_file_bytes=max(max_bytes, lim.max_file_bytes)), **opts)
        except (FrameError, OSError) as e:
            msg = str(e) if isinstance(e, FrameError) else f"{safe}: {e.strerror or type(e).__name__}"
            raise FrameError(scrub_temp_paths(msg, Path(tmp), "the upload", safe, shown)) from None
    frame.meta["source"] = f"upload:{shown}"
    return frame
