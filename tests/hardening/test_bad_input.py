"""Bad input from users, on every command-line path: one line ``error: ...``, exit code 2, no
traceback, and nothing half-written left behind.

Paths: ``orchard-hil run``, ``simulate``, ``emulate`` (and ``emulate --check``), ``replay`` (and
``replay --rerun``), and ``python3 -m emulator``. Inputs: a missing port, a port without permission,
a port already in use, a config with an unknown key, a wrong type, a value in the wrong unit,
gains outside the conditions of docs/CONTROL_LAW.md, a malformed trajectory file, a file that is not
MCAP. Where an input does not apply to a path (``simulate`` opens no port) it is not tested there.

Every check starts a real process (``python3 -m ...``, with a timeout) for its first case; its further
cases of the same command run that command's entry point in the test's process
(:func:`procs.in_process`: the same check, without another interpreter start-up). Ports are real ptys.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from procs import CONFIGS, EMULATOR, HOST, emulator, in_process

from protocols.link import serve_pty, serve_pty_bytes

SCENARIO = CONFIGS / "ci_short.toml"


def cli(args: list[str], cwd: Path, preexec=None, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run(
        args,
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        stdin=subprocess.DEVNULL,
        preexec_fn=preexec,
    )


def cli_all(commands: list[list[str]], cwd: Path, preexec=None) -> list[subprocess.CompletedProcess]:
    """:func:`cli` for each command, three at a time (each child is mostly interpreter start-up)."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=3) as pool:
        return list(pool.map(lambda args: cli(args, cwd, preexec), commands))


def cli_cases(commands: list[list[str]], cwd: Path) -> list[subprocess.CompletedProcess]:
    """The first command in a real process (:func:`cli`), the others (cases of the same command)
    in this one (:func:`procs.in_process`)."""
    return [cli(commands[0], cwd)] + [in_process(args, cwd) for args in commands[1:]]


def assert_one_line_error(r: subprocess.CompletedProcess, *needles: str, after_events: bool = False) -> str:
    """Exit code 2, no traceback, exactly one non-empty stderr line ``error: ...`` naming ``needles``
    (``after_events``: the event lines a run printed before it failed may come first)."""
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    if after_events:
        assert not any("error" in line for line in lines[:-1]), lines
        lines = lines[-1:]
    assert "Traceback" not in r.stderr, r.stderr
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def nothing_written(root: Path, keep: set[str]) -> list[str]:
    """Everything under ``root`` that the test did not put there itself."""
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.name not in keep)


def config(tmp: Path, text: str, name: str = "bad.toml") -> Path:
    """A config file holding only ``text`` (every other key takes its default)."""
    path = tmp / name
    path.write_text(text)
    return path


# -- config files -------------------------------------------------------------------------------------

#: (case, config text, words the error must contain) for the host's tables
HOST_CONFIGS = [
    ("unknown key", "[loop]\nrate_hzz = 100.0\n", ["loop.rate_hzz", "unknown key"]),
    ("wrong type", '[loop]\nrate_hz = "fast"\n', ["loop.rate_hz", "expected a number"]),
    ("unit in the value", '[loop]\nrate_hz = "100 Hz"\n', ["loop.rate_hz", "[Hz]"]),
    ("period in s for a rate in Hz", "[loop]\nrate_hz = 0.01\n", ["loop.rate_hz", "[Hz]"]),
    ("unknown table", "[lop]\nrate_hz = 100.0\n", ["'lop'"]),
    (
        "a41 outside (0, 1) (Eq. 26)",
        "[controller.improved_dprl]\na41 = [0.1, 0.1, 1.2]\n",
        ["controller.improved_dprl.a41", "(0, 1)"],
    ),
    (
        "k42 not > 0 (Eq. 26)",
        "[controller.improved_dprl]\nk42 = [0.2, 0.2, -5.0]\n",
        ["controller.improved_dprl.k42"],
    ),
    (
        "lam = 1 outside (0, 1) (Eq. 16)",
        "[controller.channels]\nlam = [0.4, 0.4, 1.0]\n",
        ["controller.channels.lam"],
    ),
    (
        "k of a channel = 0 (Eq. 15)",
        "[controller.channels]\nk = [3.0, 0.0, 3.0]\n",
        ["controller.channels.k"],
    ),
    (
        "differentiator R = 0 (Eq. 13)",
        "[controller]\ndifferentiator_r = 0.0\n",
        ["controller.differentiator_r"],
    ),
    ("B < 0 (Eq. 22)", "[controller]\nboundary_layer = -0.1\n", ["controller.boundary_layer"]),
    ("two gains for three channels", "[controller.channels]\nk = [3.0, 3.0]\n", ["controller.channels.k"]),
    ("not TOML", "[loop\nrate_hz = 100.0\n", ["not valid TOML"]),
]
CONTROLLER_CONFIGS = [c for c in HOST_CONFIGS if "controller" in c[1] or c[0] == "not TOML"]


SIMULATE_CONFIGS = [
    ("unknown key", "[simulate]\nratee = 100.0\n", ["simulate.ratee", "unknown key"]),
    ("wrong type", "[simulate]\nrate = [100.0]\n", ["simulate.rate"]),
    ("unit in the value", '[simulate]\nrate = "100 Hz"\n', ["simulate.rate", "[Hz]"]),
    ("period in s for a rate in Hz", "[simulate]\nrate = 0.01\n", ["simulate.rate", "[Hz]"]),
]
EMULATOR_CONFIGS = [
    (
        "unknown key",
        "[emulator.chassis]\ntrack_widthh = 0.6\n",
        ["emulator.chassis.track_widthh", "unknown key"],
    ),
    (
        "wrong type",
        '[emulator.chassis]\ntrack_width = "wide"\n',
        ["emulator.chassis.track_width", "expected a number"],
    ),
    (
        "unit in the value",
        '[emulator.chassis]\ntrack_width = "0.6 m"\n',
        ["emulator.chassis.track_width", "[m]"],
    ),
    (
        "degrees for an angle in rad",
        "[emulator.initial_pose]\ntheta = 90.0\n",
        ["emulator.initial_pose.theta", "[rad]"],
    ),
    (
        "probability above 1",
        "[emulator.faults]\ndrop_probability = 10.0\n",
        ["emulator.faults.drop_probability"],
    ),
]
#: a few of the host's cases for the paths that load the host config through the same loader as run
SAME_LOADER = [
    c for c in HOST_CONFIGS if c[0] in ("unknown key", "wrong type", "a41 outside (0, 1) (Eq. 26)")
]


def check_config_cases(tmp: Path, cases: list[tuple[str, str, list[str]]], command, preexec=None) -> None:
    """Run ``command(config_path)`` for every case at once (a few at a time); each must give its one-line
    error and leave nothing behind. All failing cases are reported together."""
    paths = [config(tmp, text, f"case{i}.toml") for i, (_, text, _) in enumerate(cases)]
    commands = [command(path) for path in paths]
    results = cli_all(commands, tmp, preexec) if preexec is not None else cli_cases(commands, tmp)
    failures = []
    for (case, _, needles), r in zip(cases, results):
        try:
            assert_one_line_error(r, *needles)
        except AssertionError as err:
            failures.append(f"{case}: {str(err).splitlines()[0]}")
    assert not failures, "\n".join(failures)
    assert nothing_written(tmp, {p.name for p in paths}) == []


#: run's share: every kind of mistake once (each gain condition is checked through simulate, which
#: loads the controller table with the same loader and starts faster)
RUN_CONFIGS = [
    c for c in HOST_CONFIGS if "controller" not in c[1] or c[0].startswith(("a41", "differentiator"))
]


def test_run_rejects_a_bad_config_before_opening_anything(tmp_path):
    with serve_pty("serial") as chassis:
        check_config_cases(
            tmp_path,
            RUN_CONFIGS,
            lambda cfg: [
                *HOST,
                "run",
                "--config",
                str(cfg),
                "--port",
                chassis.path,
                "--log",
                str(tmp_path / "logs" / "s.mcap"),
            ],
        )


def test_run_checks_command_line_values_as_it_checks_the_file(tmp_path):
    """Options override config keys and go through the same checks: one line naming the key."""
    rows = str(CONFIGS / "orchard_rows.csv")
    cases = [
        (["--rate", "0.01"], "loop.rate_hz"),
        (["--rate", "nan"], "loop.rate_hz"),
        (["--baudrate", "0"], "link.baudrate"),
        (["--trajectory", rows, "--speed", "-1"], "trajectory.waypoints.speed"),
    ]
    base = [
        *HOST,
        "run",
        "--config",
        str(SCENARIO),
        "--port",
        "/dev/ttyUSB_orchard_none",
        "--log",
        str(tmp_path / "l" / "s.mcap"),
    ]
    for (_extra, key), r in zip(cases, cli_cases([base + extra for extra, _ in cases], tmp_path)):
        assert_one_line_error(r, key)
    assert nothing_written(tmp_path, set()) == []


def test_simulate_rejects_a_bad_controller_or_simulate_table(tmp_path):
    cases = [c for c in HOST_CONFIGS if "controller" in c[1] or c[0] == "not TOML"] + SIMULATE_CONFIGS
    check_config_cases(
        tmp_path, cases, lambda cfg: [*HOST, "simulate", str(cfg), "--out", str(tmp_path / "out")]
    )


def test_the_emulator_rejects_a_bad_config_and_writes_no_truth(tmp_path):
    check_config_cases(
        tmp_path,
        EMULATOR_CONFIGS,
        lambda cfg: [
            *EMULATOR,
            "--config",
            str(cfg),
            "--truth",
            str(tmp_path / "truth" / "t.mcap"),
            "--duration",
            "1",
        ],
    )


def test_emulate_check_rejects_a_bad_host_config_before_starting_the_emulator(tmp_path):
    check_config_cases(
        tmp_path,
        SAME_LOADER,
        lambda cfg: [*HOST, "emulate", "--check", str(cfg), "--log", str(tmp_path / "logs" / "check.mcap")],
    )


def test_emulate_rejects_a_bad_emulator_table(tmp_path):
    """``orchard-hil emulate`` reports the emulator's error in one line naming the key and exits 2.

    The child's error line is held back until the emulator is ready; a refused start becomes
    emulate's own one line (and with ``--truth``, no truth file).
    """
    cfg = config(tmp_path, EMULATOR_CONFIGS[0][1])
    r = cli([*HOST, "emulate", "--config", str(cfg), "--truth", str(tmp_path / "t.mcap")], tmp_path)
    assert_one_line_error(r, *EMULATOR_CONFIGS[0][2])
    assert nothing_written(tmp_path, {"bad.toml"}) == []


def test_emulate_check_leaves_no_log_directory_when_the_emulator_refuses_its_table(tmp_path):
    cfg = config(tmp_path, "[emulator.chassis]\ntrack_widthh = 0.6\n")
    r = cli([*HOST, "emulate", "--check", str(cfg), "--log", str(tmp_path / "logs" / "check.mcap")], tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "track_widthh" in r.stderr, r.stderr
    assert nothing_written(tmp_path, {"bad.toml"}) == []


def test_missing_config_files(tmp_path):
    """Each command in a real process, but simulate, whose missing config is refused in a real one by
    tests/sim/test_simulate_cli.py (test_bad_input_is_one_line_exit_2): through its entry point here."""
    missing = str(tmp_path / "nothere.toml")
    for r in cli_all(
        [
            [*HOST, "run", "--config", missing, "--port", "/dev/null"],
            [*EMULATOR, "--config", missing],
            [*HOST, "emulate", "--check", missing],
            [*HOST, "replay", "--rerun", "--config", missing, missing],
        ],
        tmp_path,
    ) + [in_process([*HOST, "simulate", missing], tmp_path)]:
        assert_one_line_error(r, "nothere.toml")
    assert nothing_written(tmp_path, set()) == []


# -- trajectory files ---------------------------------------------------------------------------------

BAD_WAYPOINTS = [
    ("a word for a number", "x,y\n0.0,0.0\n0.0,abc\n", ":3:"),
    ("one waypoint", "x,y\n0.0,0.0\n", "at least 2"),
    ("no header", "0.0,0.0\n0.0,6.0\n", "waypoints.csv"),
    ("not text", "\x00\xff\xfe binary", "waypoints.csv"),
]


@pytest.mark.parametrize("case,text,needle", BAD_WAYPOINTS, ids=[c[0] for c in BAD_WAYPOINTS])
def test_a_malformed_trajectory_file(tmp_path, case, text, needle):
    """``run --trajectory`` (a path relative to the working directory), and a scenario naming the file
    for ``simulate`` and ``emulate --check``: in real processes for the first case, in this one for the
    others."""
    (tmp_path / "waypoints.csv").write_bytes(text.encode("latin-1"))
    scenario = config(
        tmp_path,
        '[trajectory]\nkind = "waypoints"\n\n[trajectory.waypoints]\nfile = "waypoints.csv"\nspeed = 0.8\n',
        "wp.toml",
    )
    start = (
        cli_all
        if case == BAD_WAYPOINTS[0][0]
        else lambda commands, cwd: [in_process(c, cwd) for c in commands]
    )
    with serve_pty("serial") as chassis:
        results = start(
            [
                [
                    *HOST,
                    "run",
                    "--config",
                    str(SCENARIO),
                    "--trajectory",
                    "waypoints.csv",
                    "--port",
                    chassis.path,
                    "--log",
                    str(tmp_path / "logs" / "s.mcap"),
                ],
                [*HOST, "simulate", str(scenario), "--out", str(tmp_path / "out")],
                [*HOST, "emulate", "--check", str(scenario), "--log", str(tmp_path / "logs" / "c.mcap")],
            ],
            tmp_path,
        )
    for r in results:
        assert_one_line_error(r, needle)
    assert nothing_written(tmp_path, {"waypoints.csv", "wp.toml"}) == []


# -- ports --------------------------------------------------------------------------------------------


def test_run_with_a_missing_port(tmp_path):
    """The first case in a real process, the others through run's entry point in this one."""
    log = tmp_path / "logs" / "s.mcap"
    assert_one_line_error(
        cli(
            [
                *HOST,
                "run",
                "--config",
                str(SCENARIO),
                "--port",
                "/dev/ttyUSB_orchard_none",
                "--log",
                str(log),
            ],
            tmp_path,
        ),
        "/dev/ttyUSB_orchard_none",
        "no such port",
    )
    with serve_pty("serial") as chassis:  # the chassis is there, the GNSS receiver is not
        assert_one_line_error(
            in_process(
                [
                    *HOST,
                    "run",
                    "--config",
                    str(SCENARIO),
                    "--port",
                    chassis.path,
                    "--gnss",
                    "/dev/ttyACM_orchard_none",
                    "--log",
                    str(log),
                ],
                tmp_path,
            ),
            "/dev/ttyACM_orchard_none",
        )
    assert_one_line_error(
        in_process([*HOST, "run", "--config", str(SCENARIO), "--log", str(log)], tmp_path), "no chassis port"
    )
    assert nothing_written(tmp_path, set()) == []


def test_run_with_a_port_that_is_not_a_chassis(tmp_path):
    """A port that opens but never answers (wrong device): the Version handshake times out."""
    cfg = config(tmp_path, "[supervisor]\nversion_timeout = 0.5\n", "quick.toml")
    with serve_pty_bytes() as silent:
        r = cli(
            [
                *HOST,
                "run",
                "--config",
                str(cfg),
                "--port",
                silent.path,
                "--log",
                str(tmp_path / "logs" / "s.mcap"),
            ],
            tmp_path,
        )
    assert_one_line_error(r, "did not send its Version")
    assert nothing_written(tmp_path, {"quick.toml"}) == []


def test_run_with_a_port_without_permission(
    tmp_path, without_permission_override, in_process_without_override
):
    """The chassis port in a real process, the GNSS port through run's entry point in a forked child
    that obeys permission bits as the real one does."""
    log = tmp_path / "logs" / "s.mcap"
    with serve_pty("serial") as chassis, serve_pty_bytes() as gnss:
        os.chmod(chassis.path, 0)
        r = cli(
            [*HOST, "run", "--config", str(SCENARIO), "--port", chassis.path, "--log", str(log)],
            tmp_path,
            preexec=without_permission_override,
        )
        assert_one_line_error(r, chassis.path, "permission denied")
        os.chmod(chassis.path, 0o620)
        os.chmod(gnss.path, 0)
        r = in_process_without_override(
            [
                *HOST,
                "run",
                "--config",
                str(SCENARIO),
                "--port",
                chassis.path,
                "--gnss",
                gnss.path,
                "--log",
                str(log),
            ],
            tmp_path,
        )
        assert_one_line_error(r, gnss.path, "permission denied")
    assert nothing_written(tmp_path, set()) == []


@pytest.fixture
def port_holder():
    """Open a port exclusively (flock, as pyserial's ``exclusive=True`` does) in another process."""
    procs: list[subprocess.Popen] = []

    def hold(path: str) -> None:
        code = (
            "import serial, sys; s = serial.Serial(sys.argv[1], exclusive=True); print('holding', "
            "flush=True); "
            "sys.stdin.read()"
        )
        p = subprocess.Popen(
            [sys.executable, "-c", code, path], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
        )
        procs.append(p)
        assert p.stdout is not None and p.stdout.readline().strip() == "holding"

    try:
        yield hold
    finally:
        for p in procs:
            p.kill()
            p.wait(10)


def test_run_with_a_port_already_in_use(tmp_path, port_holder):
    """The chassis port in a real process, the GNSS port through run's entry point in this one."""
    log = tmp_path / "logs" / "s.mcap"
    with serve_pty("serial") as chassis, serve_pty_bytes() as gnss:
        port_holder(chassis.path)
        r = cli(
            [*HOST, "run", "--config", str(SCENARIO), "--port", chassis.path, "--log", str(log)], tmp_path
        )
        assert_one_line_error(r, chassis.path, "busy")
    with serve_pty("serial") as chassis, serve_pty_bytes() as gnss:
        port_holder(gnss.path)
        r = in_process(
            [
                *HOST,
                "run",
                "--config",
                str(SCENARIO),
                "--port",
                chassis.path,
                "--gnss",
                gnss.path,
                "--log",
                str(log),
            ],
            tmp_path,
        )
        assert_one_line_error(r, gnss.path, "busy")
    assert nothing_written(tmp_path, set()) == []


#: (args with {cfg} {log} {dir} for the locked files, a word the error names, whether it starts a real
#: process): each command's first case does; its further cases run its entry point in a forked child
#: of the test's process that obeys permission bits as the real one does
#: (:func:`procs.in_process_without_permission_override`)
LOCKED = [
    pytest.param(
        [*HOST, "run", "--config", "{cfg}", "--port", "/dev/null"], "locked.toml", True, id="run config"
    ),
    pytest.param(
        [*HOST, "run", "--trajectory", "{cfg}", "--port", "/dev/null"],
        "locked.toml",
        False,
        id="run trajectory",
    ),
    pytest.param(
        [*EMULATOR, "--truth", "{dir}/t.mcap", "--duration", "1"], "t.mcap", True, id="emulator truth"
    ),
    pytest.param([*HOST, "simulate", str(SCENARIO), "--out", "{dir}/out"], "locked", True, id="simulate out"),
    pytest.param([*HOST, "simulate", "{cfg}"], "locked.toml", False, id="simulate config"),
    pytest.param([*EMULATOR, "--config", "{cfg}"], "locked.toml", False, id="emulator config"),
    pytest.param([*HOST, "emulate", "--check", "{cfg}"], "locked.toml", True, id="emulate check"),
    pytest.param([*HOST, "replay", "{log}"], "locked.mcap", True, id="replay session"),
]


@pytest.fixture
def locked_files(tmp_path):
    """A config, a session log and a directory with mode 000 (restored afterwards)."""
    paths = {"cfg": tmp_path / "locked.toml", "log": tmp_path / "locked.mcap", "dir": tmp_path / "locked"}
    paths["cfg"].write_text(SCENARIO.read_text())
    paths["log"].write_bytes(b"\x89MCAP0\r\n")
    paths["dir"].mkdir()
    for p in paths.values():
        os.chmod(p, 0)
    try:
        yield {k: str(v) for k, v in paths.items()}
    finally:
        for p in paths.values():
            os.chmod(p, 0o700)


@pytest.mark.parametrize("args,needle,real", LOCKED)
def test_a_file_without_permission(
    tmp_path, locked_files, without_permission_override, in_process_without_override, args, needle, real
):
    args = [a.format(**locked_files) for a in args]
    if real:
        r = cli(args, tmp_path, preexec=without_permission_override)
    else:
        r = in_process_without_override(args, tmp_path)
    assert_one_line_error(r, needle)
    assert nothing_written(tmp_path, {"locked.toml", "locked.mcap", "locked"}) == []


def test_run_with_a_log_directory_it_cannot_create(tmp_path, locked_files, without_permission_override):
    """The chassis answers (the real emulator); the log cannot be created: one line, exit 2, the chassis
    never enabled."""
    with emulator(tmp_path, SCENARIO) as (emu, ports):
        r = cli(
            [
                *HOST,
                "run",
                "--config",
                str(SCENARIO),
                "--port",
                ports["chassis"],
                "--gnss",
                ports["gnss serial"],
                "--log",
                f"{locked_files['dir']}/logs/s.mcap",
            ],
            tmp_path,
            preexec=without_permission_override,
        )
    assert_one_line_error(r, "logs", "cannot create", after_events=True)
    assert "firmware_applied" not in (emu.err[-1] if emu.err else "")


# -- session logs -------------------------------------------------------------------------------------

NOT_MCAP = [
    ("text", b"this is not a session log\n"),
    ("empty", b""),
    ("a PNG", b"\x89PNG\r\n\x1a\n" + bytes(64)),
]


def test_replay_of_a_file_that_is_not_mcap(tmp_path):
    commands = []
    for case, data in NOT_MCAP:
        path = tmp_path / f"{case.replace(' ', '_')}.mcap"
        path.write_bytes(data)
        commands += [[*HOST, "replay", str(path)], [*HOST, "replay", "--rerun", str(path)]]
    path = str(tmp_path / "text.mcap")
    commands += [
        [*HOST, "replay", "--json", path],
        [*HOST, "replay", "--plot", str(tmp_path / "plots"), path],
        [*HOST, "replay", "--csv", str(tmp_path / "csv"), path],
    ]
    for args, r in zip(commands, cli_cases(commands, tmp_path)):
        assert_one_line_error(r, Path(args[-1]).name)
    assert nothing_written(tmp_path, {f"{case.replace(' ', '_')}.mcap" for case, _ in NOT_MCAP}) == []


def test_replay_of_mcap_magic_then_garbage_reports_an_empty_cut_short_session(tmp_path):
    """The MCAP magic, then nothing readable: a damaged log, not a foreign file. Replay says it
    was cut short and recovered nothing (exit 0); a re-run refuses it (no tick inputs, exit 2)."""
    path = tmp_path / "session.mcap"
    path.write_bytes(b"\x89MCAP0\r\n" + b"\xff" * 200)
    r = cli([*HOST, "replay", str(path)], tmp_path)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert "CUT SHORT" in r.stdout and "recovered 0 messages" in r.stdout, r.stdout
    # the re-run's refusal in this process: tests/e2e/test_replay_rerun.py's
    # test_rerun_refuses_a_session_without_tick_inputs gives the same refusal in a real one
    assert_one_line_error(in_process([*HOST, "replay", "--rerun", str(path)], tmp_path), "no /tick/inputs")
    assert nothing_written(tmp_path, {"session.mcap"}) == []


@pytest.fixture(scope="module")
def real_session(operator_stop_session) -> Path:
    """A short real session of ``orchard-hil run`` against the emulator (about 2 s of tracking, ended
    with Ctrl-C; shared with the Ctrl-C test, tests/conftest.py)."""
    assert operator_stop_session.code == 0
    return operator_stop_session.log


def test_replay_rerun_with_a_bad_config_writes_no_rerun_log(tmp_path, real_session):
    check_config_cases(
        tmp_path,
        SAME_LOADER,
        lambda cfg: [
            *HOST,
            "replay",
            "--rerun",
            "--config",
            str(cfg),
            "--out",
            str(tmp_path / "rerun.mcap"),
            str(real_session),
        ],
    )


def test_replay_of_a_session_cut_short_reads_what_is_there(tmp_path, real_session):
    """Not bad input but a damaged file: a session cut in half reads back, flagged, exit 0."""
    cut = tmp_path / "cut.mcap"
    data = real_session.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    r = cli([*HOST, "replay", "--json", str(cut)], tmp_path)
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
