"""Running one gain set on the study's plants, round by round, on any executor.

The plants are split into ``tune.rounds`` rounds of consecutive indices (the same split for
every trial and whatever runs them, so trials are compared on the same first plants); each
round goes to the executor as the campaign's chunks (:func:`udetask.campaign.execute
.run_chunk`: a run resolves the config with the trial's gains and the plant's values, as a
campaign sample does, and an invalid or failing run is a row, never an exception).  Between
rounds the caller may stop the trial (pruning).
"""

from __future__ import annotations

import itertools
import math
import os
import signal
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import Any

from udetask.campaign.execute import chunk_size, run_chunk
from udetask.errors import UdetaskError
from udetask.interrupts import workers_start_deaf
from udetask.tune.plan import TunePlan


class ExecutorFailed(UdetaskError):
    """A worker or the scheduler was lost: the trial in progress is not a result."""

    exit_code = 1


def rounds(plants: int, count: int) -> list[range]:
    """``plants`` indices in ``count`` rounds of consecutive indices, sizes differing by at
    most one (fewer rounds when there are fewer plants)."""
    count = max(1, min(count, plants))
    edges = [k * plants // count for k in range(count + 1)]
    return [range(a, b) for a, b in itertools.pairwise(edges) if b > a]


def _init_worker(parent: int) -> None:
    """Local workers: Ctrl-C is the parent's; a worker never outlives it."""
    from udetask.interrupts import die_with_parent, worker_listens

    worker_listens(signal.SIG_IGN)                 # Ctrl-C is the parent's
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    die_with_parent(parent)


@contextmanager
def local_pool(workers: int | None) -> Iterator[Executor]:
    """A process pool of ``workers`` processes (default: the machine's cores) for a study."""
    pool = ProcessPoolExecutor(max_workers=workers or os.cpu_count() or 1,
                               initializer=_init_worker, initargs=(os.getpid(),))
    try:
        yield pool
    finally:
        pool.shutdown(wait=False, cancel_futures=True)


#: how often a tune's wait for its plants asks whether Ctrl-C came (its handler only flags)
CUT_POLL_S = 0.05


def run_plants(plan_: TunePlan, data: dict[str, Any], executor: Executor, parallel: int = 1,
               after_round: Callable[[list[dict[str, Any]]], bool] | None = None,
               cut: Callable[[], bool] | None = None) -> tuple[list[dict[str, Any]], bool]:
    """The rows of ``data`` (the config with a trial's gains) on the plants, in plant order,
    and whether every round ran: ``after_round(rows so far)`` returning True stops there.
    A round is cut into at least ``parallel`` tasks (the executor's workers) when it has
    that many plants, else into the campaign's chunks.  ``cut``: asked while the plants run
    (the caller holds Ctrl-C back as a flag); True raises KeyboardInterrupt here, the
    unstarted plants cancelled."""
    size = chunk_size(plan_.plants_plan)
    rows: list[dict[str, Any]] = []
    controller = plan_.controller
    for part in rounds(len(plan_.plants), plan_.tune.rounds):
        items = [(plan_.plants[i], controller) for i in part]
        step = max(1, min(size, math.ceil(len(items) / max(parallel, 1))))
        with workers_start_deaf():             # a local pool forks at its first submit
            futures: list[Future] = [
                executor.submit(run_chunk, data, plan_.plants_plan.base_dir, items[k:k + step])
                for k in range(0, len(items), step)]
        try:
            while wait(futures, timeout=None if cut is None else CUT_POLL_S).not_done:
                if cut is not None and cut():
                    raise KeyboardInterrupt
            if cut is not None and cut():
                raise KeyboardInterrupt
            for fut in futures:
                rows.extend(fut.result())
        except UdetaskError:
            raise
        except Exception as exc:       # a lost worker or scheduler
            first = str(exc).splitlines()[0] if str(exc) else ""
            raise ExecutorFailed(f"a worker or the scheduler failed ({type(exc).__name__}: "
                                 f"{first})") from exc
        finally:
            for fut in futures:
                fut.cancel()
        rows.sort(key=lambda r: r["run"])
        if after_round is not None and len(rows) < len(plan_.plants) and after_round(rows):
            return rows, False
    return rows, True

