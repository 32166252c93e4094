"""Contact sheets of the bundled videos: a grid of frames with captions and ground-truth points.

`python -m lfd_nemo.sim.contact [DEMOS] [DOCS]` writes `DOCS/contact_tabletop.png` and
`DOCS/contact_bin.png` from the rendered videos and their ground truth. A filled green dot
is a visible object's ground-truth point, a red ring an occluded (not visible) one.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import cv2
import numpy as np

CAPTION_H = 34  # px of caption under each tile
SCALE = 1.25  # tiles are drawn at 1.25x the video size


def _frame(video: Path, index: int) -> np.ndarray:
    cap = cv2.VideoCapture(str(video))
    try:
        cap.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, frame = cap.read()
    finally:
        cap.release()
    if not ok:
        raise ValueError(f"cannot read frame {index} of {video}")
    return frame  # BGR


def _pick(gt: dict, rule: str) -> int:
    """A frame index by rule: "first", "last", "held:<obj>", "hidden", "mid"."""
    n = gt["num_frames"]
    if rule == "first":
        return 0
    if rule == "last":
        return n - 1
    if rule == "mid":
        return n // 2
    if rule.startswith("held:"):
        obj = gt["objects"][rule[5:]]
        idx = [i for i in range(n) if obj["held"][i] and obj["visible"][i]]
        return idx[len(idx) // 3] if idx else n // 2
    if rule == "hidden":  # a frame where some object is occluded
        for i in range(n // 4, n):
            if any(not o["visible"][i] for o in gt["objects"].values()):
                return i
        return n // 2
    if rule == "hand_only":
        hx = np.asarray(gt["hand"]["xy"])
        inside = np.nonzero((hx[:, 0] > 40) & (hx[:, 0] < 280) & (hx[:, 1] > 40))[0]
        return int(inside[len(inside) // 2]) if len(inside) else n // 2
    raise ValueError(rule)


def _tile(demos: Path, rel: str, rule: str, caption: str) -> np.ndarray:
    gt = json.loads((demos / rel).with_suffix(".json").read_text())
    i = _pick(gt, rule)
    img = _frame((demos / rel).with_suffix(".mp4"), i)
    img = cv2.resize(img, None, fx=SCALE, fy=SCALE, interpolation=cv2.INTER_LINEAR)
    for obj in gt["objects"].values():
        x, y = (int(round((v + 0.5) * SCALE - 0.5)) for v in obj["xy"][i])
        if obj["visible"][i]:
            cv2.circle(img, (x, y), 4, (0, 0, 0), -1, cv2.LINE_AA)
            cv2.circle(img, (x, y), 3, (0, 230, 0), -1, cv2.LINE_AA)
        else:
            cv2.circle(img, (x, y), 5, (0, 0, 255), 2, cv2.LINE_AA)
    bar = np.full((CAPTION_H, img.shape[1], 3), 255, np.uint8)
    cv2.putText(bar, f"{rel} #{i}", (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (80, 80, 80), 1)
    cv2.putText(bar, caption, (4, 29), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1)
    return np.concatenate([img, bar], axis=0)


def _grid(tiles: list[np.ndarray], cols: int) -> np.ndarray:
    h, w = tiles[0].shape[:2]
    rows = -(-len(tiles) // cols)
    sheet = np.full((rows * (h + 4), cols * (w + 4), 3), 255, np.uint8)
    for k, t in enumerate(tiles):
        r, c = divmod(k, cols)
        sheet[r * (h + 4) : r * (h + 4) + h, c * (w + 4) : c * (w + 4) + w] = t
    return sheet


TABLETOP = [
    ("objects/cable.mp4", "held:cable", "the hand carries the cable"),
    ("objects/cow.mp4", "held:cow", "the hand carries the cow"),
    ("objects/cube.mp4", "held:cube", "the hand carries the cube"),
    ("objects/marker.mp4", "held:marker", "the hand carries the marker"),
    ("objects/phone.mp4", "held:phone", "the hand carries the phone"),
    ("objects/hand_only.mp4", "hand_only", "hand only, no object"),
    ("test/rearrange.mp4", "hidden", "rearranging; red ring = occluded"),
    ("test/rearrange.mp4", "mid", "rearranging all five"),
    ("cow_top/demo_01.mp4", "first", "cow_top demo 1: first frame"),
    ("cow_top/demo_01.mp4", "last", "cow_top demo 1: cow at top centre"),
    ("cow_top/demo_02.mp4", "first", "cow_top demo 2: first frame"),
    ("cow_top/demo_02.mp4", "last", "cow_top demo 2: cow at top centre"),
    ("all_top_left/demo_01.mp4", "first", "all_top_left demo 1: first frame"),
    ("all_top_left/demo_01.mp4", "last", "all_top_left demo 1: all top left"),
    ("all_top_left/demo_02.mp4", "first", "all_top_left demo 2: first frame"),
    ("all_top_left/demo_02.mp4", "last", "all_top_left demo 2: all top left"),
]

BIN = [
    ("bin/objects/ball.mp4", "first", "ball alone in the bin"),
    ("bin/objects/bottle.mp4", "mid", "bottle, arm sweeping"),
    ("bin/objects/bowl.mp4", "mid", "small bowl, arm sweeping"),
    ("bin/objects/cup.mp4", "mid", "cup, arm sweeping"),
    ("bin/objects/big_bowl.mp4", "mid", "large bowl, arm sweeping"),
    ("bin/test/sweep.mp4", "first", "test: all five in the bin"),
    ("bin/test/sweep.mp4", "hidden", "test: red ring = occluded"),
    ("bin/test/sweep.mp4", "last", "test: last frame"),
]


def write_contact_sheets(demos: Path, docs: Path) -> list[Path]:
    """Write the tabletop and bin contact sheets (those whose videos exist)."""
    docs.mkdir(parents=True, exist_ok=True)
    written = []
    for name, entries in (("tabletop", TABLETOP), ("bin", BIN)):
        if not all((demos / rel).exists() for rel, _, _ in entries):
            continue
        tiles = [_tile(demos, rel, rule, cap) for rel, rule, cap in entries]
        out = docs / f"contact_{name}.png"
        cv2.imwrite(str(out), _grid(tiles, 4), [cv2.IMWRITE_PNG_COMPRESSION, 9])
        written.append(out)
    return written


if __name__ == "__main__":
    demos_dir = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("demos")
    docs_dir = Path(sys.argv[2]) if len(sys.argv) > 2 else Path("docs")
    for p in write_contact_sheets(demos_dir, docs_dir):
        sys.stdout.write(f"{p}\n")
