"""Results as plain data: a run's time series (:class:`SimResult`), its metrics
(:class:`RunMetrics`), folders on disk, figures and the one number formatter.

This package imports nothing from the simulation loop or the controllers: the loop fills a
:class:`SimResult`; metrics, figures, the browser view and the command line read it.
"""

from udetask.results.folders import (
    AtomicFolder,
    WrittenRun,
    atomic_folder,
    load_run,
    write_run,
    write_run_files,
)
from udetask.results.format import number, numbers
from udetask.results.metrics import RunMetrics, plain_json
from udetask.results.result import CORE_COLUMNS, SimResult

__all__ = ["CORE_COLUMNS", "AtomicFolder", "RunMetrics", "SimResult", "WrittenRun",
           "atomic_folder", "load_run", "number", "numbers", "plain_json", "write_run",
           "write_run_files"]
