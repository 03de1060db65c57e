"""``udetask``: run, compare, validate and view task-space tracking experiments.

Exit codes: 0 a run ended ``ok``; 1 a run ended otherwise (diverged, singular, constraint
violated, interrupted: results are still written); 2 a bad config, file or option (nothing
simulated, nothing written); 3 another udetask error, or an output that cannot be written
(a full device: one line, what was written before is kept).  ``--debug`` shows tracebacks.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
import warnings
from collections.abc import Callable
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from udetask.errors import ConfigError, UdetaskError, printable
from udetask.interrupts import (
    as_flag,
    clear,
    deferred,
    ignore_further,
    interrupted,
    terminate_as_interrupt,
)

if TYPE_CHECKING:
    from udetask.results.metrics import RunMetrics

EXIT_FAILED_RUN = 1
EXIT_INTERRUPTED = 130


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Python warnings (from libraries) as one line on stderr."""
    click.echo(f"warning: {message}", err=True)


def _fail(exc: Exception, debug: bool) -> None:
    if debug:
        raise exc
    code = getattr(exc, "exit_code", 3)
    click.echo(f"error: {printable(exc)}", err=True)   # one line, whatever a field holds
    sys.exit(code)


def _guard(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Turn udetask errors into one stderr line and an exit code (unless --debug)."""
    import functools

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        debug = kwargs.get("debug", False)
        try:
            return fn(*args, **kwargs)
        except UdetaskError as exc:
            _fail(exc, debug)
        except KeyboardInterrupt:
            ignore_further()
            if _WRITTEN:
                click.echo(f"error: interrupted; the results are complete in "
                           f"{str(_WRITTEN[-1])!r}", err=True)
            else:
                click.echo("error: interrupted before a run finished; nothing written",
                           err=True)
            sys.exit(EXIT_INTERRUPTED)
    return wrapper


#: results folders this process has written completely (for the interrupt message)
_WRITTEN: list[Path] = []


#: bytes of the config's name a default results folder keeps (any legal config name then
#: makes a legal folder name, with the temporary sibling's suffix beside it)
DEFAULT_OUT_STEM_BYTES = 120


def _default_out(config: Path, label: str) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    stem = os.fsencode(config.stem)[:DEFAULT_OUT_STEM_BYTES].decode(errors="ignore")
    return Path("results") / f"{stem}-{label[:40]}-{stamp}"


def _versions() -> dict[str, str]:
    from importlib import metadata

    import numpy
    import pinocchio

    return {"udetask": metadata.version("udetask"), "pinocchio": pinocchio.__version__,
            "numpy": numpy.__version__, "python": sys.version.split()[0]}


class _Progress:
    """A rich progress bar in simulated time with the real-time factor, on terminals only."""

    def __init__(self, duration: float, enabled: bool, label: str) -> None:
        self.enabled = enabled and sys.stderr.isatty()
        self.duration = duration
        self.label = label
        self._bar = None
        self._start = time.perf_counter()

    def __enter__(self) -> _Progress:
        self._start = time.perf_counter()
        return self

    def _open(self) -> None:
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        self._bar = Progress(TextColumn("{task.description}"), BarColumn(),
                             TextColumn("t={task.completed:6.2f}/{task.total:g} s"),
                             TextColumn("{task.fields[rtf]}"), TimeRemainingColumn(),
                             transient=True, console=_console(err=True))
        self._bar.start()
        self._task = self._bar.add_task(self.label, total=self.duration, rtf="")

    def __call__(self, t: float) -> None:
        if not self.enabled:
            return
        wall = time.perf_counter() - self._start
        if self._bar is None:
            if wall < 1.0:      # short runs get no bar
                return
            self._open()
        rtf = f"{t / wall:5.1f}x real time" if wall > 0 else ""
        self._bar.update(self._task, completed=t, rtf=rtf)

    def __exit__(self, *exc: object) -> None:
        if self._bar is not None:
            self._bar.stop()


def _console(err: bool = False):
    from rich.console import Console

    return Console(stderr=err, highlight=False)


def print_summary(metrics: RunMetrics, out: Path | None) -> None:
    """A short table of one run's metrics (missing values print as "-")."""
    from rich.table import Table

    from udetask.results.format import number, numbers

    m = metrics
    table = Table(title=f"udetask run: {m.controller}", show_header=False)
    table.add_column("metric", style="bold")
    table.add_column("value")
    table.add_row("status", m.status if m.ok else f"[red]{m.status}[/red]")
    if m.reason:
        table.add_row("reason", m.reason)
    table.add_row("simulated", f"{number(m.t_end, '{:g}')} s in "
                  f"{number(m.wall_time_s, '{:.2f}')} s wall")
    table.add_row("RMS error (from t=0)", numbers(m.rms_error))
    table.add_row(f"MAX error (t > {m.max_error_after:g} s)", numbers(m.max_error))
    table.add_row("constraint violations", str(m.constraint_violations))
    table.add_row("min constraint margin", number(m.min_constraint_margin, "{:.5f}") + " m")
    table.add_row("max |τ| commanded", numbers(m.tau_commanded_max, "{:.3g}"))
    table.add_row("max |τ| applied", numbers(m.tau_applied_max, "{:.3g}") +
                  f"  (limits {numbers(m.torque_limit, '{:g}')})")
    table.add_row("time saturated", numbers([100 * f for f in m.saturated_fraction],
                                            "{:.1f} %"))
    if m.disturbance_estimate_rms_error is not None:
        table.add_row(f"UDE error RMS (t > {m.max_error_after:g} s)",
                      numbers(m.disturbance_estimate_rms_error, "{:.4f}") +
                      f"  (|D_x| RMS {numbers(m.disturbance_rms, '{:.3f}')})")
    if m.warnings:
        table.add_row("warnings", str(len(m.warnings)))
    if out is not None:
        table.add_row("results", str(out))
    _console().print(table)


def _echo_warnings(lines: list[str] | tuple[str, ...]) -> None:
    """A run's warnings, one line each on stderr (always, even with --quiet)."""
    for line in lines:
        click.echo(f"warning: {printable(line)}", err=True)


common_options = [
    click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
                 help="Override a config value, e.g. --set simulation.dt=1e-4 (repeatable)."),
    click.option("--debug", is_flag=True, help="Show tracebacks."),
]


def _apply(options: list[Callable[..., Any]]) -> Callable[..., Any]:
    def deco(fn: Callable[..., Any]) -> Callable[..., Any]:
        for opt in reversed(options):
            fn = opt(fn)
        return fn
    return deco


class _Group(click.Group):
    """The command group, with click's usage errors on one line and Ctrl-C at any moment
    (imports included) without a traceback."""

    def main(self, args: Any = None, prog_name: str | None = None,
             complete_var: str | None = None, standalone_mode: bool = True,
             **extra: Any) -> Any:
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, False, **extra)
        try:
            code = super().main(args, prog_name, complete_var, False, **extra)
        except click.UsageError as exc:
            where = f" (see: udetask {exc.ctx.info_name} --help)" if exc.ctx and \
                exc.ctx.parent is not None else " (see: udetask --help)"
            click.echo(f"error: {exc.format_message()}{where}", err=True)
            code = 2
        except click.ClickException as exc:
            click.echo(f"error: {exc.format_message()}", err=True)
            code = exc.exit_code
        except (KeyboardInterrupt, click.Abort):
            ignore_further()
            click.echo("error: interrupted; nothing was written", err=True)
            code = EXIT_INTERRUPTED
        except OSError as exc:           # e.g. the output on a full device (ENOSPC; click
            # itself ends a closed pipe, EPIPE, with exit 1)
            where = f"'{exc.filename}'" if exc.filename else "the output"
            with contextlib.suppress(OSError):
                click.echo(f"error: cannot write {where}: {exc.strerror or exc}; what was "
                           f"written before is kept", err=True)
            code = 3
        except SystemExit as exc:
            code = exc.code
        except UdetaskError:             # only with --debug (_guard says it otherwise)
            raise
        except Exception:                # a bug in udetask: its traceback, then exit 3
            import traceback

            with contextlib.suppress(OSError):
                traceback.print_exc()
                click.echo("error: a bug in udetask (the traceback above); please report it "
                           "with the command that gave it", err=True)
            code = 3
        # the work is done and said: a Ctrl-C from here on (while Python shuts down) is moot
        ignore_further()
        sys.exit(code or 0)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="udetask")
def main() -> None:
    """Task-space tracking control of uncertain manipulators (UDE + NSDF), on Pinocchio."""
    warnings.showwarning = _show_warning
    for stream in (sys.stdout, sys.stderr):   # τ, …: escaped where the terminal cannot say it
        with contextlib.suppress(AttributeError, ValueError, OSError):
            stream.reconfigure(errors="backslashreplace")


@main.command()
@click.argument("config", type=click.Path(path_type=Path))
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Results folder (default: results/<config>-<controller>-<time>).")
@click.option("--controller", "controller_name", default=None,
              help="Run this controller instead of controller.name.")
@click.option("--force", is_flag=True, help="Replace an existing --out folder.")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar and no table.")
@click.option("--json", "as_json", is_flag=True, help="Print the metrics as JSON on stdout.")
@click.option("--viz", is_flag=True, help="Show the run in meshcat afterwards (browser).")
@click.option("--open", "open_browser", is_flag=True,
              help="Open the browser on --viz's viewer (or on the --html page).")
@click.option("--html", type=click.Path(path_type=Path), default=None,
              help="Also write a standalone animated HTML page of the run.")
@click.option("--host", default=None, metavar="ADDRESS",
              help="Address --viz serves on (default 127.0.0.1: this machine only).")
@_apply(common_options)
@_guard
def run(config: Path, out: Path | None, controller_name: str | None, force: bool, quiet: bool,
        as_json: bool, viz: bool, open_browser: bool, html: Path | None, host: str | None,
        overrides: tuple[str, ...], debug: bool) -> None:
    """Simulate CONFIG and write metrics.json, timeseries.csv and config.yaml."""
    from udetask.loading import load_config
    from udetask.results.folders import check_out, write_run
    from udetask.spec import resolve

    if controller_name is not None and not controller_name.strip():
        raise ConfigError("--controller", "is empty; name a controller (see README, "
                          "Controllers) or leave the option out")
    cfg = load_config(config, overrides)
    name = controller_name or cfg.controller.name
    out = check_out(out if out is not None else _default_out(config, name), force, whole=True)
    html = _check_viewer(viz, open_browser, html, host, serve_option="--viz")
    _page_beside(html, out)
    spec = resolve(cfg, name, load_visuals=viz or html is not None)
    # from the run's start to its folder written, Ctrl-C is a flag: the run stops at its next
    # step, and one that lands between the run's end and the writing waits for a whole
    # folder too (before, the command's handler was back there and the run was lost)
    with as_flag():
        with _Progress(cfg.simulation.duration, not (quiet or as_json), name) as bar:
            result = spec.run(bar)
        clear()                         # the run has said whether it was interrupted
        written = write_run(out, result, spec.config, force=force, checked=True,
                            extra={"versions": _versions(), "config_file": str(config),
                                   "controller_label": result.label,
                                   "controller_color": result.controller_color})
    metrics = written.metrics
    _WRITTEN.append(written.folder)
    if written.folder != out:
        click.echo(f"warning: {str(out)!r} appeared while the run went on; the results are in "
                   f"{str(written.folder)!r}", err=True)
        out = written.folder
    _echo_warnings(metrics.warnings)
    if as_json:
        click.echo(json.dumps(metrics.to_json(), indent=2))
    elif not quiet:
        print_summary(metrics, out)
    if (html is not None or viz) and result.time.size == 0:
        click.echo(f"warning: no view of the run: it logged no sample (it ended "
                   f"{result.status} at t={result.t_end:g}); its results are in {str(out)!r}",
                   err=True)
    elif html is not None or viz:
        from udetask.viz import LOOPBACK, show_result

        show_result(spec.robot, result, html=html, serve=viz, open_browser=open_browser,
                    host=host or LOOPBACK)
    if interrupted() and result.status != "interrupted":   # (a run that was: exit 1 below)
        click.echo(f"error: interrupted; the finished results are complete in {str(out)!r}",
                   err=True)
        sys.exit(EXIT_INTERRUPTED)
    if result.status != "ok":
        sys.exit(EXIT_FAILED_RUN)


@main.command()
@click.argument("config", type=click.Path(path_type=Path))
@click.option("--compare", "for_compare", is_flag=True,
              help="Refuse (exit 2) a problem of any controller of compare.controllers too "
              "(default: a warning line naming compare).")
@click.option("--campaign", "for_campaign", is_flag=True,
              help="Refuse (exit 2) a problem of the campaign section too, as `udetask "
              "campaign` does (default: a warning line naming campaign).")
@_apply(common_options)
@_guard
def validate(config: Path, for_compare: bool, for_campaign: bool, overrides: tuple[str, ...],
             debug: bool) -> None:
    """Check CONFIG (schema, files, expressions, Assumptions 1-3) without simulating: exit 0
    when `udetask run CONFIG` would start."""
    from udetask.compare import named_for_compare
    from udetask.loading import load_config
    from udetask.spec import resolve_each

    cfg = load_config(config, overrides)
    name = cfg.controller.name
    others = [c for c in cfg.compare.controllers if c != name]
    outcome = resolve_each(cfg, [name, *others])
    spec = outcome.pop(name)
    if isinstance(spec, UdetaskError):
        raise spec
    problems = {n: named_for_compare(n, e) for n, e in outcome.items()
                if isinstance(e, UdetaskError)}
    if for_compare and problems:
        raise next(iter(problems.values()))
    campaign_runs, campaign_problem = "", []
    if for_campaign and cfg.campaign is None:
        raise ConfigError("--campaign", "the config has no campaign section to check")
    if cfg.campaign is not None:          # the campaign's plan, checked as `campaign` checks it
        from udetask.campaign import plan as campaign_plan

        try:
            campaign_runs = f"; campaign: {campaign_plan(config, overrides).total} runs"
        except ConfigError as exc:        # `run` does not read the campaign section
            if for_campaign:
                raise
            said = str(exc) if str(exc).startswith("campaign") else f"campaign: {exc}"
            campaign_problem = [f"{said} (`udetask campaign` refuses it; `run` does not read "
                                "the campaign section)"]
            campaign_runs = ", campaign with a warning"
    robot = spec.robot
    _echo_warnings([*spec.warnings, *map(str, problems.values()), *campaign_problem])
    checked = f"; compare: {', '.join(others)}" if others else ""
    checked += f", {len(problems)} with a warning" if problems else ""
    checked += campaign_runs
    click.echo(f"{config}: ok ({robot.name}, {robot.n} joints, {robot.m} task axes "
               f"{robot.axis_names}; controller {name}{checked})")


@main.command()
@click.argument("config", type=click.Path(path_type=Path))
@click.option("--controllers", default=None,
              help="Comma-separated controller names, each once and "
              "compare.reference_controller among them (default: compare.controllers).")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Results folder (default: results/<config>-compare-<time>).")
@click.option("--force", is_flag=True, help="Replace an existing --out folder.")
@click.option("--jobs", "-j", type=click.IntRange(min=1), default=None,
              help="Parallel processes (default: cores).")
@click.option("--quiet", "-q", is_flag=True, help="No table.")
@click.option("--json", "as_json", is_flag=True, help="Print comparison.json on stdout.")
@_apply(common_options)
@_guard
def compare(config: Path, controllers: str | None, out: Path | None, force: bool,
            jobs: int | None, quiet: bool, as_json: bool, overrides: tuple[str, ...],
            debug: bool) -> None:
    """Run several controllers on the same plant and write Table III, Figs. 1-4, a report."""
    from udetask.figure_process import FigureProcess

    # started before the heavy imports: it loads matplotlib while this process imports,
    # validates and runs (udetask.figure_process)
    with FigureProcess.start() as figures:
        from udetask.compare import print_comparison, run_comparison
        from udetask.loading import load_config

        cfg = load_config(config, overrides)
        out = out or _default_out(config, "compare")
        names = [c.strip() for c in controllers.split(",")] if controllers is not None \
            else None
        cmp = run_comparison(cfg, config, names, out, overrides=overrides, force=force,
                             jobs=jobs, versions=_versions(), figures=figures)
    if cmp.folder is not None and cmp.folder != out:
        click.echo(f"warning: {str(out)!r} appeared while the runs went on; the results are "
                   f"in {str(cmp.folder)!r}", err=True)
        out = cmp.folder
    _WRITTEN.append(out)
    for name, m in cmp.metrics.items():
        _echo_warnings([f"{name}: {w}" for w in m.warnings])
    if quiet or as_json:     # (the printed table says it otherwise)
        _echo_warnings([f"{name}: did not run ({why})" for name, why in cmp.not_started.items()])
    if as_json:
        click.echo(json.dumps(cmp.to_json(), indent=2))
    elif not quiet:
        print_comparison(cmp, out)
    if interrupted():
        click.echo(f"error: interrupted; the finished runs are complete in {str(out)!r}",
                   err=True)
        sys.exit(EXIT_INTERRUPTED)
    if cmp.failed:
        sys.exit(EXIT_FAILED_RUN)


@main.command()
@click.argument("config", type=click.Path(path_type=Path))
@click.option("--runs", type=click.IntRange(min=1), default=None,
              help="Random draws per grid point (default: campaign.runs).")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Campaign folder (default: results/<config>-campaign); run again to resume.")
@click.option("--workers", "-j", type=click.IntRange(min=1), default=None,
              help="Local worker processes (default: cores).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="A Dask scheduler, e.g. tcp://host:8786 (pip install udetask[cluster]).")
@click.option("--scheduler-timeout", type=click.FloatRange(min=0, min_open=True),
              default=30.0, show_default=True, metavar="SECONDS",
              help="How long the scheduler has to answer before the campaign gives up.")
@click.option("--force", is_flag=True, help="Start over in an --out holding another campaign.")
@click.option("--wait", is_flag=True,
              help="If another campaign is running in --out, wait for it instead of refusing.")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar or table.")
@_apply(common_options)
@_guard
def campaign(config: Path, runs: int | None, out: Path | None, workers: int | None,
             scheduler: str | None, scheduler_timeout: float, force: bool, wait: bool,
             quiet: bool, overrides: tuple[str, ...], debug: bool) -> None:
    """Run a Monte Carlo campaign or sweep (the config's campaign section), resumably."""
    from udetask.campaign import finish, plan, table
    from udetask.campaign.cluster import connect
    from udetask.campaign.execute import execute
    from udetask.campaign.store import Store

    extra = [f"campaign.runs={runs}"] if runs else []
    plan_ = plan(config, [*overrides, *extra])
    out = out or Path("results") / f"{Path(config).stem}-campaign"
    executor, client = None, None
    if scheduler:             # reached before anything is written
        client = connect(scheduler, scheduler_timeout)
        executor = client.get_executor()

    def waiting(pid: str) -> None:
        click.echo(f"{out}: waiting for the campaign of pid {pid} to finish", err=True)

    try:
        store = Store(out, plan_, force, wait=wait, on_wait=waiting)
    except BaseException:
        if client is not None:
            client.close()
        raise
    try:
        if store.note():
            click.echo(f"warning: {store.note()}", err=True)
        done = len(store.rows)
        if done and not quiet:
            click.echo(f"{out}: resuming, {done} of {plan_.total} runs already done", err=True)
        # from the runs to the report, Ctrl-C and SIGTERM are a flag (the runs stop, the rows
        # are kept), and while the summary, kept runs and report are written only remembered:
        # they are completed, then the command exits 130 naming the folder
        with as_flag():
            try:
                outcome = _with_progress(lambda p: execute(plan_, executor, store=store,
                                                           workers=workers, progress=p), quiet)
            finally:
                if client is not None:
                    client.close()
            with deferred() as came:
                df = table(outcome.rows)
                finish(out, df, plan_, outcome)
                _WRITTEN.append(out)
        if (came[0] or interrupted()) and not outcome.stopped:
            outcome.stopped = "interrupted"
    finally:
        store.close()
    if not quiet:
        _print_campaign(df, plan_, out, outcome)
    if outcome.missing or outcome.stopped == "interrupted":
        why = outcome.stopped or "stopped"
        rest = (f"; run the same command again to run the other {outcome.missing}"
                if outcome.missing else "")
        click.echo(f"error: {why}: {plan_.total - outcome.missing} of {plan_.total} runs are "
                   f"in {str(out)!r}{rest}", err=True)
        sys.exit(EXIT_INTERRUPTED if outcome.stopped == "interrupted" else EXIT_FAILED_RUN)


@main.command()
@click.argument("config", type=click.Path(path_type=Path))
@click.option("--trials", type=click.IntRange(min=1), default=None,
              help="Finished trials the study should hold in all (default: tune.trials); run "
              "again with more to continue.")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="Results folder, and the study's SQLite file study.db unless --storage "
              "(default: results/<config>-tune).")
@click.option("--workers", "-j", type=click.IntRange(min=1), default=None,
              help="Local worker processes running the plants (default: cores).")
@click.option("--storage", default=None, metavar="URL",
              help="An Optuna storage URL shared by several processes, e.g. "
              "postgresql://user:pass@host/db (default: sqlite:///<out>/study.db).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="A Dask scheduler, e.g. tcp://host:8786 (pip install udetask[cluster]).")
@click.option("--scheduler-timeout", type=click.FloatRange(min=0, min_open=True),
              default=30.0, show_default=True, metavar="SECONDS",
              help="How long the scheduler has to answer before the tune gives up.")
@click.option("--quiet", "-q", is_flag=True, help="No line per trial and no table.")
@_apply(common_options)
@_guard
def tune(config: Path, trials: int | None, out: Path | None, workers: int | None,
         storage: str | None, scheduler: str | None, scheduler_timeout: float, quiet: bool,
         overrides: tuple[str, ...], debug: bool) -> None:
    """Tune gains over many plants (the config's tune section) with Optuna, resumably."""
    from udetask.campaign.cluster import connect
    from udetask.tune import plan, run

    plan_ = plan(config, overrides)              # every refusal comes before anything runs
    out = out or Path("results") / f"{Path(config).stem}-tune"
    executor, client, parallel = None, None, None
    if scheduler:
        client = connect(scheduler, scheduler_timeout)
        executor = client.get_executor()
        parallel = max(1, sum(client.nthreads().values()))

    def progress(trial: Any, done: int, total: int) -> None:
        if quiet:
            return
        why = trial.user_attrs.get("reason") or trial.user_attrs.get("first_not_ok") or ""
        judged = trial.user_attrs.get("judgement") or {}
        values = ", ".join(f"{k} {v:.4g}" for k, v in (judged.get("values") or {}).items())
        click.echo(f"trial {trial.number} {trial.state.name.lower()} ({done}/{total})"
                   f"{': ' + values if values else ''}{'; ' + why if why else ''}", err=True)

    try:
        with terminate_as_interrupt():   # SIGTERM as Ctrl-C: the cut trial told, the report
            result = run(plan_, trials, out=out, storage=storage, executor=executor,
                         workers=workers, parallel=parallel, progress=progress)
            _WRITTEN.append(out)
    finally:
        if client is not None:
            client.close()
    outcome, summary = result.outcome, result.summary
    if not quiet:
        click.echo(f"{out}: {summary['trials']} trials in the study, {outcome.ran} run now in "
                   f"{outcome.wall_s:.1f} s ({outcome.complete} complete, {outcome.pruned} "
                   f"pruned, {outcome.failed} failed)")
        best = summary.get("best")
        if best is None:
            click.echo("no complete trial yet: run again with more --trials")
        else:
            from rich.table import Table

            t = Table(title=f"best: trial {best['number']}, " + ", ".join(
                f"{k}={v:.4g}" for k, v in best["params"].items()))
            for col in ("", "config's own gains", "best gains", "change"):
                t.add_column(col)
            for row in best["comparison"]:
                t.add_row(*row)
            _console().print(t)
            click.echo(f"best.yaml, trials.parquet, report.md: {out}/")
    if outcome.stopped == "interrupted":
        cut = " (the cut one is run again next time)" if outcome.cut else ""
        click.echo(f"error: interrupted: the study holds {summary.get('trials', 0)} trials"
                   f"{cut}; the report is in {str(out)!r}; run the same command again to "
                   "continue", err=True)
        sys.exit(EXIT_INTERRUPTED)


def _with_progress(body, quiet: bool):
    """Run ``body(progress)`` under a rich progress bar (runs done, failed, ETA)."""
    if quiet:
        return body(None)
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    with Progress(TextColumn("campaign"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[failed]} not ok"), TimeRemainingColumn(),
                  console=_console(err=True), transient=False) as bar:
        task = bar.add_task("runs", total=None, failed=0)

        def progress(done: int, failed: int, total: int) -> None:
            bar.update(task, completed=done, total=total, failed=failed)

        return body(progress)


def _print_campaign(df, plan_, out: Path, outcome) -> None:
    from rich.table import Table

    t = Table(title=f"campaign: {plan_.total} runs, {outcome.ran} run now in "
                    f"{outcome.wall_s:.1f} s")
    for col in ("controller", "runs", "ok", "success", "median max error", "95 % max error"):
        t.add_column(col)
    for ctrl in plan_.controllers:
        g = df[df["controller"] == ctrl] if len(df) else df
        cols = [c for c in g.columns if c.startswith("max_error_")]
        score = g[cols].astype(float).max(axis=1) if cols and len(g) else None
        ok = int((g["status"] == "ok").sum()) if len(g) else 0
        known = score is not None and score.notna().any()     # (none: "-", as `run` prints)
        t.add_row(ctrl, str(len(g)), str(ok), f"{100 * ok / len(g):.1f} %" if len(g) else "-",
                  f"{score.median():.3g}" if known else "-",
                  f"{score.quantile(0.95):.3g}" if known else "-")
    _console().print(t)
    click.echo(f"summary, report and kept runs: {out}/")


@main.command()
@_guard
def robots() -> None:
    """List the arms known by name (example-robot-data) with joints and end-effector frame."""
    from rich.table import Table

    from udetask.robot import KNOWN_ROBOTS, Robot, example_robot_data_dir

    base = example_robot_data_dir()
    table = Table(title=f"arms in {base}")
    for col in ("name", "joints", "end effector", "locked", "description"):
        table.add_column(col)
    for r in KNOWN_ROBOTS.values():
        try:
            robot = Robot.from_urdf(base / r.urdf, r.end_effector, ["x", "y", "z"],
                                    locked_joints=dict(r.locked_joints), load_visuals=False)
            joints = str(robot.n)
        except UdetaskError as exc:
            joints = f"unavailable ({exc})"
        table.add_row(r.name, joints, r.end_effector, ", ".join(n for n, _ in r.locked_joints),
                      r.description)
    _console().print(table)


def _page_beside(html: Path | None, folder: Path) -> None:
    """Refuse an ``--html`` page inside the results folder ``folder``: that folder holds what
    the run wrote (its marker lists it), and a page there would be a file it did not write
    (a later ``--force`` refuses it)."""
    if html is None:
        return
    page, root = html.expanduser().resolve(), Path(folder).expanduser().resolve()
    if root == page or root in page.parents:
        beside = root.parent / (page.name if page != root else f"{root.name}.html")
        raise ConfigError("--html", f"{str(html)!r} is inside the results folder "
                          f"{str(folder)!r}, which holds what the run wrote; write the page "
                          f"beside it, e.g. --html {beside}")


def _check_viewer(serve: bool, open_browser: bool, html: Path | None, host: str | None,
                  serve_option: str) -> Path | None:
    """The viewer's options, checked before anything is simulated or written: ``--html``'s
    path (:func:`udetask.viz.page.check_page`), ``--open`` and ``--host`` only where they act."""
    from udetask.viz.page import check_page
    from udetask.viz.server import check_host

    if open_browser and not serve and html is None:
        raise ConfigError("--open", f"opens the viewer: add {serve_option} (or --html FILE to "
                          "open the page)")
    if host is not None and not serve:
        raise ConfigError("--host", f"is the address {serve_option} serves on: add "
                          f"{serve_option}")
    if host is not None:
        check_host(host)
    return check_page(html) if html is not None else None


@main.command()
@click.argument("results", type=click.Path(path_type=Path))
@click.option("--html", type=click.Path(path_type=Path), default=None,
              help="Write a standalone animated HTML page and exit (add --serve to serve too).")
@click.option("--serve/--no-serve", default=None,
              help="Serve the scene until Ctrl-C (default: serve unless --html is given).")
@click.option("--open", "open_browser", is_flag=True,
              help="Open the browser on the served scene (or on the --html page).")
@click.option("--host", default=None, metavar="ADDRESS",
              help="Address to serve on (default 127.0.0.1: this machine only).")
@click.option("--debug", is_flag=True, help="Show tracebacks.")
@_guard
def view(results: Path, html: Path | None, serve: bool | None, open_browser: bool,
         host: str | None, debug: bool) -> None:
    """Show a finished run (a results folder) in meshcat: serve it, or write --html."""
    from udetask.config import read_yaml
    from udetask.loading import config_from_dict
    from udetask.results.folders import check_replay, load_run
    from udetask.spec import load_robot
    from udetask.viz import LOOPBACK, show_result

    result = load_run(results)
    if serve is None:
        serve = html is None
    if not serve and html is None:
        raise ConfigError("--no-serve", "leaves nothing to do: add --html FILE or drop "
                          "--no-serve")
    html = _check_viewer(serve, open_browser, html, host, serve_option="--serve")
    _page_beside(html, results)
    config_yaml = results / "config.yaml"
    data = read_yaml(config_yaml)
    config_file = json.loads((results / "metrics.json").read_text()).get("config_file")
    base = Path(config_file).resolve().parent if config_file else results.resolve()
    try:          # a view needs the arm, not the law: a plugin's run shows without it
        cfg = config_from_dict(data, base_dir=base, controllers=_any_controller)
    except ConfigError as exc:
        raise type(exc)(f"{config_yaml}: {exc.field}", exc.detail) from None
    robot = load_robot(cfg, load_visuals=True)
    check_replay(result, robot, results)
    show_result(robot, result, html=html, serve=serve, open_browser=open_browser,
                host=host or LOOPBACK)


def _any_controller(name: str, field: str) -> Any:
    """The controller lookup of ``view``: the registered class, or, for a name no longer
    (or not here) registered, one whose parameters take any value: the view replays the
    recorded run and never evaluates a law."""
    from udetask.controllers.base import Controller, ControllerParams
    from udetask.controllers.registry import get_controller
    from udetask.errors import ControllerError

    try:
        return get_controller(name, field)
    except ControllerError:
        class Recorded(Controller):
            class Params(ControllerParams):
                model_config = ControllerParams.model_config | {"extra": "allow"}

        return Recorded


if __name__ == "__main__":  # pragma: no cover
    os.environ.setdefault("MPLBACKEND", "Agg")
    main()
