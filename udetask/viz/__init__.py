"""The browser view (meshcat): a served scene or a standalone HTML page of a run.

``scene`` draws a run, ``server`` runs meshcat's server as a child that dies with udetask and
listens on one address, ``page`` checks and writes the standalone page, ``browser`` opens it,
``show`` puts them together.  Names are imported on first use, so the server child (``python
-m udetask.viz.server``) loads neither Pinocchio nor the scene.
"""

from __future__ import annotations

_PUBLIC = {
    "ROOT": "udetask.viz.scene", "build_scene": "udetask.viz.scene",
    "sample_frames": "udetask.viz.scene",
    "show_result": "udetask.viz.show",
    "check_page": "udetask.viz.page", "write_page": "udetask.viz.page",
    "start_server": "udetask.viz.server", "LOOPBACK": "udetask.viz.server",
    "open_in_browser": "udetask.viz.browser",
}
__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    if name in _PUBLIC:
        import importlib

        value = getattr(importlib.import_module(_PUBLIC[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'udetask.viz' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_PUBLIC])
