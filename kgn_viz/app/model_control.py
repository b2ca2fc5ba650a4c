"""The Model panel: which checkpoint runs, and a second one on the same frame.

Choosing a model loads it (once: loaded models are kept), outside the state lock, then runs it on
the shown frame once; every decode setting then re-decodes its cached outputs, as for the shipped
model. The decode starts from the one the model serves (an original KGN checkpoint: the original's
own, box keypoints only). *Compare with* runs a second model on every frame with its own decode and
draws its grasps as their own layer, with its own row in Metrics. A checkpoint that cannot be read
is a notification naming the problem; the shown model and frame stay.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

from kgn_viz.settings import DEFAULT_CHECKPOINT, MODEL_SUFFIXES, models_dir
from kgn_viz.app.callbacks import Callbacks
from kgn_viz.app.loading import FrameLoader
from kgn_viz.app.panels import NO_COMPARE, ModelPanel
from kgn_viz.app.render import Renderer
from kgn_viz.app.state import AppState


@dataclass(frozen=True)
class ModelChoice:
    """One entry of the Model list: a checkpoint file and the runtime it runs in (None: the app's ``--runtime``)."""

    path: Path
    runtime: str | None = None


# The shipped weights in float32 beside their int8 default: *Compare with* it shows what int8 changes on a frame.
FLOAT_LABEL = f"shipped, float32 ({Path(DEFAULT_CHECKPOINT).name})"


def model_choices(checkpoint: str | Path | None = None, folder: Path | None = None,
                  float_twin: bool = False) -> dict[str, ModelChoice]:
    """Model-choice label -> checkpoint and runtime: the given ``checkpoint`` (else the shipped one) first, then
    the shipped one (and with ``float_twin`` its float32 run, ``FLOAT_LABEL``), then every ``*.pt`` /
    ``*.pth`` in ``models/`` (``settings.models_dir``); each file once in the app's runtime."""
    out: dict[str, ModelChoice] = {}

    def add(path: Path, label: str) -> None:
        if path.resolve() not in {c.path.resolve() for c in out.values() if c.runtime is None}:
            out[label if label not in out else f"{label} ({path.parent.name})"] = ModelChoice(path)

    if checkpoint:
        add(Path(checkpoint), Path(checkpoint).name)
    add(Path(DEFAULT_CHECKPOINT), f"shipped ({Path(DEFAULT_CHECKPOINT).name})")
    if float_twin:  # the same file in another runtime
        out[FLOAT_LABEL] = ModelChoice(Path(DEFAULT_CHECKPOINT), "onnx")
    folder = models_dir() if folder is None else folder
    if folder.is_dir():
        for p in sorted(folder.iterdir()):
            if p.suffix in MODEL_SUFFIXES and p.is_file():
                add(p, p.name)
    return out


class ModelControl:
    """Binds the Model panel; ``choices`` maps its labels to checkpoints and runtimes (``model_choices``)."""

    def __init__(self, state: AppState, panel: ModelPanel, callbacks: Callbacks, renderer: Renderer,
                 loader: FrameLoader, choices: dict[str, ModelChoice], runtime: str) -> None:
        self.state, self.panel, self.callbacks, self.renderer, self.loader = state, panel, callbacks, renderer, loader
        self.choices, self.runtime = dict(choices), runtime
        self._loaded: dict[str, object] = {}  # label -> app.models.LoadedModel
        self._load_lock = threading.Lock()  # one load at a time (each takes seconds and memory)

    def adopt(self, model) -> None:
        """The model loaded at start-up: kept, chosen in the dropdown, described."""
        self._loaded[model.label] = model
        with self.callbacks.programmatic():
            if model.label in self.choices:
                self.panel.model.value = model.label
        self.panel.note.content = model.note()

    def get(self, label: str):
        """The loaded model for a dropdown label, loading it the first time (outside the state lock)."""
        from kgn_viz.app.models import load_model  # lazy: torch, as at start-up

        with self._load_lock:
            if label not in self._loaded:
                choice = self.choices.get(label)
                if choice is None:
                    raise ValueError(f"{label}: not in the model list")
                self._loaded[label] = load_model(choice.path, label=label, runtime=choice.runtime or self.runtime)
            return self._loaded[label]

    def bind(self) -> None:
        panel, callbacks = self.panel, self.callbacks

        @panel.model.on_update
        @callbacks.unlocked
        def _(event) -> None:
            self.choose(panel.model.value, event)

        @panel.compare.on_update
        @callbacks.unlocked
        def _(event) -> None:
            self.compare(panel.compare.value, event)

        panel.show_compare.on_update(callbacks.locked(lambda _e: self.renderer.draw_visibility()))

    def choose(self, label: str, event=None) -> bool:
        """Run the model ``label`` on the shown frame (and every later one). Returns success."""
        previous = self.state.model
        self.renderer.set_status(f"loading {label}&hellip;")
        try:
            model = self.get(label)
        except Exception as e:
            self.callbacks.notify(event, f"Could not load {label}", f"{type(e).__name__}: {e} (the current model is kept)")
            with self.state.lock, self.callbacks.programmatic():
                if previous is not None:
                    self.panel.model.value = previous.label
                self.renderer.draw_status()
            return False
        with self.state.lock:
            self.state.set_model(model)
            self.panel.note.content = model.note()
        if self.state.frame is not None:  # the same frame again, through the new network (once)
            return self.loader.load_or_keep(event, lambda: self.state.frame, self.state.source_label)
        return True

    def compare(self, label: str, event=None) -> bool:
        """Run ``label`` beside the shown model on every frame (NO_COMPARE: stop)."""
        comparison = None
        try:
            if label != NO_COMPARE:
                comparison = self.state.comparison_for(self.get(label))
                frame, index = self.state.frame, self.state.frame_index
                if frame is not None:  # the slow forward before the lock; set_comparison then reuses it
                    comparison.run(frame, index)
        except Exception as e:
            self.callbacks.notify(event, f"Could not load {label}", f"{type(e).__name__}: {e}")
            with self.state.lock, self.callbacks.programmatic():
                self.panel.compare.value = NO_COMPARE
            return False
        with self.state.lock:
            self.state.set_comparison(comparison)
            if self.state.frame is not None:
                self.renderer.render(decode=True)
        if comparison is not None and comparison.error:
            self.callbacks.notify(event, f"{label} failed on this frame", comparison.error, color="yellow")
        return True
