"""`kgn-viz export --onnx OUT`: write the network as ONNX (what the Predictor runs in ONNX Runtime)."""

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
    ) -> None:
        """Export the network to ONNX: input x (1, 4, H, W) normalised and padded to the model's multiple,
        one output per head (hm after its sigmoid), H and W dynamic."""
        import numpy as np

        from kgn_viz.commands.options import load_predictor
        from kgn_viz.network.onnx import OPSET, OnnxNetwork, RuntimeUnavailable, export_onnx, max_difference

        pred = load_predictor(checkpoint, "torch")
        try:
            data = export_onnx(pred.model, onnx)
        except (RuntimeUnavailable, OSError) as e:
            raise typer.BadParameter(str(e), param_hint="--onnx") from e
        msg = f"wrote {onnx} ({len(data) / 1e6:.1f} MB, model {pred.config.name}, opset {OPSET}, input x: 1 x 4 x H x W)"
        if check:
            pm = pred.config.pad_multiple
            x = np.random.default_rng(0).standard_normal((1, 4, 15 * pm, 20 * pm)).astype(np.float32)
            try:
                err = max_difference(pred.model, OnnxNetwork(data), x)
            except RuntimeUnavailable as e:
                raise typer.BadParameter(str(e), param_hint="--check") from e
            msg += f"; ONNX Runtime vs PyTorch: max abs difference {err:.2e}"
        typer.echo(msg)
