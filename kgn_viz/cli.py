"""`kgn-viz` command line: one typer app; each subcommand lives in kgn_viz/commands/<name>.py.

Each command module exposes ``register(app)`` and imports its heavy dependencies
inside the command body, so `kgn-viz --help` stays fast.
"""

from __future__ import annotations

import importlib
import sys

import typer

COMMANDS = ("serve", "generate", "train", "predict", "eval", "ablate", "export")

app = typer.Typer(add_completion=False, no_args_is_help=True, help="Inspect and debug Keypoint-GraspNet grasps.")

for _name in COMMANDS:
    try:
        importlib.import_module(f"kgn_viz.commands.{_name}").register(app)
    except ModuleNotFoundError as _e:  # a command not built yet must not break the others
        if _e.name != f"kgn_viz.commands.{_name}":
            raise


def main(argv: list[str] | None = None) -> None:
    app(args=argv if argv is not None else sys.argv[1:], prog_name="kgn-viz")


if __name__ == "__main__":
    main()
