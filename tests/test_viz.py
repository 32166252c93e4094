from __future__ import annotations

import numpy as np
import pytest
from rerun.chunk import RrdReader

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
from lfd_nemo.viz import ellipse_points, recorded_entities, write_recording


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


def test_recording_written_and_read_back(tmp_path):
    goal, demos = make_run()
    reward = build_reward_spec(goal, {"cow": "detectors/cow.pt", "cube": "detectors/cube.pt"})
    losses = {"cow": {"total": [3.0, 2.0, 1.5], "presence": [1.0, 0.5, 0.2]}}
    path = write_recording(
        tmp_path / "out" / "recording.rrd", goal, demos, reward=reward, losses=losses, summary="# t"
    )
    assert path.is_file()
    assert [p.name for p in path.parent.iterdir()] == ["recording.rrd"]  # no temp file left
    entities = recorded_entities(path)
    for e in [
        "/summary",
        "/demos/d_01/image",
        "/demos/d_01/detections",
        "/demos/d_02/image",
        "/goal/image",
        "/goal/cow/mean",
        "/goal/cow/three_sigma",
        "/goal/cow/success",
        "/goal/cow/motion",
        "/goal/cube/mean",
        "/goal/cube/three_sigma",
        "/training/cow/total",
        "/training/cow/presence",
    ]:
        assert e in entities, e
    assert "/goal/cube/success" not in entities  # not relevant: no reward term

    chunks = RrdReader(str(path)).stream().to_chunks()
    loss = [c for c in chunks if c.entity_path == "/training/cow/total"]
    assert sum(c.num_rows for c in loss) == 3 and "step" in loss[0].timeline_names
    images = [c for c in chunks if c.entity_path == "/demos/d_01/image"]
    # first frame 0, last frame 19 and the fallback frame 18 on the frame timeline
    assert sum(c.num_rows for c in images) == 3
    assert "frame" in images[0].timeline_names and "demo" in images[0].timeline_names
