"""``tcmdp sweep --address`` on a Ray cluster of several nodes on this machine (``ray.cluster_utils.Cluster``,
each node with its own processes and 1 CPU): tasks run on both nodes; a node lost mid-training has its task
retried on the other, resumed from its checkpoint into the same numbers as an uninterrupted sweep; a driver
killed and started again redoes nothing that finished and resumes the training it interrupted; two tasks share
a logical GPU; a node that does not share ``--out`` stops the sweep before anything runs."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tcmdp.deep.sweep.engine import Options, Sweep
from tcmdp.deep.sweep.spec import spec_from_toml
from tcmdp.deep.sweep.tasks import read_record

ray = pytest.importorskip("ray")
cluster_utils = pytest.importorskip("ray.cluster_utils")
pytestmark = pytest.mark.slow

# Two runs of STEPS steps, a checkpoint every 200 (Pendulum-v1's episodes are 200 steps: every checkpoint falls
# between episodes, so a run resumed from one continues exactly as the uninterrupted run). STEPS leaves a
# training seconds to run after its first checkpoint, so that a node removed then dies mid-training even on a
# fast machine (at 1000 steps a training on an idle AMD EPYC finished before its node was gone).
SPEC = """
envs = ["Pendulum-v1"]
methods = ["TD3"]
seeds = [0, 1]
steps = {steps}
checkpoint_every = 200
log_every = 100
metrics = "jsonl"
[td3]
learning_starts = 100
batch_size = 32
hidden = 32
[eval]
protocols = ["fixed"]
horizon = 20
fixed_episodes = 1
"""
TRAIN = [f"train:Pendulum-v1/TD3/seed-{s}" for s in (0, 1)]
STEPS = 3000


def write_spec(tmp_path: Path, steps: int = STEPS) -> Path:
    path = tmp_path / "spec.toml"
    path.write_text(SPEC.format(steps=steps))
    return path


@pytest.fixture(scope="module")
def cluster():
    """A head node with 1 CPU; each test adds the nodes it needs."""
    c = cluster_utils.Cluster(
        initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False}, shutdown_at_exit=True
    )
    yield c
    c.shutdown()


def node_of(c) -> str:
    return c.head_node.node_id


def sweep_cmd(spec: Path, out: Path, address: str) -> list[str]:
    return [sys.executable, "-m", "tcmdp", "sweep", str(spec), "--out", str(out), "--no-progress", "--address", address]


def tasks_of(out: Path) -> dict:
    return json.loads((out / "sweep.json").read_text())["tasks"]


def rows(run_dir: Path) -> list[dict]:
    return [{k: v for k, v in json.loads(x).items() if k != "sps"} for x in (run_dir / "metrics.jsonl").open()]


def results(out: Path) -> dict:
    """Every run's metrics rows and fixed-adversary numbers."""
    found = {}
    for seed in (0, 1):
        run = out / "runs" / f"Pendulum-v1/TD3/seed-{seed}"
        found[seed] = (rows(run), json.loads((run / "eval" / "fixed.json").read_text())["schedules"])
    return found


def wait_for(condition, what: str, timeout: float = 300.0, every: float = 0.02):
    deadline = time.time() + timeout
    while time.time() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(every)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture(scope="module")
def uninterrupted(cluster, tmp_path_factory):
    """The sweep on the head and a second node, nothing lost: its directory and the two node ids."""
    tmp = tmp_path_factory.mktemp("uninterrupted")
    second = cluster.add_node(num_cpus=1)
    try:
        out = tmp / "sweep"
        done = subprocess.run(sweep_cmd(write_spec(tmp), out, cluster.address), capture_output=True, text=True)
        assert done.returncode == 0, done.stdout + done.stderr
    finally:
        cluster.remove_node(second)
    return out, node_of(cluster), second.node_id


def test_a_sweep_with_address_runs_tasks_on_both_nodes(uninterrupted):
    out, head, second = uninterrupted
    state = json.loads((out / "sweep.json").read_text())
    assert set(state["nodes"]) == {head, second}  # both probed before anything ran
    tasks = state["tasks"]
    assert {t["state"] for t in tasks.values()} == {"done"}
    assert {tasks[t]["node"] for t in TRAIN} == {head, second}  # one training per node, side by side
    assert all(t["host"] and t["pid"] and t["ended"] > t["started"] for t in tasks.values())
    assert [r["step"] for r in rows(out / "runs" / "Pendulum-v1/TD3/seed-0")] == list(range(100, STEPS + 1, 100))


def driver_log(path: Path) -> str:
    """The end of a driver's console output, for a failure message."""
    return path.read_text()[-4000:] if path.is_file() else "(no driver log)"


def test_a_lost_node_costs_no_number(cluster, uninterrupted, tmp_path):
    ref, head, _ = uninterrupted
    spec, out, log_path = write_spec(tmp_path), tmp_path / "sweep", tmp_path / "driver.log"
    second = cluster.add_node(num_cpus=1)
    with log_path.open("w") as log:
        driver = subprocess.Popen(sweep_cmd(spec, out, cluster.address), stdout=log, stderr=subprocess.STDOUT)
        try:
            # The second node dies after its training's first checkpoint (step 200; the record says 300).
            def on_second():
                records = [read_record(out, t) for t in TRAIN]
                return next((r for r in records if r.get("node") == second.node_id and r["step"] >= 300), None)

            lost = wait_for(on_second, "a training on the second node past its first checkpoint")
            cluster.remove_node(second, allow_graceful=False)
            assert driver.wait(timeout=300) == 0, driver_log(log_path)
        finally:
            if driver.poll() is None:
                driver.kill()
    tasks, record = tasks_of(out), read_record(out, lost["task"])
    assert {t["state"] for t in tasks.values()} == {"done"}, driver_log(log_path)
    # Retried once, on the head, from a checkpoint the lost attempt wrote (every 200 steps, between episodes).
    assert tasks[lost["task"]]["attempts"] == record["attempt"] == 2 and record["node"] == head
    assert record["resumed_from"] >= 200 and record["resumed_from"] % 200 == 0, record
    # Every metrics row once, and every number as in the sweep that lost nothing.
    assert results(out) == results(ref)


def test_a_killed_driver_started_again_redoes_nothing_finished(cluster, tmp_path):
    """Only the head (1 CPU): the two trainings run one after the other, and the driver is killed while the
    second trains. Ray then stops the driver's workers; the training catches that as SIGTERM and checkpoints
    where it stands (inside an episode as a rule), and the driver started again finishes it."""
    steps = STEPS  # the second training runs for seconds after the first is recorded done, even on a busy machine
    spec, out, log_path = write_spec(tmp_path, steps=steps), tmp_path / "sweep", tmp_path / "driver.log"
    with log_path.open("w") as log:
        driver = subprocess.Popen(sweep_cmd(spec, out, cluster.address), stdout=log, stderr=subprocess.STDOUT)
        try:

            def one_done_one_training():
                records = {t: read_record(out, t) for t in TRAIN}
                ended = [t for t, r in records.items() if "ended" in r]
                running = [t for t, r in records.items() if r.get("step", 0) >= 300 and "ended" not in r]
                if len(ended) == len(running) == 1 and tasks_of(out)[ended[0]]["state"] == "done":
                    return ended[0], running[0]
                return None

            trained, killed = wait_for(one_done_one_training, "one training done and the other past a checkpoint")
            driver.kill()
            driver.wait(timeout=60)
        finally:
            if driver.poll() is None:
                driver.kill()
    finished = [t for t, v in tasks_of(out).items() if v["state"] == "done"]
    assert trained in finished and killed not in finished
    run_dir = out / "runs" / tasks_of(out)[trained]["run"]
    stamps = {p: p.stat().st_mtime_ns for p in run_dir.glob("*") if p.is_file() and p.name != ".lock"}

    again = subprocess.run(sweep_cmd(spec, out, cluster.address), capture_output=True, text=True)
    assert again.returncode == 0, again.stdout + again.stderr
    assert f"({len(finished)} finished before)" in again.stdout
    tasks = tasks_of(out)
    assert {t["state"] for t in tasks.values()} == {"done"}
    assert all(tasks[t]["attempts"] == read_record(out, t)["attempt"] == 1 for t in finished)
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps
    record = read_record(out, killed)
    assert tasks[killed]["attempts"] == record["attempt"] == 2 and record["resumed_from"] >= 200
    # The killed training's metrics rows each once, up to the end.
    assert [r["step"] for r in rows(out / "runs" / tasks[killed]["run"])] == list(range(100, steps + 1, 100))


def test_two_tasks_share_a_logical_gpu(cluster, tmp_path):
    gpu_node = cluster.add_node(num_cpus=2, num_gpus=1)
    try:
        ray.init(address=cluster.address, log_to_driver=False)
        options = Options(device="cuda", gpus_per_run=0.5, progress=False)
        options.device = "cpu"  # no CUDA here: the tasks get half the logical GPU each and train on the CPU
        out = tmp_path / "sweep"
        # STEPS, not fewer: on a loaded machine a short training ended before the second worker had started.
        assert Sweep(spec_from_toml(write_spec(tmp_path)), out, options).run()
    finally:
        ray.shutdown()
        cluster.remove_node(gpu_node)
    tasks = tasks_of(out)
    a, b = (tasks[t] for t in TRAIN)
    assert a["node"] == b["node"] == gpu_node.node_id  # the head has no GPU
    assert a["gpus"] == b["gpus"] == ["0"]
    assert a["started"] < b["ended"] and b["started"] < a["ended"]  # at once
    assert {read_record(out, t)["cuda_visible_devices"] for t in TRAIN} == {"0"}  # as Ray sets it


def node_with_its_own_disk(cluster, shared: Path) -> subprocess.Popen:
    """A node of 1 CPU whose processes see an empty disk of their own mounted at ``shared`` (skips the test
    without mount namespaces)."""
    if shutil.which("unshare") is None or subprocess.run(["unshare", "-rm", "true"]).returncode != 0:
        pytest.skip("needs mount namespaces (unshare -rm) to give one node a disk of its own")
    ray_start = f"{sys.executable} -c 'from ray.scripts.scripts import main; main()' start"
    return subprocess.Popen(
        [
            "unshare",
            "-rm",
            "sh",
            "-c",
            f"mount -t tmpfs none {shared} && exec {ray_start} --address={cluster.address} --num-cpus=1 "
            "--disable-usage-stats --block",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )


def test_a_node_that_does_not_share_out_stops_the_sweep_before_anything_runs(cluster, tmp_path):
    shared = tmp_path / "shared"
    out = shared / "sweep"
    shared.mkdir()
    node = node_with_its_own_disk(cluster, shared)
    try:
        ray.init(address=cluster.address, log_to_driver=False)
        try:
            wait_for(lambda: sum(n["Alive"] for n in ray.nodes()) == 2, "the node with its own disk", every=0.5)
        finally:
            ray.shutdown()
        done = subprocess.run(sweep_cmd(write_spec(tmp_path), out, cluster.address), capture_output=True, text=True)
    finally:
        os.killpg(node.pid, signal.SIGTERM)
        node.wait(timeout=60)
    assert done.returncode == 2, done.stdout + done.stderr
    assert f"--out {out} is not shared by every node of the cluster" in done.stderr
    lines = [x for x in done.stderr.splitlines() if x.startswith("node ")]
    assert len(lines) == 1 and f"does not see the file {out / '.probe'}/" in lines[0], done.stderr
    assert node_of(cluster) not in lines[0]  # the other node, not the head, named by its id and host
    assert not (out / "runs").exists() and not list((out / ".probe").iterdir())


def test_a_node_that_joins_later_with_its_own_disk_halts_the_sweep(cluster, tmp_path):
    """The probe saw only the head; a node that joins afterwards, a disk of its own at --out, gets the second
    training (the head is busy with the first), which refuses to run there instead of writing that disk. The
    sweep then starts no new task (Ray would keep sending that node tasks), finishes the first and says why."""
    shared = tmp_path / "shared"
    out = shared / "sweep"
    shared.mkdir()
    # Three times STEPS: the first training must outlast the late node's start, on an idle machine too.
    spec = write_spec(tmp_path, steps=3 * STEPS)
    driver = subprocess.Popen(
        sweep_cmd(spec, out, cluster.address), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    node = None
    try:
        wait_for(lambda: any(read_record(out, t).get("step", 0) >= 100 for t in TRAIN), "the first training")
        node = node_with_its_own_disk(cluster, shared)
        stdout, stderr = driver.communicate(timeout=300)
    finally:
        if driver.poll() is None:
            driver.kill()
        if node is not None:
            os.killpg(node.pid, signal.SIGTERM)
            node.wait(timeout=60)
    assert driver.returncode == 1, stdout + stderr
    state = tasks_of(out)
    lost = [t for t in TRAIN if state[t]["state"] == "pending"]
    assert len(lost) == 1 and state[next(t for t in TRAIN if t not in lost)]["state"] == "done", state
    error = state[lost[0]]["error"]
    assert error.startswith("OutNotShared: worker on host "), error
    assert f"does not see the file {out / '.probe'}/" in error and "its --out " in error
    assert not read_record(out, lost[0])  # it raised before writing its record
    assert "no new task was started: take that node out of the cluster" in stderr.splitlines()[-1]
    assert {t["state"] for k, t in state.items() if k not in TRAIN} == {"pending"}  # no evaluation started
    assert not list((out / ".probe").iterdir())  # the driver's mark went with it
