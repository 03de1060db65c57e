"""Running a campaign: chunks of runs on any ``concurrent.futures`` executor, every finished
run appended to disk at once, resumable.

The parent resolves the plan once; workers receive the config's plain data and their samples,
apply the samples, validate, resolve and simulate each run, and return one row of scalars per
run (:func:`row_of`).  A run whose config a sample makes invalid becomes a row with status
``invalid``; one that raises, a row with status ``error``; neither stops the campaign.  Runs
are grouped into chunks of at least :data:`CHUNK_SECONDS` of estimated work, so a scheduler's
per-task overhead (1-4 ms for Dask here) stays small.

``DIR/runs.jsonl`` receives each chunk's rows as it finishes (one JSON object per line,
flushed and synced); ``DIR/campaign.yaml`` holds the plan and its fingerprint.  Running the
same command again reads both and runs only what is missing; a different campaign in the same
folder is refused unless ``--force``.  Ctrl-C, a killed worker or a lost scheduler stop the
campaign with every finished run kept.
"""

from __future__ import annotations

import contextlib
import copy
import hashlib
import json
import math
import os
import signal
import tempfile
import time
from collections.abc import Callable, Iterable
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from udetask.campaign.sampling import Sample, columns_of, count, samples
from udetask.config import CampaignConfig, config_from_dict, read_yaml, set_dotted, set_value
from udetask.errors import ConfigError, UdetaskError
from udetask.interrupts import as_flag, die_with_parent, interrupted
from udetask.results.folders import MARKER, check_out
from udetask.results.metrics import RunMetrics, plain_json

ROWS_FILE = "runs.jsonl"
PLAN_FILE = "campaign.yaml"
#: the least estimated work per chunk, seconds
CHUNK_SECONDS = 0.1
#: an estimate of one RK4 step's cost with the compiled engine, for chunking (s)
STEP_SECONDS = 2e-5
#: how long to wait, after Ctrl-C, for the chunks already running to finish
DRAIN_SECONDS = 60.0


@dataclass(frozen=True)
class CampaignPlan:
    """A resolved campaign: the config's data (campaign section removed), the campaign, the
    controllers each sample runs with, and the arm's sizes (for ``size: joints | axes``)."""

    config_file: str
    overrides: tuple[str, ...]
    data: dict[str, Any]
    base_dir: str
    campaign: CampaignConfig
    controllers: tuple[str, ...]
    joints: int
    axes: int
    steps: int

    @property
    def samples(self) -> int:
        """Number of samples (grid points x runs)."""
        return count(self.campaign)

    @property
    def total(self) -> int:
        """Number of runs: samples x controllers."""
        return self.samples * len(self.controllers)

    def fingerprint(self) -> str:
        """What makes two campaigns the same: the config data, the campaign, the controllers."""
        text = json.dumps({"data": self.data, "campaign": self.campaign.model_dump(mode="json"),
                           "controllers": self.controllers}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()

    def describe(self) -> dict[str, Any]:
        """``campaign.yaml``'s content."""
        return {"config": self.config_file, "overrides": list(self.overrides),
                "fingerprint": self.fingerprint(), "samples": self.samples,
                "controllers": list(self.controllers), "runs_total": self.total,
                "campaign": self.campaign.model_dump(mode="json")}


def plan(config_file: str | Path, overrides: Iterable[str] = ()) -> CampaignPlan:
    """Read, validate and resolve the campaign of ``config_file`` (its ``campaign:`` section,
    with ``overrides`` applied as ``--set`` would).  Every varied key is checked against the
    schema with a drawn value, so a typo is one error before anything runs."""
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
    first = samples(campaign, joints, axes, [0])[0]
    for key, value in first.values.items():       # each key alone: errors name the key
        trial = copy.deepcopy(plain)
        set_value(trial, key, value, f"campaign.vary.{key}")
        try:
            config_from_dict(trial, Path(base_dir))
        except ConfigError as exc:   # a key that does not exist (a drawn value out of range
            # is the run's to report, as an invalid row)
            if "unknown key" in exc.detail or "not a section" in exc.detail \
                    or exc.field == f"campaign.vary.{key}":
                raise ConfigError(f"campaign.vary.{key}", f"cannot be set ({exc.field}: "
                                  f"{exc.detail})") from None
    return CampaignPlan(str(path), tuple(overrides), plain, base_dir, campaign, controllers,
                        joints, axes, nominal.settings.steps)


# ----------------------------------------------------------------------------- one run
def row_of(metrics: RunMetrics) -> dict[str, Any]:
    """Every scalar of a run's metrics as flat columns (vectors per axis or joint)."""
    m = metrics.to_json()
    row: dict[str, Any] = {"status": m["status"], "reason": m["reason"],
                           "engine": m.get("engine", "python"), "t_end": m["t_end"],
                           "samples": m["samples"],
                           "constraint_violations": m["constraint_violations"],
                           "min_constraint_margin": m["min_constraint_margin"],
                           "wall_time_s": m["wall_time_s"], "warnings": len(m["warnings"])}
    per = {"rms_error": m["axes"], "max_error": m["axes"],
           "disturbance_estimate_rms_error": m["axes"], "disturbance_rms": m["axes"],
           "tau_commanded_max": m["joints"], "tau_applied_max": m["joints"],
           "saturated_fraction": m["joints"]}
    for key, names in per.items():
        values = m.get(key)
        if values is None:
            continue
        for name, value in zip(names, values):
            row[f"{key}_{name}"] = value
    limits = m.get("joint_limit_violations") or {}
    for kind in ("position", "velocity"):
        row[f"joint_limit_{kind}_samples"] = (limits.get(kind) or {}).get("samples", 0)
    row["max_local_error"] = (m.get("accuracy") or {}).get("max_local_error")
    for key, value in (m.get("control") or {}).items():     # continuous, or the sampling
        row[f"control_{key}"] = value
    return row


def configured(data: dict[str, Any], sample: Sample) -> dict[str, Any]:
    """The config data of one sample: its values set, and its seed unless ``seed`` varies."""
    out = copy.deepcopy(data)
    if "seed" not in sample.values:
        out["seed"] = sample.seed
    for key, value in sample.values.items():
        set_value(out, key, value, f"campaign.vary.{key}")
    return out


def run_one(data: dict[str, Any], base_dir: str, sample: Sample, controller: str
            ) -> dict[str, Any]:
    """One run's row; never raises (an invalid sample or an exception becomes the row)."""
    from udetask.spec import resolve

    t0 = time.perf_counter()
    row: dict[str, Any] = {"run": sample.index, "controller": controller, "seed": sample.seed,
                           **columns_of(sample.values)}
    try:
        spec = resolve(config_from_dict(configured(data, sample), Path(base_dir)), controller)
        row.update(row_of(spec.run().metrics()))
    except UdetaskError as exc:
        field_ = getattr(exc, "field", "")
        detail = getattr(exc, "detail", str(exc))
        row.update(status="invalid", reason=f"{field_}: {detail}" if field_ else detail)
    except Exception as exc:  # a worker exception is a row, not the end of the campaign
        row.update(status="error", reason=f"{type(exc).__name__}: {exc}")
    row["run_wall_s"] = time.perf_counter() - t0
    return row


def run_chunk(data: dict[str, Any], base_dir: str, items: list[tuple[Sample, str]]
              ) -> list[dict[str, Any]]:
    """Worker: the rows of a chunk of runs."""
    return [run_one(data, base_dir, sample, controller) for sample, controller in items]


def _init_local_worker(parent: int) -> None:
    """Local pool workers: Ctrl-C is the parent's to handle (a chunk in progress finishes and
    is kept); a worker never outlives the parent."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    die_with_parent(parent)


# ----------------------------------------------------------------------------- the folder
class Store:
    """A campaign's folder: the plan, the rows appended as they finish, resuming."""

    def __init__(self, folder: str | Path, plan_: CampaignPlan, force: bool = False) -> None:
        self.folder = Path(folder)
        plan_file = self.folder / PLAN_FILE
        previous = None
        if (self.folder / MARKER).is_file() and plan_file.is_file():
            import yaml

            with contextlib.suppress(Exception):
                previous = yaml.safe_load(plan_file.read_text()).get("fingerprint")
        if previous is not None and previous != plan_.fingerprint() and not force:
            raise ConfigError("--out", f"{str(self.folder)!r} holds another campaign (its "
                              "config, campaign section or controllers differ); choose another "
                              "--out, or pass --force to start this one over there")
        if previous is None or previous != plan_.fingerprint():
            check_out(self.folder, force)          # refuses what udetask must not replace
            if self.folder.exists():                # ours (check_out said so): start over
                import shutil

                shutil.rmtree(self.folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        (self.folder / MARKER).write_text("written by udetask; --force may replace this "
                                          "folder\n")
        import yaml

        atomic_text(plan_file, yaml.safe_dump(plain_json(plan_.describe()), sort_keys=False))
        self.rows = self._read()

    def _read(self) -> list[dict[str, Any]]:
        path = self.folder / ROWS_FILE
        rows: list[dict[str, Any]] = []
        if not path.is_file():
            return rows
        for line in path.read_text().splitlines():
            with contextlib.suppress(ValueError):     # a line cut by a crash is run again
                row = json.loads(line)
                if isinstance(row, dict) and "run" in row and "controller" in row:
                    rows.append(row)
        return rows

    def append(self, rows: list[dict[str, Any]]) -> None:
        """Add finished rows durably."""
        with open(self.folder / ROWS_FILE, "a") as f:
            for row in rows:
                f.write(json.dumps(plain_json(row)) + "\n")
            f.flush()
            os.fsync(f.fileno())


def atomic_text(path: Path, text: str) -> None:
    """Write ``path`` whole or not at all."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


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
        """Runs not done yet."""
        return self.total - len({(r["run"], r["controller"]) for r in self.rows})


def chunk_size(plan_: CampaignPlan) -> int:
    """Runs per chunk: at least :data:`CHUNK_SECONDS` of estimated work."""
    return max(1, math.ceil(CHUNK_SECONDS / max(plan_.steps * STEP_SECONDS, 1e-9)))


def execute(plan_: CampaignPlan, executor: Executor | None = None, *,
            store: Store | None = None, workers: int | None = None,
            progress: Callable[[int, int, int], None] | None = None) -> Outcome:
    """Run what is missing of ``plan_`` on ``executor`` (default: a local process pool with
    ``workers`` processes, the machine's cores); rows go to ``store`` as they finish."""
    t0 = time.perf_counter()
    rows = list(store.rows) if store is not None else []
    done = {(r["run"], r["controller"]) for r in rows}
    todo_samples = [i for i in range(plan_.samples)
                    if any((i, c) not in done for c in plan_.controllers)]
    items: list[tuple[Sample, str]] = []
    for s in samples(plan_.campaign, plan_.joints, plan_.axes, todo_samples):
        items += [(s, c) for c in plan_.controllers if (s.index, c) not in done]
    size = chunk_size(plan_)
    chunks = [items[i: i + size] for i in range(0, len(items), size)]
    outcome = Outcome(rows, plan_.total)
    failed = sum(r.get("status") != "ok" for r in rows)
    if progress is not None:
        progress(len(rows), failed, plan_.total)
    if not chunks:
        outcome.failed = failed
        return outcome
    own = executor is None
    if own:
        workers = workers or os.cpu_count() or 1
        executor = ProcessPoolExecutor(max_workers=min(workers, len(chunks)),
                                       initializer=_init_local_worker,
                                       initargs=(os.getpid(),))
    outcome.workers = workers or 0
    pending: dict[Future, list[tuple[Sample, str]]] = {}
    queue = list(reversed(chunks))
    limit = 2 * (workers or 4) + 2            # chunks in flight: enough to keep every worker busy

    def take(fut: Future) -> None:
        nonlocal failed
        new = [r for r in fut.result() if r.get("status") != "interrupted"]
        if store is not None:
            store.append(new)
        rows.extend(new)
        outcome.ran += len(new)
        failed += sum(r.get("status") != "ok" for r in new)
        if progress is not None:
            progress(len(rows), failed, plan_.total)

    try:
        with as_flag():
            while queue or pending:
                while queue and len(pending) < limit and not interrupted():
                    chunk = queue.pop()
                    pending[executor.submit(run_chunk, plan_.data, plan_.base_dir, chunk)] = chunk
                if interrupted():
                    outcome.stopped = "interrupted"
                    break
                finished, _ = wait(list(pending), timeout=0.25, return_when=FIRST_COMPLETED)
                for fut in finished:
                    pending.pop(fut)
                    try:
                        take(fut)
                    except Exception as exc:  # the executor lost a worker or its scheduler
                        first = str(exc).splitlines()[0] if str(exc) else ""
                        outcome.stopped = (f"a worker or the scheduler failed "
                                           f"({type(exc).__name__}: {first})")
                if outcome.stopped:
                    break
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
    outcome.failed = failed
    outcome.wall_s = time.perf_counter() - t0
    return outcome
