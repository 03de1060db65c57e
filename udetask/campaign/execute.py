"""Running a campaign: chunks of runs on any ``concurrent.futures`` executor, every finished
run appended to disk at once, resumable.

The parent resolves the plan once; workers receive the config's plain data and their samples,
apply the samples, validate, resolve and simulate each run, and return one row of scalars per
run (:func:`~udetask.campaign.planning.row_of`).  A run whose config a sample makes invalid
becomes a row with status ``invalid``; one that raises, a row with status ``error``; neither
stops the campaign.  Runs
are grouped into chunks of at least :data:`CHUNK_SECONDS` of estimated work, so a scheduler's
per-task overhead (1-4 ms for Dask here) stays small.

The folder (:mod:`udetask.campaign.store`) receives each chunk's rows as it finishes; running
the same command again runs only what is missing.  Ctrl-C, a killed worker or a lost scheduler
stop the campaign with every finished run kept; on a local pool Ctrl-C (or SIGTERM) also stops
the runs in progress at their next step, so it ends without waiting for the chunks in flight.
Samples are drawn as chunks are submitted, never all at once, so memory holds the finished
rows and a few chunks in flight.
"""

from __future__ import annotations

import contextlib
import copy
import functools
import itertools
import json
import math
import os
import shutil
import signal
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from udetask.campaign.planning import CampaignPlan, configured, identity, input_files, row_of
from udetask.campaign.sampling import Sample, iter_samples, sample_at
from udetask.config import read_yaml, set_dotted, set_value
from udetask.errors import ConfigError, UdetaskError, UnknownKeyError
from udetask.interrupts import (
    as_flag,
    die_with_parent,
    interrupted,
    request_interrupt,
    worker_listens,
    workers_start_deaf,
)
from udetask.loading import config_from_dict
from udetask.results.metrics import plain_json

if TYPE_CHECKING:
    from udetask.campaign.store import Store
    from udetask.spec import Parts

#: the least estimated work per chunk, seconds
CHUNK_SECONDS = 0.1
#: an estimate of one RK4 step's cost with the compiled engine, for chunking (s)
STEP_SECONDS = 2e-5
#: how long to wait, after Ctrl-C, for the chunks already running to return (their runs stop
#: at their next step on a local pool; on a cluster they finish)
DRAIN_SECONDS = 60.0


def plan(config_file: str | Path, overrides: Iterable[str] = ()) -> CampaignPlan:
    """Read, validate and resolve the campaign of ``config_file`` (its ``campaign:`` section,
    with ``overrides`` applied as ``--set`` would).  Every varied key is checked against the
    schema with a drawn value, so a typo is one error before anything runs."""
    from udetask.campaign.checks import check_plan
    from udetask.controllers.registry import get_controller
    from udetask.spec import resolve

    path = Path(config_file)
    data = read_yaml(path)
    for item in overrides:
        set_dotted(data, item)
    base_dir = str(path.resolve().parent)
    cfg = config_from_dict(data, Path(base_dir))
    if cfg.campaign is None:
        raise ConfigError("campaign", f"{path} has no campaign section; add one (see "
                          "configs/twolink-montecarlo.yaml) or set it with --set "
                          "'campaign={runs: 20, vary: {...}}'")
    campaign = cfg.campaign
    controllers = tuple(campaign.controllers or [cfg.controller.name])
    for name in controllers:
        get_controller(name, "campaign.controllers")
    plain = {k: v for k, v in data.items() if k != "campaign"}
    nominal = resolve(config_from_dict(plain, Path(base_dir)), controllers[0])
    joints, axes = nominal.robot.n, nominal.robot.m
    check_plan(plain, campaign, controllers, joints, axes)
    first = sample_at(campaign, joints, axes, 0)
    for key, value in first.values.items():       # each key alone: errors name the key
        trial = copy.deepcopy(plain)
        set_value(trial, key, value, f"campaign.vary.{key}")
        try:
            config_from_dict(trial, Path(base_dir))
        except ConfigError as exc:   # a key that does not exist (a drawn value out of range,
            # or a parameter foreign to the controller a draw names, is the run's to report,
            # as an invalid row)
            if isinstance(exc, UnknownKeyError) or exc.field == f"campaign.vary.{key}":
                raise UnknownKeyError(f"campaign.vary.{key}", f"cannot be set ({exc.field}: "
                                      f"{exc.detail})") from None
    return CampaignPlan(str(path), tuple(overrides), plain, base_dir, campaign, controllers,
                        joints, axes, nominal.settings.steps,
                        input_files(plain, base_dir, campaign))


# ----------------------------------------------------------------------------- one run


@functools.cache
def worker_parts() -> Parts:
    """This process's :class:`~udetask.spec.Parts`: the robot and the checked reference that
    the samples of a campaign share are resolved once per worker, not once per run."""
    from udetask.spec import Parts

    return Parts()


def run_one(data: dict[str, Any], base_dir: str, sample: Sample, controller: str
            ) -> dict[str, Any]:
    """One run's row; never raises (an invalid sample or an exception becomes the row)."""
    from udetask.spec import resolve

    t0 = time.perf_counter()
    row: dict[str, Any] = identity(sample, controller)
    try:
        spec = resolve(config_from_dict(configured(data, sample), Path(base_dir)), controller,
                       parts=worker_parts())
        row.update(row_of(spec.run().metrics()))
    except UdetaskError as exc:
        field_ = getattr(exc, "field", "")
        detail = getattr(exc, "detail", str(exc))
        row.update(status="invalid", reason=f"{field_}: {detail}" if field_ else detail)
    except Exception as exc:  # a worker exception is a row, not the end of the campaign
        row.update(status="error", reason=f"{type(exc).__name__}: {exc}")
    row["run_wall_s"] = time.perf_counter() - t0
    return row


def run_chunk(data: dict[str, Any], base_dir: str, items: list[tuple[Sample, str]],
              spool: str | None = None) -> list[dict[str, Any]]:
    """Worker: the rows of a chunk of runs.  Once Ctrl-C reached the worker the run in progress
    ends at its next step (its row says ``interrupted``) and the chunk's later runs are not
    started: the rows returned are those of the runs begun.  ``spool``: a file each finished
    row is also appended to at once (one JSON line), from which the parent takes the chunk's
    finished rows should this worker die before the chunk returns (:func:`spooled_rows`)."""
    rows = []
    for sample, controller in items:
        if interrupted():
            break
        row = run_one(data, base_dir, sample, controller)
        rows.append(row)
        if spool is not None:
            with contextlib.suppress(OSError, TypeError, ValueError):   # (only a fallback)
                line = json.dumps(plain_json(row)) + "\n"
                with open(spool, "a", encoding="utf-8") as fh:
                    fh.write(line)
    return rows


def spooled_rows(spool: str, items: list[tuple[Sample, str]]) -> list[dict[str, Any]]:
    """The finished rows of the chunk ``items`` its worker spooled before it died: each whole
    line that parses and names a run of the chunk once (a line cut by the kill is left out)."""
    wanted = {(s.index, c) for s, c in items}
    rows: list[dict[str, Any]] = []
    try:
        with open(spool, encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except OSError:
        return rows
    for line in lines:
        try:
            row = json.loads(line)
        except ValueError:
            continue
        key = (row.get("run"), row.get("controller")) if isinstance(row, dict) else None
        if key in wanted:
            wanted.discard(key)
            rows.append(row)
    return rows


def _init_local_worker(parent: int) -> None:
    """Local pool workers: Ctrl-C or SIGTERM (from the terminal, or forwarded by the parent)
    only sets the simulation's stop flag, as in ``udetask compare``: the run in progress stops
    at its next step and the worker returns its chunk's finished rows.  A worker never
    outlives the parent."""
    worker_listens(request_interrupt)
    die_with_parent(parent)


def _stop_workers(executor: Executor) -> None:
    """Ask the local pool's workers to stop their runs (a SIGTERM to the parent alone, or a
    Ctrl-C not sent to the whole process group, reaches them this way)."""
    for pid in list((getattr(executor, "_processes", None) or {}).keys()):
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGINT)


# ----------------------------------------------------------------------------- the loop
@dataclass
class Outcome:
    """What a campaign call did."""

    rows: list[dict[str, Any]]
    total: int
    ran: int = 0
    stopped: str = ""                 # why it stopped before the end ("" when complete)
    wall_s: float = 0.0
    workers: int = 1
    failed: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def missing(self) -> int:
        """Runs not done yet (rows are those of the plan, each run once)."""
        return self.total - len({(r["run"], r["controller"]) for r in self.rows})


def _lost(exc: BaseException) -> str:
    """Why a campaign stopped when its executor lost a worker or its scheduler."""
    first = str(exc).splitlines()[0] if str(exc) else ""
    return f"a worker or the scheduler failed ({type(exc).__name__}: {first})"


def chunk_size(plan_: CampaignPlan) -> int:
    """Runs per chunk: at least :data:`CHUNK_SECONDS` of estimated work."""
    return max(1, math.ceil(CHUNK_SECONDS / max(plan_.steps * STEP_SECONDS, 1e-9)))


def _chunks(plan_: CampaignPlan, done: set[tuple[int, str]], size: int
            ) -> Iterator[list[tuple[Sample, str]]]:
    """The runs not in ``done``, ``size`` at a time, each sample drawn when its chunk is."""
    todo = (i for i in range(plan_.samples)
            if any((i, c) not in done for c in plan_.controllers))
    items = ((s, c) for s in iter_samples(plan_.campaign, plan_.joints, plan_.axes, todo)
             for c in plan_.controllers if (s.index, c) not in done)
    while chunk := list(itertools.islice(items, size)):
        yield chunk


def execute(plan_: CampaignPlan, executor: Executor | None = None, *,
            store: Store | None = None, workers: int | None = None,
            progress: Callable[[int, int, int], None] | None = None) -> Outcome:
    """Run what is missing of ``plan_`` on ``executor`` (default: a local process pool with
    ``workers`` processes, the machine's cores); rows go to ``store`` as they finish."""
    t0 = time.perf_counter()
    rows = list(store.rows) if store is not None else []
    done = {(r["run"], r["controller"]) for r in rows}
    outcome = Outcome(rows, plan_.total)
    failed = sum(r.get("status") != "ok" for r in rows)
    if progress is not None:
        progress(len(rows), failed, plan_.total)
    todo = outcome.missing
    if not todo:
        outcome.failed = failed
        return outcome
    size = chunk_size(plan_)
    queue = _chunks(plan_, done, size)
    own = executor is None
    if own:
        workers = workers or os.cpu_count() or 1
        executor = ProcessPoolExecutor(max_workers=min(workers, math.ceil(todo / size)),
                                       initializer=_init_local_worker,
                                       initargs=(os.getpid(),))
    outcome.workers = workers or 0
    pending: dict[Future, list[tuple[Sample, str]]] = {}
    limit = 2 * (workers or 4) + 2            # chunks in flight: enough to keep every worker busy
    chunk = next(queue, None)
    # a local pool's workers spool each finished row (a killed worker's chunk keeps them)
    spool_dir = tempfile.mkdtemp(prefix="udetask-campaign-") if own else None
    spools: dict[Future, str] = {}
    taken_items: dict[Future, list[tuple[Sample, str]]] = {}
    chunks = itertools.count()

    def take(fut: Future) -> None:
        try:
            got = fut.result()
        except Exception:                    # the worker died: its spooled rows, then say so
            items = pending.get(fut) or taken_items.get(fut, [])
            if fut in spools:
                keep(spooled_rows(spools[fut], items))
            raise
        keep(got)

    def keep(got: list[dict[str, Any]]) -> None:
        nonlocal failed
        new = [r for r in got if r.get("status") != "interrupted"]
        if store is not None:
            store.append(new)
        rows.extend(new)
        outcome.ran += len(new)
        failed += sum(r.get("status") != "ok" for r in new)
        if progress is not None:
            progress(len(rows), failed, plan_.total)

    try:
        with as_flag():
            while chunk is not None or pending:
                while chunk is not None and len(pending) < limit and not interrupted():
                    try:
                        spool = (None if spool_dir is None
                                 else os.path.join(spool_dir, f"{next(chunks)}.jsonl"))
                        with workers_start_deaf():   # a local pool forks at its first submit
                            fut = executor.submit(run_chunk, plan_.data, plan_.base_dir,
                                                  chunk, spool)
                        pending[fut] = chunk
                        if spool is not None:
                            spools[fut] = spool
                    except Exception as exc:   # a worker died meanwhile: the pool is broken
                        outcome.stopped = _lost(exc)
                        break
                    chunk = next(queue, None)
                if outcome.stopped:          # (the finished chunks are still taken below)
                    break
                if interrupted():
                    outcome.stopped = "interrupted"
                    break
                finished, _ = wait(list(pending), timeout=0.25, return_when=FIRST_COMPLETED)
                for fut in finished:
                    taken_items[fut] = pending.pop(fut)
                    try:
                        take(fut)
                    except Exception as exc:  # the executor lost a worker or its scheduler
                        outcome.stopped = _lost(exc)
                if outcome.stopped:
                    break
            if interrupted():
                outcome.stopped = "interrupted"
                if own:
                    _stop_workers(executor)
            # keep what is still finishing: cancel what has not started
            for fut in list(pending):
                if fut.cancel():
                    pending.pop(fut)
            if pending:
                finished, _ = wait(list(pending), timeout=DRAIN_SECONDS)
                for fut in finished:
                    with contextlib.suppress(Exception):
                        take(fut)
    finally:
        if own:
            executor.shutdown(wait=False, cancel_futures=True)
        if spool_dir is not None:      # udetask's own temporary folder, made above
            shutil.rmtree(spool_dir, ignore_errors=True)
    outcome.failed = failed
    outcome.wall_s = time.perf_counter() - t0
    return outcome
