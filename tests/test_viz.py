from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
from rerun.chunk import RrdReader

from lfd_nemo.detector import Detections
from lfd_nemo.goals import DemoEnds
from lfd_nemo.reward import build_reward_spec
from lfd_nemo.spec import (
    DemoEntry,
    EndDetection,
    FrameSize,
    GoalSpec,
    GoalStats,
    ObjectGoal,
    StartStats,
)
from lfd_nemo.viz import (
    DetectorRecord,
    ellipse_points,
    recorded_entities,
    recorded_views,
    write_recording,
)
from lfd_nemo.viz_colors import PALETTE, clash, object_colors
from lfd_nemo.viz_layout import _overlap, label_box, layout, place_labels, training_title


@pytest.mark.parametrize(
    ("cov", "k", "radii"),
    [
        ([[4.0, 0.0], [0.0, 1.0]], 3.0, (6.0, 3.0)),
        ([[1.0, 0.0], [0.0, 9.0]], 1.0, (1.0, 3.0)),
    ],
)
def test_ellipse_points_axis_aligned(cov, k, radii):
    pts = ellipse_points((10.0, 20.0), np.array(cov), k=k, n=400)
    assert pts.shape == (401, 2)
    np.testing.assert_allclose(pts[0], pts[-1])
    d = pts - [10.0, 20.0]
    np.testing.assert_allclose(np.abs(d[:, 0]).max(), radii[0], rtol=1e-3)
    np.testing.assert_allclose(np.abs(d[:, 1]).max(), radii[1], rtol=1e-3)
    # every point is exactly k standard deviations away
    m = np.sqrt(np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d))
    np.testing.assert_allclose(m, k, rtol=1e-9)


# ------------------------------------------------------------------------------ colours


def test_clash_hue_not_grey():
    red = np.full((10, 3), (220, 30, 30), np.uint8)
    grey = np.full((10, 3), (128, 128, 128), np.uint8)
    assert clash(red, (255, 40, 40)) > 0.5
    assert clash(red, (0, 220, 255)) == 0.0  # cyan is opposite red
    assert 0.0 < clash(red, (210, 95, 0)) < clash(red, (255, 40, 40))  # orange: partly
    assert clash(grey, (255, 40, 40)) == 0.0  # grey, black and white clash with nothing
    assert clash(np.zeros((0, 3), np.uint8), (255, 40, 40)) == 0.0


def test_object_colors_avoid_the_objects_own_colours():
    red = np.full((50, 3), (220, 30, 30), np.uint8)
    magenta = np.full((50, 3), (250, 40, 220), np.uint8)
    white = np.full((50, 3), (245, 245, 240), np.uint8)
    colors = object_colors(["cube", "cup", "cow"], {"cube": red, "cup": magenta, "cow": white})
    assert len(set(colors.values())) == 3
    assert clash(red, colors["cube"]) == 0.0
    assert clash(magenta, colors["cup"]) == 0.0
    assert set(colors.values()) == set(PALETTE[:3])  # no clash left: the palette's first colours
    # deterministic, and an object without pixels still gets a colour
    assert object_colors(["a", "b"], {}) == {"a": PALETTE[0], "b": PALETTE[1]}


def test_object_colors_reuse_the_palette_beyond_its_length():
    names = [f"o{i}" for i in range(len(PALETTE) + 2)]
    colors = object_colors(names, {})
    assert list(colors) == names
    assert len(set(colors.values())) == len(PALETTE)


# ------------------------------------------------------------------------------ recording


def make_run():
    frames = np.zeros((3, 24, 32, 3), np.uint8)
    frames[:, 5:8, 5:8] = 255
    demos = [
        DemoEnds("demos/d_01.mp4", frames, [0, 1, 2], frames, [19, 18, 17]),
        DemoEnds("demos/d_02.mp4", frames, [0, 1, 2], frames, [29, 28, 27]),
    ]

    def obj(relevant, fallback, note=None):
        entries = [
            DemoEntry(
                d.video,
                EndDetection((6.0, 6.0), 2.0, 0),
                EndDetection((20.0, 4.0), 2.5, d.last_indices[1 if fallback else 0], note),
            )
            for d in demos
        ]
        return ObjectGoal(
            relevant=relevant,
            motion_px=14.1 if relevant else 0.0,
            start=StartStats((6.0, 6.0), (0.0, 0.0)),
            goal=GoalStats((20.0, 4.0), (1.0, 0.5), ((1.0, 0.0), (0.0, 0.25)), (3.0, 1.5)),
            demos=entries,
        )

    goal = GoalSpec(
        task="t",
        frame_size=FrameSize(32, 24),
        relevance_px=10.0,
        objects={"cow": obj(True, True, "fallback"), "cube": obj(False, False)},
    )
    return goal, demos


META = {
    "losses": {"variation": [0.5, 0.4, 0.3], "presence": [1.0, 0.5, 0.2], "total": [3.0, 2.0, 1.5]},
    "val_losses": [[2, 1.8], [3, 1.6]],
    "best_step": 3,
    "best_restart": 1,
    "restarts": {"0": {"steps": 2}, "1": {"steps": 3}},
    "config": {"w_variation": 2.0, "w_presence": 5.0},
}


def records(box: bool = False):
    # rows: d_01 first, d_02 first, d_01 last, d_02 last
    xy = np.array([[6.0, 6.0], [6.0, 6.0], [20.0, 4.0], [20.0, 4.0]])
    conf = np.array([9.0, 9.0, 1.0, 9.0], np.float32)
    if box:
        ends = SimpleNamespace(
            xy=xy, confidence=conf, present=conf >= 5.0, box=np.tile([4.0, 4.0, 8.0, 8.0], (4, 1))
        )
    else:
        ends = Detections(xy, conf, conf >= 5.0)
    heat = np.full((4, 6, 8), 1 / 48, np.float32)
    return {
        "cow": DetectorRecord(5.0, META, ends, heat),
        "cube": DetectorRecord(5.0, {}, ends, None),  # no training curves: still a panel
    }


def chunks_of(path):
    return RrdReader(str(path)).stream().to_chunks()


def column(chunks, entity, name):
    out = []
    for c in chunks:
        if c.entity_path == entity:
            batch = c.to_record_batch()
            if name in batch.schema.names:
                out += batch.column(name).to_pylist()
    return out


@pytest.fixture
def recording(tmp_path):
    goal, demos = make_run()
    reward = build_reward_spec(goal, {"cow": "detectors/cow.pt", "cube": "detectors/cube.pt"})
    path = write_recording(
        tmp_path / "out" / "recording.rrd",
        goal,
        demos,
        reward=reward,
        detectors=records(),
        summary="# t",
    )
    return path


def test_recording_written_atomically(recording):
    assert recording.is_file()
    assert [p.name for p in recording.parent.iterdir()] == ["recording.rrd"]  # no temp file
    assert recording.stat().st_size < 2_000_000


def test_blueprint_in_the_file(recording):
    views = recorded_views(recording)
    by_origin = {v["origin"]: v for v in views}
    assert by_origin["goal"]["kind"] == "2D"
    assert by_origin["summary"]["kind"] == "TextDocument"
    for demo in ("d_01", "d_02"):
        for end in ("first", "last"):
            assert by_origin[f"demos/{demo}/{end}"]["kind"] == "2D"
    # every object gets its training panel, named with the kept restart when known
    assert by_origin["training/cow"]["kind"] == "TimeSeries"
    assert by_origin["training/cow"]["name"] == "cow: kept restart 1 of 2 at step 3"
    assert by_origin["training/cube"]["kind"] == "TimeSeries"
    assert len(views) == 1 + 1 + 4 + 2


def test_overlays_live_under_their_image(recording):
    entities = recorded_entities(recording)
    for demo in ("d_01", "d_02"):
        for end in ("first", "last"):
            image = f"/demos/{demo}/{end}/image"
            assert image in entities
            assert f"{image}/cow" in entities and f"{image}/cube" in entities
            assert f"{image}/heatmaps/cow" in entities
            assert f"{image}/heatmaps/cube" not in entities  # no heatmaps given for it
    # every demo entity is an image or lies under one, so any 2-D view shows the overlays
    for e in entities:
        if e.startswith("/demos/"):
            assert e.split("/")[4] == "image", e
    # the spec used fallback frame 18 for the cow's last location: a ring where it found it
    assert "/demos/d_01/last/image/cow/used" in entities
    assert "/demos/d_01/first/image/cow/used" not in entities
    for e in ["/goal/image", "/goal/image/cow/three_sigma", "/goal/image/cow/mean"]:
        assert e in entities, e
    assert "/goal/image/cow/demos" in entities  # arrows from each demo's start
    # not relevant: a marker, no ellipse, no success region
    assert "/goal/image/cube/where" in entities
    cube = {e for e in entities if e.startswith("/goal/image/cube/")}
    assert cube == {"/goal/image/cube/where", "/goal/image/cube/label"}


def test_frames_static_and_compressed(recording):
    chunks = chunks_of(recording)
    for c in chunks:
        if c.entity_path.startswith(("/demos/", "/goal/")):
            assert c.is_static, c.entity_path
    media = column(chunks, "/demos/d_01/first/image", "EncodedImage:media_type")
    assert media == [["image/jpeg"]]
    assert column(chunks, "/demos/d_01/first/image/heatmaps/cow", "EncodedImage:media_type") == [
        ["image/png"]
    ]
    # the heatmap (8x6 network cells) is scaled onto the 32x24 frame
    assert column(chunks, "/demos/d_01/first/image/heatmaps/cow", "Transform3D:scale") == [
        [[4.0, 4.0, 1.0]]
    ]


def test_detection_labels_say_present_or_absent(recording):
    chunks = chunks_of(recording)
    assert column(chunks, "/demos/d_01/first/image/cow/label", "Points2D:labels") == [["cow"]]
    # confidence 1 under the threshold 5 in d_01's last frame
    labels = column(chunks, "/demos/d_01/last/image/cow/label", "Points2D:labels")
    assert labels == [["cow absent"]]
    assert column(chunks, "/demos/d_01/last/image/cow", "confidence") == [[1.0]]
    assert column(chunks, "/demos/d_01/last/image/cow", "threshold") == [[5.0]]
    # pixel centre (6, 6) -> Rerun's pixel-area coordinates
    assert column(chunks, "/demos/d_01/first/image/cow", "Points2D:positions") == [[[6.5, 6.5]]]
    # one class per object, in task order
    (context,) = column(chunks, "/", "AnnotationContext:context")[0]
    labels = [(c["class_id"], c["class_description"]["info"]["label"]) for c in context]
    assert labels == [(1, "cow"), (2, "cube")]
    mean = column(chunks, "/goal/image/cow/label", "Points2D:labels")
    assert mean == [["cow: moved 14 px \u2265 10"]]
    assert column(chunks, "/goal/image/cube/label", "Points2D:labels") == [["cube: 0 px"]]


def test_goal_labels_say_a_failed_self_check(tmp_path):
    import dataclasses

    from lfd_nemo.agreement import self_check_note

    goal, demos = make_run()
    note = self_check_note({"agreement": 0.4})
    objects = {n: dataclasses.replace(o, notes=[*o.notes, note]) for n, o in goal.objects.items()}
    goal = dataclasses.replace(goal, objects=objects)
    chunks = chunks_of(write_recording(tmp_path / "r.rrd", goal, demos))
    mean = column(chunks, "/goal/image/cow/label", "Points2D:labels")
    assert mean == [["cow: moved 14 px \u2265 10, self-check failed"]]
    where = column(chunks, "/goal/image/cube/label", "Points2D:labels")
    assert where == [["cube: 0 px, self-check failed"]]


def test_boxes_drawn_when_detections_have_them(tmp_path):
    goal, demos = make_run()
    path = write_recording(tmp_path / "r.rrd", goal, demos, detectors=records(box=True))
    entities = recorded_entities(path)
    assert "/demos/d_01/first/image/cow/box" in entities
    assert "/demos/d_01/last/image/cow/box" not in entities  # absent there: no box


def test_training_panels(recording):
    chunks = chunks_of(recording)
    entities = recorded_entities(recording)
    for term in ("variation", "presence", "total", "validation", "kept"):
        assert f"/training/cow/{term}" in entities, term
    rows = [c for c in chunks if c.entity_path == "/training/cow/total" and not c.is_static]
    assert sum(c.num_rows for c in rows) == 3 and "step" in rows[0].timeline_names
    # weighted as trained, so the terms add up to the total
    assert column(chunks, "/training/cow/variation", "Scalars:scalars") == [[1.0], [0.8], [0.6]]
    names = column(chunks, "/training/cow/variation", "SeriesLines:names")
    assert names == [["cow: 2 x variation"]]
    assert column(chunks, "/training/cow/kept", "Scalars:scalars") == [[1.6]]
    assert column(chunks, "/training/cow/kept", "SeriesPoints:names") == [
        ["cow: kept: step 3, restart 1"]
    ]
    assert not any(e.startswith("/training/cube") for e in entities)


@pytest.mark.parametrize(
    ("anchors", "texts"),
    [
        ([(50.0, 50.0), (52.0, 50.0), (54.0, 51.0)], ["cow", "cube", "phone"]),  # a cluster
        ([(300.0, 10.0), (300.0, 12.0)], ["a long label near the edge", "another one"]),
    ],
)
def test_place_labels_keeps_labels_apart_and_in_the_frame(anchors, texts):
    spots = place_labels(anchors, texts, (320, 240), 1.0)
    boxes = [label_box(p, t, 1.0) for p, t in zip(spots, texts, strict=True)]
    for i, a in enumerate(boxes):
        assert a[0] >= 0 and a[2] <= 320 and a[1] >= 0 and a[3] <= 240
        assert not any(_overlap(a, b) for b in boxes[i + 1 :])
    # a label with room under its anchor stays there (Rerun's own spot)
    assert place_labels([(100.0, 100.0)], ["cow"], (320, 240), 1.0) == [(100.0, 100.0)]


def test_training_title_without_metadata():
    assert training_title("cube", {}) == "cube: training"


def test_layout_without_demos_or_detectors():
    goal, _ = make_run()
    assert layout(goal, [], {}) is not None


def test_relative_goal_drawn_around_the_reference(tmp_path):
    """Issue 15: a goal relative to the cube is drawn around the cube's detection in the
    backdrop and in every demo's last frame; the label says so."""
    goal, demos = make_run()
    cube_last = (10.0, 12.0)
    cube = dataclasses.replace(
        goal.objects["cube"],
        demos=[
            dataclasses.replace(e, last=EndDetection(cube_last, 2.0, 0))
            for e in goal.objects["cube"].demos
        ],
    )
    offset = GoalStats((10.0, -8.0), (1.0, 1.0), ((1.0, 0.0), (0.0, 1.0)), (3.0, 3.0))
    cow = dataclasses.replace(goal.objects["cow"], relative_to="cube", relative_goal=offset)
    goal = dataclasses.replace(goal, objects={"cow": cow, "cube": cube})
    reward = build_reward_spec(goal, {"cow": "detectors/cow.pt", "cube": "detectors/cube.pt"})
    path = write_recording(
        tmp_path / "recording.rrd", goal, demos, reward=reward, detectors=records(), summary="#"
    )
    entities = recorded_entities(path)
    assert "/goal/image/cow/relative_goal" in entities
    assert "/goal/image/cow/success" not in entities  # the success region is in offset space
    chunks = chunks_of(path)
    for demo in ("d_01", "d_02"):
        ent = f"/demos/{demo}/last/image/cow/relative_goal"
        assert ent in entities
        (strip,) = column(chunks, ent, "LineStrips2D:strips")[0]
        centre = np.mean(np.array(strip)[:-1], axis=0)  # closed ring: last point = first
        np.testing.assert_allclose(centre, np.add(cube_last, (10.0, -8.0)) + 0.5, atol=1e-3)
    assert "/demos/d_01/first/image/cow/relative_goal" not in entities


def test_demo_names_are_unique_in_the_recording():
    from lfd_nemo.viz_layout import demo_names

    assert demo_names(["d/demo_01.mp4", "d/demo_02.mp4"]) == ["demo_01", "demo_02"]
    # same stems in two folders (two LeRobot datasets), one episode seen by two cameras
    videos = ["a/demo_01.mp4", "b/demo_01.mp4", "ds/episode_000000", "ds/episode_000000"]
    names = demo_names(videos)
    assert len(set(names)) == 4 and names[:2] == ["a_demo_01", "b_demo_01"]


def test_no_display_needs_x11_or_wayland_outside_macos_and_windows(monkeypatch):
    import lfd_nemo.viz as viz

    for key in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(key, raising=False)
    for platform, needs in (("linux", True), ("freebsd14", True), ("darwin", False)):
        monkeypatch.setattr(viz.sys, "platform", platform)
        assert (viz.no_display() is not None) == needs, platform
    monkeypatch.setattr(viz.sys, "platform", "linux")
    monkeypatch.setenv("WAYLAND_DISPLAY", "wayland-0")
    assert viz.no_display() is None
