"""`lfd-nemo label` (issue 16): per-frame rewards of a LeRobot dataset, resumable, and a copy.

The reward is the tiny trained world of tests/test_hostile.py (`hostile_base`: one detector,
always present, one term), so its values are a real detector's; the dataset is a LeRobot
**v3.0** dataset with AV1 video written as LeRobot writes it (`benchmarks.lerobot_fixtures`)
from the demo world's renders ``demos/cow_top/demo_0[1-3].mp4``; one check runs on a **v2.1**
h264 dataset. Labels against the demo world's ground truth, with detectors trained on the
demo world, are checked in tests/test_extract_demo.py.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks import lerobot_fixtures as lf
from lfd_nemo.cli import main
from lfd_nemo.errors import InputError
from lfd_nemo.label import label_dataset, next_columns, parts_dir, write_labelled_copy
from lfd_nemo.lerobot import LeRobotDataset, iter_episode
from lfd_nemo.reward import RewardFunction

pq = pytest.importorskip("pyarrow.parquet")
pytest.importorskip("av")

ROOT = Path(__file__).resolve().parents[1]
DEMOS = sorted((ROOT / "demos" / "cow_top").glob("demo_0[1-3].mp4"))
CAMERA = "observation.images.top"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    """LeRobot v3.0, AV1: the three cow_top demos as episodes 0-2."""
    if len(DEMOS) < 3:
        pytest.skip("bundled demos not rendered (lfd-nemo render-demos)")
    root = tmp_path_factory.mktemp("label") / "ds"
    return lf.write_v30(root, [lf.mp4_frames(p) for p in DEMOS], CAMERA)


@pytest.fixture(scope="module")
def spec(hostile_base) -> Path:
    return hostile_base.spec


@pytest.fixture(scope="module")
def rf(spec) -> RewardFunction:
    return RewardFunction.from_spec(spec)


def test_sidecar_rewards_equal_the_reward_function(dataset, spec, rf, tmp_path):
    out = tmp_path / "rewards.parquet"
    res = label_dataset(spec, dataset, CAMERA, out, batch=20)
    ds = LeRobotDataset.open(dataset)
    eps = ds.episodes(CAMERA)
    assert res.frames == sum(e.length for e in eps) and res.episodes == 3 and res.resumed == 0
    t = pq.read_table(out)
    cols = ["index", "episode_index", "frame_index", "reward", "success", "term_red"]
    assert t.column_names == cols
    d = {k: np.asarray(t.column(k)) for k in cols}
    np.testing.assert_array_equal(d["index"], np.arange(res.frames))
    for ep in eps:
        sel = d["episode_index"] == ep.index
        np.testing.assert_array_equal(d["frame_index"][sel], np.arange(ep.length))
        frames = np.concatenate(list(iter_episode(ep, ds.fps)))
        expect = rf.evaluate(frames)
        # batches of 20 here, of rf's own size there: float rounding of the convolutions only
        np.testing.assert_allclose(d["reward"][sel], expect.reward, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(d["success"][sel], expect.success)
        np.testing.assert_allclose(d["term_red"][sel], expect.terms["red"], rtol=0, atol=1e-6)
    assert np.ptp(d["reward"]) > 0  # a real detector's rewards vary over the demos
    assert not parts_dir(out).exists()


def test_interrupted_run_keeps_finished_episodes(dataset, spec, rf, tmp_path):
    out = tmp_path / "rewards.parquet"
    first_len = LeRobotDataset.open(dataset).episodes(CAMERA)[0].length
    seen = [0]

    def stop_in_episode_1(n: int) -> None:
        seen[0] += n
        if seen[0] > first_len + 10:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        label_dataset(spec, dataset, CAMERA, out, rf=rf, batch=8, on_frames=stop_in_episode_1)
    assert not out.exists()
    parts = sorted(parts_dir(out).rglob("*.parquet"))
    assert [p.name for p in parts] == ["episode_000000.parquet"]  # no half episode

    evaluated = []
    orig = rf.evaluate
    rf.evaluate = lambda frames: (evaluated.append(len(frames)), orig(frames))[1]
    try:
        res = label_dataset(spec, dataset, CAMERA, out, rf=rf, batch=8)
    finally:
        del rf.evaluate
    assert res.resumed == 1 and sum(evaluated) == res.frames - first_len
    assert parts[0].exists() is False  # merged and removed at the end
    fresh = label_dataset(spec, dataset, CAMERA, tmp_path / "fresh.parquet", rf=rf, batch=8)
    assert pq.read_table(out).equals(pq.read_table(fresh.output))  # same as one run


def test_ctrl_c_then_rerun_from_the_command_line(dataset, spec, tmp_path, caplog):
    """A real SIGINT to `lfd-nemo label`: exit 130, finished episodes kept, the rerun ends."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "r.parquet"
    args = ["label", str(spec), str(dataset), "--camera", CAMERA, "-o", str(out), "--batch", "4"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "lfd_nemo.cli", "-q", *args],
        env=env,
        stderr=subprocess.PIPE,
        text=True,
        # a shell starts background jobs (CI runners, nohup) with SIGINT ignored; Python then
        # installs no KeyboardInterrupt handler: give the child the default, as a terminal does
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120
    while not list(parts_dir(out).rglob("*.parquet")) and time.monotonic() < deadline:
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    if proc.returncode == 0:
        pytest.skip("the run finished before the interrupt")  # a very fast machine
    assert proc.returncode == 130, err
    assert "finished episodes are kept" in err
    done = sorted(p.name for p in parts_dir(out).rglob("*.parquet"))
    assert 1 <= len(done) < 3 and not out.exists()
    with caplog.at_level("INFO", logger="lfd_nemo"):
        assert main(args) == 0
    assert f"({len(done)} already labelled by an earlier run)" in caplog.text
    assert pq.read_table(out).num_rows == sum(
        e.length for e in LeRobotDataset.open(dataset).episodes(CAMERA)
    )


def test_another_reward_does_not_reuse_parts(dataset, spec, rf, tmp_path):
    import shutil

    out = tmp_path / "r.parquet"
    first_len = LeRobotDataset.open(dataset).episodes(CAMERA)[0].length
    seen = [0]

    def stop_after_episode_0(n: int) -> None:
        seen[0] += n
        if seen[0] > first_len:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        label_dataset(spec, dataset, CAMERA, out, rf=rf, on_frames=stop_after_episode_0)
    assert len(list(parts_dir(out).rglob("*.parquet"))) == 1
    other = shutil.copytree(spec.parent, tmp_path / "spec")
    s = json.loads((other / "reward.json").read_text())
    s["terms"][0]["mean"] = [40.0, 30.0]  # another goal: other rewards
    (other / "reward.json").write_text(json.dumps(s))
    res = label_dataset(other / "reward.json", dataset, CAMERA, out, episodes=[0])
    assert res.resumed == 0 and not parts_dir(out).exists()


def test_copy_has_next_reward_success_done(dataset, spec, tmp_path):
    side = label_dataset(spec, dataset, CAMERA, tmp_path / "r.parquet").output
    out = write_labelled_copy(dataset, side, tmp_path / "copy")
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["features"]["next.reward"] == {"dtype": "float32", "shape": [1], "names": None}
    data = pq.read_table(next((out / "data").rglob("*.parquet")))
    labels = pq.read_table(side)
    r = np.asarray(labels.column("reward"))
    ep = np.asarray(data.column("episode_index"))
    nr = np.asarray(data.column("next.reward"))
    done = np.asarray(data.column("next.done"))
    for e in np.unique(ep):
        sel = np.flatnonzero(ep == e)
        np.testing.assert_allclose(nr[sel[:-1]], r[sel[1:]], rtol=1e-6)  # reward of t+1
        assert nr[sel[-1]] == np.float32(r[sel[-1]]) and done[sel[-1]] and not done[sel[:-1]].any()
    assert (out / "videos").is_dir() and not (tmp_path / ".copy.tmp").exists()
    with pytest.raises(InputError, match="exists"):
        write_labelled_copy(dataset, side, out)


def test_copy_extends_the_statistics_lerobot_reads(spec, tmp_path):
    """stats.json and v2.1's episodes_stats.jsonl (which LeRobot's v2.1 loader aggregates)
    gain next.*'s statistics; what they held is kept."""
    root = lf.write_v21(tmp_path / "ds", [lf.mp4_frames(p) for p in DEMOS[:2]], CAMERA)
    theirs = {"min": [0.0], "max": [1.0], "mean": [0.5], "std": [0.1], "count": [7]}
    (root / "meta" / "stats.json").write_text(json.dumps({"action": theirs}))
    rows = [{"episode_index": e, "stats": {"action": theirs}} for e in (0, 1)]
    (root / "meta" / "episodes_stats.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    side = label_dataset(spec, root, CAMERA, tmp_path / "r.parquet").output
    out = write_labelled_copy(root, side, tmp_path / "copy")
    cols = next_columns(pq.read_table(side))
    stats = json.loads((out / "meta" / "stats.json").read_text())
    assert stats["action"] == theirs and stats["next.reward"]["count"] == [len(cols["index"])]
    np.testing.assert_allclose(stats["next.reward"]["mean"], [cols["next.reward"].mean()], 1e-6)
    lines = (out / "meta" / "episodes_stats.jsonl").read_text().splitlines()
    for e, line in enumerate(lines):
        row = json.loads(line)
        mine = cols["episode_index"] == e
        assert row["episode_index"] == e and row["stats"]["action"] == theirs
        assert row["stats"]["next.done"]["count"] == [int(mine.sum())]
        assert row["stats"]["next.done"]["max"] == [1.0]  # each episode ends once
        np.testing.assert_allclose(
            row["stats"]["next.reward"]["max"], [cols["next.reward"][mine].max()], 1e-6
        )
    assert len(lines) == 2
    # the dataset itself is left as it was
    assert "next.reward" not in (root / "meta" / "episodes_stats.jsonl").read_text()


def test_next_columns_hand_computed():
    pa = pytest.importorskip("pyarrow")
    t = pa.table(
        {
            "index": [0, 1, 2, 3, 4],
            "episode_index": [0, 0, 0, 1, 1],
            "frame_index": [0, 1, 2, 0, 1],
            "reward": [0.1, 0.2, 0.3, 0.5, 0.9],
            "success": [False, False, True, False, True],
        }
    )
    c = next_columns(t)
    np.testing.assert_allclose(c["next.reward"], [0.2, 0.3, 0.3, 0.9, 0.9], rtol=1e-6)
    assert c["next.success"].tolist() == [False, True, True, True, True]
    assert c["next.done"].tolist() == [False, False, True, False, True]


def test_cli_label_v21_h264_and_errors(spec, tmp_path, capsys):
    root = lf.write_v21(tmp_path / "ds", [lf.mp4_frames(DEMOS[0])], CAMERA, vcodec="libx264")
    out = tmp_path / "r.parquet"
    args = ["-q", "label", str(spec), str(root), "--camera", CAMERA, "-o", str(out)]
    assert main(args) == 0
    t = pq.read_table(out)
    assert t.num_rows == 126 and np.asarray(t.column("frame_index")).tolist() == list(range(126))
    capsys.readouterr()
    bad = [
        (["--camera", "observation.images.wrist"], "no video camera"),
        (["--camera", CAMERA, "--episodes", "3"], "no episode 3"),
        (["--camera", CAMERA, "--episodes", "0,0"], "name an episode twice"),
        (["--camera", CAMERA, "--episodes", "0", "--into-dataset", str(tmp_path / "c")], "every"),
        (["--camera", CAMERA, "-o", str(spec)], "also an input"),
        (["--camera", CAMERA, "-o", str(root / "meta" / "info.json")], "inside the input"),
        (["--camera", CAMERA, "-o", str(root / "data" / "new.parquet")], "inside the input"),
        (["--camera", CAMERA, "-o", str(out), "--into-dataset", str(root / "copy")], "inside"),
        # -o inside the copy-to-be: refused before labelling, nothing created (it was
        # "'cp' exists" after writing cp, or an empty cp/meta/ left behind)
        (
            [
                "--camera",
                CAMERA,
                "-o",
                str(tmp_path / "cp"),
                "--into-dataset",
                str(tmp_path / "cp"),
            ],
            "lies inside --into-dataset",
        ),
        (
            [
                "--camera",
                CAMERA,
                "-o",
                str(tmp_path / "cq" / "meta" / "r.parquet"),
                "--into-dataset",
                str(tmp_path / "cq"),
            ],
            "lies inside --into-dataset",
        ),
    ]
    info = (root / "meta" / "info.json").read_bytes()
    for extra, message in bad:
        assert main(["-q", "label", str(spec), str(root), *extra]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "cp").exists() and not (tmp_path / "cq").exists()
    assert (root / "meta" / "info.json").read_bytes() == info  # the dataset is untouched
    assert not (root / "data" / "new.parquet").exists()
    with pytest.raises(SystemExit) as exit_:  # a usage error, from argparse
        main(["-q", "label", str(spec), str(root), "--camera", CAMERA, "--batch", "0"])
    assert exit_.value.code == 2 and "integer >= 1" in capsys.readouterr().err
    video = next((root / "videos").rglob("*.mp4"))
    video.write_bytes(b"\x00" * 1000)
    assert main(["-q", "label", str(spec), str(root), "--camera", CAMERA, "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be" in err[0]
    assert pq.read_table(out).num_rows == 126  # the previous sidecar is untouched
    assert not parts_dir(out).exists()  # nothing finished, nothing left behind


def test_label_with_the_onnx_backend_equals_torch(dataset, spec, tmp_path, capsys):
    pytest.importorskip("onnxruntime", reason="the 'onnx' extra (pip install 'lfd-nemo[onnx]')")
    graph = tmp_path / "reward.onnx"
    assert main(["-q", "export", str(spec), "-o", str(graph)]) == 0
    work = tmp_path / "spec"  # the onnx backend reads the graph next to the spec
    work.mkdir()
    for f in spec.parent.iterdir():
        if f.is_file() or f.name == "detectors":
            (work / f.name).symlink_to(f)
    (work / "reward.onnx").symlink_to(graph)
    out = {}
    for backend, s in (("torch", spec), ("onnx", work / spec.name)):
        out[backend] = tmp_path / f"{backend}.parquet"
        args = ["-q", "label", str(s), str(dataset), "--camera", CAMERA, "--episodes", "0"]
        assert main([*args, "-o", str(out[backend]), "--backend", backend]) == 0
    t, o = (pq.read_table(out[k]) for k in ("torch", "onnx"))
    # the graph is fp32; the torch CLI autocasts to bf16 where the CPU has it
    from lfd_nemo.model import resolve_precision

    atol = 1e-4 if resolve_precision("auto") == "fp32" else 2e-2
    reward = {k: np.asarray(v.column("reward")) for k, v in (("torch", t), ("onnx", o))}
    np.testing.assert_allclose(reward["onnx"], reward["torch"], atol=atol)
    assert np.ptp(reward["torch"]) > 0
    if atol < 1e-3:
        np.testing.assert_array_equal(
            np.asarray(o.column("success")), np.asarray(t.column("success"))
        )


def test_a_full_disk_names_the_part_and_leaves_no_folder(dataset, spec, tmp_path, capsys):
    """pyarrow's ENOSPC message names no file: `label` says which one, in one line."""
    out = tmp_path / "r.parquet"

    def full(table, where, **kwargs):
        raise OSError("Error writing bytes to file. Detail: [errno 28] No space left on device")

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(pq, "write_table", full)
        rc = main(["-q", "label", str(spec), str(dataset), "--camera", CAMERA, "-o", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert "cannot write label part" in err[0] and "episode_000000.parquet" in err[0], err
    assert not out.exists() and not parts_dir(out).exists()


def test_an_unwritable_copy_folder_is_refused_before_labelling(dataset, spec, tmp_path, capsys):
    out = tmp_path / "new" / "r.parquet"  # in a folder that does not exist yet
    (tmp_path / "a_file").write_text("")
    copy = tmp_path / "a_file" / "labelled"  # its folder cannot be made: a file is in the way
    args = ["-q", "label", str(spec), str(dataset), "--camera", CAMERA, "-o", str(out)]
    assert main([*args, "--into-dataset", str(copy)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--into-dataset folder" in err[0], err
    assert not out.exists() and not parts_dir(out).exists()  # refused before any labelling
    assert not out.parent.exists()  # nor was -o's folder made for nothing
