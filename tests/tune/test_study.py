"""The study in process (in-memory storage): each sampler, a refused candidate pruned, a failed run
scored as failed without stopping the study."""

from __future__ import annotations

import math

import optuna
import pytest
from tune_helpers import TINY_TUNE, tiny_text

from orchard_hil.tune.evaluate import Problem
from orchard_hil.tune.output import best_trial, front_trials, ok_trials
from orchard_hil.tune.study import FINISHED, WorkerSpec, open_study, run_trials


def problem_and_study(tmp_path, tune: str = TINY_TUNE, **overrides) -> tuple[Problem, optuna.Study]:
    path = tmp_path / "c.toml"
    path.write_text(tiny_text(tune))
    problem = Problem.load(path, tune_overrides=overrides)
    spec = WorkerSpec(config=path, chassis=None, tune_overrides=overrides, storage=None, study="s", trials=2)
    return problem, open_study(problem, spec, create=True)


@pytest.mark.parametrize("sampler", ["cmaes", "nsga2"])
def test_samplers(tmp_path, sampler):
    problem, study = problem_and_study(tmp_path, sampler=sampler)
    run_trials(problem, study, 2)
    finished = study.get_trials(states=FINISHED)
    assert len(finished) == 2 and finished[0].user_attrs["start"]
    if sampler == "nsga2":  # two objectives: cross-track RMS and chattering
        assert len(study.directions) == 2
        for t in finished:
            f = t.user_attrs["figures"]
            assert t.values == [f["cross_track_rms"], f["chattering"]]
        assert front_trials(ok_trials(study))
    assert best_trial(study) is not None


def test_a_candidate_the_loader_refuses_is_pruned(tmp_path):
    tune = TINY_TUNE + '"channels.lam[0,1]" = { low = 0.5, high = 1.5 }\n'
    problem, study = problem_and_study(tmp_path, tune)
    study.enqueue_trial({"boundary_layer": 0.5, "channels.k[0,1]": 1.0, "channels.lam[0,1]": 1.2})
    run_trials(problem, study, 2)  # the start, then the refused one
    refused = study.trials[1]
    assert refused.state is optuna.trial.TrialState.PRUNED
    assert "refused by the config loader: controller.channels.lam" in refused.user_attrs["pruned"]


def test_a_failed_run_fails_its_trial_and_the_study_goes_on(tmp_path):
    problem, study = problem_and_study(tmp_path, max_cross_track=0.001)  # every run "leaves the path"
    run_trials(problem, study, 2)
    finished = study.get_trials(states=FINISHED)
    assert len(finished) == 2
    for t in finished:
        assert t.state is optuna.trial.TrialState.COMPLETE and t.value == problem.tune.failed_score
        assert "left the path" in t.user_attrs["failed"]
    assert best_trial(study) is None and finished[0].value is not None and math.isfinite(finished[0].value)


def test_workers_on_one_sqlite_storage_never_pop_the_same_waiting_trial(tmp_path):
    """Optuna pops an enqueued trial by reading it WAITING and setting it RUNNING; on SQLite that read
    ran outside a transaction, so two workers could both run the enqueued start trial (the second's
    tell then failed: "Cannot tell a COMPLETE trial"). Four workers popping 40 enqueued trials at once
    must get each exactly once (before the storage serialized its transactions: 65 pops)."""
    import threading

    from orchard_hil.tune.study import open_storage

    url = f"sqlite:///{tmp_path / 'race.db'}"
    study = optuna.create_study(storage=open_storage(url, 1.0), study_name="race")
    for i in range(40):
        study.enqueue_trial({"x": float(i)})
    popped: list[int] = []
    start = threading.Barrier(4)

    def worker() -> None:
        storage = open_storage(url, 1.0)
        assert storage is not None  # a url gives a storage
        mine = optuna.load_study(study_name="race", storage=storage)
        start.wait()
        while (trial_id := mine._pop_waiting_trial_id()) is not None:
            popped.append(trial_id)

    threads = [threading.Thread(target=worker) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert sorted(popped) == sorted({t._trial_id for t in study.get_trials()})
