"""The Optuna study: its storage, its sampler, and the trials (ask, run the plants, tell).

* **Storage.**  Any URL Optuna accepts: ``sqlite:///DIR/study.db`` by default, or a
  PostgreSQL / MySQL URL shared by several processes on several machines.  The study's name
  holds the tune's fingerprint (:meth:`TunePlan.study_name`), so every process running the same
  config joins the same study and another tune never mixes in.  ``--trials N`` is the total:
  a process asks for trials until the study holds N finished ones (complete, pruned, or
  failed for a reason of their gains), so running the command again runs only the missing
  ones; processes sharing a study may each finish one trial past N (a trial under way
  elsewhere is not counted: one whose process was killed never finishes).
* **The config's own gains** are judged first on the plants (the study's first trial when
  they lie inside the ranges, so the best is never worse than them) and kept in the study
  (``reference``): they scale the scalarisation (:mod:`udetask.tune.objective`).
* **A trial** sets its gains, resolves the nominal config with them (an error there, the
  controller's ``Params`` or the step-size check refusing the gains, is a FAIL trial with the
  reason), then runs the plants round by round (:mod:`udetask.tune.evaluate`).  Between rounds
  it is pruned by ``bound`` (its ok rate can no longer reach the best feasible trial's: exact)
  or ``median`` (Optuna's MedianPruner on the running scalar, the objective over the plants so
  far, every trial having run the same first plants).  A trial whose plants are all invalid is
  FAIL with the first reason.  Ctrl-C or a lost worker make the trial in progress FAIL without
  a reason: it is not counted and runs again next time.
* **Seeds.**  The sampler's seed comes from ``tune.seed`` and the number of trials already in
  the study, so one process from scratch is reproducible and a resumed study does not repeat
  its first proposals.
"""

from __future__ import annotations

import contextlib
import math
import time
import warnings
from collections.abc import Callable, Iterator
from concurrent.futures import Executor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from udetask.errors import ConfigError, UdetaskError
from udetask.interrupts import deferred
from udetask.loading import config_from_dict
from udetask.tune.evaluate import run_plants
from udetask.tune.objective import OK_RATE, Judgement, ok_rate_bound
from udetask.tune.plan import CONSTRAINED_SAMPLERS, TunePlan

#: the user attributes a trial carries
JUDGEMENT = "judgement"
REASON = "reason"
#: a trial cut by Ctrl-C or SIGTERM (told failed, as Optuna needs, without a reason: not a
#: finished trial, so a later call runs it again; its row says INTERRUPTED)
INTERRUPTED = "interrupted"
REFERENCE = "reference"
#: trials of the median pruner before it prunes (Optuna's default)
MEDIAN_STARTUP = 5


def _optuna() -> Any:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    return optuna


@contextlib.contextmanager
def creation_lock(url: str | None) -> Iterator[None]:
    """Several processes opening one new SQLite file at once race to create its tables and
    the study: they take turns on ``FILE.lock`` (a ``flock``, released by the kernel when a
    process dies).  A server database is created by whichever process comes first."""
    from udetask.campaign.store import FolderLock

    prefix = "sqlite:///"
    if url is None or not url.startswith(prefix) or url[len(prefix):] in ("", ":memory:"):
        yield
        return
    path = Path(url[len(prefix):])
    if not path.parent.is_dir():
        raise ConfigError("--storage", f"{url!r}: the folder {str(path.parent)!r} does not "
                          "exist; create it or name another file")
    lock = FolderLock(path.with_name(path.name + ".lock"), wait=True)
    try:
        yield
    finally:
        lock.release()


def storage_of(url: str) -> Any:
    """The Optuna storage at ``url`` (a :class:`ConfigError` naming ``--storage`` when it
    cannot be opened).  SQLite waits up to a minute for another process's write."""
    optuna = _optuna()
    kwargs: dict[str, Any] = {}
    if url.startswith("sqlite:"):
        kwargs["engine_kwargs"] = {"connect_args": {"timeout": 60}}
    try:
        return optuna.storages.RDBStorage(url, **kwargs)
    except ModuleNotFoundError as exc:
        raise ConfigError("--storage", f"{url!r} needs the database driver {exc.name!r}: "
                          f"pip install {exc.name}") from None
    except Exception as exc:      # SQLAlchemy: a malformed URL, an unreachable server
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise ConfigError("--storage", f"cannot open {url!r} ({first})") from None


def sampler_of(plan_: TunePlan, existing: int) -> Any:
    """The sampler of ``tune.sampler``, seeded from ``tune.seed`` and ``existing`` (the trials
    already in the study)."""
    optuna = _optuna()
    seed = int(np.random.SeedSequence([plan_.tune.seed, existing]).generate_state(1)[0])
    kind = plan_.tune.sampler
    constraints = _constraints_func(plan_)
    if kind == "tpe":
        return optuna.samplers.TPESampler(seed=seed, **constraints)
    if kind == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, **constraints)
    if kind == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed)
    return optuna.samplers.RandomSampler(seed=seed)


def _set_constraint_api() -> bool:
    """Optuna >= 5 takes constraints per trial (``Trial.set_constraint``)."""
    return hasattr(_optuna().trial.Trial, "set_constraint")


def _constraints_func(plan_: TunePlan) -> dict[str, Any]:
    """Older Optuna reads constraints through the sampler's ``constraints_func``."""
    if not plan_.objectives.constraints or _set_constraint_api():
        return {}

    def constraints(trial: Any) -> list[float]:
        return list(trial.user_attrs.get("constraints", [math.inf]))

    return {"constraints_func": constraints}


def open_study(plan_: TunePlan, storage: Any) -> Any:
    """The plan's study in ``storage`` (created, or loaded to go on)."""
    optuna = _optuna()
    name = plan_.study_name() + ("-pareto" if plan_.multi_objective else "")
    pruner = (optuna.pruners.MedianPruner(n_startup_trials=MEDIAN_STARTUP)
              if plan_.pruner == "median" else optuna.pruners.NopPruner())
    try:
        existing = optuna.load_study(study_name=name, storage=storage)
        count = len(existing.trials)
    except KeyError:
        count = 0
    kwargs: dict[str, Any] = ({"directions": [o.direction for o in plan_.objectives.items]}
                              if plan_.multi_objective else {"direction": "minimize"})
    study = optuna.create_study(storage=storage, study_name=name, load_if_exists=True,
                                sampler=sampler_of(plan_, count), pruner=pruner, **kwargs)
    own = plan_.own_in_range()
    if REFERENCE not in study.user_attrs and own is not None and not any(
            _holds(t, own) and not t.user_attrs.get(INTERRUPTED) for t in study.trials):
        # the first trial is the config's own gains: its judgement is the reference (again
        # when the trial that held them was cut: the best is never worse than these gains)
        study.enqueue_trial(own)
    if "fingerprint" not in study.user_attrs:
        study.set_user_attr("fingerprint", plan_.fingerprint())
        study.set_user_attr("config", plan_.config_file)
        study.set_user_attr("objectives", [o.text for o in plan_.objectives.items])
    return study


def _holds(trial: Any, params: dict[str, float]) -> bool:
    """Whether ``trial`` has (or, waiting in the queue, will have) exactly ``params``."""
    given = trial.params or trial.system_attrs.get("fixed_params", {})
    return given.keys() == params.keys() and all(given[k] == params[k] for k in params)


def distributions(plan_: TunePlan) -> dict[str, Any]:
    optuna = _optuna()
    return {k: optuna.distributions.IntDistribution(int(r.low), int(r.high), log=r.log)
            if r.integer else optuna.distributions.FloatDistribution(r.low, r.high, log=r.log)
            for k, r in plan_.tune.params.items()}


def judgement_of(trial: Any) -> Judgement | None:
    data = trial.user_attrs.get(JUDGEMENT)
    return Judgement.from_json(data) if data else None


def counted(trial: Any) -> bool:
    """A finished result: complete, pruned, or failed for a reason of its gains."""
    state = trial.state.name
    return state in ("COMPLETE", "PRUNED") or (state == "FAIL" and REASON in trial.user_attrs)


def best_trial(plan_: TunePlan, study: Any) -> Any:
    """The best complete trial by the exact priority order (feasible first; for nsga2 the
    objectives' listed order picks one of the Pareto front), or None."""
    done = [(t, judgement_of(t)) for t in study.get_trials(deepcopy=False)
            if t.state.name == "COMPLETE" and JUDGEMENT in t.user_attrs]
    if not done:
        return None
    return min(done, key=lambda tj: (plan_.objectives.key(tj[1]), tj[0].number))[0]


@dataclass
class Outcome:
    """What one call did."""

    ran: int = 0
    complete: int = 0
    pruned: int = 0
    failed: int = 0
    stopped: str = ""
    cut: bool = False      # a trial was cut by the interrupt (told, run again next time)
    wall_s: float = 0.0
    rows: dict[str, list[dict[str, Any]]] = field(default_factory=dict)  # "own", trial numbers


class Tuner:
    """The trials of one process on ``executor`` (``parallel`` tasks at once)."""

    def __init__(self, plan_: TunePlan, study: Any, executor: Executor, parallel: int = 1,
                 progress: Callable[[Any, int, int], None] | None = None) -> None:
        self.plan = plan_
        self.study = study
        self.executor = executor
        self.parallel = parallel
        self.progress = progress
        self.outcome = Outcome()
        self.penalty = plan_.tune.sampler not in CONSTRAINED_SAMPLERS

    # ------------------------------------------------------------------ the reference
    def reference(self) -> dict[str, float]:
        """The config's own gains judged on the plants (computed once per study)."""
        ref = self.study.user_attrs.get(REFERENCE)
        if ref is None:
            rows, _ = run_plants(self.plan, self.plan.data, self.executor, self.parallel,
                                 cut=self._cut)
            self.outcome.rows["own"] = rows
            ref = self.plan.objectives.judge(rows).to_json()
            self.study.set_user_attr(REFERENCE, ref)
        return Judgement.from_json(ref).values

    # ------------------------------------------------------------------ the loop
    def _cut(self) -> bool:
        """Whether Ctrl-C or SIGTERM came (held back as a flag while the study is used)."""
        return self._came[0]

    def _tell(self, trial: Any, *args: Any, **kwargs: Any) -> None:
        self.study.tell(trial, *args, **kwargs)
        self._told.add(trial.number)

    def run(self, trials: int) -> Outcome:
        """Ask and run trials until the study holds ``trials`` finished ones.

        Ctrl-C and SIGTERM are held back as a flag the whole time (a KeyboardInterrupt
        raised inside Optuna's storage, mid-transaction, left the database locked, a trial
        RUNNING forever or told twice: a traceback): they cut the trial at the next safe
        point (between storage calls, or while its plants run), which is told failed and
        marked interrupted, then raise KeyboardInterrupt here."""
        with deferred() as came:
            self._came, self._told = came, set()
            return self._run(trials)

    def _run(self, trials: int) -> Outcome:
        t0 = time.perf_counter()
        own = self.plan.own_in_range()
        reference: dict[str, float] | None = None
        optuna = _optuna()
        try:
            if REFERENCE in self.study.user_attrs or own is None:
                reference = self.reference()
            dists = distributions(self.plan)
            while sum(counted(t) for t in self.study.get_trials(deepcopy=False)) < trials:
                if self._cut():
                    raise KeyboardInterrupt
                trial = self.study.ask(dists)
                try:
                    if self._cut():
                        raise KeyboardInterrupt
                    if reference is None and (trial.params != own or
                                              REFERENCE in self.study.user_attrs):
                        reference = self.reference()    # the own trial is another process's
                    state, reference = self._trial(trial, reference)
                except BaseException as exc:
                    cut = isinstance(exc, KeyboardInterrupt)
                    if trial.number not in self._told:
                        if cut:
                            trial.set_user_attr(INTERRUPTED, True)
                        self._tell(trial, state=optuna.trial.TrialState.FAIL)
                    self.outcome.cut = self.outcome.cut or cut
                    self.outcome.stopped = "interrupted" if cut else str(exc)
                    raise
                self.outcome.ran += 1
                setattr(self.outcome, state, getattr(self.outcome, state) + 1)
                if self.progress is not None:
                    done = sum(counted(t) for t in self.study.get_trials(deepcopy=False))
                    self.progress(self.study.trials[trial.number], done, trials)
        except KeyboardInterrupt:
            self.outcome.stopped = "interrupted"
            raise
        finally:
            self.outcome.wall_s = time.perf_counter() - t0
        return self.outcome

    def _nominal_problem(self, data: dict[str, Any]) -> str:
        """Why the gains cannot run on the config's own plant ("" when they can)."""
        from udetask.spec import resolve

        try:
            resolve(config_from_dict(data, self.plan.plants_plan.base_dir), self.plan.controller)
        except UdetaskError as exc:
            field_ = getattr(exc, "field", "")
            detail = getattr(exc, "detail", str(exc))
            return f"{field_}: {detail}" if field_ else detail
        return ""

    def _best_ok_rate(self) -> float:
        """The best ok rate of the complete feasible trials (-inf without any)."""
        rates = [j.values[OK_RATE] for t in self.study.get_trials(deepcopy=False)
                 if t.state.name == "COMPLETE" and (j := judgement_of(t)) is not None
                 and j.feasible]
        return max(rates, default=-math.inf)

    def _trial(self, trial: Any, reference: dict[str, float] | None
               ) -> tuple[str, dict[str, float] | None]:
        """Run one trial and tell the study: complete, pruned or failed, and the reference
        (set by the first trial when it holds the config's own gains)."""
        optuna = _optuna()
        plan_ = self.plan
        objectives = plan_.objectives
        n = len(plan_.plants)
        data = plan_.with_params(trial.params)
        problem = self._nominal_problem(data)
        if problem:
            trial.set_user_attr(REASON, problem)
            self._tell(trial, state=optuna.trial.TrialState.FAIL)
            return "failed", reference
        best_ok = self._best_ok_rate() if plan_.pruner == "bound" else -math.inf

        def after_round(rows: list[dict[str, Any]]) -> bool:
            j = objectives.judge(rows)
            if reference is None:       # the config's own gains: run every plant
                return False
            if not plan_.multi_objective:
                trial.report(objectives.scalar(j, reference, n, self.penalty), len(rows))
            if plan_.pruner == "bound":
                return ok_rate_bound(j.ok, len(rows), n) < best_ok
            return plan_.pruner == "median" and trial.should_prune()

        t0 = time.perf_counter()
        rows, whole = run_plants(plan_, data, self.executor, self.parallel, after_round,
                                 cut=self._cut)
        j = objectives.judge(rows)
        trial.set_user_attr(JUDGEMENT, j.to_json())
        trial.set_user_attr("plants_run", len(rows))
        trial.set_user_attr("plants_wall_s", time.perf_counter() - t0)
        not_ok = [r for r in rows if r.get("status") != "ok"]
        if not_ok:
            trial.set_user_attr("first_not_ok", f"plant {not_ok[0]['run']}: "
                                f"{not_ok[0]['status']} ({not_ok[0].get('reason') or ''})")
        if not rows:                     # (no plant's row came back: nothing to judge)
            trial.set_user_attr(REASON, "no plant's run came back (its workers stopped)")
            self._tell(trial, state=optuna.trial.TrialState.FAIL)
            return "failed", reference
        if not whole:
            self._tell(trial, state=optuna.trial.TrialState.PRUNED)
            return "pruned", reference
        if reference is None:
            reference = j.values
            self.study.set_user_attr(REFERENCE, j.to_json())
            self.outcome.rows["own"] = rows
        if all(r.get("status") == "invalid" for r in rows):
            trial.set_user_attr(REASON, f"every plant is invalid, e.g. plant {rows[0]['run']}: "
                                f"{rows[0].get('reason')}")
            self._tell(trial, state=optuna.trial.TrialState.FAIL)
            return "failed", reference
        self._keep_rows(trial.number, rows, j)
        if objectives.constraints:
            violations = [j.violations[c.text] for c in objectives.constraints]
            if _set_constraint_api():
                for c, g in zip(objectives.constraints, violations):
                    trial.set_constraint(c.text, g)
            else:
                trial.set_user_attr("constraints", violations)
        values = (objectives.raw(j) if plan_.multi_objective
                  else objectives.scalar(j, reference, n, self.penalty))
        self._tell(trial, values)
        return "complete", reference

    def _keep_rows(self, number: int, rows: list[dict[str, Any]], j: Judgement) -> None:
        """Keep the rows of this process's best trial so far (for the report)."""
        kept = [k for k in self.outcome.rows if k != "own"]
        if kept:
            old = judgement_of(self.study.trials[int(kept[0])])
            if old is not None and self.plan.objectives.key(old) <= self.plan.objectives.key(j):
                return
            del self.outcome.rows[kept[0]]
        self.outcome.rows[str(number)] = rows
