"""What a sweep checks before it runs anything (no Ray cluster): every field of a spec (name, type, range, all
problems at once, one a line), path parts that stay inside --out, one sweep per --out, an --address that does not
answer, and how the driver settles a preempted or failed task."""

from __future__ import annotations

import json
import socket
import threading
import time

import pytest

from tcmdp.cli import main as cli_main
from tcmdp.deep.sweep import Grid, SweepSpec, spec_from_toml, tasks
from tcmdp.deep.sweep.engine import Options, Sweep, check_reachable
from tcmdp.deep.sweep.spec import TD3_FIELDS, TRAIN_FIELDS, SpecError, SweepRun, path_part_problem
from tcmdp.deep.sweep.tasks import Preempted
from tcmdp.io import RunLock, RunLocked

ray = pytest.importorskip("ray")

GOOD = 'envs = ["Pendulum-v1"]\nmethods = ["TD3"]\nseeds = [0]\nsteps = 300\n[td3]\nlearning_starts = 100\n'
# Values that would leave --out as a path part: separators, parent and current directory, absolute, empty, NUL, a
# backslash (a separator elsewhere), a name too long for any file system.
ESCAPES = ["a/../../../victim", "..", ".", "/etc", "", "x\0y", "a\\b", "../x", "a" * 300]


BASE = {"name": "main", "envs": ("Pendulum-v1",), "methods": ("TD3",), "seeds": (0,)}


def _problems(**fields) -> list[str]:
    with pytest.raises(SpecError) as info:
        Grid(**{**BASE, **fields})
    return info.value.problems


@pytest.mark.parametrize("value", ESCAPES)
@pytest.mark.parametrize(("section", "key"), [*(("train", k) for k in TRAIN_FIELDS), *(("td3", k) for k in TD3_FIELDS)])
def test_no_swept_value_of_any_field_escapes_out(section, key, value):
    """Each field a grid sweeps becomes a directory 'FIELD=VALUE' of its runs: no value may leave runs/."""
    problems = _problems(
        train={key: [value]} if section == "train" else {}, td3={key: [value]} if section == "td3" else {}
    )
    assert any(key in p and repr(value) in p for p in problems), problems


@pytest.mark.parametrize("value", ESCAPES)
def test_no_grid_name_env_method_or_seed_escapes_out(value):
    problems = _problems(name=value)  # the report goes to DIR/report-NAME
    assert any(repr(value) in p for p in problems) and "name" in problems[0]
    for axis in ("envs", "methods", "seeds"):
        problems = _problems(**{axis: (value,)})
        assert any(axis in p and repr(value) in p for p in problems), problems
    with pytest.raises(ValueError, match="every run stays inside --out/runs"):
        SweepRun(f"Pendulum-v1/TD3/{value}/seed-0" if value else "Pendulum-v1//seed-0", {}, "main", ())


def test_a_toml_grid_name_that_escapes_is_refused_with_the_rest(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(GOOD + '[[grid]]\nname = "../../outside"\n[[grid]]\nname = "fine"\nmetrics = ["csv", "a/b"]\n')
    with pytest.raises(SpecError) as info:
        spec_from_toml(path)
    assert info.value.problems == [
        "grid '../../outside': its name cannot name a report folder (report-NAME): it holds a path separator",
        "grid 'fine': metrics = 'a/b' cannot name a run directory: 'metrics=a/b' holds a path separator",
    ]


@pytest.mark.parametrize(
    ("part", "why"),
    [("", "is empty"), ("a\0", "NUL"), ("a/b", "separator"), ("a\\b", "separator"), ("..", "'..'"), ("é" * 128, "255")],
)
def test_path_part_problem_names_each_reason(part, why):
    assert why in path_part_problem(part)
    assert path_part_problem("radius=0.1") is None and path_part_problem("seed-0") is None


# (TOML, the problems it must give): every kind of mistake, each a line naming grid or table, field and value.
BAD = [
    (GOOD + "[eval]\nhorizon = 1\n", ["eval: horizon must be >= 2 (a schedule needs two steps), got 1"]),
    (GOOD + '[eval]\ngrid_size = "2"\n', ["eval: grid_size = '2': must be int, got str"]),
    (GOOD + "[eval]\nn_envs = 0\n", ["eval: n_envs must be a positive integer, got 0"]),
    (GOOD + "[eval]\nn_envs = [10, 20]\n", ["eval: n_envs = [10, 20]: must be int, got list"]),
    (GOOD + "[eval]\nfixed_radius = nan\n", ["eval: fixed_radius = nan: must be finite"]),
    (GOOD + "[eval]\nadversary_radius = 2.0\n", ["eval: adversary_radius 2 normalized lets nature cross all"]),
    (GOOD + '[eval]\nprotocols = ["static", "stat"]\n', ["eval.protocols must be a list of"]),
    ("td3 = 5\n" + GOOD.replace("steps = 300\n[td3]\nlearning_starts = 100\n", ""), ["td3 must be a table ([td3])"]),
    ("eval = 5\n" + GOOD, ["eval must be a table ([eval]), got 5"]),
    (GOOD.replace("steps = 300", 'steps = "300"'), ["grid 'main': steps = '300': must be int, got str"]),
    (GOOD.replace("steps = 300", "steps = true"), ["grid 'main': steps = True: must be int, got bool"]),
    ("tau = 0.5\n" + GOOD, ["grid 'main': ['tau'] are not train fields"]),
    (GOOD + "tau = -1.0\n".replace("tau", "gamma"), ["grid 'main': gamma must be in [0, 1), got -1.0"]),
    (GOOD + "learning_rate = [1e-3, inf]\n", ["grid 'main': td3.learning_rate = inf: must be finite"]),
    (GOOD + "batch_size = [32, 32]\n", ["grid 'main': td3.batch_size lists 32 more than once"]),
    (GOOD + "hidden = 1.5\n", ["grid 'main': td3.hidden = 1.5: must be int, got float"]),
    (GOOD.replace("learning_starts = 100", "learning_starts = 300"), ["grid 'main': steps (300) must be larger"]),
    (GOOD.replace("steps = 300", 'steps = 300\ndevice = "cuda"'), ["grid 'main': device is not set here"]),
    (GOOD.replace("steps = 300", "steps = 300\nmax_episode_steps = 0.5"), ["max_episode_steps = 0.5: must be int"]),
    (
        GOOD.replace("steps = 300", 'steps = 300\nradius_units = ["raw", "cm"]'),
        ["grid 'main': radius_units: units must be one of"],
    ),
    (GOOD + "[[grid]]\nname = 'g'\n[grid.eval]\nepisodes = 2\n", ["grid 'g': [eval] belongs at the top"]),
    (GOOD.replace("seeds = [0]", "seeds = [0, 1.5]"), ["grid 'main': seeds must be non-negative integers"]),
    (GOOD.replace('methods = ["TD3"]', 'methods = ["TD3", 3]'), ["grid 'main': methods: a method is a name, got 3"]),
    ("grid = 5\n" + GOOD, ["grid must be an array of tables ([[grid]]), got 5"]),
    ("name = 5\n" + GOOD, ["name must be a string, got 5"]),
]


@pytest.mark.parametrize(("text", "expected"), BAD)
def test_every_kind_of_bad_field_is_one_line_before_anything_runs(tmp_path, text, expected):
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(SpecError) as info:
        spec_from_toml(path)
    problems = info.value.problems
    assert len(problems) == len(expected) and all("\n" not in p for p in problems)
    for line, start in zip(problems, expected):
        assert start in line, problems


def test_all_problems_of_all_grids_come_together_and_the_cli_prints_them(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(
        GOOD.replace("steps = 300", 'steps = "300"\nn_envs = 0')
        + "tau = -1.0\n[eval]\nhorizon = 1\nn_envs = 0\n[[grid]]\nname = 'g'\nmethods = ['TD4']\n"
    )
    out = tmp_path / "sweep"
    with pytest.raises(SystemExit) as exit_:
        cli_main(["sweep", str(path), "--out", str(out)])
    lines = capsys.readouterr().err.splitlines()
    assert exit_.value.code == 2 and not out.exists()
    assert lines[0] == "tcmdp sweep: error: 9 problems in the spec, one a line:"
    assert lines[1:] == [
        "grid 'main': ['n_envs'] are not train fields; known: " + str(list(TRAIN_FIELDS)),
        "grid 'main': steps = '300': must be int, got str",
        "grid 'main': tau must be > 0, got -1.0",
        "grid 'g': methods: " + lines[4].split("methods: ", 1)[1],
        "grid 'g': ['n_envs'] are not train fields; known: " + str(list(TRAIN_FIELDS)),
        "grid 'g': steps = '300': must be int, got str",
        "grid 'g': tau must be > 0, got -1.0",
        "eval: horizon must be >= 2 (a schedule needs two steps), got 1",
        "eval: n_envs must be a positive integer, got 0",
    ]
    assert "TD4" in lines[4]


def test_a_second_sweep_on_one_out_stops_at_once_naming_the_lock_and_its_holder(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(GOOD)
    out = tmp_path / "sweep"
    with RunLock(out, "tcmdp sweep s"):  # what the first sweep's driver holds
        with pytest.raises(SystemExit) as exit_:
            cli_main(["sweep", str(path), "--out", str(out), "--no-progress"])
    err = capsys.readouterr().err
    assert exit_.value.code == 1 and len(err.splitlines()) == 1
    assert f"{out / '.lock'}: locked by PID" in err and "(tcmdp sweep s)" in err and "one sweep per --out" in err
    assert not (out / "sweep.json").exists() and not (out / "runs").exists()


class _Server:
    """A TCP server on 127.0.0.1 that accepts and answers ``reply`` (or nothing) to whatever it is sent."""

    def __init__(self, reply: bytes | None) -> None:
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port, self.reply = self.sock.getsockname()[1], reply
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        conn, _ = self.sock.accept()
        with conn:
            conn.recv(100)
            if self.reply is not None:
                conn.sendall(self.reply)
            time.sleep(2)


@pytest.mark.parametrize(
    ("reply", "message"),
    [
        (b"HTTP/1.1 400 Bad Request\r\n\r\n", "something answers there, but not a Ray cluster"),
        (None, r"no Ray cluster there \(no answer within 0.5 s\)"),
        (b"\x00\x00\x00\x04\x00\x00\x00\x00\x00", None),  # a gRPC server's first frame: a Ray GCS
    ],
)
def test_an_address_answers_within_the_timeout(reply, message):
    server = _Server(reply)
    address = f"127.0.0.1:{server.port}"
    t0 = time.perf_counter()
    if message is None:
        check_reachable(address, 0.5)
    else:
        with pytest.raises(ValueError, match=f"--address {address}: {message}"):
            check_reachable(address, 0.5)
    assert time.perf_counter() - t0 < 2.0
    server.sock.close()


def test_an_unreachable_address_is_one_line_in_seconds(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(GOOD)
    for bad in ("nohost", "host:port", ":6379"):
        with pytest.raises(ValueError, match=f"--address must be 'auto' or HOST:PORT, got '{bad}'"):
            check_reachable(bad, 1)
    t0 = time.perf_counter()
    with pytest.raises(SystemExit) as exit_:
        cli_main(["sweep", str(path), "--out", str(tmp_path / "o"), "--address", "127.0.0.1:1", "--no-progress"])
    assert exit_.value.code == 2 and time.perf_counter() - t0 < 30  # the import of Ray included
    err = capsys.readouterr().err.splitlines()
    assert err == [
        "tcmdp sweep: error: --address 127.0.0.1:1: no Ray cluster there (Connection refused); check the address, "
        "or start the cluster there with 'ray start --head'"
    ]
    with pytest.raises(ValueError, match="connect_timeout must be a finite number of seconds > 0, got 0"):
        Options(connect_timeout=0)


def test_a_preempted_training_goes_back_to_pending_within_its_retries_and_other_errors_fail(tmp_path):
    spec = SweepSpec("s", (Grid("main", ("Pendulum-v1",), ("TD3",), (0,), {"steps": 300}, {"learning_starts": 100}),))
    sweep = Sweep(spec, tmp_path, Options(max_retries=2))
    task = sweep.by_id["train:Pendulum-v1/TD3/seed-0"]
    preempted = ray.exceptions.RayTaskError("train", "tb", Preempted("training stopped at step 200 (interrupted)"))
    for times in (1, 2):
        sweep.settle(task, preempted)
        assert (task.state, task.preempted) == ("pending", times)
    sweep.settle(task, preempted)
    assert task.state == "failed" and task.error.startswith("Preempted 3 times, more than --max-retries 2")
    other = sweep.by_id["fixed:Pendulum-v1/TD3/seed-0"]
    sweep.settle(other, ray.exceptions.RayTaskError("evaluate", "tb", ValueError("bad run directory")))
    assert (other.state, other.preempted, other.error) == ("failed", 0, "ValueError: bad run directory")
    sweep.settle(other, None)
    assert (other.state, other.error) == ("done", None)
    died = sweep.by_id["static:Pendulum-v1/TD3/seed-0"]
    sweep.settle(died, ray.exceptions.WorkerCrashedError())
    assert died.state == "failed" and died.error.startswith("WorkerCrashedError after 0 attempts")


def test_a_retried_training_waits_for_the_lock_of_the_attempt_it_replaces(tmp_path, monkeypatch):
    """The first attempt fails at once on a held lock; a retry (attempt 2) waits until the holder lets go."""
    monkeypatch.setattr(tasks, "RETRY_LOCK_WAIT_S", 30.0)
    run = "Pendulum-v1/TD3/seed-0"
    config = {"env": "Pendulum-v1", "method": "TD3", "seed": 0, "steps": 200, "td3": {"learning_starts": 100}}
    held = RunLock(tmp_path / "runs" / run, "the attempt of a lost node").acquire()
    with pytest.raises(RunLocked, match="the attempt of a lost node"):
        tasks.train(str(tmp_path), "train:x", run, config)
    assert tasks.read_record(tmp_path, "train:x")["attempt"] == 1
    releaser = threading.Timer(1.5, held.release)
    releaser.start()
    t0 = time.monotonic()
    assert tasks.train(str(tmp_path), "train:x", run, config) == {"steps": 200}
    assert time.monotonic() - t0 >= 1.5 and tasks.read_record(tmp_path, "train:x")["attempt"] == 2
    releaser.join()


def test_a_retried_evaluation_waits_for_the_eval_lock_of_the_attempt_it_replaces(tmp_path, monkeypatch):
    """As a training's retry waits for its run's lock, an evaluation's retry waits for the run's eval/ lock."""
    monkeypatch.setattr(tasks, "RETRY_LOCK_WAIT_S", 30.0)
    run = "Pendulum-v1/TD3/seed-0"
    config = {"env": "Pendulum-v1", "method": "TD3", "seed": 0, "steps": 200, "td3": {"learning_starts": 100}}
    tasks.train(str(tmp_path), "train:x", run, config)
    sizes = {"fixed_episodes": 1, "horizon": 20}
    held = RunLock(tmp_path / "runs" / run / "eval", "the attempt of a lost node").acquire()
    with pytest.raises(RunLocked, match="the attempt of a lost node"):
        tasks.evaluate(str(tmp_path), "fixed:x", run, "fixed", sizes, "cpu", None)
    assert not (tmp_path / "runs" / run / "eval" / "fixed.json").exists()
    releaser = threading.Timer(1.5, held.release)
    releaser.start()
    t0 = time.monotonic()
    tasks.evaluate(str(tmp_path), "fixed:x", run, "fixed", sizes, "cpu", None)
    assert time.monotonic() - t0 >= 1.5 and tasks.read_record(tmp_path, "fixed:x")["attempt"] == 2
    assert json.loads((tmp_path / "runs" / run / "eval" / "fixed.json").read_text())["protocol"] == "fixed"
    releaser.join()


def test_an_invocation_killed_without_unwinding_keeps_the_wall_time_of_its_last_state_write(tmp_path):
    """A driver that dies at once (SIGKILL, or Ray's core worker exiting with its raylet) runs no ``finally``:
    the wall time on disk is the one its last state write put there, never a missing one."""
    spec = SweepSpec("s", (Grid("main", ("Pendulum-v1",), ("TD3",), (0,), {"steps": 300}, {"learning_starts": 100}),))
    sweep = Sweep(spec, tmp_path, Options())
    on_disk = lambda: json.loads((tmp_path / "sweep.json").read_text())["invocations"]  # noqa: E731
    with sweep.invocation("tcmdp sweep s --out x"):
        (started,) = on_disk()  # written before Ray starts: a kill during its start leaves the record too
        assert started["command"] == "tcmdp sweep s --out x" and started["wall_s"] < 0.05
        time.sleep(0.05)
        sweep.write_state(force=True)
        (killed,) = on_disk()  # read as the driver is killed here
        assert killed["command"] == "tcmdp sweep s --out x" and killed["wall_s"] >= 0.05
        time.sleep(0.05)
    (ended,) = on_disk()
    assert ended["wall_s"] >= killed["wall_s"] + 0.05
    sweep.write_state(force=True)  # a write after the invocation leaves its wall time alone
    assert on_disk() == [ended]
