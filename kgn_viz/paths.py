"""Where kgn-viz writes by default: ``recordings/`` under the current working directory.

Never inside the installed package (a site-packages folder is no place for user data); started
from the repository's root, as the README does, it is the repository's own ``recordings/``.
``KGN_VIZ_RECORDINGS`` overrides it. Read at call time, so it follows the working directory.
"""

from __future__ import annotations

import os
from pathlib import Path

RECORDINGS_ENV = "KGN_VIZ_RECORDINGS"


def recordings_dir() -> Path:
    env = os.environ.get(RECORDINGS_ENV)
    return Path(env).expanduser() if env else Path.cwd() / "recordings"
