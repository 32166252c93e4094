"""Ray (issue 17): detectors trained as Ray jobs, LeRobot labels on Ray Data, the extra.

One local Ray instance (`ray.init(num_cpus=2)`) serves the module. The worlds are the tiny
ones of tests/test_pipeline.py (two 4-step detectors, a few seconds each) and the labelled
dataset is tests/test_label.py's (three AV1 episodes, the `hostile_base` reward). The module
is skipped where the `ray` extra is not installed (pip install 'lfd-nemo[ray]'); CI installs
it (scripts/install.sh).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import torch
from test_hostile import one_thread
from test_label import CAMERA, dataset, spec  # noqa: F401 - module fixtures used here
from test_pipeline import TINY, Recorder, make_world, run

from lfd_nemo import ray_backend
from lfd_nemo.cli import main
from lfd_nemo.config import TaskConfig
from lfd_nemo.detector import Detector
from lfd_nemo.errors import InputError
from lfd_nemo.label import label_dataset
from lfd_nemo.pipeline import extract_tasks
from lfd_nemo.ray_backend import LOCAL_SYSTEM_CONFIG, RayOptions, connect

ray = pytest.importorskip("ray", reason="the 'ray' extra (pip install 'lfd-nemo[ray]')")

ROOT = Path(__file__).resolve().parents[1]
JOB_TITLE = b"ray::_train_job"  # the process title of a worker running a detector job


def test_default_extract_does_not_import_ray(tmp_path):
    world = make_world(tmp_path / "w")
    code = (
        "import sys; from lfd_nemo.cli import main; "
        f"main(['-q', 'extract', {str(world)!r}, '--out', {str(tmp_path / 'o')!r}, "
        f"'--cache-dir', {str(tmp_path / 'c')!r}]); "
        "print('ray' in sys.modules, any(m.startswith('lfd_nemo.ray') for m in sys.modules))"
    )
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines()[-1].split() == ["False", "False"]  # after the summary table
    assert len(list((tmp_path / "c" / "detectors").glob("*.pt"))) == 2  # it did train


def test_ray_without_the_extra_exits_2(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    world = make_world(tmp_path / "w")
    args = ["-q", "extract", str(world), "--cache-dir", str(tmp_path / "c"), "--ray"]
    assert main([*args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install 'lfd-nemo[ray]'" in err[0]
    assert not (tmp_path / "c" / "detectors").exists() or not any(
        (tmp_path / "c" / "detectors").iterdir()
    )  # nothing trained before the error


def test_local_instance_runs_workers_at_the_drivers_niceness():
    # Ray's default nice 15 starves a multi-thread job beside other work (5.7x its idle time
    # with one of two cores busy, 1.9x at nice 0: benchmarks/studies/ray_niceness); the
    # instance `connect` starts runs its workers at nice 0. A fresh process: this module's
    # own instance is started by its fixture.
    code = (
        "import os; from lfd_nemo.ray_backend import RayOptions, connect\n"
        "from lfd_nemo.errors import InputError\n"
        "try:\n"  # and a job larger than the instance is refused, not waited for
        "    with connect(RayOptions(cpus=os.cpu_count() + 1)): pass\n"
        "except InputError as err: print('refused:', err)\n"
        "with connect(RayOptions()) as ray:\n"
        "    print(ray.get(ray.remote(lambda: os.nice(0)).remote()), os.nice(0))"
    )
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env["PYTHONPATH"] = str(ROOT)
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr
    assert f"refused: --ray-cpus {os.cpu_count() + 1} is more" in out.stdout, out.stdout
    worker, driver = out.stdout.split()[-2:]
    assert worker == driver


def test_a_cluster_that_ray_start_runs_here_is_joined_as_it_is(monkeypatch):
    # ray.init without an address joins such a cluster and refuses new settings for it
    calls: list = []

    class RayWithAClusterRunning:
        def is_initialized(self) -> bool:
            return False

        def init(self, address=None, **kwargs) -> None:
            calls.append(kwargs)
            if "_system_config" in kwargs:
                raise ValueError(
                    "When connecting to an existing cluster, _system_config must not be provided."
                )

        def shutdown(self) -> None:
            calls.append("shutdown")

        def nodes(self) -> list[dict]:
            return [{"Alive": True, "Resources": {"CPU": 4.0}}]

    monkeypatch.setattr(ray_backend, "import_ray", RayWithAClusterRunning)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    with connect(RayOptions()):
        pass
    assert calls[0]["_system_config"] == LOCAL_SYSTEM_CONFIG
    assert "_system_config" not in calls[1] and calls[2] == "shutdown"


def test_more_cpus_per_job_than_any_node_has_is_said_not_waited_on(caplog):
    # Ray waits for such a node for ever, printing nothing (extract and label hung)
    class Nodes:
        def nodes(self) -> list[dict]:
            return [
                {"Alive": True, "Resources": {"CPU": 2.0}},
                {"Alive": False, "Resources": {"CPU": 8.0}},  # a dead node runs nothing
            ]

    ray_backend._require_cpus(Nodes(), 2, fixed=True)  # fits
    with pytest.raises(InputError, match="--ray-cpus 3 is more .* has [(]2 CPUs[)].* 2 or fewer"):
        ray_backend._require_cpus(Nodes(), 3, fixed=True)  # the local instance started here
    caplog.clear()
    ray_backend._require_cpus(Nodes(), 3, fixed=False)  # a cluster: a node may still join
    assert any("no node of the Ray cluster has 3 CPUs" in r.getMessage() for r in caplog.records)


@pytest.fixture(scope="module", autouse=True)
def local_ray() -> Iterator[None]:
    """A 2-CPU local Ray instance whose workers import this checkout, one thread each, with
    the settings of the instance `connect` starts (`LOCAL_SYSTEM_CONFIG`)."""
    env = {"PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        logging_level="WARNING",
        runtime_env={"env_vars": env},
        _system_config=LOCAL_SYSTEM_CONFIG,
    )
    try:
        yield
    finally:
        ray.shutdown()


def tasks_over_one_world(root: Path, steps: int = 4) -> list[Path]:
    """Two tasks (different names and demos) over the same two objects, videos and config."""
    first = make_world(root)
    data = json.loads(first.read_text())
    data["detector"] = {**TINY, "steps": steps}
    first.write_text(json.dumps(data))
    second = root / "task2.yaml"
    second.write_text(json.dumps({**data, "name": "red_top_left_again"}))
    return [first, second]


def state_dicts_equal(a: Path, b: Path) -> bool:
    sa, sb = (Detector.load(p).model.state_dict() for p in (a, b))
    return sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


# --------------------------------------------------------------------------------------------
# detectors


def test_detectors_on_ray_are_bit_identical_and_trained_once_for_two_tasks(tmp_path):
    tasks = [TaskConfig.load(p) for p in tasks_over_one_world(tmp_path / "w")]
    with one_thread():  # the same thread count as each Ray job (cpus=1)
        local = run(tasks[0], tmp_path / "local", tmp_path / "local_cache")
    assert sorted(local.trained) == ["blue", "red"]

    events = Recorder()
    outs = [tmp_path / "ray_a", tmp_path / "ray_b"]
    cache = tmp_path / "ray_cache"
    options = RayOptions(cpus=1, videos="store")  # bytes through the object store
    try:
        results = extract_tasks(tasks, outs, cache, progress=events, ray=options)
    except Exception as err:  # tiny detectors may miss an object: outputs are written anyway
        results = getattr(err, "results", None)
        assert results is not None, err
    assert not any(e[0] == "step" for e in events.events)  # trained in Ray workers, not here
    starts = [e for e in events.events if e[0] == "start"]
    assert sorted(e[1] for e in starts) == ["blue", "red"]  # 4 detectors asked, 2 jobs
    for result in results:  # each detector trained once in this run, used by both tasks
        assert sorted(result.trained) == ["blue", "red"]
    assert len(list((cache / "detectors").glob("*.pt"))) == 2
    for name in ("red", "blue"):
        key = f"detector:{name}"
        assert state_dicts_equal(local.paths[key], results[0].paths[key])
        assert state_dicts_equal(local.paths[key], results[1].paths[key])
    # a later run on one machine reuses what Ray trained
    again = run(tasks[0], tmp_path / "again", cache)
    assert sorted(again.cached) == ["blue", "red"] and again.trained == []


def train_job_pids() -> list[int]:
    pids = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as fh:
                title = fh.read().split(b"\0")[0]
        except OSError:
            continue
        if title.startswith(JOB_TITLE):
            pids.append(int(entry))
    return pids


def self_killing_second_job(log: Path):
    """`ray_train._train_job` whose second job SIGKILLs its own worker on its first attempt.

    Deterministic, unlike killing from outside at the right moment: each attempt appends its
    positive video to `log`, and the first attempt of the second object's job dies as if the
    node had killed it. Nested, so Ray pickles it by value (workers cannot import tests/).
    """

    def job(config, videos, threads):
        from lfd_nemo import ray_train  # in the worker: the real job

        positive = videos[0]["path"]
        with open(log, "a") as fh:
            fh.write(positive + "\n")
        attempts = log.read_text().splitlines()
        if len(set(attempts)) == 2 and attempts.count(positive) == 1:
            os.kill(os.getpid(), signal.SIGKILL)
        return ray_train._train_job(config, videos, threads)

    return job


def test_killed_worker_is_retried_and_finished_detector_kept(tmp_path, monkeypatch):
    from lfd_nemo import ray_train

    task = TaskConfig.load(tasks_over_one_world(tmp_path / "w")[0])
    log = tmp_path / "attempts.txt"
    monkeypatch.setattr(ray_train, "_train_job", self_killing_second_job(log))
    cache = tmp_path / "cache"
    # cpus=2: one job at a time on the 2-CPU instance, so the first has finished when the
    # second's worker dies
    result = run(task, tmp_path / "out", cache, ray=RayOptions(cpus=2, videos="path"))
    attempts = log.read_text().splitlines()
    first, second = dict.fromkeys(attempts)  # positive videos in the order the jobs started
    assert attempts == [first, second, second]  # the killed job ran again, the first did not
    assert sorted(result.trained) == ["blue", "red"]
    assert len(list((cache / "detectors").glob("*.pt"))) == 2


def test_ctrl_c_cancels_pending_jobs_and_keeps_finished(tmp_path):
    task = TaskConfig.load(tasks_over_one_world(tmp_path / "w")[0])
    cache = tmp_path / "cache"

    class CtrlC(Recorder):
        def object_done(self, name, status, seconds):
            super().object_done(name, status, seconds)
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        extract_tasks([task], [tmp_path / "out"], cache, progress=CtrlC(), ray=RayOptions(cpus=2))
    assert len(list((cache / "detectors").glob("*.pt"))) == 1  # the finished one
    deadline = time.monotonic() + 10  # the pending job was cancelled: its worker is gone
    while train_job_pids() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert train_job_pids() == []
    assert not (tmp_path / "out" / "goal.json").exists()
    # the next run trains only the cancelled one
    again = run(task, tmp_path / "out", cache, ray=RayOptions(cpus=2))
    assert len(again.trained) == 1 and len(again.cached) == 1


def test_cli_extract_two_tasks_on_ray(tmp_path, capsys, monkeypatch):
    paths = tasks_over_one_world(tmp_path / "w")
    cache = tmp_path / "cache"
    args = ["-q", "extract", *map(str, paths), "--cache-dir", str(cache), "--ray"]
    monkeypatch.chdir(tmp_path)  # each task writes out/<name>/ here
    code = main(args)
    assert code in (0, 2)  # 2: a 4-step detector may miss an object (outputs are written)
    for name in ("red_top_left", "red_top_left_again"):
        assert (tmp_path / "out" / name / "reward.json").is_file()
    assert len(list((cache / "detectors").glob("*.pt"))) == 2
    capsys.readouterr()
    assert main(["-q", "extract", str(paths[0]), "--out", "x", "--ray", str(paths[1])]) == 2
    err = capsys.readouterr().err
    assert "--ray took" in err and err.count("\n") == 1
    # the only task after --ray: argparse's usage error (two lines) came first
    assert main(["-q", "extract", "--ray", str(paths[0])]) == 2
    err = capsys.readouterr().err
    assert "--ray took" in err and err.count("\n") == 1, err


# --------------------------------------------------------------------------------------------
# labels


def test_labels_on_ray_data_equal_local_ones(dataset, spec, tmp_path, monkeypatch, capfd):  # noqa: F811
    import lfd_nemo.ray_label

    pq = pytest.importorskip("pyarrow.parquet")
    on_ray_episodes: list[int] = []
    label_on_ray = lfd_nemo.ray_label.label_on_ray

    def counted(*args, **kwargs):
        for ep, table in label_on_ray(*args, **kwargs):
            on_ray_episodes.append(ep.index)
            yield ep, table

    monkeypatch.setattr(lfd_nemo.ray_label, "label_on_ray", counted)
    local, on_ray = tmp_path / "local.parquet", tmp_path / "ray.parquet"
    with one_thread():
        label_dataset(spec, dataset, CAMERA, local, batch=20)
    args = ["-q", "label", str(spec), str(dataset), "--camera", CAMERA, "-o", str(on_ray)]
    capfd.readouterr()
    assert main([*args, "--batch", "20", "--ray", "--ray-actors", "2"]) == 0  # 2 actors
    err = capfd.readouterr().err
    # -q: Ray Data's INFO lines (execution plan, "execution finished") and the warning our
    # own disabling of its progress bars causes stay in its log files
    assert "streaming_executor" not in err and "Progress bars disabled" not in err, err
    assert sorted(on_ray_episodes) == [0, 1, 2]  # every episode came from the Ray Data actors
    assert not any(tmp_path.glob(".*.parts"))  # the parts were merged and removed
    ta, tb = pq.read_table(local), pq.read_table(on_ray)
    assert ta.num_rows == tb.num_rows == 361  # the 3 episodes
    assert ta.schema.equals(tb.schema, check_metadata=True)  # same columns, order, dtypes
    for col in ta.column_names:
        x, y = np.asarray(ta.column(col)), np.asarray(tb.column(col))
        if x.dtype.kind == "f":
            np.testing.assert_allclose(y, x, rtol=0, atol=1e-6)
        else:
            np.testing.assert_array_equal(y, x)
    assert np.ptp(np.asarray(ta.column("reward"))) > 0
