"""Tuning: gains chosen by Optuna for robustness over many plants, resumable, on one machine
or many.

    from udetask import tune
    plan = tune.plan("configs/twolink-tune.yaml")
    result = tune.run(plan, trials=30, out="results/twolink-tune")   # a local process pool
    result = tune.run(plan, executor=client.get_executor())          # a Dask cluster

``udetask tune CONFIG`` does the same from the command line.  Every trial runs the same
plants (a campaign's samples drawn once from ``tune.seed``: common random numbers) with its
gains; :mod:`.plan` checks the section, :mod:`.objective` says how trials are compared,
:mod:`.evaluate` runs the plants, :mod:`.study` holds the Optuna study, :mod:`.report` writes
the results and :mod:`.folder` guards ``DIR``.
"""

from __future__ import annotations

import contextlib
from concurrent.futures import Executor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from udetask.interrupts import deferred
from udetask.tune.plan import TunePlan, plan

__all__ = ["TunePlan", "TuneResult", "plan", "run"]


@dataclass
class TuneResult:
    """What :func:`run` did: the Optuna study, the trials table (a DataFrame), the best trial
    (None before any is complete), this call's counts and the results summary."""

    study: Any
    trials: Any
    best: Any
    outcome: Any
    summary: dict[str, Any]
    folder: Path | None


def run(spec: TunePlan | str | Path, trials: int | None = None, *,
        out: str | Path | None = None, storage: str | None = None,
        executor: Executor | None = None, workers: int | None = None, parallel: int | None = None,
        progress: Any = None) -> TuneResult:
    """Run the study of ``spec`` (a :class:`TunePlan` or a config file) until it holds
    ``trials`` finished trials (default ``tune.trials``).  The study lives in ``storage`` (an
    Optuna URL), else in ``out/study.db``, else in memory.  With ``out`` the results are
    written there (``best.yaml``, ``trials.parquet``, ``plants.parquet``, ``report.md``).
    ``executor`` is any ``concurrent.futures.Executor`` running ``parallel`` tasks at once
    (default: a local pool of ``workers`` processes)."""
    import os

    from udetask.tune import folder as folders
    from udetask.tune import report
    from udetask.tune.evaluate import local_pool
    from udetask.tune.study import Tuner, best_trial, creation_lock, open_study, storage_of

    plan_ = spec if isinstance(spec, TunePlan) else plan(spec)
    trials = trials or plan_.tune.trials
    folder = folders.prepare(out, plan_) if out is not None else None
    if storage is None and folder is not None:
        storage = folders.default_storage(folder)
    with creation_lock(storage):
        if storage is None:
            import optuna

            store: Any = optuna.storages.InMemoryStorage()
        else:
            store = storage_of(storage)
        study = open_study(plan_, store)
    with contextlib.ExitStack() as stack:
        if executor is None:
            workers = workers or os.cpu_count() or 1
            executor = stack.enter_context(local_pool(workers))
            parallel = workers
        parallel = parallel or 1
        tuner = Tuner(plan_, study, executor, parallel, progress)
        try:
            outcome = tuner.run(trials)   # Ctrl-C: the finished trials are in the study
        except KeyboardInterrupt:         # the cut trial is told (interrupted), the rest kept
            outcome = tuner.outcome
            outcome.stopped = "interrupted"
        summary: dict[str, Any] = {}
        if folder is not None:            # whole once begun; after an interrupt, no more runs
            with deferred() as came, folders.locked(folder):
                summary = report.write(folder, plan_, study, outcome, executor, parallel,
                                       simulate=not outcome.stopped)
            if came[0] and not outcome.stopped:
                outcome.stopped = "interrupted"
    return TuneResult(study, report.trials_table(plan_, study), best_trial(plan_, study),
                      outcome, summary, folder)
