"""Showing a run: draw its scene on a server child, write the standalone page, serve it until
Ctrl-C (which closes the viewer, not an interruption of anything), and stop the server."""

from __future__ import annotations

import contextlib
import os
import sys
from pathlib import Path
from typing import Any

from udetask.errors import ResultsError
from udetask.interrupts import clear
from udetask.results import SimResult
from udetask.robot import Robot
from udetask.viz.browser import open_in_browser
from udetask.viz.page import write_page
from udetask.viz.scene import build_scene
from udetask.viz.server import LOOPBACK, ViewerServerError, start_server


def _connect(zmq_url: str):
    """A meshcat Visualizer talking to an already running server (meshcat's banner, printed
    on stdout, is dropped: the URL is printed when serving)."""
    import meshcat

    with open(os.devnull, "w") as devnull, contextlib.redirect_stdout(devnull):
        return meshcat.Visualizer(zmq_url=zmq_url)


def show_result(robot: Robot, result: SimResult, *, html: Path | None = None,
                serve: bool = True, open_browser: bool = False,
                host: str = LOOPBACK) -> dict[str, Any]:
    """Draw ``result``; write ``html`` if given; with ``serve``, keep the server on ``host``
    up until Ctrl-C (printing the URL it binds).  ``open_browser`` opens the served URL, or
    the written page when not serving.  The server is stopped on return, on any error, and
    (being a child that dies with this process) on any signal."""
    if result.time.size == 0:
        raise ResultsError("results", f"the run logged no sample to show (it ended "
                           f"{result.status} at t={result.t_end:g}: {result.reason or '-'})")
    server = start_server(host)
    vis = None
    try:
        vis = _connect(server.zmq_url)
        info = build_scene(vis, robot, result)
        if html is not None:
            write_page(vis.static_html(), html)
            print(f"wrote {html} (standalone page, opens with no server or network)",
                  file=sys.stderr)
        if not serve:
            if open_browser and html is not None:
                open_in_browser(Path(html).resolve().as_uri())
            return info
        try:        # from the moment the URL is shown, Ctrl-C closes the viewer
            print(f"meshcat: {server.web_url}  (the run is animated in real time; Ctrl-C to "
                  f"stop)", file=sys.stderr)
            print(f"smallest margin {info['min_margin']:.4f} m on axis "
                  f"{info['min_margin_axis']} at t={info['min_margin_time']:.2f} s (red "
                  f"marker); {info['violations']} samples outside the box", file=sys.stderr,
                  flush=True)
            if open_browser:
                open_in_browser(server.web_url)
            code = server.wait()
        except KeyboardInterrupt:
            clear()                 # Ctrl-C closed the viewer: nothing was interrupted
            print("viewer closed", file=sys.stderr)
            return info
        raise ViewerServerError(f"the viewer's server stopped by itself (exit code {code})")
    finally:
        if vis is not None:
            with contextlib.suppress(Exception):
                vis.window.zmq_socket.close(linger=0)
        server.stop()
