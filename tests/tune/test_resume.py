"""A study killed with SIGKILL mid-way resumes with every finished trial kept (real processes, real
SQLite storage): the killed process's running trial is failed by its stale heartbeat and retried."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import threading

import optuna
import pytest
from tune_helpers import TINY_TUNE, run_tune, tiny_text


def finished(storage: str, name: str) -> dict[int, tuple[str, object, dict]]:
    study = optuna.load_study(study_name=name, storage=storage)
    return {t.number: (t.state.name, t.values, t.params) for t in study.trials if t.state.is_finished()}


@pytest.mark.e2e
def test_sigkill_mid_study_then_resume_keeps_every_finished_trial(tmp_path):
    config = tmp_path / "c.toml"
    config.write_text(tiny_text(TINY_TUNE.replace("trials = 3", "trials = 4")))
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    args = [str(config), "--storage", storage, "--study", "killed", "--no-holdout"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "orchard_hil", "tune", *args],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines: queue.Queue[str | None] = queue.Queue()

    def read() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=read, daemon=True).start()
    try:
        done = 0
        while done < 2:  # two trials finished (one line each): kill while the third runs
            line = lines.get(timeout=180)
            assert line is not None, "tune exited before two trials finished"
            done += line.startswith("trial ")
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait(timeout=30) == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    before = finished(storage, "killed")
    assert len(before) >= 2

    resumed = run_tune(*args, cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert f"resuming with {len(before)} finished trial(s)" in resumed.stderr
    after = finished(storage, "killed")
    assert {n: after[n] for n in before} == before  # every finished trial kept, unchanged
    counted = [n for n, (state, _, _) in after.items() if state in ("COMPLETE", "PRUNED")]
    assert len(counted) == 4  # --trials counts the kept ones: only the missing ones ran
    study = optuna.load_study(study_name="killed", storage=storage)
    killed = [t for t in study.trials if t.state.name == "FAIL"]
    assert len(killed) <= 1  # the trial that was running at the kill, failed by its heartbeat
    for t in killed:  # and tried again with its parameters
        assert any(u.params == t.params and u.number > t.number for u in study.trials)
