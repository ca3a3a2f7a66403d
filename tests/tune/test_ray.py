"""``--ray ADDRESS``: the trials as Ray tasks against the one Optuna study, on a local Ray instance that
the test starts and shuts down (single-machine mode: every Ray server on 127.0.0.1; 2 CPUs, 80 MB of
object store)."""

from __future__ import annotations

import json
import logging
import subprocess
import sys

import optuna
import pytest
from tune_helpers import TINY_TUNE, tiny_text


@pytest.fixture
def local_ray(monkeypatch):
    # Ray's single-machine mode (its default on macOS and Windows): node address 127.0.0.1, servers
    # bound there; Ray's processes and the CLI's driver inherit it through the environment
    monkeypatch.setenv("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    import ray
    from ray._private import ray_constants

    monkeypatch.setattr(ray_constants, "ENABLE_RAY_CLUSTER", False)  # read when ray was imported
    ray.init(
        address="local",
        num_cpus=2,
        include_dashboard=False,
        object_store_memory=80 * 1024 * 1024,
        logging_level=logging.WARNING,
    )
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()


@pytest.mark.e2e
def test_trials_run_as_ray_tasks_on_one_study(local_ray, tmp_path):
    assert local_ray.startswith("127.0.0.1:")
    config = tmp_path / "c.toml"
    # two trials for two tasks: each task runs one while the other is counted as running; a task that
    # counted only its own trials would run two, and the study would end with four
    config.write_text(tiny_text(TINY_TUNE.replace("trials = 3", "trials = 2")))
    storage = "sqlite:///study.db"  # relative: the workers run in Ray's session directory
    proc = subprocess.Popen(
        [sys.executable, "-m", "orchard_hil", "tune", str(config), "--ray", local_ray, "--jobs", "2"]
        + ["--storage", storage, "--study", "ray", "--no-holdout", "--json"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        out, err = proc.communicate(timeout=400)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, err
    assert json.loads(out)["trials"]["finished"] == 2
    study = optuna.load_study(study_name="ray", storage=f"sqlite:///{tmp_path / 'study.db'}")
    finished = [t for t in study.trials if t.state.is_finished()]
    assert len(finished) == 2
    pids = {t.user_attrs["process"] for t in finished}
    assert all(not p.endswith(f":{proc.pid}") for p in pids)  # run by Ray's workers, not the CLI
