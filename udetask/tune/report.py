"""A study's results: ``best.yaml``, ``trials.parquet``, ``plants.parquet``, ``report.md``
and its figures.

* ``best.yaml``: the config with the best trial's gains, every default filled in and every
  path absolute (``Config.dump``), without the ``tune`` section: ready for ``udetask run`` and
  ``udetask compare``.
* ``trials.parquet``: one row per trial: number, state, the Optuna value(s), every tuned
  value, every objective's statistic and constraint's g, the plants run and ok, the reason of
  a failed trial, its wall time.
* ``plants.parquet``: the config's own gains and the best gains on every plant (the
  campaign's row columns, ``gains`` = own | best): the comparison is measured, not assumed.
* ``report.md``: the best gains against the config's own (ok rate, every objective, quantiles
  of the error over the plants, side by side), the trials by state, and the figures:
  optimisation history, parameter importances (Optuna's default evaluator over the complete
  trials),
  the Pareto front (nsga2), and the error of each plant with the own and the best gains.
"""

from __future__ import annotations

import contextlib
import math
import os
import tempfile
import warnings
from concurrent.futures import Executor
from pathlib import Path
from typing import Any

import numpy as np

from udetask.loading import config_from_dict
from udetask.results.folders import atomic_text
from udetask.results.metrics import plain_json
from udetask.tune.evaluate import rounds, run_plants
from udetask.tune.objective import OK_RATE, run_value
from udetask.tune.plan import TunePlan
from udetask.tune.study import (
    INTERRUPTED,
    REASON,
    REFERENCE,
    Outcome,
    best_trial,
    judgement_of,
)
from udetask.yamlsafe import dump_text

#: the quantiles of the per-plant metrics the report puts side by side
QUANTILES = (5, 50, 95)
#: the per-plant metrics always compared (beside those of the objectives)
COMPARED = ("max_error", "rms_error", "min_constraint_margin", "tau_commanded_max")


def _best_yaml(plan_: TunePlan, study: Any, df: Any, best: Any) -> str:
    """best.yaml: the config with the best trial's gains, under a header saying whence."""
    header = (f"# written by udetask tune: the best of {len(df)} trials of study "
              f"{study.study_name} (trial {best.number})\n# on {len(plan_.plants)} plants "
              f"of {plan_.config_file}; see report.md\n")
    return header + dump_text(plain_json(best_config(plan_, best.params)))


def trials_table(plan_: TunePlan, study: Any) -> Any:
    """One row per trial (see the module docstring)."""
    import pandas as pd

    rows = []
    for t in study.get_trials(deepcopy=False):
        j = judgement_of(t)
        state = t.state.name
        if state == "FAIL" and t.user_attrs.get(INTERRUPTED):
            state = "INTERRUPTED"            # cut by Ctrl-C: not a failure of its gains
        row: dict[str, Any] = {"number": t.number, "state": state}
        if plan_.multi_objective:
            for o, v in zip(plan_.objectives.items, t.values or [None] * len(
                    plan_.objectives.items)):
                row[f"value:{o.text}"] = v
        else:
            row["value"] = t.value
        for key in plan_.tune.params:
            row[key] = t.params.get(key)
        for o in plan_.objectives.items:
            row[o.text] = j.values.get(o.text) if j else None
        for c in plan_.objectives.constraints:
            row[f"g:{c.text}"] = j.violations.get(c.text) if j else None
        row["feasible"] = j.feasible if j else None
        row["plants_run"] = j.plants if j else 0
        row["plants_ok"] = j.ok if j else 0
        row["reason"] = t.user_attrs.get(REASON, "")
        row["first_not_ok"] = t.user_attrs.get("first_not_ok", "")
        row["wall_s"] = (t.duration.total_seconds() if t.duration is not None else None)
        rows.append(row)
    return pd.DataFrame(rows)


def _atomic_parquet(df: Any, path: Path) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}-", dir=path.parent)
    os.close(fd)
    try:
        df.to_parquet(tmp, index=False)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def best_config(plan_: TunePlan, params: dict[str, Any]) -> dict[str, Any]:
    """The config data with ``params``, resolved as ``config.yaml`` is (no tune section)."""
    cfg = config_from_dict(plan_.with_params(params), Path(plan_.plants_plan.base_dir))
    data = cfg.dump_for(plan_.controller)
    # the files the study's runs read, pinned by the sha256 the plan recorded of them (the
    # config was only parsed here, so a rerun of best.yaml uses the arm and the data the gains
    # were tuned on, or is refused naming the file that changed)
    recorded = {str(Path(f.path).resolve()): f.sha256 for f in plan_.plants_plan.inputs}
    robot = data["robot"]
    if robot.get("urdf") and not robot.get("urdf_sha256"):
        robot["urdf_sha256"] = recorded.get(str(Path(robot["urdf"]).resolve()))
    for part in (data.get("reference") or {}).values():
        if isinstance(part, dict) and part.get("file"):
            part["sha256"] = recorded.get(str(Path(part["file"]).resolve()), part.get("sha256"))
    data.pop("tune", None)
    if data.get("campaign") is None:
        data.pop("campaign", None)
    return data


def _fmt(x: Any, spec: str = "{:.4g}") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return spec.format(x)


def _quantiles(rows: list[dict[str, Any]], metric: str) -> list[float]:
    values = np.array([run_value(r, metric) for r in rows if r.get("status") == "ok"], float)
    values = values[np.isfinite(values)]
    return [float(np.percentile(values, q)) for q in QUANTILES] if values.size else \
        [math.nan] * len(QUANTILES)


def comparison(plan_: TunePlan, own: list[dict[str, Any]], best: list[dict[str, Any]]
               ) -> list[tuple[str, str, str, str]]:
    """(quantity, own, best, change) rows: ok rate, objectives, constraints, quantiles."""
    j_own, j_best = plan_.objectives.judge(own), plan_.objectives.judge(best)
    n = len(plan_.plants)
    out = [("ok rate", f"{100 * j_own.ok / n:.1f} % ({j_own.ok}/{n})",
            f"{100 * j_best.ok / n:.1f} % ({j_best.ok}/{n})",
            f"{100 * (j_best.ok - j_own.ok) / n:+.1f} points")]
    for o in plan_.objectives.items:
        if o.statistic.metric == OK_RATE:
            continue
        a, b = j_own.values[o.text], j_best.values[o.text]
        change = f"{100 * (b - a) / abs(a):+.1f} %" if a and math.isfinite(a) and \
            math.isfinite(b) else "-"
        out.append((f"{o.direction} {o.text}", _fmt(a), _fmt(b), change))
    for c in plan_.objectives.constraints:
        out.append((f"constraint {c.text} (g <= 0)", _fmt(j_own.violations[c.text]),
                    _fmt(j_best.violations[c.text]), ""))
    metrics = list(dict.fromkeys([*COMPARED, *(o.statistic.metric for o in
                                               plan_.objectives.items
                                               if o.statistic.metric != OK_RATE)]))
    for metric in metrics:
        qa, qb = _quantiles(own, metric), _quantiles(best, metric)
        out.append((f"{metric} q{'/q'.join(map(str, QUANTILES))} (ok plants)",
                    " / ".join(_fmt(x, "{:.3g}") for x in qa),
                    " / ".join(_fmt(x, "{:.3g}") for x in qb), ""))
    return out


def _figures(folder: Path, plan_: TunePlan, study: Any, df: Any,
             own: list[dict[str, Any]] | None, best: list[dict[str, Any]] | None
             ) -> dict[str, str]:
    """The figures as PNG files; {caption: file name}."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out: dict[str, str] = {}

    def save(fig: Any, name: str, caption: str) -> None:
        fig.tight_layout()
        fd, tmp = tempfile.mkstemp(prefix=f".{name}-", suffix=".png", dir=folder)
        os.close(fd)
        fig.savefig(tmp, dpi=110)
        plt.close(fig)
        os.replace(tmp, folder / name)
        out[caption] = name

    # optimisation history
    complete = df[df["state"] == "COMPLETE"]
    targets = ([f"value:{o.text}" for o in plan_.objectives.items] if plan_.multi_objective
               else ["value"])
    fig, axes = plt.subplots(len(targets), 1, figsize=(6.4, 2.6 * len(targets)), squeeze=False)
    for ax, col in zip(axes[:, 0], targets):
        ax.plot(complete["number"], complete[col], "o", color="tab:blue", label="complete")
        pruned = df[df["state"] == "PRUNED"]
        failed = df[df["state"] == "FAIL"]
        for part, mark, color, label in ((pruned, "x", "tab:orange", "pruned"),
                                         (failed, "v", "tab:red", "failed")):
            if len(part):
                ax.plot(part["number"], [np.nanmax(complete[col]) if len(complete) else 0]
                        * len(part), mark, color=color, label=label)
        if col == "value" and len(complete):
            ax.plot(complete["number"], np.minimum.accumulate(complete[col].to_numpy()), "-",
                    color="black", label="best so far")
        ax.set_xlabel("trial")
        ax.set_ylabel("scalarised objective (smaller is better)" if col == "value" else
                      col.removeprefix("value:"))
        ax.legend(fontsize=7)
    save(fig, "history.png", "optimisation history (failed and pruned trials drawn at the top)")

    # parameter importances
    try:
        import optuna

        kwargs: dict[str, Any] = {}
        if plan_.multi_objective:
            kwargs = {"target": lambda t: t.values[0],
                      "target_name": plan_.objectives.items[0].text}
        with warnings.catch_warnings():     # "too few trials": the figure says what it has
            warnings.simplefilter("ignore")
            imp = optuna.importance.get_param_importances(study, **kwargs)
        fig, ax = plt.subplots(figsize=(6.4, 0.5 + 0.45 * len(imp)))
        ax.barh(list(imp)[::-1], list(imp.values())[::-1], color="tab:blue")
        ax.set_xlabel("importance (Optuna, normalised to sum 1)")
        save(fig, "importances.png", "parameter importances")
    except (RuntimeError, ValueError, ZeroDivisionError):
        pass                                   # fewer than two complete trials

    # Pareto front
    if plan_.multi_objective and len(plan_.objectives.items) >= 2 and len(complete):
        a, b = plan_.objectives.items[:2]
        front = {t.number for t in study.best_trials}
        fig, ax = plt.subplots(figsize=(5.6, 4.2))
        on = complete["number"].isin(front)
        ax.plot(complete[~on][a.text], complete[~on][b.text], "o", color="0.7", label="trials")
        ax.plot(complete[on][a.text], complete[on][b.text], "o", color="tab:red",
                label="Pareto front")
        ax.set_xlabel(f"{a.text} ({a.direction})")
        ax.set_ylabel(f"{b.text} ({b.direction})")
        ax.legend(fontsize=7)
        save(fig, "pareto.png", "Pareto front of the first two objectives")

    # own gains against the best, plant by plant
    if own is not None and best is not None:
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9.0, 3.8),
                                       gridspec_kw={"width_ratios": [1, 2.2]})
        n = len(plan_.plants)
        oks = [sum(r["status"] == "ok" for r in rows) / n for rows in (own, best)]
        ax1.bar(["config's own", "best"], [100 * x for x in oks],
                color=["tab:gray", "tab:red"])
        ax1.set_ylabel("plants ending ok (%)")
        ax1.set_ylim(0, 105)
        xa = np.array([run_value(r, "max_error") if r["status"] == "ok" else np.nan
                       for r in own])
        xb = np.array([run_value(r, "max_error") if r["status"] == "ok" else np.nan
                       for r in best])
        idx = np.arange(n)
        ax2.semilogy(idx, xa, "o", color="tab:gray", label="config's own gains")
        ax2.semilogy(idx, xb, ".", color="tab:red", label="best gains")
        top = np.nanmax(np.concatenate([xa, xb])) if np.isfinite(np.concatenate(
            [xa, xb])).any() else 1.0
        for x, color in ((xa, "tab:gray"), (xb, "tab:red")):
            bad = idx[np.isnan(x)]
            ax2.plot(bad, [top * 2] * len(bad), "x", color=color)
        ax2.set_xlabel("plant (x at the top: did not end ok)")
        ax2.set_ylabel("MAX error, max over axes (m)")
        ax2.legend(fontsize=7)
        save(fig, "own-vs-best.png", "the config's own gains and the best gains on each plant")
    return out


def write(folder: Path, plan_: TunePlan, study: Any, outcome: Outcome, executor: Executor,
          parallel: int = 1, *, simulate: bool = True) -> dict[str, Any]:
    """Write the results (module docstring); returns a summary for the command line.
    ``simulate=False`` (after an interrupt) runs no plant: a comparison whose runs this call
    does not hold is left out, said in the report."""
    import pandas as pd

    df = trials_table(plan_, study)
    _atomic_parquet(df, folder / "trials.parquet")
    best = best_trial(plan_, study)
    summary: dict[str, Any] = {"trials": len(df), "states": df["state"].value_counts()
                               .to_dict() if len(df) else {}, "best": None}
    own_rows = best_rows = None
    if best is not None and not simulate and (
            "own" not in outcome.rows or str(best.number) not in outcome.rows):
        atomic_text(folder / "best.yaml", _best_yaml(plan_, study, df, best))
        summary["best"] = {"number": best.number, "params": dict(best.params),
                           "comparison": None}
        with contextlib.suppress(FileNotFoundError):   # an earlier best's runs: not these
            (folder / "plants.parquet").unlink()
    elif best is not None:
        own_rows = outcome.rows.get("own")
        if own_rows is None:
            own_rows, _ = run_plants(plan_, plan_.data, executor, parallel)
        best_rows = outcome.rows.get(str(best.number))
        if best_rows is None:
            best_rows, _ = run_plants(plan_, plan_.with_params(best.params), executor, parallel)
        plants = pd.DataFrame([{"gains": "own", **r} for r in own_rows] +
                              [{"gains": "best", **r} for r in best_rows])
        _atomic_parquet(plants.astype({c: "string" for c in plants.columns
                                       if plants[c].dtype == object}),
                        folder / "plants.parquet")
        atomic_text(folder / "best.yaml", _best_yaml(plan_, study, df, best))
        summary["best"] = {"number": best.number, "params": dict(best.params),
                           "comparison": comparison(plan_, own_rows, best_rows)}
    figures = _figures(folder, plan_, study, df, own_rows, best_rows)
    atomic_text(folder / "report.md", _markdown(plan_, study, df, best, summary, figures,
                                                outcome))
    return summary


def _markdown(plan_: TunePlan, study: Any, df: Any, best: Any, summary: dict[str, Any],
              figures: dict[str, str], outcome: Outcome) -> str:
    t = plan_.tune
    lines = [f"# Tuning {plan_.controller} on {plan_.config_file}", "",
             f"Study `{study.study_name}`: {len(df)} trials "
             f"({', '.join(f'{n} {s.lower()}' for s, n in summary['states'].items())}); "
             f"sampler {t.sampler}, pruner {plan_.pruner}, {len(plan_.plants)} plants "
             f"(seed {t.seed}) in {len(rounds(len(plan_.plants), t.rounds))} rounds.  "
             f"This call ran {outcome.ran} trials in {outcome.wall_s:.1f} s" +
             ("; it was interrupted" + (", and the trial it cut is run again by the next "
                                         "call." if outcome.cut else ".")
              if outcome.stopped == "interrupted" else "."), "",
             "Objectives, in order of priority: " +
             ", ".join(f"{o.direction} `{o.text}`" for o in plan_.objectives.items) +
             (" (a Pareto front)" if plan_.multi_objective else "") + ".", ""]
    if plan_.objectives.constraints:
        lines += ["Constraints: " + ", ".join(
            f"`{c.text}`" + (f" <= {c.high:g}" if c.high is not None else "") +
            (f" >= {c.low:g}" if c.low is not None else "")
            for c in plan_.objectives.constraints) + ".", ""]
    lines += ["Tuned: " + ", ".join(f"`{k}` in [{r.low:g}, {r.high:g}]" +
                                    (" (log)" if r.log else "") for k, r in t.params.items())
              + ".", ""]
    if best is None:
        lines += ["No trial is complete yet: nothing to compare; run the command again with "
                  "more trials.", ""]
    else:
        own = plan_.own
        lines += ["## The best gains against the config's own, on the same plants", "",
                  f"Trial {best.number}: " + ", ".join(f"`{k}` = {v:.5g}" for k, v in
                                                      best.params.items()) +
                  "; the config's own: " + ", ".join(f"`{k}` = {v}" for k, v in own.items())
                  + ".", "", "| | config's own gains | best gains | change |", "|---|---|---|---|"]
        if summary["best"]["comparison"] is None:
            lines += ["| (not computed: the tune was interrupted before it; run the command "
                      "again) | | | |"]
        else:
            lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in
                      summary["best"]["comparison"]]
        if best.number == 0 and plan_.own_in_range() is not None:
            lines += ["", "The config's own gains are the best trial: tuning found nothing "
                      "better on these plants."]
        lines += ["", "`best.yaml` holds the best gains (`udetask run best.yaml`); "
                  "`plants.parquet` both runs of every plant; `trials.parquet` every trial.", ""]
    failed = df[(df["state"] == "FAIL") & (df["reason"] != "")] if len(df) else df
    if len(failed):
        lines += ["## Failed trials (their gains cannot run)", "", "| trial | reason |",
                  "|---|---|"]
        lines += [f"| {r.number} | {r.reason} |" for r in failed.head(20).itertuples()]
        lines += [""]
    ref = study.user_attrs.get(REFERENCE)
    if ref is not None:
        lines += ["The config's own gains, judged once for the study: "
                  + ", ".join(f"`{k}` = {_fmt(v)}" for k, v in ref["values"].items()) + ".", ""]
    for caption, name in figures.items():
        lines += [f"![{caption}]({name})", "", f"*{caption}*", ""]
    return "\n".join(lines)
