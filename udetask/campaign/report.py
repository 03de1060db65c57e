"""A campaign's summary, report and kept folders.

``summary.parquet`` and ``summary.csv``: one row per run, sorted by run and controller.
``report.md``: per controller the share of runs that ended ``ok``, quantiles of each metric
over the runs that ran (status ok or a stop the run reports), the worst runs by the chosen
metric, and the figures: each metric's distribution per controller, the chosen metric against
each varied value, and for two grid entries the region where runs end ok.  ``runs/`` holds the
whole results folder of the worst runs and of runs that did not end ok (``campaign.keep``),
each computed again (the runs are deterministic, so it is the same run).  A kept folder is
taken as it is only when it is complete and agrees with its row (:func:`kept_problem`); every
file is written whole into a name udetask checked is its own (never through a link).

Columns are typed from their values, not from the first row: integers stay integers (nullable
``Int64``), a column of numbers is float, of booleans ``boolean``, of strings text, and a column
mixing types (a choice of a number and a string) is text; a row that lacks the value (an
invalid sample has no metrics) holds null.  Every figure axis carries its unit
(:data:`~udetask.campaign.planning.METRICS` for the metrics, :data:`VALUE_UNITS` for varied
values) and every controller the colour its class declares, as in the compare figures.
"""

from __future__ import annotations

import functools
import io
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from udetask.campaign.checks import metric_without_samples
from udetask.campaign.planning import METRICS, CampaignPlan, configured, row_of
from udetask.campaign.sampling import samples
from udetask.errors import ConfigError
from udetask.files import MOVE_IT, EntryRefused, read_regular
from udetask.files import append_own as _append_own
from udetask.files import check_entry as _check_entry
from udetask.files import open_own as _open_own
from udetask.files import replace_own as _replace_own
from udetask.results.folders import MARKER
from udetask.results.metrics import STATUSES

#: what :func:`finish <udetask.campaign.finish>` writes into a campaign's folder
SUMMARY_CSV, SUMMARY_PARQUET, REPORT = "summary.csv", "summary.parquet", "report.md"
FIGURES = ("fig_distributions.png", "fig_metric_vs_values.png", "fig_success_region.png")
#: the folder of the kept runs, and the files of each (a results folder of ``udetask run``)
KEPT = "runs"
RUN_FILES = (MARKER, "config.yaml", "metrics.json", "timeseries.csv")

_F = TypeVar("_F", bound=Callable[..., Any])


def _refused_as_out(fn: _F) -> _F:
    """``fn`` of :mod:`udetask.files` with its :class:`~udetask.files.EntryRefused` said as
    one line of ``--out`` (a :class:`ConfigError`, exit 2)."""
    @functools.wraps(fn)
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except EntryRefused as exc:
            raise ConfigError("--out", str(exc)) from None

    return wrapped  # type: ignore[return-value]


#: the campaign's and the tune's folder entries, checked, opened, appended to and replaced
#: never through a link (:mod:`udetask.files`), refusals naming ``--out``
check_entry = _refused_as_out(_check_entry)
open_own = _refused_as_out(_open_own)
append_own = _refused_as_out(_append_own)
replace_own = _refused_as_out(_replace_own)

FIRST = ["run", "controller", "seed"]
#: the metrics the report tabulates (prefixes of summary columns)
REPORTED = ("rms_error", "max_error", "min_constraint_margin", "constraint_violations",
            "tau_commanded_max", "saturated_fraction", "disturbance_estimate_rms_error",
            "joint_limit_position_samples", "max_local_error")


#: units of the varied config values the figures label (the longest matching prefix wins;
#: others are labelled as the config gives them)
VALUE_UNITS = {"initial.position": "m", "initial.q": "rad", "initial.seed": "rad",
               "initial.velocity": "rad/s", "plant.torque_limit": "N m",
               "plant.uncertainty": "scale factor", "plant.uncertainty.com_shift": "m",
               "control.period": "s", "control.delay": "s", "control.noise.q": "rad",
               "control.noise.dq": "rad/s", "control.quantization": "rad",
               "simulation.dt": "s", "simulation.duration": "s",
               "metrics.max_error_after": "s"}


def _null(value: Any) -> bool:
    return value is None or (isinstance(value, float) and value != value)


def typed(values: list[Any]) -> Any:
    """A column of plain values as a typed pandas Series (nulls where a value is missing):
    Int64, float64, boolean, str, or str of every value when the types are mixed."""
    import pandas as pd

    present = [v for v in values if not _null(v)]
    if all(isinstance(v, bool) for v in present) and present:
        return pd.Series(values, dtype="boolean")
    if all(isinstance(v, int) and not isinstance(v, bool) for v in present) and present:
        return pd.Series([None if _null(v) else v for v in values], dtype="Int64")
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pd.Series([np.nan if _null(v) else float(v) for v in values], dtype="float64")
    return pd.Series([None if _null(v) else v if isinstance(v, str) else json.dumps(v)
                      for v in values], dtype="str")


def floats(values: Any) -> np.ndarray:
    """A numeric column as a float array (NaN for nulls)."""
    import pandas as pd

    return pd.to_numeric(values, errors="coerce").to_numpy(dtype=float, na_value=np.nan)


def table(rows: list[dict[str, Any]]) -> Any:
    """The rows as a pandas DataFrame in a stable column and row order, typed by
    :func:`typed` column by column."""
    import pandas as pd

    names = list(dict.fromkeys(k for row in rows for k in row))
    df = pd.DataFrame({name: typed([row.get(name) for row in rows]) for name in names})
    if df.empty:
        return df
    varied = [c for c in df.columns if c not in FIRST and c not in _metric_columns(df)
              and c not in ("status", "reason", "run_wall_s")]
    order = FIRST + varied + ["status", "reason"] + sorted(_metric_columns(df)) + ["run_wall_s"]
    df = df[[c for c in order if c in df.columns]]
    return df.sort_values(["run", "controller"], kind="stable").reset_index(drop=True)


def _metric_columns(df: Any) -> list[str]:
    keys = ("engine", "t_end", "samples", "constraint_violations", "min_constraint_margin",
            "wall_time_s", "warnings", "rms_error_", "max_error_", "disturbance_",
            "tau_commanded_max_", "tau_applied_max_", "saturated_fraction_", "joint_limit_",
            "max_local_error", "control_")
    return [c for c in df.columns if any(c == k or c.startswith(k) for k in keys)]


def write_summary(folder: Path, df: Any) -> None:
    """summary.csv and summary.parquet, each written whole or not at all (a temporary file of
    a unique name renamed into place), never through a link."""
    replace_own(folder / SUMMARY_CSV, df.to_csv(index=False).encode())
    buffer = io.BytesIO()
    df.to_parquet(buffer, index=False)
    replace_own(folder / SUMMARY_PARQUET, buffer.getvalue())


def ranking(df: Any, metric: str) -> Any:
    """A score per run for ``metric`` (largest is worst): the largest over axes or joints of
    a vector metric; the negated margin for min_constraint_margin."""
    cols = [c for c in df.columns if c == metric or c.startswith(metric + "_")]
    if not cols:
        return None
    values = df[cols].astype(float)
    return -values.min(axis=1) if metric == "min_constraint_margin" else values.max(axis=1)


def kept_runs(df: Any, plan: CampaignPlan) -> list[tuple[int, str, str]]:
    """(run, controller, why) of the runs whose whole folder is kept."""
    keep = plan.campaign.keep
    out: dict[tuple[int, str], str] = {}
    score = ranking(df, keep.metric)
    ran = df[df["status"].isin(STATUSES)]        # simulated (not invalid, not an error)
    if score is not None and keep.worst:
        for ctrl, group in ran.groupby("controller"):
            ranked = score.loc[group.index]
            why = f"worst {keep.metric}"
            if not ranked.notna().any():      # (the report says why no run has it)
                why = f"the first runs: no run has {keep.metric}"
            worst = ranked.sort_values(ascending=False, kind="stable", na_position="last")
            for i in worst.index[: keep.worst]:
                out[(int(df.at[i, "run"]), str(ctrl))] = why
    if keep.failed:
        limit = None if keep.failed is True else int(keep.failed)
        failed = ran[ran["status"] != "ok"]
        for n, i in enumerate(failed.index):
            if limit is not None and n >= limit:
                break
            out.setdefault((int(df.at[i, "run"]), str(df.at[i, "controller"])),
                           f"status {df.at[i, 'status']}")
    return [(r, c, why) for (r, c), why in sorted(out.items())]


def write_kept(folder: Path, df: Any, plan: CampaignPlan) -> list[tuple[int, str, str]]:
    """Compute again and write the kept runs' folders under ``runs/``."""
    from udetask.loading import config_from_dict
    from udetask.results.folders import write_run
    from udetask.spec import resolve

    kept = kept_runs(df, plan)
    check_entry(folder / KEPT, "folder")
    (folder / KEPT).mkdir(exist_ok=True)
    by_index = {s.index: s for s in samples(plan.campaign, plan.joints, plan.axes,
                                             sorted({r for r, _, _ in kept}))}
    rows = {(int(r["run"]), str(r["controller"])): r for r in df.to_dict("records")}
    for run, ctrl, _why in kept:
        target = folder / KEPT / f"{run:05d}-{ctrl}"
        cfg = config_from_dict(configured(plan.data, by_index[run]), Path(plan.base_dir))
        if not kept_problem(target, ctrl, rows[(run, ctrl)], cfg.dump_for(ctrl)):
            continue                  # complete, and the run of its row: computed already
        spec = resolve(cfg, ctrl)
        write_run(target, spec.run(), spec.config, force=True, contents=False)
    return kept


def foreign_in_run(target: Path) -> str:
    """The first entry of the kept folder ``target`` udetask did not write there ("" when
    none): a name not of a results folder, a link, a folder, a FIFO."""
    try:
        names = sorted(p.name for p in target.iterdir())
    except OSError:
        return ""
    for name in names:
        try:
            check_entry(target / name)
        except ConfigError:
            return name
        if name not in RUN_FILES:
            return name
    return ""


def kept_problem(target: Path, controller: str, row: dict[str, Any],
                 config: dict[str, Any]) -> str:
    """Why the kept folder ``target`` is not the complete run of its ``row`` with the config
    ``config`` (the sample's, :meth:`~udetask.config.Config.dump_for` its controller) ("" when
    it is): missing, or lacking a file, or its ``metrics.json`` not the row's (each metric the
    row holds, its wall time aside: the runs are deterministic), or its ``config.yaml`` not
    the sample's (the input files' sha256 aside: the plan checks those), or its
    ``timeseries.csv`` not as long as ``metrics.json`` says.  An entry of it udetask did not
    write (or ``target`` not a real folder udetask wrote) is refused: a
    :class:`ConfigError` naming it, ``--out``, and nothing is replaced."""
    if not check_entry(target, "folder"):
        return "missing"
    if not check_entry(target / MARKER):
        raise ConfigError("--out", f"{str(target)!r} is a folder udetask did not write; "
                          f"{MOVE_IT}")
    if name := foreign_in_run(target):
        raise ConfigError("--out", f"{str(target)!r} holds {name!r}, which udetask did not "
                          f"write; {MOVE_IT}")
    files = {name: read_regular(target / name, 1 << 34) for name in RUN_FILES}
    if any(not data for data in files.values()):
        return "incomplete"
    try:
        metrics = json.loads(files["metrics.json"])
    except (ValueError, UnicodeDecodeError, RecursionError):
        return "metrics.json is not JSON"
    if not isinstance(metrics, dict) or metrics.get("status") != row.get("status") \
            or metrics.get("controller") != controller:
        return "metrics.json is not the run of its row"
    from udetask.results.metrics import RunMetrics
    from udetask.yamlsafe import YAMLInputError, load_bytes

    try:
        written = row_of(RunMetrics.from_json(metrics))
    except Exception:
        return "metrics.json is not a run's metrics"
    for key, value in written.items():
        if key != "wall_time_s" and key in row and not _same(value, row[key]):
            return f"metrics.json is not the run of its row ({key})"
    try:
        kept_config = load_bytes(files["config.yaml"])
    except (YAMLInputError, ValueError):
        return "config.yaml is not YAML"
    if _without_sha256(kept_config) != _without_sha256(config):
        return "config.yaml is not the sample's config"
    samples_ = metrics.get("samples")
    lines = files["timeseries.csv"]
    if not isinstance(samples_, int) or not lines.startswith(b"t,") \
            or not lines.endswith(b"\n") or lines.count(b"\n") != samples_ + 1:
        return "timeseries.csv is not the run of metrics.json"
    return ""


#: how far a kept folder's metric may lie from its row's, relative (the row may come from a
#: Dask worker on another machine, the folder from this one: the last bits may differ)
KEPT_TOLERANCE = 1e-9


def _same(a: Any, b: Any) -> bool:
    """Equal values of a metric, read back from JSON or from a table (NaN, None and a
    table's missing value are one "no value"; numbers within :data:`KEPT_TOLERANCE`)."""
    def missing(v: Any) -> bool:
        try:
            return v is None or bool(v != v)      # NaN, pandas' NA
        except TypeError:                         # (NA's truth value: ambiguous)
            return True

    if missing(a) or missing(b):
        return missing(a) and missing(b)
    if isinstance(a, (int, float)) and not isinstance(a, bool):
        try:
            return math.isclose(float(a), float(b), rel_tol=KEPT_TOLERANCE, abs_tol=1e-300)
        except (TypeError, ValueError):
            return False
    return a == b


def _without_sha256(data: Any) -> Any:
    """``data`` (a config) without its ``sha256`` entries (the input files the run read)."""
    if isinstance(data, dict):
        return {k: _without_sha256(v) for k, v in data.items()
                if not str(k).endswith("sha256")}       # (sha256, robot.urdf_sha256)
    if isinstance(data, list):
        return [_without_sha256(v) for v in data]
    return data


def _quantiles(values: Any) -> list[float]:
    v = floats(values)
    v = v[np.isfinite(v)]
    if not v.size:
        return [np.nan] * 5
    return [*np.quantile(v, [0.05, 0.25, 0.5, 0.95]), float(v.max())]


def report(folder: Path, df: Any, plan: CampaignPlan, kept: list[tuple[int, str, str]],
           complete: bool, note: str = "") -> Path:
    """report.md with its figures."""
    lines = [f"# Campaign: {Path(plan.config_file).name}", ""]
    lines += [f"{plan.samples} samples x {len(plan.controllers)} controllers = {plan.total} "
              f"runs; {len(df)} done" + ("" if complete else f" ({note or 'incomplete'}; run "
                                          "the same command again to resume)") + ".", ""]
    if plan.campaign.vary:
        lines += ["Varied: " + "; ".join(f"`{k}` {v.kind} {_spec_text(v)}"
                                         for k, v in plan.campaign.vary.items()) + ".", ""]
    lines += ["## Success", "", "| controller | runs | ok | success rate | statuses |",
              "|---|---|---|---|---|"]
    for ctrl in plan.controllers:
        g = df[df["controller"] == ctrl] if len(df) else df
        ok = int((g["status"] == "ok").sum()) if len(g) else 0
        counts = g["status"].value_counts().to_dict() if len(g) else {}
        rate = f"{100 * ok / len(g):.1f} %" if len(g) else "-"
        lines.append(f"| {ctrl} | {len(g)} | {ok} | {rate} | "
                     + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())) + " |")
    lines += ["", "## Metrics (quantiles over the runs that ran)", "",
              "| metric | controller | 5 % | 25 % | median | 95 % | max |",
              "|---|---|---|---|---|---|---|"]
    ran = df[df["status"] != "invalid"] if len(df) else df
    for col in [c for c in df.columns if any(c.startswith(p) for p in REPORTED)]:
        for ctrl in plan.controllers:
            g = ran[ran["controller"] == ctrl][col]
            if not len(g):
                continue
            q = _quantiles(g)
            lines.append(f"| {col} | {ctrl} | " + " | ".join(_num(x) for x in q) + " |")
    keep = plan.campaign.keep
    score = ranking(df, keep.metric)
    if score is not None and len(df) and not score.notna().any():
        lines += ["", f"## Worst runs by {keep.metric}", "",
                  f"No run has {keep.metric} (" + (metric_without_samples(plan.data,
                                                                           plan.campaign)
                                                   or "no run computed it") + ")."]
    elif score is not None and len(df):
        lines += ["", f"## Worst runs by {keep.metric}", "",
                  "| run | controller | status | score | varied values |", "|---|---|---|---|---|"]
        varied = [c for c in df.columns if any(c == k or c.startswith(k + "[")
                                               for k in plan.campaign.vary)]
        for i in score.dropna().sort_values(ascending=False, kind="stable").index[:10]:
            vals = ", ".join(f"{c}={_num(df.at[i, c])}" for c in varied)
            lines.append(f"| {df.at[i, 'run']} | {df.at[i, 'controller']} | "
                         f"{df.at[i, 'status']} | {_num(score[i])} | {vals} |")
    if kept:
        lines += ["", "Whole results folders in `runs/`: " + ", ".join(
            f"`{r:05d}-{c}` ({why})" for r, c, why in kept) + "."]
    figures = _figures(folder, df, plan)
    if figures:
        lines += ["", "## Figures", ""] + [f"![{f.stem}]({f.name})" for f in figures]
    path = folder / REPORT
    replace_own(path, ("\n".join(lines) + "\n").encode())
    return path


def _spec_text(v: Any) -> str:
    if v.kind == "uniform":
        return f"[{v.uniform[0]}, {v.uniform[1]}]" + (f" x{v.size}" if v.size else "")
    if v.kind == "normal":
        return f"mean {v.normal.mean}, std {v.normal.std}" + (f" x{v.size}" if v.size else "")
    return str(v.choice if v.kind == "choice" else v.grid)


def _num(x: Any) -> str:
    try:
        f = float(x)
    except (TypeError, ValueError):
        return str(x)
    if not np.isfinite(f):
        return "-"
    return f"{f:.4g}"


def _figures(folder: Path, df: Any, plan: CampaignPlan) -> list[Path]:
    """The figures of :func:`figures` written to ``folder``."""
    import matplotlib.pyplot as plt

    paths = []
    for name, fig in figures(df, plan).items():
        buffer = io.BytesIO()             # then written whole, never through a link
        fig.savefig(buffer, format="png", dpi=110)
        plt.close(fig)
        replace_own(folder / name, buffer.getvalue())
        paths.append(folder / name)
    return paths


def figures(df: Any, plan: CampaignPlan) -> dict[str, Any]:
    """{file name: matplotlib figure}: distributions per controller, the chosen metric against
    each varied value, and the success region of a 2-D grid."""
    if not len(df):
        return {}
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out: dict[str, Any] = {}
    colours = controller_colours(plan.controllers)
    ran = df[df["status"] != "invalid"]
    metrics = [c for c in df.columns if c.startswith(("rms_error_", "max_error_"))]
    metrics += [c for c in ("min_constraint_margin",) if c in df.columns]
    if metrics and len(ran):
        fig, axes = plt.subplots(1, len(metrics), figsize=(3.2 * len(metrics), 3.4),
                                 squeeze=False)
        for ax, col in zip(axes[0], metrics):
            data = [floats(ran[ran["controller"] == c][col]) for c in plan.controllers]
            data = [d[np.isfinite(d)] for d in data]
            boxes = ax.boxplot([d if d.size else [np.nan] for d in data],
                               tick_labels=list(plan.controllers), patch_artist=True)
            for box, ctrl in zip(boxes["boxes"], plan.controllers):
                box.set(facecolor=colours[ctrl], alpha=0.6, edgecolor=colours[ctrl])
            ax.set_title(col, fontsize=9)
            ax.set_xlabel("controller", fontsize=8)
            ax.set_ylabel(f"{col} [{metric_unit(col)}]", fontsize=8)
            ax.tick_params(axis="x", labelrotation=30, labelsize=8)
            if col != "min_constraint_margin" and all(d.size and d.min() > 0 for d in data):
                ax.set_yscale("log")
        fig.tight_layout()
        out["fig_distributions.png"] = fig
    metric = plan.campaign.keep.metric
    score = ranking(df, metric)
    varied = [c for c in df.columns if any(c == k or c.startswith(k + "[")
                                           for k in plan.campaign.vary)]
    numeric = [c for c in varied if _numeric(df[c])]
    if score is not None and numeric:
        cols = min(3, len(numeric))
        rows_ = int(np.ceil(len(numeric) / cols))
        fig, axes = plt.subplots(rows_, cols, figsize=(4 * cols, 3.2 * rows_), squeeze=False)
        for ax, col in zip(axes.ravel(), numeric):
            for ctrl in plan.controllers:
                g = ran[ran["controller"] == ctrl]
                ax.scatter(floats(g[col]), floats(score[g.index]), s=8, label=ctrl,
                           color=colours[ctrl])
            ax.set_xlabel(f"{col} [{value_unit(col)}]", fontsize=8)
            largest = " (largest over axes or joints)" if _vector(df, metric) else ""
            ax.set_ylabel(f"{metric}{largest} [{METRICS[metric]}]", fontsize=8)
            if np.all(score[ran.index] > 0):
                ax.set_yscale("log")
        for ax in axes.ravel()[len(numeric):]:
            ax.axis("off")
        axes.ravel()[0].legend(fontsize=7)
        fig.tight_layout()
        out["fig_metric_vs_values.png"] = fig
    grids = [k for k, v in plan.campaign.vary.items() if v.kind == "grid"]
    if len(grids) == 2 and all(k in df.columns for k in grids):
        a, b = grids
        xs, ys = list(plan.campaign.vary[a].grid), list(plan.campaign.vary[b].grid)
        fig, axes = plt.subplots(1, len(plan.controllers),
                                 figsize=(3.6 * len(plan.controllers), 3.2), squeeze=False)
        for ax, ctrl in zip(axes[0], plan.controllers):
            rate = np.full((len(ys), len(xs)), np.nan)
            g = df[df["controller"] == ctrl]
            for ix, x in enumerate(xs):
                for iy, y in enumerate(ys):
                    cell = g[(g[a] == x) & (g[b] == y)]
                    if len(cell):
                        rate[iy, ix] = float((cell["status"] == "ok").mean())
            im = ax.imshow(rate, origin="lower", vmin=0, vmax=1, cmap="RdYlGn", aspect="auto")
            ax.set_xticks(range(len(xs)), [f"{x:g}" if isinstance(x, float) else str(x)
                                           for x in xs], fontsize=7, rotation=45)
            ax.set_yticks(range(len(ys)), [f"{y:g}" if isinstance(y, float) else str(y)
                                           for y in ys], fontsize=7)
            ax.set_xlabel(f"{a} [{value_unit(a)}]", fontsize=8)
            ax.set_ylabel(f"{b} [{value_unit(b)}]", fontsize=8)
            ax.set_title(f"{ctrl}: share ok", fontsize=9, color=colours[ctrl])
        bar = fig.colorbar(im, ax=axes[0].tolist(), shrink=0.8)
        bar.set_label("share of runs ended ok [fraction]", fontsize=8)
        out["fig_success_region.png"] = fig
    return out


def controller_colours(names: Any) -> dict[str, str]:
    """Each controller's colour as its class declares it (the compare figures' colours), the
    matplotlib cycle's ``Ck`` for a controller that declares none."""
    from udetask.controllers.registry import get_controller

    return {name: get_controller(name, "campaign.controllers").color or f"C{k}"
            for k, name in enumerate(names)}


def metric_unit(column: str) -> str:
    """The unit of a metric column (``max_error_x`` is a ``max_error``)."""
    for name in sorted(METRICS, key=len, reverse=True):
        if column == name or column.startswith(name + "_"):
            return METRICS[name]
    return "as configured"


def value_unit(column: str) -> str:
    """The unit of a varied value's column (``initial.position[0]`` is an initial.position)."""
    key = column.split("[")[0]
    for prefix in sorted(VALUE_UNITS, key=len, reverse=True):
        if key == prefix or key.startswith(prefix + "."):
            return VALUE_UNITS[prefix]
    return "as in the config"


def _vector(df: Any, metric: str) -> bool:
    return any(c.startswith(metric + "_") for c in df.columns)


def _numeric(column: Any) -> bool:
    import pandas as pd

    return pd.api.types.is_numeric_dtype(column) and not pd.api.types.is_bool_dtype(column)
