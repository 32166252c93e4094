from __future__ import annotations

import datetime
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import write_frame_folder

from lfd_nemo.config import TaskConfig
from lfd_nemo.errors import InputError


@pytest.fixture
def videos(tmp_path) -> Path:
    """A folder with object videos (frame folders), a hand video and three demos."""
    frame = np.full((2, 8, 10, 3), 120, np.uint8)
    for name in (
        "objects/cow",
        "objects/cube",
        "objects/hand",
        "demos/d_02",
        "demos/d_01",
        "demos/d_03",
    ):
        write_frame_folder(tmp_path / name, frame)
    (tmp_path / "tasks").mkdir()
    return tmp_path


def write_task(root: Path, **overrides) -> Path:
    data = {
        "name": "cow_top",
        "description": "move the cow",
        "objects": {"cow": "../objects/cow", "cube": "../objects/cube"},
        "negatives": ["../objects/hand"],
        "demonstrations": ["../demos/d_*"],
        "relevance_px": 10,
        "detector": {"steps": 5},
    }
    for k, v in overrides.items():
        if v is KeyError:
            data.pop(k)
        else:
            data[k] = v
    p = root / "tasks" / "task.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def test_load_resolves_paths_and_globs(videos):
    task = TaskConfig.load(write_task(videos))
    assert task.name == "cow_top" and task.description == "move the cow"
    assert task.objects == {"cow": videos / "objects/cow", "cube": videos / "objects/cube"}
    assert task.demonstrations == [videos / f"demos/d_0{i}" for i in (1, 2, 3)]  # sorted
    assert task.negatives == [videos / "objects/hand"]
    assert task.relevance_px == 10.0 and isinstance(task.relevance_px, float)
    assert task.train_config().steps == 5
    assert task.negatives_for("cow") == [videos / "objects/cube", videos / "objects/hand"]
    assert task.negatives_for("cube") == [videos / "objects/cow", videos / "objects/hand"]
    with pytest.raises(KeyError):
        task.negatives_for("horse")


def test_defaults(videos):
    p = write_task(
        videos, negatives=KeyError, relevance_px=KeyError, detector=KeyError, description=KeyError
    )
    task = TaskConfig.load(p)
    assert task.negatives == [] and task.relevance_px == 10.0 and task.detector == {}
    assert task.description == ""


def test_single_string_demonstration(videos):
    task = TaskConfig.load(write_task(videos, demonstrations="../demos/d_01"))
    assert task.demonstrations == [videos / "demos/d_01"]


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"colour": "red"}, "unknown key 'colour' at the top level"),
        ({"name": KeyError}, "missing required key 'name'"),
        ({"objects": KeyError}, "missing required key 'objects'"),
        ({"demonstrations": KeyError}, "missing required key 'demonstrations'"),
        ({"name": "Cow Top"}, "'name' 'Cow Top' is not a valid name"),
        ({"name": "cow\n"}, "'name' 'cow\\n' is not a valid name"),  # `$` matched before "\n"
        ({"objects": {"Big Cow": "../objects/cow"}}, "object name 'Big Cow' in 'objects'"),
        # unquoted YAML that is no text: said so, with the fix (was "123 is not a valid name")
        ({"name": 123}, "'name' is not text: YAML reads it as a number (123); write the name in q"),
        ({"name": datetime.date(2024, 1, 1)}, "YAML reads it as a date (2024-01-01)"),
        ({"objects": {False: "../objects/cow"}}, "an object name in 'objects' is not text: YAML r"),
        ({"objects": ["../objects/cow"]}, "'objects' must be a non-empty mapping"),
        (
            {"objects": {"cow": "../objects/horse"}},
            "'objects.cow' video '../objects/horse' not found",
        ),
        ({"objects": {"cow": 3}}, "'objects.cow' must be a video path"),
        (
            {"demonstrations": ["../demos/x_*"]},
            "'demonstrations[0]' glob '../demos/x_*' matches no files",
        ),
        ({"demonstrations": []}, "'demonstrations' is empty"),
        ({"demonstrations": {"a": 1}}, "'demonstrations' must be a list"),
        ({"negatives": ["../objects/none"]}, "'negatives[0]' video '../objects/none' not found"),
        ({"relevance_px": "ten"}, "'relevance_px' must be a number"),
        ({"relevance_px": True}, "'relevance_px' must be a number"),
        ({"relevance_px": -1}, "'relevance_px' must be >= 0"),
        ({"detector": [1]}, "'detector' must be a mapping"),
        ({"detector": {"stepz": 3}}, "section 'detector': unknown detector config key(s) 'stepz'"),
        ({"detector": {"steps": -3}}, "section 'detector': detector config 'steps' = -3"),
        # accepted, and trained for ever (the other integers had upper bounds already)
        ({"detector": {"steps": 10**23}}, "'steps' = 100000000000000000000000 is invalid: use at"),
        ({"detector": {"d_max": 10**9}}, "'d_max' = 1000000000 is invalid: use at most 1000000"),
        ({"schema": True}, "'schema' is True"),
        ({"schema": 2}, "'schema' is 2 but this version reads schema 1"),
    ],
)
def test_errors_name_the_key(videos, overrides, message):
    p = write_task(videos, **overrides)
    with pytest.raises(InputError) as err:
        TaskConfig.load(p)
    text = str(err.value)
    assert message in text
    assert "\n" not in text
    assert str(p) in text


def test_file_errors(tmp_path):
    with pytest.raises(InputError, match="task file '.*nope.yaml' not found"):
        TaskConfig.load(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(InputError, match="is not valid YAML"):
        TaskConfig.load(bad)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(InputError, match="must be a YAML mapping"):
        TaskConfig.load(empty)


def test_undecodable_video_fails_early(videos):
    (videos / "demos" / "d_04.mp4").write_bytes(b"this is not a video")
    p = write_task(videos, demonstrations=["../demos/d_01", "../demos/d_04.mp4"])
    with pytest.raises(InputError, match=r"'demonstrations': video '.*d_04.mp4' cannot be decoded"):
        TaskConfig.load(p)
    assert TaskConfig.load(p, check_videos=False).demonstrations[-1].name == "d_04.mp4"


def test_bundled_tasks_parse(root):
    for p in sorted((root / "tasks").glob("*.yaml")):
        if not (root / "demos" / "objects").exists():
            pytest.skip("bundled demos not rendered")
        try:
            task = TaskConfig.load(p, check_videos=False)
        except InputError as err:
            if "not found" in str(err) or "matches no files" in str(err):
                pytest.skip(f"bundled demos incomplete: {err}")
            raise
        assert task.name == p.stem
