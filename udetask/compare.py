"""``udetask compare``: several controllers on exactly the same plant, reference, constraints
and disturbance (section 4 of the paper), run in parallel processes.

The config is validated and every run resolved once, in the parent; the workers receive the
resolved :class:`~udetask.spec.RunSpec` objects and only simulate.  Writes, into one folder
(atomically: a temporary sibling renamed into place): each controller's run folder (as
``udetask run`` writes it), ``comparison.json`` (Table III's columns and more per controller,
and the paper's "improvement of the proposed controller" rows), Figs. 1-4 as PNG, and
``report.md`` embedding both.  Tables are printed from the results in memory.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from udetask.config import Config, check_controller_names
from udetask.controllers.registry import get_controller
from udetask.errors import ConfigError, UdetaskError
from udetask.figure_process import FigureProcess
from udetask.interrupts import (
    as_flag,
    clear,
    deferred,
    die_with_parent,
    interrupted,
    request_interrupt,
    worker_listens,
    workers_start_deaf,
)
from udetask.results.folders import (
    MARKER,
    atomic_folder,
    check_out,
    marker_text,
    write_run_files,
)
from udetask.results.format import number, numbers
from udetask.results.metrics import RunMetrics, plain_json
from udetask.results.result import SimResult
from udetask.spec import RunSpec, resolve_many
from udetask.yamlsafe import dump_text

#: Table III of the paper (RMS from t = 0; MAX over t > 2 s), for the report's side-by-side.
PAPER_TABLE_III = {
    "ude": [0.007529, 0.000097, 0.000093, 0.000186],
    "adaptive_nn": [0.007745, 0.000804, 0.001423, 0.001435],
    "idcsmc": [0.010259, 0.000754, 0.001818, 0.001677],
}
HEADER_TAIL = ["violations", "min margin (m)", "peak |τ| cmd", "time saturated"]
#: the columns of the paper's Table III (its MAX over t > 2 s, whatever the run's setting)
PAPER_COLUMNS = ["RMS(e31)", "RMS(e32)", "MAX(e31), t>2s", "MAX(e32), t>2s"]


@dataclass
class Comparison:
    """The runs of one comparison and what is tabulated from them."""

    config_file: str
    overrides: list[str]
    controllers: list[str]
    reference_controller: str
    max_error_after: float
    results: dict[str, SimResult] = field(default_factory=dict)
    metrics: dict[str, RunMetrics] = field(default_factory=dict)
    not_started: dict[str, str] = field(default_factory=dict)   # name -> why
    versions: dict[str, str] = field(default_factory=dict)
    #: where the set was written: ``--out``, or beside it when another process created that
    #: while the runs went on
    folder: Path | None = None

    @property
    def axes(self) -> list[str]:
        """Task axis names (of the tabulated runs)."""
        if self.metrics:
            return list(next(iter(self.metrics.values())).axes)
        return next(iter(self.results.values())).axis_names if self.results else []

    @property
    def columns(self) -> list[str]:
        """Table III's column names."""
        m = len(self.axes)
        return ([f"RMS(e3{i + 1})" for i in range(m)] +
                [f"MAX(e3{i + 1}), t>{self.max_error_after:g}s" for i in range(m)])

    def row(self, name: str) -> list[float]:
        """Table III's numbers of one controller (NaN where missing)."""
        mt = self.metrics[name]
        return [*mt.rms_error, *mt.max_error]

    def improvements(self) -> dict[str, list[float]]:
        """(other - proposed) / other in percent, per Table III column (the paper's last rows);
        NaN where undefined, and where either run stopped before the end (its RMS over a
        prefix is not the other's over the whole run)."""
        ref = self.reference_controller
        if ref not in self.metrics:
            return {}
        mine = np.array(self.row(ref), float)
        whole = self.metrics[ref].ran_its_duration
        out = {}
        for name in self.metrics:
            if name == ref:
                continue
            other = np.array(self.row(name), float)
            if not (whole and self.metrics[name].ran_its_duration):
                out[name] = [float("nan")] * other.size
                continue
            with np.errstate(all="ignore"):
                out[name] = [float(p) for p in 100.0 * (other - mine) / other]
        return out

    @property
    def failed(self) -> bool:
        """True when a run diverged, went singular, was interrupted, stopped before the end
        of its duration (the UDE's barrier at the box) or did not start (a baseline leaving
        its box or a joint limit and running on is a result, counted in the table, not a
        failure)."""
        return bool(self.not_started) or any(
            not m.ran_its_duration for m in self.metrics.values())

    def to_json(self) -> dict[str, Any]:
        """``comparison.json``."""
        return plain_json({
            "config_file": self.config_file, "overrides": self.overrides,
            "controllers": self.controllers, "axes": self.axes,
            "max_error_after": self.max_error_after, "columns": self.columns,
            "runs": {n: m.to_json() for n, m in self.metrics.items()},
            "not_started": self.not_started, "improvement_percent": self.improvements(),
            "reference_controller": self.reference_controller, "versions": self.versions})

    def label(self, name: str) -> str:
        """A controller's display name."""
        res = self.results.get(name)
        return res.label if res is not None else name

    def checks_rows(self) -> list[list[str]]:
        """Status, constraint and saturation cells per controller."""
        rows = []
        for name, m in self.metrics.items():
            rows.append([name, m.status, str(m.constraint_violations),
                         number(m.min_constraint_margin, "{:.4f}"),
                         numbers(m.tau_commanded_max, "{:.3g}"),
                         numbers([100 * f for f in m.saturated_fraction], "{:.1f}%")])
        return rows


def _child(spec: RunSpec, answer: Any, parent: int) -> None:
    """A run's own process: Ctrl-C and SIGTERM only set the simulation's stop flag (the run
    ends ``interrupted`` at its next step and its prefix is sent), and it never outlives the
    parent (PR_SET_PDEATHSIG on Linux, else a watchdog).  Sends (True, result) or (False,
    why), then leaves without Python's finalisation (the parent's exit handlers are the
    parent's)."""
    code = 1
    try:
        worker_listens(request_interrupt)
        die_with_parent(parent)
        try:
            message: tuple[bool, Any] = (True, spec.run())
        except Exception as exc:  # (said as the run's reason, not lost)
            message = (False, f"{type(exc).__name__}: {exc}" if str(exc) else
                       type(exc).__name__)
        answer.send(message)
        code = 0
    finally:
        os._exit(code)


def _ended(process: Any) -> str:
    """Why a run's process ended without its result."""
    process.join()
    code = process.exitcode
    if code is not None and code < 0:
        try:
            return f"its process was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"its process was killed by signal {-code}"
    return f"its process ended with exit code {code} before sending its result"


def _run_all(specs: list[RunSpec], workers: int
             ) -> tuple[dict[str, SimResult], dict[str, str]]:
    """Run the specs, in ``workers`` processes at a time when ``workers`` > 1: one forked
    process per run, each answering on its own pipe, so a run whose process dies (killed,
    out of memory) is "did not run" with the reason and the others are still collected (a
    pool whose worker died stopped every run with it, or waited for ever).  Ctrl-C reaches
    the processes too (one process group; a signal to this process alone is passed on): each
    stops its run with status ``interrupted`` and sends its prefix, which is collected here
    instead of being lost; the runs not started by then do not start."""
    results: dict[str, SimResult] = {}
    failed: dict[str, str] = {}
    if workers <= 1 or len(specs) <= 1 or not hasattr(os, "fork"):
        # in this process, one after the other: Ctrl-C is a flag throughout (between runs
        # too), the run under way stops with its prefix and the later ones do not start
        with as_flag(reset=False):
            for spec in specs:
                name = spec.controller_name
                if interrupted():
                    failed[name] = "interrupted before it started"
                    continue
                try:
                    results[name] = spec.run()
                except UdetaskError:
                    raise
                except Exception as exc:  # (said as the run's reason, as a process's is)
                    failed[name] = f"{type(exc).__name__}: {exc}" if str(exc) else \
                        type(exc).__name__
        return results, failed
    import multiprocessing
    from multiprocessing.connection import wait

    context = multiprocessing.get_context("fork")
    waiting = list(specs)
    running: dict[str, tuple[Any, Any]] = {}     # name: (process, the answer's read end)
    told = False
    while waiting or running:
        try:              # (a Ctrl-C anywhere in here comes back to the loop)
            while waiting and len(running) < workers and not told:
                # held back until the run is on the books (else a Ctrl-C right after its
                # start lost it: neither run nor "did not run")
                with deferred() as came, workers_start_deaf():
                    spec = waiting[0]
                    receive, send = context.Pipe(duplex=False)
                    process = context.Process(target=_child, args=(spec, send, os.getpid()),
                                              name=f"udetask-compare-{spec.controller_name}")
                    waiting.pop(0)
                    try:
                        process.start()      # (the child takes its signals once listening)
                        running[spec.controller_name] = (process, receive)
                    except OSError as exc:   # (a process limit, no memory to fork)
                        failed[spec.controller_name] = f"its process could not start ({exc})"
                        receive.close()
                    finally:
                        send.close()
                if came[0]:
                    raise KeyboardInterrupt
            if told:
                for spec in waiting:
                    failed[spec.controller_name] = "interrupted before it started"
                waiting.clear()
            if not running:
                continue
            ready = wait([receive for _, receive in running.values()])
            with deferred() as came:     # an answer is read whole once begun
                for name, (process, receive) in list(running.items()):
                    if receive not in ready:
                        continue
                    try:
                        ok, payload = receive.recv()
                    except Exception:  # (EOF, a message cut by its death)
                        ok, payload = False, _ended(process)
                    receive.close()
                    process.join()
                    del running[name]
                    if ok:
                        results[name] = payload
                    else:
                        failed[name] = payload
            if came[0]:
                raise KeyboardInterrupt
        except KeyboardInterrupt:
            if not told:    # a signal to this process alone (kill PID, a scheduler)
                told = True         # reaches the runs too: they stop and send their prefix
                for process, _ in running.values():
                    with contextlib.suppress(OSError):
                        os.kill(process.pid, signal.SIGINT)
    return results, failed


def compared_controllers(cfg: Config, names: list[str] | None,
                         option: str = "--controllers") -> list[str]:
    """The controllers to compare: ``names`` as given with ``option`` (each registered,
    none twice, ``compare.reference_controller`` among them, errors naming ``option``), or
    ``compare.controllers`` (checked with the config) when ``names`` is None."""
    if names is None:
        return list(cfg.compare.controllers)
    check_controller_names(names, option, indexed=False)
    for name in names:
        get_controller(name, option)
    ref = cfg.compare.reference_controller
    if ref not in names:
        others = [n for n in names if n in cfg.compare.controllers]
        alt = f" or --set compare.reference_controller={others[0]}" if others else ""
        raise ConfigError(option, f"leaves out compare.reference_controller {ref!r}, which "
                          f"the improvement rows of Table III compare against; add it to "
                          f"{option}{alt}")
    return list(names)


def named_for_compare(name: str, exc: ConfigError) -> ConfigError:
    """``exc``, which refuses controller ``name`` of a comparison, as the same type of error
    naming ``compare`` and the controller first (``compare: adaptive_nn: simulation.dt: ...``):
    what ``udetask validate`` warns about, or refuses with ``--compare``."""
    return type(exc)(f"compare: {name}: {exc.field}", exc.detail)


def run_comparison(cfg: Config, config_file: str | Path, names: list[str] | None,
                   out: str | Path, *, overrides: list[str] | tuple[str, ...] = (),
                   force: bool = False, jobs: int | None = None,
                   versions: dict[str, str] | None = None,
                   figures: FigureProcess | None = None) -> Comparison:
    """Run every controller of ``names`` (the ``--controllers`` option; default
    ``compare.controllers``) and write the set.  ``figures``: the process that draws Figs. 1-4
    (``udetask compare`` starts it before its imports); without, one is started here, before
    the runs.

    Raises KeyboardInterrupt (nothing written) when Ctrl-C came before any run finished.
    """
    names = compared_controllers(cfg, names)
    out = check_out(out, force, whole=True)       # fail before running anything
    settings = cfg.simulation.model_copy(update={"on_violation": cfg.compare.on_violation})
    cfg = cfg.model_copy(update={"simulation": settings})
    specs = resolve_many(cfg, names)   # every run checked before any starts
    own = figures is None
    drawing = FigureProcess.start() if figures is None else figures
    try:
        # by default every run starts at once (so Ctrl-C reaches all of them), up to two
        # per core; --jobs N: at most N processes
        workers = min(2 * (os.cpu_count() or 1), len(specs)) if jobs is None else jobs
        results, failed = _run_all(specs, workers)
        if not results:
            raise KeyboardInterrupt
        clear()                    # the runs have said whether they were interrupted
        return _write_comparison(cfg, config_file, names, out, overrides, force, versions,
                                 specs, results, failed, drawing)
    finally:
        if own:
            drawing.close()


def _write_comparison(cfg: Config, config_file: str | Path, names: list[str], out: Path,
                      overrides: list[str] | tuple[str, ...], force: bool,
                      versions: dict[str, str] | None, specs: list[RunSpec],
                      results: dict[str, SimResult], failed: dict[str, str],
                      figures: FigureProcess) -> Comparison:
    cmp = Comparison(str(config_file), [*overrides, f"simulation.on_violation="
                                        f"{cfg.compare.on_violation}"], names,
                     cfg.compare.reference_controller, cfg.metrics.max_error_after,
                     versions=versions or {}, not_started=failed)
    extra = {"versions": versions or {}, "config_file": str(config_file)}
    target = atomic_folder(out, force, checked=True)     # checked above, before the runs
    with as_flag(reset=False), target as tmp:   # Ctrl-C waits for the folder
        done = [spec for spec in specs if spec.controller_name in results]
        for spec in done:
            cmp.results[spec.controller_name] = results[spec.controller_name]

        def write_runs() -> None:    # (while the figure process draws)
            for spec in done:
                name = spec.controller_name
                (tmp / name).mkdir()
                (tmp / name / MARKER).write_text(marker_text([]))   # (filled when placed)
                result = results[name]      # (each folder as `udetask run` writes it)
                cmp.metrics[name] = write_run_files(
                    tmp / name, result, spec.config,
                    {**extra, "controller_label": result.label,
                     "controller_color": result.controller_color})

        drawn = figures.draw(cmp.results, tmp, meanwhile=write_runs)
        (tmp / "comparison.json").write_text(json.dumps(cmp.to_json(), indent=2))
        (tmp / "report.md").write_text(_report(cmp, drawn, cfg.dump()))
    cmp.folder = target.written
    return cmp


def comparison_tables(cmp: Comparison) -> list[Any]:
    """Table III with the improvement rows, and the constraint and saturation checks, as
    rich tables readable on an 80-column terminal: the names (controllers, improvement rows,
    statuses) and counts never wrap nor truncate, each column wide at least as its longest
    entry; the other columns wrap, a number folding rather than losing digits.  Drawn with a
    header rule only and collapsed padding, so Table III of a three-axis task fits."""
    from rich import box
    from rich.table import Table

    def table(title: str, whole: dict[str, list[str]]) -> Table:
        t = Table(title=title, box=box.SIMPLE_HEAD, show_edge=False, pad_edge=False,
                  collapse_padding=True)
        for col, cells in whole.items():
            t.add_column(col, no_wrap=True, min_width=max(map(len, [col, *cells])))
        return t

    improvements = cmp.improvements()
    ref = cmp.reference_controller
    vs = [f"{ref} vs {name}" for name in improvements]
    m = len(cmp.axes)
    table3 = table(f"Table III (RMS from t = 0, MAX over t > {cmp.max_error_after:g} s)",
                   {"controller": [*cmp.metrics, *vs]})
    for col in [f"RMS(e3{i + 1})" for i in range(m)] + [f"MAX(e3{i + 1})" for i in range(m)]:
        table3.add_column(col, justify="right", overflow="fold")
    for name in cmp.metrics:
        table3.add_row(name, *[number(v) for v in cmp.row(name)])
    if improvements:
        table3.add_section()
    for label, pct in zip(vs, improvements.values(), strict=True):
        table3.add_row(label, *[number(p, "{:.0f}%") for p in pct])
    rows = cmp.checks_rows()
    checks = table("Constraints and saturation",
                   {col: [r[i] for r in rows] for i, col in
                    enumerate(["controller", "status", HEADER_TAIL[0]])})
    for col in HEADER_TAIL[1:]:
        checks.add_column(col, overflow="fold")
    for row in rows:
        checks.add_row(*row)
    return [table3, checks]


def print_comparison(cmp: Comparison, out: Path) -> None:
    """Table III with the improvement rows, then the constraint and saturation checks."""
    from rich.console import Console

    console = Console(highlight=False)
    for table in comparison_tables(cmp):
        console.print(table)
    for name, why in cmp.not_started.items():
        console.print(f"[red]{name}: did not run ({why})[/red]")
    console.print(f"results: {out}")


def _cell(text: str) -> str:
    """``text`` as a Markdown table cell (a ``|`` inside, as in ``|τ|``, ends the cell)."""
    return text.replace("|", "\\|")


def _report(cmp: Comparison, figures: dict[str, str], config: dict[str, Any]) -> str:
    cols = [_cell(c) for c in ["controller", "status", *cmp.columns, *HEADER_TAIL]]
    lines = ["# udetask comparison", "",
             f"Config: `{cmp.config_file}`"
             + (f" with `{' '.join(cmp.overrides)}`" if cmp.overrides else ""), "",
             f"RMS over every logged sample from t = 0; MAX over t > {cmp.max_error_after:g} s.",
             "", "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in cmp.checks_rows():
        name = row[0]
        cells = [cmp.label(name), row[1], *[number(v) for v in cmp.row(name)], *row[2:]]
        lines.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    ref = cmp.label(cmp.reference_controller)
    for name, pct in cmp.improvements().items():
        cells = [number(p, "{:.0f}%") for p in pct]
        lines.append(f"| improvement of {ref} vs {cmp.label(name)} | | "
                     + " | ".join(cells) + " |" + " |" * len(HEADER_TAIL))
    if set(cmp.metrics) & set(PAPER_TABLE_III) and len(cmp.axes) == 2:
        lines += ["", "The paper's Table III, for reference (its two-link case):", "",
                  "| controller | " + " | ".join(PAPER_COLUMNS) + " |", "|---|" + "---|" * 4]
        for name, vals in PAPER_TABLE_III.items():
            lines.append(f"| {name} | " + " | ".join(f"{v:.6f}" for v in vals) + " |")
    for title, fname in figures.items():
        lines += ["", f"## {title}", "", f"![{title}]({fname})"]
    reasons = [f"- {cmp.label(n)}: {m.status}" + (f" ({m.reason})" if m.reason else "")
               for n, m in cmp.metrics.items()]
    reasons += [f"- {n}: did not run ({why})" for n, why in cmp.not_started.items()]
    lines += ["", "## Runs", "", *reasons, "", "## Configuration", "", "```yaml",
              dump_text(config).rstrip(), "```", "",
              "Versions: " + ", ".join(f"{k} {v}" for k, v in cmp.versions.items()), ""]
    return "\n".join(lines)
