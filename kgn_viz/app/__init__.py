"""The viser browser app (``kgn-viz serve`` / ``python app.py``).

- state.py: AppState, the viser-free logic (cached network outputs, re-decode on change)
- sources.py: generator and file sources
- models.py: network / ground-truth labels forward functions
- scene_layers.py, colors.py, images.py: 3D layers, colours and legend, 2D overlays
- panels.py: the GUI handles, one typed builder per folder / tab; text.py: the panels' markdown
- server.py: KgnApp, the wiring
- simulation.py: pybullet trials of the shown grasps, played back in the 3D view
- upload_guard.py: the browser upload's size and name checks
"""

from kgn_viz.app.state import AppState

__all__ = ["AppState", "KgnApp", "run_app"]


def __getattr__(name):  # keep `import kgn_viz.app` free of viser until the server is needed
    if name in ("KgnApp", "run_app"):
        from kgn_viz.app import server

        return getattr(server, name)
    raise AttributeError(name)
