"""The CLI's subcommands; each module has ``register(app)``. Options shared by several live here.

Command bodies import the package's heavy parts (torch ~8 s to import here, rerun ~2 s,
pybullet, viser) inside the command, the one place lazy imports are the rule: `kgn-viz --help`
and each command start without the others' dependencies (kgn_viz/cli.py registers all six).
"""

from __future__ import annotations

import typer

from kgn_viz.refine import check_mode


def refine_option(default: str = "off"):
    """``--depth-refine off|surface|learned`` (serve, predict, eval, ablate)."""
    return typer.Option(
        default, "--depth-refine",
        help="Depth scale refinement: off | surface (the paper: center on the observed depth) | "
        "learned (observed depth + the network's dz offset).",
        callback=_check_refine,
    )


def _check_refine(value: str) -> str:
    try:
        return check_mode(value)
    except ValueError as e:
        raise typer.BadParameter(str(e)) from e


def check_network(predictor, params) -> None:
    """BadParameter when the checkpoint cannot serve the decode parameters (no dz head)."""
    try:
        predictor.check_params(params)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="--depth-refine") from e
