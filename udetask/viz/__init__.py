"""The browser view (meshcat): live server or standalone HTML of a run."""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
import time
import webbrowser
from pathlib import Path
from typing import Any

from udetask.errors import ResultsError
from udetask.results import SimResult
from udetask.robot import Robot
from udetask.viz.scene import ROOT, build_scene, sample_frames

__all__ = ["ROOT", "build_scene", "open_visualizer", "sample_frames", "show_result",
           "write_html"]


def open_visualizer(zmq_url: str | None = None):
    """A meshcat Visualizer with its own server subprocess (the viewer files ship with the
    meshcat package: nothing is fetched).  meshcat's own banner is dropped: the CLI prints the
    URL when it serves."""
    import meshcat

    with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
        return meshcat.Visualizer(zmq_url=zmq_url)


def write_html(vis, path: Path) -> Path:
    """The current scene as one standalone HTML page (viewer code inlined), written atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    html = vis.static_html()
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    with os.fdopen(fd, "w") as fh:
        fh.write(html)
    os.chmod(tmp, 0o644)
    os.replace(tmp, path)
    return path


def _close(vis) -> None:
    proc = getattr(vis.window, "server_proc", None)
    if proc is not None:
        proc.terminate()
        with contextlib.suppress(Exception):
            proc.wait(timeout=5)


def show_result(robot: Robot, result: SimResult, *, html: Path | None = None,
                serve: bool = True, open_browser: bool = False) -> dict[str, Any]:
    """Draw ``result``; write ``html`` if given; with ``serve``, keep the server up until
    Ctrl-C (printing its URL)."""
    if result.time.size == 0:
        raise ResultsError("results", f"the run logged no sample to show (it ended "
                           f"{result.status} at t={result.t_end:g}: {result.reason or '-'})")
    vis = open_visualizer()
    try:
        info = build_scene(vis, robot, result)
        if html is not None:
            write_html(vis, html)
            print(f"wrote {html} (standalone page, opens with no server or network)",
                  file=sys.stderr)
        if serve:
            url = vis.url()
            print(f"meshcat: {url}  (the run is animated in real time; Ctrl-C to stop)",
                  file=sys.stderr)
            print(f"smallest margin {info['min_margin']:.4f} m on axis {info['min_margin_axis']}"
                  f" at t={info['min_margin_time']:.2f} s (red marker); "
                  f"{info['violations']} samples outside the box", file=sys.stderr)
            if open_browser:
                webbrowser.open(url, new=2)
            try:
                while True:
                    time.sleep(0.5)
            except KeyboardInterrupt:
                print("stopped", file=sys.stderr)
        return info
    finally:
        _close(vis)
