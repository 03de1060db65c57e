"""The library's front door: one call from a config file to a result.

    from udetask import simulate
    result = simulate("configs/twolink.yaml", ["simulation.duration=5"])
    print(result.metrics().rms_error)
    result.plot()
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from udetask.config import Config
from udetask.loading import load_config
from udetask.results.result import SimResult
from udetask.spec import RunSpec, resolve


def prepare(config: str | Path | Config, overrides: Sequence[str] = (),
            controller: str | None = None) -> RunSpec:
    """Load (unless given a :class:`Config`), validate and resolve one run."""
    cfg = config if isinstance(config, Config) else load_config(config, list(overrides))
    return resolve(cfg, controller)


def simulate(config: str | Path | Config, overrides: Sequence[str] = (),
             controller: str | None = None) -> SimResult:
    """Validate, resolve and run ``config`` (a file, or a loaded :class:`Config`)."""
    return prepare(config, overrides, controller).run()
