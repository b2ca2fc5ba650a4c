"""`kgn-viz serve`: the browser app."""

from __future__ import annotations

from typing import Optional

import typer

from kgn_viz.commands.options import check_rrd_output, decode_options, runtime_option
from kgn_viz.types import DecodeParams


def register(app: typer.Typer) -> None:
    @app.command("serve")
    @decode_options()  # the app's starting decode; its KGN panel changes it live
    def serve(
        host: str = typer.Option("127.0.0.1", help="Interface to listen on (127.0.0.1 = this machine only)."),
        port: int = typer.Option(8080, help="HTTP/websocket port."),
        checkpoint: Optional[str] = typer.Option(None, help="Model checkpoint (default: assets/kgn.pt)."),
        scene: Optional[str] = typer.Option(
            None, help="Start scene: an RGB-D file, or single[:SEED[:VIEW]] / multi[:SEED[:VIEW]] (default single:0:0)."
        ),
        rrd: str = typer.Option("auto", help="Recording: 'auto' (recordings/<time>_<source>.rrd), 'off', or a path."),
        runtime: str = runtime_option(),
        *,
        params: DecodeParams,
    ) -> None:
        """Start the KGN viewer in the browser: live decode, predicted vs ground-truth grippers, metrics."""
        from kgn_viz.app.server import run_app
        from kgn_viz.app.sources import parse_scene_arg
        from kgn_viz.types import FrameError

        try:
            parse_scene_arg(scene)  # fail before the server starts, with the reason
        except FrameError as e:
            raise typer.BadParameter(str(e), param_hint="--scene") from None
        check_rrd_output(rrd, "app")  # a recording path that cannot be written fails now, not later
        run_app(host=host, port=port, checkpoint=checkpoint, scene=scene, rrd=rrd, params=params, runtime=runtime)
