"""The Optuna study: samplers, pruning, storage, and the workers that run trials.

- Samplers: TPE (default, multivariate), CMA-ES (``cmaes``), NSGA-II (``nsga2``: two objectives,
  cross-track RMS and chattering, and its Pareto front). The starting config is the first trial of a
  new study when its values lie inside the space, so every study measures its own baseline.
- Pruning: Optuna's median pruner on the running mean of a trial's runs (one objective). A
  candidate the config loader refuses (a condition of docs/CONTROL_LAW.md: 0 < lam < 1, ...) is pruned.
- Storage: any Optuna RDB URL (``sqlite:///tune.db``). Every finished trial is committed when it
  finishes; a running trial keeps a heartbeat, so one whose process was killed (SIGKILL, a lost
  node) is failed on the next start and its parameters are tried again. ``--trials N`` counts
  finished (complete or pruned) trials, so a resumed study runs only what is missing.
- Workers: ``jobs`` processes on this machine (each runs ``study.optimize`` against the one
  storage, Optuna's own way of parallel optimisation), or the same worker as ``jobs`` Ray tasks on a
  cluster (``--ray ADDRESS``): no scheduling code of ours either way.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import os
import signal
import socket
import tempfile
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import optuna
import sqlalchemy
from optuna.trial import FrozenTrial, Trial, TrialState

from orchard_hil.tune.evaluate import Problem, TuneError
from protocols.configfile import ConfigError

logger = logging.getLogger(__name__)

FINISHED = (TrialState.COMPLETE, TrialState.PRUNED)


@dataclass(frozen=True)
class WorkerSpec:
    """What a worker process needs to rebuild the problem and join the study (picklable)."""

    config: Path
    chassis: Path | None
    tune_overrides: dict[str, Any]
    storage: str | None  # RDB URL; None: in memory (one worker in this process only)
    study: str
    trials: int  # finished trials the study runs to
    worker: int = 0
    kill_with_parent: bool = False


def absolute_storage(url: str) -> str:
    """``url`` with a relative SQLite path made absolute (workers run elsewhere: Ray's session dir)."""
    prefix = "sqlite:///"
    if url.startswith(prefix) and not url.startswith(prefix + "/"):
        path = url[len(prefix) :]
        if path and path != ":memory:":
            return prefix + str(Path(path).resolve())
    return url


def check_storage_url(url: str) -> None:
    """A one-line error for a storage URL Optuna cannot use (before anything is written)."""
    try:
        from sqlalchemy.engine import make_url

        parsed = make_url(url)
    except Exception:
        raise TuneError(f"--storage {url!r}: not a database URL (e.g. sqlite:///tune.db)") from None
    if parsed.drivername.startswith("sqlite") and parsed.database:
        parent = Path(parsed.database).resolve().parent
        if not parent.is_dir():
            raise TuneError(f"--storage {url!r}: directory {parent} does not exist")


def open_storage(url: str | None, heartbeat: float) -> optuna.storages.BaseStorage | None:
    if url is None:
        return None
    interval = max(1, round(heartbeat))
    retry = getattr(optuna.storages, "RetryHeartbeatStaleTrialCallback", None) or (
        optuna.storages.RetryFailedTrialCallback
    )
    with warnings.catch_warnings():  # the heartbeat is marked experimental (since Optuna 2.9)
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        storage = optuna.storages.RDBStorage(
            url,
            heartbeat_interval=interval,
            grace_period=2 * interval,
            heartbeat_stale_trial_callback=retry(max_retry=1),
        )
    if storage.engine.dialect.name == "sqlite":
        serialize_sqlite_transactions(storage.engine)
    return storage


def serialize_sqlite_transactions(engine: sqlalchemy.engine.Engine) -> None:
    """Make every transaction on a SQLite storage take the database's write lock when it begins.

    pysqlite opens a transaction only at the first write, so Optuna's pop of a waiting trial (read
    its state, set it RUNNING if still WAITING; ``SELECT ... FOR UPDATE`` is a no-op in SQLite) ran
    its read outside any transaction: two workers both saw the enqueued start trial WAITING, both ran
    it, and the second one's tell failed with "Cannot tell a COMPLETE trial" (4 threads popping 40
    enqueued trials took 65). The pysqlite recipe of SQLAlchemy's SQLite dialect docs: the driver's
    own transaction handling off, ``BEGIN IMMEDIATE`` at each begin (SQLite has one writer anyway).
    The pool's connections made before the hook are discarded so every later one has it.
    """

    @sqlalchemy.event.listens_for(engine, "connect")
    def _driver_transactions_off(dbapi_connection: Any, _record: Any) -> None:
        dbapi_connection.isolation_level = None

    @sqlalchemy.event.listens_for(engine, "begin")
    def _begin_immediate(connection: sqlalchemy.engine.Connection) -> None:
        connection.exec_driver_sql("BEGIN IMMEDIATE")

    engine.dispose()


def make_sampler(problem: Problem, worker: int) -> optuna.samplers.BaseSampler:
    cfg = problem.tune
    seed = cfg.seed + worker
    if cfg.sampler == "cmaes":
        start = problem.space.start_params()
        x0 = {
            k: v for k, v in (start or {}).items() if isinstance(v, (int, float)) and not isinstance(v, bool)
        }
        # x0 (CMA-ES' initial mean: the configured gains, not the middle of the box) is deprecated
        # since Optuna 4.9 and scheduled for removal in 6.0; pyproject pins optuna < 6 for it
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            return optuna.samplers.CmaEsSampler(
                x0=x0 or None, seed=seed, n_startup_trials=1, warn_independent_sampling=False
            )
    if cfg.sampler == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=max(4, cfg.startup_trials))
    return optuna.samplers.TPESampler(
        seed=seed, n_startup_trials=cfg.startup_trials, multivariate=True, constant_liar=True
    )


def make_pruner(problem: Problem) -> optuna.pruners.BasePruner:
    p = problem.tune.pruner
    if p.kind == "none" or problem.tune.multi_objective:
        return optuna.pruners.NopPruner()
    return optuna.pruners.MedianPruner(n_startup_trials=p.startup_trials, n_warmup_steps=p.warmup_steps)


def space_signature(problem: Problem) -> list[str]:
    return [p.describe() for p in problem.space.parameters]


def open_study(problem: Problem, spec: WorkerSpec, *, create: bool) -> optuna.Study:
    """Create or load the study ``spec.study``; a study made for another space or sampler is an error."""
    storage = open_storage(spec.storage, problem.tune.heartbeat)
    sampler = make_sampler(problem, spec.worker)
    pruner = make_pruner(problem)
    minimize = optuna.study.StudyDirection.MINIMIZE
    directions = [minimize, minimize] if problem.tune.multi_objective else [minimize]
    if create:
        study = optuna.create_study(
            storage=storage,
            study_name=spec.study,
            sampler=sampler,
            pruner=pruner,
            directions=directions,
            load_if_exists=True,
        )
        attrs = study.user_attrs
        signature = {"space": space_signature(problem), "sampler": problem.tune.sampler}
        if not attrs:
            for key, value in signature.items():
                study.set_user_attr(key, value)
            study.set_user_attr("config", str(spec.config))
        elif any(attrs.get(k) != v for k, v in signature.items()):
            raise TuneError(
                f"study {spec.study!r} in {spec.storage} was made for another space or sampler "
                f"({attrs.get('sampler')}: {'; '.join(attrs.get('space', []))}): use another --study"
            )
        if len(study.directions) != len(directions):
            raise TuneError(
                f"study {spec.study!r} has {len(study.directions)} objective(s), "
                f"this config {len(directions)}"
            )
        if not study.trials:
            start = problem.space.start_params()
            if start is not None:
                study.enqueue_trial(start, user_attrs={"start": True})
        return study
    if storage is None:
        raise TuneError("worker processes need a storage (--storage URL)")
    return optuna.load_study(study_name=spec.study, storage=storage, sampler=sampler, pruner=pruner)


def make_objective(problem: Problem) -> Callable[[Trial], float | tuple[float, float]]:
    """The objective: draw a candidate, load it with the host's loader, run and score it."""
    cfg = problem.tune

    def objective(trial: Trial) -> float | tuple[float, float]:
        params = problem.space.suggest(trial)
        try:
            host = problem.candidate(params)
        except ConfigError as err:
            trial.set_user_attr("pruned", f"refused by the config loader: {err}")
            raise optuna.TrialPruned(str(err)) from None

        def report(step: int, value: float) -> None:
            if cfg.multi_objective:
                return
            trial.report(value, step)
            if trial.should_prune():
                trial.set_user_attr("pruned", f"running score {value:.4g} after {step + 1} run(s)")
                raise optuna.TrialPruned()

        trial.set_user_attr("process", f"{socket.gethostname()}:{os.getpid()}")
        score = problem.evaluate(host, cfg.seeds, report=report)
        trial.set_user_attr("figures", score.figures)
        trial.set_user_attr("objective", score.objective)
        if score.failed:
            trial.set_user_attr("failed", score.failed)
        return score.values(cfg)

    return objective


def counted(study: optuna.Study) -> int:
    """Trials that count towards ``--trials``: finished ones and those running now."""
    return len(study.get_trials(deepcopy=False, states=(*FINISHED, TrialState.RUNNING)))


def _die_with_parent() -> None:
    """Linux: this process gets SIGTERM when the process that started it dies (even by SIGKILL)."""
    with contextlib.suppress(Exception):
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


def run_trials(
    problem: Problem,
    study: optuna.Study,
    trials: int,
    callback: Callable[[FrozenTrial], None] | None = None,
    poll_interval: float = 1.0,
) -> int:
    """Run trials until ``study`` has ``trials`` finished ones; the number run here.

    Trials running in other workers count as on their way; one whose worker died is failed by the
    heartbeat check (then retried) and stops counting.
    """
    objective = make_objective(problem)
    callbacks = [lambda s, t: callback(t)] if callback is not None else []
    ran = 0
    while True:
        with warnings.catch_warnings(), contextlib.suppress(NotImplementedError):
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            optuna.storages.fail_stale_trials(study)  # trials of a killed process: failed, retried
        finished = len(study.get_trials(deepcopy=False, states=FINISHED))
        if finished >= trials:
            return ran
        if counted(study) >= trials:  # the rest is running elsewhere: wait for it to finish or go stale
            time.sleep(poll_interval)
            continue
        study.optimize(objective, n_trials=1, callbacks=callbacks, gc_after_trial=False)
        ran += 1


def run_worker(spec: WorkerSpec) -> int:
    """A worker process (or Ray task): rebuild the problem, join the study, run its trials."""
    if spec.kill_with_parent:
        _die_with_parent()
        signal.signal(signal.SIGTERM, signal.default_int_handler)  # as Ctrl-C: the trial is failed, stored
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    problem = Problem.load(spec.config, chassis=spec.chassis, tune_overrides=spec.tune_overrides)
    return run_trials(problem, open_study(problem, spec, create=False), spec.trials)


@dataclass
class Poller:
    """Reports each newly finished trial of a study (trials run in other processes)."""

    study: optuna.Study
    on_trial: Callable[[FrozenTrial], None]
    seen: set[int] = field(default_factory=set)

    def __post_init__(self) -> None:
        self.seen = {t.number for t in self.study.get_trials(deepcopy=False, states=FINISHED)}

    def poll(self) -> None:
        for t in self.study.get_trials(deepcopy=False, states=(*FINISHED, TrialState.FAIL)):
            if t.number not in self.seen:
                self.seen.add(t.number)
                self.on_trial(t)


def ray_host_port(address: str) -> tuple[str, int] | None:
    """(host, port) of a Ray address (``HOST:PORT`` or ``ray://HOST:PORT``); None for ``auto``."""
    if address == "auto":
        return None
    parts = urlsplit(address if "://" in address else f"ray://{address}")
    if parts.hostname is None or parts.port is None:
        raise TuneError(f"--ray {address!r}: expected HOST:PORT (or ray://HOST:PORT, or auto)")
    return parts.hostname, parts.port


def check_ray_reachable(address: str, timeout: float = 5.0) -> None:
    hp = ray_host_port(address)
    if hp is None:
        return
    try:
        with socket.create_connection(hp, timeout=timeout):
            pass
    except OSError as err:
        raise TuneError(
            f"--ray {address}: cannot reach a Ray cluster there ({err.strerror or err})"
        ) from None


@contextlib.contextmanager
def temporary_storage(url: str | None, needed: bool) -> Iterator[str | None]:
    """``url`` made absolute; a temporary SQLite file when several workers need one and none is given."""
    if url is not None:
        yield absolute_storage(url)
        return
    if not needed:
        yield None
        return
    with tempfile.TemporaryDirectory(prefix="orchard-tune-") as tmp:
        yield f"sqlite:///{os.path.join(tmp, 'study.db')}"


def run_local(specs: list[WorkerSpec], poller: Poller, poll_interval: float = 0.5) -> None:
    """One process per spec; report finished trials while they run."""
    ctx = multiprocessing.get_context("spawn")
    procs = [ctx.Process(target=run_worker, args=(s,), name=f"tune-worker-{s.worker}") for s in specs]
    for p in procs:
        p.start()
    try:
        while any(p.is_alive() for p in procs):
            for p in procs:
                p.join(timeout=poll_interval / len(procs))
            poller.poll()
        poller.poll()
    except BaseException:
        for p in procs:
            if p.is_alive():
                p.terminate()
        for p in procs:
            p.join(timeout=10.0)
            if p.is_alive():
                p.kill()
                p.join()
        raise
    bad = [p for p in procs if p.exitcode != 0]
    if bad:
        raise TuneError(f"trial worker {bad[0].name} exited with code {bad[0].exitcode} (see its log above)")


def run_ray(address: str, specs: list[WorkerSpec], poller: Poller, poll_interval: float = 0.5) -> None:
    """The same workers as Ray tasks on the cluster at ``address`` (one CPU each)."""
    import ray

    owned = not ray.is_initialized()  # a caller already connected (a benchmark) keeps its connection
    if owned:
        started = time.monotonic()
        ray.init(address=address, logging_level=logging.WARNING, log_to_driver=True)
        logger.info("connected to Ray at %s in %.1f s", address, time.monotonic() - started)
    try:
        task = ray.remote(num_cpus=1, max_retries=0)(run_worker)
        pending = [task.remote(s) for s in specs]
        while pending:
            done, pending = ray.wait(pending, timeout=poll_interval)
            ray.get(done)  # a task's exception is raised here
            poller.poll()
        poller.poll()
    except ray.exceptions.RayTaskError as err:
        raise TuneError(f"a Ray trial task failed: {err.cause!r}") from None
    finally:
        if owned:
            ray.shutdown()
