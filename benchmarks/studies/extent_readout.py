"""The study behind the extent head's defaults (issue 13): which trunk, which readout.

For one seed, takes trained trunks from a detector cache (the previous default, trained
without the extent loss, and the new default, trained with it: ``w_extent`` 0 / 1), fits
the extent head on each exactly as `lfd_nemo.train.train_detector` does
(`lfd_nemo.extent.fit_extent_head`), and scores several readouts on the held-out test
frames:

- ``point``: the location map's soft-argmax (the detector before issue 13);
- ``mask_centroid``: the probability-weighted centroid of the head's mask part at the peak
  (the default readout), ``iou_mask`` its box's IoU;
- ``reg_centroid`` / ``iou_reg``: the head's per-cell centroid and box regression, averaged
  over that part;
- ``peak_centroid`` / ``iou_peak``: the same regression read at the 3x3 cells of the peak.

Settings: the tabletop test video (error = distance to the true centre, % of the diagonal)
and the real clip on every split of `benchmarks.real_study.SPLITS` (distance to the
silhouette's centroid). ``--weak`` overrides the hysteresis level (`extent.readout_level`),
``--no-limit`` lets it grow beyond the object's typical size (`extent_readout.GROWTH_LIMIT`).

One-off (not in ``run_all``); the records it made are in ``benchmarks/studies/extent_readout/``
(see docs/method.md, "Choosing the extent readout")::

    python -m benchmarks.studies.extent_readout tabletop --seed 0 --cache-dir CACHE --w-extent 1
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

from benchmarks.accuracy import (
    _frames_digest,
    _inits,
    demo_settings,
    eval_frames,
    normalised_errors,
)
from benchmarks.baselines import load_ground_truth
from benchmarks.real_clip import REAL_CLIP, inside_box, label_clip
from benchmarks.real_study import SPLITS, box_iou
from lfd_nemo import extent as ex
from lfd_nemo import extent_readout
from lfd_nemo.batches import val_mask
from lfd_nemo.detector import Detector
from lfd_nemo.model import (
    SpatialEncoder,
    autocast,
    box_to_pixels,
    soft_argmax,
    spatial_softmax,
    to_input,
    z_to_pixels,
)
from lfd_nemo.pipeline import fingerprint
from lfd_nemo.train import TrainConfig
from lfd_nemo.video import Video, file_digest, read_video

ROOT = Path(__file__).resolve().parents[2]


def load_trunk(cache: Path, pos, negs, cfg: TrainConfig, digest) -> Detector | None:
    """The cached detector's network without its extent head (the fingerprint of `cfg`, or
    of the same config without the keys added since, for caches made before them)."""
    for drop in ((), ("w_extent",), ("extent", "w_extent")):
        d = cfg.to_dict()
        for k in drop:
            d.pop(k)
        pt = cache / "detectors" / f"{fingerprint(digest(pos), [digest(n) for n in negs], d)}.pt"
        if pt.is_file():
            meta = json.loads(pt.with_suffix(".json").read_text())
            m = meta["model"]
            state = torch.load(pt, weights_only=True)
            net = SpatialEncoder(m["depth"], m["channels"], half_blocks=m.get("half_blocks", 0))
            net.load_state_dict({k: v for k, v in state.items() if not k.startswith("extent.")})
            return Detector(net, tuple(m["input_size"]), meta["threshold"])
    return None


def readouts(det: Detector, frames: np.ndarray, size: tuple[int, int], weak: float) -> dict:
    """Every readout of the study on ``frames`` (network size), in pixels of ``size``."""
    head = det.model.extent
    with torch.inference_mode(), autocast(det.precision):
        parts = [
            det.model.features(to_input(np.ascontiguousarray(frames[i : i + 256])))
            for i in range(0, len(frames), 256)
        ]
        logits = torch.cat([det.model.head(f)[:, 0].float() for f in parts])
        out = torch.cat([head(f) for f in parts])
    point = soft_argmax(spatial_softmax(logits)).numpy()
    res = {"point": z_to_pixels(point, size)}
    centre, box, _ = ex.read_extent(logits, out, weak)
    res["mask_centroid"], res["mask_box"] = z_to_pixels(centre, size), box_to_pixels(box, size)
    n, h, w = logits.shape
    peak = logits.reshape(n, -1).argmax(dim=1).numpy()
    o = out.numpy()
    prob = 1 / (1 + np.exp(-o[:, 0]))
    rows, cols = np.mgrid[0:h, 0:w] + 0.5
    reg_c, reg_b, pk_c, pk_b = (np.zeros((n, k)) for k in (2, 4, 2, 4))
    for i in range(n):
        r, c = divmod(int(peak[i]), w)
        part = ex.object_part(prob[i], (r, c), weak)
        win = np.zeros((h, w), bool)
        win[max(0, r - 1) : r + 2, max(0, c - 1) : c + 2] = True
        for cells, cen, bx in (
            (part if part is not None else win, reg_c, reg_b),
            (win, pk_c, pk_b),
        ):
            wt = prob[i][cells] / prob[i][cells].sum()
            d = np.exp(o[i, 1:5][:, cells])
            x, y = cols[cells], rows[cells]
            cen[i] = [
                ((x + o[i, 5][cells]) * wt).sum() * 2 / w - 1,
                ((y + o[i, 6][cells]) * wt).sum() * 2 / h - 1,
            ]
            e = [(x - d[0]) * wt, (y - d[1]) * wt, (x + d[2]) * wt, (y + d[3]) * wt]
            bx[i] = [
                e[0].sum() * 2 / w - 1,
                e[1].sum() * 2 / h - 1,
                e[2].sum() * 2 / w - 1,
                e[3].sum() * 2 / h - 1,
            ]
    res["reg_centroid"], res["reg_box"] = z_to_pixels(reg_c, size), box_to_pixels(reg_b, size)
    res["peak_centroid"], res["peak_box"] = z_to_pixels(pk_c, size), box_to_pixels(pk_b, size)
    return res


def fit(det: Detector, pos: Video, negs: list[Video], cfg: TrainConfig) -> dict:
    t0 = time.perf_counter()
    det.model.extent, f = ex.fit_extent_head(
        det.model, torch.from_numpy(pos.frames), [torch.from_numpy(n.frames) for n in negs],
        ~val_mask(len(pos), cfg.val_fraction), det.precision, cfg.seed,
    )  # fmt: skip
    return {
        "fit_s": round(time.perf_counter() - t0, 1),
        **f.to_dict(),
        "weak": ex.readout_level(det.model.extent),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.studies.extent_readout")
    parser.add_argument("setting", choices=("tabletop", "real"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--cache-dir", type=Path, required=True)
    parser.add_argument("--w-extent", type=float, default=1.0)
    parser.add_argument("--weak", type=float, help="hysteresis level (default: the calibrated one)")
    parser.add_argument(
        "--no-limit", action="store_true", help="hysteresis not bounded by the typical size"
    )
    parser.add_argument("--out", type=Path, help="append JSON lines here")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.no_limit:
        extent_readout.GROWTH_LIMIT = float("inf")  # object_part reads it from there
    cfg = TrainConfig.from_dict({"seed": args.seed, "w_extent": args.w_extent})
    rows = []
    if args.setting == "real":
        labels0 = label_clip()
        small = read_video(REAL_CLIP, cfg.input_size((labels0.width, labels0.height)))
        for split in SPLITS:
            labels = dataclasses.replace(labels0, test_visitors=list(SPLITS[split]))
            pi, ni, ti = labels.split()
            pos = Video(small.frames[pi], small.original_size, small.fps, small.path)
            neg = Video(small.frames[ni], small.original_size, small.fps, small.path)
            det = load_trunk(args.cache_dir, pos, [neg], cfg, lambda v: _frames_digest(v.frames))
            if det is None:
                continue
            row = {"setting": "real", "split": split, **fit(det, pos, [neg], cfg)}
            person = ti[labels.present[ti]]
            r = readouts(det, small.frames[person], small.original_size, args.weak or row["weak"])
            truth, gbox = labels.xy[person], labels.box[person]
            diag = math.hypot(labels.width, labels.height)
            for k in ("point", "mask_centroid", "reg_centroid", "peak_centroid"):
                row[k] = float(100 * (np.linalg.norm(r[k] - truth, axis=1) / diag).mean())
            row["inside"] = float(100 * inside_box(r["mask_centroid"], gbox).mean())
            for k in ("mask", "reg", "peak"):
                row[f"iou_{k}"] = float(box_iou(r[f"{k}_box"], gbox).mean())
            rows.append(row)
    else:
        st = demo_settings(ROOT)["tabletop"]
        truth = load_ground_truth(st.ground_truth)
        for obj in truth.objects:
            pp, nps = st.training_videos(obj, list(truth.objects))
            det = load_trunk(args.cache_dir, pp, nps, cfg, file_digest)
            if det is None:
                continue
            pos, negs = read_video(pp, det.input_size), [read_video(n, det.input_size) for n in nps]
            row = {"setting": "tabletop", "object": obj, **fit(det, pos, negs, cfg)}
            test = read_video(st.test_video, det.input_size)
            r = readouts(det, test.frames, test.original_size, args.weak or row["weak"])
            fr = eval_frames(
                truth.objects[obj], truth.segments, _inits({"methods": {}}, obj, truth)
            )
            gt = truth.objects[obj]
            for k in ("point", "mask_centroid", "reg_centroid", "peak_centroid"):
                row[k] = float(100 * normalised_errors(r[k][fr], gt.xy[fr], truth.diagonal).mean())
            gb = gt.box[fr]
            ok = np.isfinite(gb).all(axis=1)
            for k in ("mask", "reg", "peak"):
                row[f"iou_{k}"] = float(box_iou(r[f"{k}_box"][fr][ok], gb[ok]).mean())
            rows.append(row)
    for row in rows:
        row.update(
            seed=args.seed, w_extent=args.w_extent, weak_override=args.weak, limit=not args.no_limit
        )
        print(json.dumps({k: round(v, 3) if isinstance(v, float) else v for k, v in row.items()}))
        if args.out:
            args.out.parent.mkdir(parents=True, exist_ok=True)
            with args.out.open("a") as fh:
                fh.write(json.dumps(row) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
