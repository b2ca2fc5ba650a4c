"""`kgn-viz export --onnx OUT [--int8]`: write the network as ONNX (what the Predictor runs in ONNX Runtime)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer


def register(app: typer.Typer) -> None:
    @app.command("export")
    def export(
        onnx: Path = typer.Option(Path("kgn.onnx"), "--onnx", help="Output .onnx file."),
        checkpoint: Optional[Path] = typer.Option(None, "--checkpoint", help="Network checkpoint (default assets/kgn.pt)."),
        check: bool = typer.Option(True, "--check/--no-check", help="Run the file in ONNX Runtime on a random input and compare with PyTorch."),
        int8: bool = typer.Option(False, "--int8", help="Write the int8 graph (static quantization calibrated on "
                                  "generated frames, about 10 s) and its .json beside it; --runtime auto runs "
                                  "assets/kgn_int8.onnx for the shipped weights."),
    ) -> None:
        """Export the network to ONNX: input x (1, 4, H, W) normalised and padded to the model's multiple,
        one output per head (hm after its sigmoid), H and W dynamic."""
        import numpy as np

        from kgn_viz.commands.options import load_predictor
        from kgn_viz.network.int8 import write_graph
        from kgn_viz.network.onnx import (OPSET, OnnxNetwork, RuntimeUnavailable, cached_export, export_onnx,
                                          max_difference)

        pred = load_predictor(checkpoint, "torch")
        if not hasattr(pred, "config"):
            raise typer.BadParameter("export writes kgn-viz's own networks; this is an original KGN checkpoint",
                                     param_hint="--checkpoint")
        try:
            data = write_graph(pred.model, onnx)[0] if int8 else export_onnx(pred.model, onnx)
        except (RuntimeUnavailable, OSError) as e:
            raise typer.BadParameter(str(e), param_hint="--onnx") from e
        kind = "int8" if int8 else "float32"
        msg = (f"wrote {onnx} ({len(data) / 1e6:.1f} MB, {kind}, model {pred.config.name}, opset {OPSET}, "
               f"input x: 1 x 4 x H x W)")
        if check:
            pm = pred.config.pad_multiple
            x = np.random.default_rng(0).standard_normal((1, 4, 15 * pm, 20 * pm)).astype(np.float32)
            try:
                net = OnnxNetwork(data)
                if int8:  # an int8 graph is not equal to float32: say how far its scores are
                    ref = OnnxNetwork(cached_export(pred.model)[0])  # write_graph's own float export
                    err = float(np.median(np.abs(net(x)["hm"] - ref(x)["hm"])))
                    msg += f"; int8 vs float32 scores: median abs difference {err:.2e}"
                else:
                    msg += f"; ONNX Runtime vs PyTorch: max abs difference {max_difference(pred.model, net, x):.2e}"
            except RuntimeUnavailable as e:
                raise typer.BadParameter(str(e), param_hint="--check") from e
        typer.echo(msg)
