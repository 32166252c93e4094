from __future__ import annotations

import json
import os

import pytest

from lfd_nemo.errors import InputError
from lfd_nemo.fileio import write_json_atomic
from lfd_nemo.spec import (
    GOAL_SCHEMA,
    REWARD_SCHEMA,
    DemoEntry,
    EndDetection,
    FrameSize,
    GoalSpec,
    GoalStats,
    ObjectGoal,
    RewardSpec,
    RewardTerm,
    StartStats,
)


def make_goal() -> GoalSpec:
    cow = ObjectGoal(
        relevant=True,
        motion_px=83.4,
        start=StartStats(mean=(100.25, 150.5), std=(12.0, 3.5)),
        goal=GoalStats(
            mean=(160.0, 40.125),
            std=(2.0, 1.0),
            cov=((4.0, 0.5), (0.5, 1.0)),
            three_sigma=(6.0, 3.0),
        ),
        demos=[
            DemoEntry(
                video="demos/cow_top/demo_01.mp4",
                first=EndDetection(xy=(99.0, 151.0), confidence=3.25, frame=0),
                last=EndDetection(
                    xy=(161.0, 40.0), confidence=2.5, frame=117, note="not detected in frame 119"
                ),
            ),
            DemoEntry(
                video="demos/cow_top/demo_02.mp4",
                first=EndDetection(xy=(80.0, 120.0), confidence=3.0, frame=0),
                last=EndDetection(xy=(220.0, 90.0), confidence=2.0, frame=99),
                outlier=True,
            ),
        ],
        notes=["demo_01.mp4: not detected in frame 119"],
    )
    ghost = ObjectGoal(
        relevant=False,
        motion_px=None,
        start=None,
        goal=None,
        demos=[
            DemoEntry(
                video="demos/cow_top/demo_01.mp4",
                first=EndDetection(None, None, None, "not detected near the first frame"),
                last=EndDetection(None, None, None, "not detected near the last frame"),
            )
        ],
        notes=["never detected in any demonstration: no location"],
    )
    return GoalSpec(
        task="cow_top",
        frame_size=FrameSize(320, 240),
        relevance_px=10.0,
        objects={"cow": cow, "ghost": ghost},
    )


def make_reward() -> RewardSpec:
    return RewardSpec(
        task="cow_top",
        frame_size=FrameSize(320, 240),
        detectors={"cow": "detectors/cow.pt"},
        terms=[RewardTerm("cow", (160.0, 40.125), ((64.0, 0.5), (0.5, 64.0)), 1.0)],
        min_std_px=8.0,
    )


def test_goal_round_trip_exact(tmp_path):
    g = make_goal()
    assert GoalSpec.from_json(g.to_json()) == g
    g.save(tmp_path / "goal.json")
    assert GoalSpec.load(tmp_path / "goal.json") == g
    assert (tmp_path / "goal.json").read_text() == g.to_json()


def test_specs_saved_with_a_byte_order_mark_load(tmp_path):
    """Windows editors (Notepad) save UTF-8 with a byte-order mark: the spec is the same."""
    for spec, name in ((make_goal(), "goal.json"), (make_reward(), "reward.json")):
        p = tmp_path / name
        p.write_bytes(b"\xef\xbb\xbf" + spec.to_json().encode("utf-8"))
        assert type(spec).load(p) == spec


def test_goal_json_layout_matches_design():
    d = json.loads(make_goal().to_json())
    assert d["schema"] == GOAL_SCHEMA == "lfd-nemo/goal/1"
    assert d["frame_size"] == {"width": 320, "height": 240}
    cow = d["objects"]["cow"]
    assert set(cow) >= {"relevant", "motion_px", "start", "goal", "demos"}
    assert set(cow["start"]) == {"mean", "std"}
    assert set(cow["goal"]) == {"mean", "std", "cov", "three_sigma"}
    assert cow["goal"]["cov"] == [[4.0, 0.5], [0.5, 1.0]]
    demo = cow["demos"][0]
    assert demo["video"] == "demos/cow_top/demo_01.mp4"
    assert demo["first"] == {"xy": [99.0, 151.0], "confidence": 3.25, "frame": 0}
    assert "outlier" not in demo  # written only where true (an extension of DESIGN.md)
    assert cow["demos"][1]["outlier"] is True
    ghost = d["objects"]["ghost"]
    assert ghost["goal"] is None and ghost["motion_px"] is None
    assert ghost["demos"][0]["first"]["xy"] is None


def test_reward_round_trip_exact(tmp_path):
    r = make_reward()
    assert RewardSpec.from_json(r.to_json()) == r
    r.save(tmp_path / "reward.json")
    assert RewardSpec.load(tmp_path / "reward.json") == r
    d = json.loads(r.to_json())
    assert d["schema"] == REWARD_SCHEMA == "lfd-nemo/reward/1"
    assert d["terms"][0] == {
        "object": "cow",
        "mean": [160.0, 40.125],
        "cov": [[64.0, 0.5], [0.5, 64.0]],
        "weight": 1.0,
    }
    assert d["success"]["sigma"] == 3.0 and "3-sigma" in d["reward"]


def _mutate(d: dict, path: list, value) -> dict:
    node = d
    for k in path[:-1]:
        node = node[k]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        (["schema"], "lfd-nemo/goal/0", "schema is 'lfd-nemo/goal/0', expected 'lfd-nemo/goal/1'"),
        (["task"], KeyError, "missing field 'task'"),
        (["frame_size", "width"], -3, "'frame_size.width' must be a positive integer"),
        (["objects", "cow", "relevant"], "yes", "'objects.cow.relevant' must be true or false"),
        (
            ["objects", "cow", "goal", "mean"],
            [1.0],
            "'objects.cow.goal.mean' must be a list [x, y]",
        ),
        (["objects", "cow", "goal", "cov"], KeyError, "missing field 'objects.cow.goal.cov'"),
        (["objects", "cow", "motion_px"], "far", "'objects.cow.motion_px' must be a finite number"),
        (
            ["objects", "cow", "demos", 0, "last", "frame"],
            1.5,
            "'objects.cow.demos[0].last.frame' must be an integer or null",
        ),
        (["objects", "cow", "demos", 1, "outlier"], "no", "'objects.cow.demos[1].outlier'"),
    ],
)
def test_goal_validation_names_the_field(path, value, message):
    d = _mutate(make_goal().to_dict(), path, value)
    with pytest.raises(InputError) as err:
        GoalSpec.from_dict(d)
    assert message in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        # a goal spec where a reward spec goes: said as such, not "write it with this version"
        (["schema"], "lfd-nemo/goal/1", "it is a goal spec (goal.json), not a reward spec"),
        (["schema"], "lfd-nemo/detector/1", "it is a detector's metadata (DET.json), not a"),
        (["schema"], "lfd-nemo/reward/0", "expected 'lfd-nemo/reward/1'"),
        (["terms", 0, "cov"], [[1.0, 0.0], [0.0, -1.0]], "symmetric positive definite"),
        (["terms", 0, "weight"], 0.0, "'terms[0].weight' must be > 0"),
        (["detectors"], {}, "no entry for it"),
        (["min_std_px"], KeyError, "missing field 'min_std_px'"),
    ],
)
def test_reward_validation_names_the_field(path, value, message):
    d = _mutate(make_reward().to_dict(), path, value)
    with pytest.raises(InputError, match=None) as err:
        RewardSpec.from_dict(d)
    assert message in str(err.value)


def test_load_errors(tmp_path):
    with pytest.raises(InputError, match="not found: run 'lfd-nemo extract"):
        GoalSpec.load(tmp_path / "nope.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(InputError, match="is not valid JSON"):
        RewardSpec.load(bad)


def test_atomic_write_leaves_no_temp_and_keeps_old_on_failure(tmp_path):
    p = tmp_path / "x.json"
    write_json_atomic(p, {"a": 1})
    assert json.loads(p.read_text()) == {"a": 1}
    with pytest.raises(ValueError):
        write_json_atomic(p, {"a": float("nan")})  # not JSON: nothing replaced
    assert json.loads(p.read_text()) == {"a": 1}
    assert [f.name for f in tmp_path.iterdir()] == ["x.json"]
    umask = os.umask(0)
    os.umask(umask)
    assert p.stat().st_mode & 0o777 == 0o666 & ~umask  # not mkstemp's private 0600


def test_lerobot_demo_entry_round_trip_and_errors():
    import dataclasses

    from lfd_nemo.spec import EpisodeRef

    g = make_goal()
    ref = EpisodeRef(dataset="data/ds", episode_index=3, camera="observation.images.top")
    cow = g.objects["cow"]
    demo = dataclasses.replace(cow.demos[0], video="data/ds/episode_000003", lerobot=ref)
    g = dataclasses.replace(
        g, objects={**g.objects, "cow": dataclasses.replace(cow, demos=[demo, *cow.demos[1:]])}
    )
    assert GoalSpec.from_json(g.to_json()) == g
    d = json.loads(g.to_json())
    entry = d["objects"]["cow"]["demos"][0]
    assert entry["lerobot"] == {
        "dataset": "data/ds",
        "episode_index": 3,
        "camera": "observation.images.top",
    }
    assert "lerobot" not in d["objects"]["cow"]["demos"][1]  # written only when set
    entry["lerobot"]["episode_index"] = -1
    with pytest.raises(InputError, match="lerobot.episode_index"):
        GoalSpec.from_dict(d)


# ------------------------------------------------------------- goal frames (issue 15)


def test_goal_frame_is_written_and_old_files_read_as_image():
    d = make_goal().to_dict()
    assert d["objects"]["cow"]["frame"] == "image"
    del d["objects"]["cow"]["frame"]  # a goal.json of an earlier version
    assert GoalSpec.from_dict(d).objects["cow"].relative_to is None


@pytest.mark.parametrize(
    ("frame", "message"),
    [
        ("cube", 'must be "image" or {"relative_to"'),
        ({"relative_to": "cow"}, "the object itself"),
        ({"relative_to": "ghost"}, "not an object with a goal"),
        ({"relative_to": "nobody"}, "not an object with a goal"),
    ],
)
def test_bad_goal_frame_is_named(frame, message):
    d = make_goal().to_dict()
    d["objects"]["cow"]["frame"] = frame
    d["objects"]["cow"]["relative_goal"] = d["objects"]["cow"]["goal"]
    with pytest.raises(InputError, match=message):
        GoalSpec.from_dict(d)


def test_relative_frame_needs_its_goal():
    d = make_goal().to_dict()
    d["objects"]["cow"]["frame"] = {"relative_to": "cow"}
    with pytest.raises(InputError, match="relative_goal is missing"):
        GoalSpec.from_dict(d)


# ------------------------------------------------------------- hostile hand edits


def _two_terms() -> dict:
    d = make_reward().to_dict()
    d["detectors"]["cube"] = "detectors/cube.pt"
    d["terms"].append({**d["terms"][0], "object": "cube"})
    return d


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        # det = inf - inf = NaN: not positive definite, and numpy cannot invert it
        (["terms", 0, "cov"], [[1e200, 1e200], [1e200, 1e200]], "'terms[0].cov' must be"),
        (["terms", 0, "cov"], [[1e200, 0.0], [0.0, 1e200]], "finite determinant"),  # det = inf
        (["terms", 0, "cov"], [[1e-170, 0.0], [0.0, 1e-170]], "finite determinant"),  # det = 0
        (["frame_size", "width"], 10**400, "'frame_size.width' must be a positive integer <="),
        (["frame_size", "height"], 100_001, "'frame_size.height' must be a positive integer <="),
        (["terms", 0, "object"], "c,o\nw", "'terms[0].object' must be an object name"),
        (["terms", 0, "relative_to"], "Cube", "'terms[0].relative_to' must be an object name"),
        (["detectors"], {"cow": "detectors/cow.pt", "a b": "x.pt"}, "'detectors' must be an"),
    ],
)
def test_reward_rejects_hostile_values(path, value, message):
    d = _mutate(make_reward().to_dict(), path, value)
    with pytest.raises(InputError) as err:
        RewardSpec.from_dict(d)
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_reward_weights_must_have_a_finite_sum():
    d = _two_terms()
    assert len(RewardSpec.from_dict(d).terms) == 2
    for t in d["terms"]:
        t["weight"] = 1e308  # each finite, their sum inf
    with pytest.raises(InputError, match=r"'terms\[\*\]\.weight' sum to inf"):
        RewardSpec.from_dict(d)


def test_frame_size_of_8k_video_is_fine():
    d = make_reward().to_dict()
    d["frame_size"] = {"width": 7680, "height": 4320}
    assert RewardSpec.from_dict(d).frame_size == FrameSize(7680, 4320)


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        (
            ["objects", "cow", "goal", "cov"],
            [[1e200, 1e200], [1e200, 1e200]],  # det = inf - inf = NaN
            "'objects.cow.goal.cov' must be a symmetric positive semi-definite 2x2 matrix",
        ),
        (["objects", "cow", "goal", "cov"], [[1e200, 0.0], [0.0, 1e200]], "finite determinant"),
        (["frame_size", "width"], 10**400, "'frame_size.width' must be a positive integer <="),
    ],
)
def test_goal_rejects_hostile_values(path, value, message):
    d = _mutate(make_goal().to_dict(), path, value)
    with pytest.raises(InputError) as err:
        GoalSpec.from_dict(d)
    assert message in str(err.value)


@pytest.mark.parametrize("name", ["c,o\nw", "cow\n", "Cow", "", 3])
def test_goal_object_names_follow_the_task_rule(name):
    d = make_goal().to_dict()
    d["objects"] = {name: d["objects"]["cow"], "ghost": d["objects"]["ghost"]}
    with pytest.raises(InputError, match="field 'objects' must be an object name") as err:
        GoalSpec.from_dict(d)
    assert "\n" not in str(err.value)


def test_goal_reference_names_follow_the_task_rule():
    d = make_goal().to_dict()
    d["objects"]["cow"]["frame"] = {"relative_to": "gh,ost"}
    d["objects"]["cow"]["relative_goal"] = d["objects"]["cow"]["goal"]
    with pytest.raises(InputError, match=r"'objects\.cow\.frame\.relative_to' must be an object"):
        GoalSpec.from_dict(d)
    d["objects"]["cow"]["frame"] = "image"
    d["objects"]["cow"]["frame_scores"] = {"image": 1.0, "c,o": 2.0}
    with pytest.raises(InputError, match=r"'objects\.cow\.frame_scores' must be an object name"):
        GoalSpec.from_dict(d)
