"""Campaigns: Monte Carlo draws and parameter sweeps of one config, on any executor.

    from udetask import campaign
    plan = campaign.plan("configs/twolink-montecarlo.yaml")
    table = campaign.run(plan)                      # a local process pool
    table = campaign.run(plan, executor=client.get_executor())   # a Dask cluster

``udetask campaign CONFIG`` does the same from the command line and writes the summary,
report and kept folders (:mod:`udetask.campaign.report`).
"""

from __future__ import annotations

from concurrent.futures import Executor
from pathlib import Path
from typing import Any

from udetask.campaign.execute import Outcome, execute, plan
from udetask.campaign.planning import CampaignPlan
from udetask.campaign.report import report, table, write_kept, write_summary
from udetask.campaign.sampling import Sample, samples
from udetask.campaign.store import Store

__all__ = ["CampaignPlan", "Outcome", "Sample", "Store", "finish", "plan", "run", "samples"]


def run(spec: CampaignPlan | str | Path, executor: Executor | None = None, *,
        out: str | Path | None = None, workers: int | None = None, force: bool = False,
        wait: bool = False, progress: Any = None) -> Any:
    """Run a campaign (a :class:`CampaignPlan` or a config file) and return its table: a
    pandas DataFrame with one row per run (run index, seed, every varied value, status,
    reason and every scalar metric).  ``executor`` is any ``concurrent.futures.Executor``
    (default: a local process pool of ``workers`` processes).  With ``out`` the rows are
    appended to ``out/runs.jsonl`` as they finish, a second call resumes, and the summary,
    report and kept folders are written; ``df.attrs`` says whether it is complete.  The
    folder is locked meanwhile: another campaign on it raises
    :class:`~udetask.campaign.store.FolderBusyError`, or is waited for with ``wait``.  Rows
    of ``runs.jsonl`` that are not this campaign's runs are set aside (one warning) and run
    again."""
    import warnings

    plan_ = spec if isinstance(spec, CampaignPlan) else plan(spec)
    store = Store(out, plan_, force, wait=wait) if out is not None else None
    try:
        if store is not None and store.note():
            warnings.warn(store.note(), stacklevel=2)
        outcome = execute(plan_, executor, store=store, workers=workers, progress=progress)
        df = table(outcome.rows)
        if store is not None:
            finish(Path(out), df, plan_, outcome)
    finally:
        if store is not None:
            store.close()
    df.attrs.update(complete=outcome.missing == 0, missing=outcome.missing,
                    stopped=outcome.stopped, ran=outcome.ran, wall_s=outcome.wall_s,
                    rejected=sum(store.rejected.values()) if store is not None else 0)
    return df


def finish(folder: Path, df: Any, plan_: CampaignPlan, outcome: Outcome) -> None:
    """The summary files, the kept folders (once the campaign is complete) and the report."""
    write_summary(folder, df)
    complete = outcome.missing == 0
    kept = write_kept(folder, df, plan_) if complete and len(df) else []
    report(folder, df, plan_, kept, complete, outcome.stopped)
