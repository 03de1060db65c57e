"""``udetask compare``: several controllers on exactly the same plant, reference, constraints
and disturbance (section 4 of the paper), run in parallel processes.

Writes, into one folder (atomically: a temporary sibling renamed into place):
each controller's run folder (as ``udetask run`` writes it), ``comparison.json`` (Table III's
four columns and more per controller, and the paper's "improvement of the proposed
controller" rows), Figs. 1-4 as PNG, and ``report.md`` embedding both.
"""

from __future__ import annotations

import json
import os
import signal
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from udetask.errors import ConfigError
from udetask.results import SimResult, _clean, atomic_folder, write_run

#: Table III of the paper (RMS from t = 0; MAX over t > 2 s), for the report's side-by-side.
PAPER_TABLE_III = {
    "ude": [0.007529, 0.000097, 0.000093, 0.000186],
    "adaptive_nn": [0.007745, 0.000804, 0.001423, 0.001435],
    "idcsmc": [0.010259, 0.000754, 0.001818, 0.001677],
}
LABELS = {"ude": "Proposed (UDE)", "adaptive_nn": "Adaptive NN [41]", "idcsmc": "IDCSMC [42]"}


def _init_worker() -> None:
    """Ctrl-C in a worker only sets the simulation's stop flag: a run in progress ends with
    status ``interrupted`` at its next step, a later one at its first, an idle worker lives."""
    from udetask.sim import request_interrupt

    signal.signal(signal.SIGINT, request_interrupt)


def _run_one(args: tuple[str, tuple[str, ...], str]
             ) -> tuple[str, SimResult | None, dict[str, Any]]:
    """Worker: build and run one controller from the config file (picklable inputs only).

    A Ctrl-C during the run comes back as a result with status ``interrupted`` (see
    :func:`_init_worker`); ``None`` is for a run that could not start.
    """
    import warnings

    from udetask.config import load_config
    from udetask.scenario import build_scenario

    config, overrides, name = args
    try:
        cfg = load_config(config, overrides)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sc = build_scenario(cfg, name)
            result = sc.run()
    except KeyboardInterrupt:
        return name, None, {}
    dump = cfg.dump()
    dump["controller"] = {"name": name, **sc.controller.params.model_dump()}
    return name, result, dump


def _parallel(tasks: list[tuple[str, tuple[str, ...], str]], workers: int
              ) -> list[tuple[str, SimResult, dict[str, Any]]]:
    """Run the tasks in worker processes.  Ctrl-C reaches the workers too (one process
    group): each stops its run with status ``interrupted`` and returns its prefix, which is
    collected here instead of being lost."""
    with ProcessPoolExecutor(max_workers=workers, initializer=_init_worker) as pool:
        futures = [pool.submit(_run_one, t) for t in tasks]
        results = []
        for fut in futures:
            while True:
                try:
                    results.append(fut.result())
                    break
                except KeyboardInterrupt:
                    continue        # the workers are finishing their interrupted runs
        return results


def _row(metrics: dict[str, Any]) -> list[float]:
    return [*metrics["rms_error"], *metrics["max_error"]]


def run_comparison(config: str | Path, overrides: tuple[str, ...] | list[str],
                   names: list[str] | None, out: str | Path, *, force: bool = False,
                   jobs: int | None = None, versions: dict[str, str] | None = None
                   ) -> dict[str, Any]:
    """Run every controller of ``names`` (default ``compare.controllers``) and write the set."""
    import warnings

    from udetask.config import load_config
    from udetask.scenario import build_scenario

    out = Path(out)
    if out.exists() and not force:    # fail before running anything
        raise ConfigError("--out", f"{str(out)!r} already exists; pass --force to replace it "
                          "or choose another --out")
    cfg = load_config(config, overrides)
    names = names or list(cfg.compare.controllers)
    if len(set(names)) != len(names):
        raise ConfigError("--controllers", "names a controller twice")
    overrides = (*overrides, f"simulation.on_violation={cfg.compare.on_violation}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in names:            # validate every controller before running any
            build_scenario(load_config(config, overrides), name)
    jobs = jobs or os.cpu_count() or 1
    tasks = [(str(config), tuple(overrides), n) for n in names]
    if jobs > 1 and len(tasks) > 1:
        # every run starts at once (so Ctrl-C reaches all of them), up to two per core
        outcomes = _parallel(tasks, min(2 * jobs, len(tasks)))
    else:
        outcomes = [_run_one(t) for t in tasks]

    with atomic_folder(out, force) as tmp:
        runs: dict[str, dict[str, Any]] = {}
        results: dict[str, SimResult] = {}
        not_started = []
        for name, result, dump in outcomes:
            if result is None:
                not_started.append(name)
                continue
            write_run(tmp / name, result, dump, extra={"versions": versions or {},
                                                      "config_file": str(config)})
            runs[name] = json.loads((tmp / name / "metrics.json").read_text())
            results[name] = result
        if not results:
            raise KeyboardInterrupt
        ref = cfg.compare.reference_controller
        summary = {"config_file": str(config), "overrides": list(overrides),
                   "controllers": names, "axes": next(iter(results.values())).axis_names,
                   "max_error_after": cfg.metrics.max_error_after,
                   "columns": _columns(next(iter(results.values())).axis_names,
                            cfg.metrics.max_error_after),
                   "runs": runs, "not_started": not_started,
                   "improvement_percent": _improvements(runs, ref),
                   "reference_controller": ref, "versions": versions or {}}
        (tmp / "comparison.json").write_text(json.dumps(_clean(summary), indent=2))
        from udetask.plots import comparison_figures

        figures = comparison_figures(results, tmp)
        (tmp / "report.md").write_text(_report(summary, figures, cfg.dump()))
    return summary


def _columns(axes: list[str], after: float) -> list[str]:
    return ([f"RMS(e3{i + 1})" for i in range(len(axes))] +
            [f"MAX(e3{i + 1}), t>{after:g}s" for i in range(len(axes))])


def _improvements(runs: dict[str, dict[str, Any]], ref: str) -> dict[str, list[float | None]]:
    """(other - proposed) / other in percent, per Table III column (the paper's last rows)."""
    if ref not in runs:
        return {}
    mine = np.array(_row(runs[ref]), float)
    out = {}
    for name, m in runs.items():
        if name == ref:
            continue
        other = np.array(_row(m), float)
        with np.errstate(all="ignore"):
            pct = 100.0 * (other - mine) / other
        out[name] = [None if not np.isfinite(p) else float(p) for p in pct]
    return out


def _table_rows(summary: dict[str, Any]) -> list[list[str]]:
    rows = []
    for name, m in summary["runs"].items():
        rows.append([LABELS.get(name, name), m["status"],
                     *[f"{v:.6f}" if v is not None else "-" for v in _row(m)],
                     str(m["constraint_violations"]), f"{m['min_constraint_margin']:.4f}",
                     ", ".join(f"{v:.3g}" for v in m["tau_commanded_max"]),
                     ", ".join(f"{100 * v:.1f}%" for v in m["saturated_fraction"])])
    return rows


HEADER_TAIL = ["violations", "min margin (m)", "peak |τ| cmd", "time saturated"]


def print_comparison(summary: dict[str, Any], out: Path) -> None:
    """Table III with the improvement rows, then the constraint and saturation checks."""
    from rich.console import Console
    from rich.table import Table

    console = Console(highlight=False)
    table = Table(title="Table III (RMS from t = 0, MAX after the transient)")
    for col in ["controller", *summary["columns"]]:
        table.add_column(col, justify="right")
    for name, m in summary["runs"].items():
        table.add_row(name, *[f"{v:.6f}" if v is not None else "-" for v in _row(m)])
    for name, pct in summary["improvement_percent"].items():
        table.add_row(f"{summary['reference_controller']} vs {name}",
                      *[f"{p:.0f}%" if p is not None else "-" for p in pct])
    console.print(table)
    checks = Table(title="Constraints and saturation")
    for col in ["controller", "status", *HEADER_TAIL]:
        checks.add_column(col)
    for name, row in zip(summary["runs"], _table_rows(summary)):
        checks.add_row(name, row[1], *row[-4:])
    console.print(checks)
    console.print(f"results: {out}")


def _report(summary: dict[str, Any], figures: dict[str, str], config: dict[str, Any]) -> str:
    import yaml

    cols = ["controller", "status", *summary["columns"], *HEADER_TAIL]
    lines = ["# udetask comparison", "",
             f"Config: `{summary['config_file']}`"
             + (f" with `{' '.join(summary['overrides'])}`" if summary["overrides"] else ""), "",
             "RMS over every 0.01 s sample from t = 0; MAX over t > "
             f"{summary['max_error_after']:g} s.", "",
             "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(r) + " |" for r in _table_rows(summary)]
    ref = LABELS.get(summary["reference_controller"], summary["reference_controller"])
    for name, pct in summary["improvement_percent"].items():
        cells = [f"{p:.0f}%" if p is not None else "-" for p in pct]
        lines.append(f"| improvement of {ref} vs {LABELS.get(name, name)} | | "
                     + " | ".join(cells) + " |" + " |" * len(HEADER_TAIL))
    if set(summary["runs"]) & set(PAPER_TABLE_III) and len(summary["axes"]) == 2:
        lines += ["", "The paper's Table III, for reference (its two-link case):", "",
                  "| controller | " + " | ".join(summary["columns"]) + " |",
                  "|---|" + "---|" * 4]
        for name, vals in PAPER_TABLE_III.items():
            lines.append(f"| {LABELS[name]} | " + " | ".join(f"{v:.6f}" for v in vals) + " |")
    for title, fname in figures.items():
        lines += ["", f"## {title}", "", f"![{title}]({fname})"]
    reasons = [f"- {LABELS.get(n, n)}: {m['status']}" + (f" ({m['reason']})" if m["reason"]
                                                         else "")
               for n, m in summary["runs"].items()]
    lines += ["", "## Runs", "", *reasons, "", "## Configuration", "", "```yaml",
              yaml.safe_dump(config, sort_keys=False).rstrip(), "```", "",
              "Versions: " + ", ".join(f"{k} {v}" for k, v in summary["versions"].items()), ""]
    return "\n".join(lines)
