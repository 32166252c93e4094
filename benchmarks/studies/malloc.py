"""The study behind `lfd_nemo.malloc` (2026-12-18): glibc's malloc reusing freed memory.

Trains default detectors of the demo world (``redraws`` off) once with
``LFD_NEMO_MALLOC=system`` (glibc as it is) and once with
`lfd_nemo.malloc.keep_freed_memory` (the default), each in a fresh process, one after the
other, and times `benchmarks.detect_speed` the same way. Each training prints its time and
what shows whether the network changed (threshold, last validation loss, a hash of the
weights and of its detections on the tabletop test video). Run on an idle machine::

    python -m benchmarks.studies.malloc [--objects cable cow] [--out DIR]

Record: ``benchmarks/studies/malloc/records.jsonl`` and the ``detect_speed_*.log`` next to
it (docs/method.md, Speed); ``detect_speed_cable.log`` is `benchmarks.detect_speed
--detector` on a trained cable detector (90x120), and the peak memory of ``memory_*.json``
is `benchmarks.memory`, both run by hand with and without ``LFD_NEMO_MALLOC=system``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

NAMES = ["cable", "cow", "cube", "marker", "phone"]  # the tabletop's objects
SETTINGS = {"reuse": {}, "system": {"LFD_NEMO_MALLOC": "system"}}
OUT = Path(__file__).with_suffix("")


def train_one(name: str) -> dict:
    """Train `name`'s default detector in this process; its time and fingerprints."""
    import torch

    from benchmarks.accuracy import demo_settings
    from lfd_nemo.malloc import keep_freed_memory
    from lfd_nemo.train import train_detector
    from lfd_nemo.train_config import TrainConfig

    setting = demo_settings()["tabletop"]
    positive, negatives = setting.training_videos(name, NAMES)
    t = time.perf_counter()
    det = train_detector(positive, negatives, TrainConfig(redraws=0))
    seconds = time.perf_counter() - t
    weights = b"".join(
        v.detach().float().numpy().tobytes() for v in det.model.state_dict().values()
    )
    d = det.detect_video(setting.test_video)
    detections = d.xy.tobytes() + d.confidence.tobytes() + d.box.tobytes()
    return {
        "object": name,
        "malloc_reused": keep_freed_memory(),
        "threads": torch.get_num_threads(),
        "seconds": round(seconds, 1),
        "train_seconds": det.metadata["train_seconds"],
        "input_size": list(det.input_size),
        "threshold": det.threshold,
        "val": det.metadata["val_losses"][-1],
        "weights_sha256": hashlib.sha256(weights).hexdigest()[:16],
        "detections_sha256": hashlib.sha256(detections).hexdigest()[:16],
    }


def _run(args: list[str], setting: str) -> str:
    env = {**os.environ, **SETTINGS[setting]}
    proc = subprocess.run([sys.executable, *args], env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(proc.stderr[-2000:])
    return proc.stdout


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--objects", nargs="+", choices=NAMES, default=["cable", "cow"])
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--train-one", choices=NAMES, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.train_one:
        print(json.dumps(train_one(args.train_one)))
        return
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "records.jsonl").open("a") as records:
        for setting in ["system", "reuse"]:
            log = _run(["-m", "benchmarks.detect_speed"], setting)
            (args.out / f"detect_speed_{setting}.log").write_text(log)
            print(f"--- detect_speed, malloc {setting}\n{log}", flush=True)
        for name in args.objects:
            for setting in ["system", "reuse"]:
                out = _run(["-m", "benchmarks.studies.malloc", "--train-one", name], setting)
                r = {"study": "malloc", "setting": setting, **json.loads(out.splitlines()[-1])}
                records.write(json.dumps(r) + "\n")
                records.flush()
                print(json.dumps(r), flush=True)


if __name__ == "__main__":
    main()
