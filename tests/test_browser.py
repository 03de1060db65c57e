"""The browser view in a real headless Chromium: an exported page (no server, no network) and
a served scene; each screenshot must show the scene, not a blank canvas."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import CONFIGS

pytestmark = pytest.mark.slow
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
         "--window-size=1200,800"]


def screenshot(url: str, out: Path, served: bool = False, ready=None) -> np.ndarray:
    """A served scene arrives over a websocket after the load event: give it virtual time.
    A standalone page draws while it loads (its meshes can take real seconds to parse, many
    more on a loaded machine): with ``ready`` (a test of the picture), the page is shot again
    with a longer budget until the picture is ready or the budgets run out, so the deadline
    is generous and the scene, not the clock, ends the wait."""
    budgets = (15000, 45000, 120000) if ready is not None else (15000,)
    for budget in budgets:
        img = _shoot(url, out, served, budget)
        if ready is None or ready(img):
            break
    return img


def _shoot(url: str, out: Path, served: bool, budget: int) -> np.ndarray:
    if not CHROMIUM:
        if os.environ.get("UDETASK_REQUIRE_BROWSER") == "1":
            pytest.fail("chromium is not installed and UDETASK_REQUIRE_BROWSER=1 "
                        "(apt-get install chromium; .ci/run does it)")
        pytest.skip("chromium is not installed (apt-get install chromium, or set "
                    "UDETASK_REQUIRE_BROWSER=1 to make this a failure)")
    # virtual time runs ahead whenever the page is idle: a generous budget costs little and
    # survives a loaded machine, where the scene arrives over the websocket later
    wait = f"--virtual-time-budget={budget}" if served else f"--timeout={budget}"
    with contextlib.suppress(FileNotFoundError):
        out.unlink()
    subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={out.parent / 'profile'}", wait,
                    f"--screenshot={out}", url], capture_output=True,
                   timeout=60 + budget / 1000, check=False)
    assert out.exists() and out.stat().st_size > 0, "no screenshot"
    keep = os.environ.get("UDETASK_SCREENSHOTS")   # the README's pictures come from here
    if keep:
        Path(keep).mkdir(parents=True, exist_ok=True)
        shutil.copy(out, Path(keep) / out.name)
    import matplotlib.image as mpimg

    return mpimg.imread(out)[..., :3]


def foreground_share(img: np.ndarray) -> float:
    # meshcat's background is a vertical gradient: compare each pixel with its row's median
    background = np.median(img, axis=1, keepdims=True)
    return float((np.abs(img - background).max(axis=2) > 0.15).mean())


def assert_not_blank(img: np.ndarray, share: float = 0.003) -> None:
    assert foreground_share(img) > share, f"blank: {foreground_share(img):.4%} foreground"


def shows_the_scene(img: np.ndarray) -> bool:
    """The readiness test of a two-link picture (what :func:`assert_shows_the_scene` checks)."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    orange = (r > 0.7) & (g > 0.3) & (g < 0.65) & (b < 0.3)
    red = (r > 0.7) & (g < 0.3) & (b < 0.3)
    return foreground_share(img) > 0.003 and orange.sum() > 50 and red.sum() > 10


def assert_shows_the_scene(img: np.ndarray) -> None:
    assert_not_blank(img)
    # the two-link arm's orange link (URDF rgba 0.9 0.5 0.1) and the red smallest-margin marker
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    orange = (r > 0.7) & (g > 0.3) & (g < 0.65) & (b < 0.3)
    red = (r > 0.7) & (g < 0.3) & (b < 0.3)
    assert orange.sum() > 50, f"arm not visible ({orange.sum()} orange pixels)"
    assert red.sum() > 10, f"min-margin marker not visible ({red.sum()} red pixels)"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("viz") / "run"
    subprocess.run([sys.executable, "-m", "udetask", "run", str(CONFIGS / "twolink.yaml"),
                    "--set", "simulation.duration=3", "--out", str(out), "--quiet"],
                   check=True, timeout=300)
    return out


def test_exported_page_opens_offline_and_shows_the_scene(run_dir, tmp_path):
    page = tmp_path / "scene.html"
    proc = subprocess.run([sys.executable, "-m", "udetask", "view", str(run_dir), "--html",
                           str(page), "--no-serve"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    html = page.read_text()
    assert "http://" not in html.split("<script>", 1)[0]     # nothing to fetch in the head
    assert_shows_the_scene(screenshot(page.as_uri(), tmp_path / "twolink-page.png",
                                      ready=shows_the_scene))


def test_served_scene_shows_in_the_browser_and_ctrl_c_stops_it(run_dir, tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "udetask", "view", str(run_dir)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    url = None
    deadline = time.time() + 120
    lines = []
    while time.time() < deadline and url is None:
        line = proc.stderr.readline()
        lines.append(line)
        m = re.search(r"meshcat: (http://\S+)", line)
        if m:
            url = m.group(1)
        if proc.poll() is not None:
            break
    assert url, "".join(lines)
    try:
        assert_shows_the_scene(screenshot(url, tmp_path / "twolink-served.png", served=True,
                                          ready=shows_the_scene))
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert "Traceback" not in err


def test_exported_panda_page_shows_the_arm(tmp_path):
    out = tmp_path / "panda"
    subprocess.run([sys.executable, "-m", "udetask", "run", str(CONFIGS / "panda.yaml"),
                    "--set", "simulation.duration=2", "--out", str(out), "--quiet", "--html",
                    str(tmp_path / "panda.html")], check=True, timeout=300,
                   capture_output=True)
    img = screenshot((tmp_path / "panda.html").as_uri(), tmp_path / "panda-page.png",
                     ready=lambda img: foreground_share(img) > 0.02)
    assert_not_blank(img, share=0.02)             # the white Panda covers a good part
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    assert ((r > 0.85) & (g > 0.85) & (b > 0.85)).sum() > 2000    # its white links
