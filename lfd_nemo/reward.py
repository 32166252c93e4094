"""The learned reward: how close each relevant object is to its demonstrated goal.

Formula (also written into every reward.json). For the relevant objects ``i`` with goal mean
``mu_i`` and covariance ``S_i`` (the demos' goal covariance with every standard deviation
floored at ``min_std_px``), and the location ``p_i`` that object i's detector finds in the
image (mapped to the demo frame size)::

    d_i^2  = (p_i - mu_i)^T S_i^-1 (p_i - mu_i)       # squared Mahalanobis distance
    r_i    = exp(-d_i^2 / (2 * 3^2))                  # 0 if object i is not detected
    reward = sum_i w_i r_i / sum_i w_i                # in [0, 1]
    success = all_i (detected_i and d_i <= 3)

A goal relative to a reference object ``ref_i`` (issue 15, `lfd_nemo.frames`) scores the
offset instead: ``p_i`` above is ``p_i - p_ref_i``, both detected in the same image, ``mu_i``
and ``S_i`` are the demos' offsets' mean and (floored) covariance, and the term is 0 and
success false when either object is not detected.

``r_i`` is the (unnormalised) Gaussian likelihood of the location under the *3-sigma*
covariance ``9 S_i``: 1 at the goal mean, exp(-1/2) = 0.61 on the 3-sigma ellipse, smooth
everywhere and bounded in [0, 1]. The floor keeps the reward informative when every
demonstration put the object on the same pixel: without it ``S_i`` would be (near) singular
and ``r_i`` a needle. A task with no relevant object has reward 0 and never succeeds.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lfd_nemo.coords import other_aspect
from lfd_nemo.errors import InputError
from lfd_nemo.spec import FrameSize, GoalSpec, RewardSpec, RewardTerm

if TYPE_CHECKING:
    from lfd_nemo.detector import Detections, Detector
    from lfd_nemo.onnx_backend import OnnxGraph

logger = logging.getLogger(__name__)

REWARD_SIGMA = 3.0  # the reward's Gaussian is that of the 3-sigma goal ellipse
MIN_STD_FRACTION = 0.02  # default floor on goal std: this fraction of the frame diagonal
MIN_STD_PX = 2.0  # ... but at least this many pixels
BATCH = 256  # frames per detector call (a call costs much more than a frame)


def default_min_std(frame_size: FrameSize) -> float:
    """Default floor on goal standard deviations (px): 2 % of the frame diagonal, >= 2 px.

    For 320x240 frames that is 8 px, so the smallest success ellipse has a 24 px radius.
    """
    return max(MIN_STD_PX, MIN_STD_FRACTION * math.hypot(frame_size.width, frame_size.height))


def floor_cov(cov: np.ndarray, min_std: float) -> np.ndarray:
    """Floor the standard deviations of a covariance along its principal axes.

    Args:
        cov: ``(2, 2)`` symmetric positive semi-definite, px^2.
        min_std: Smallest allowed standard deviation along any axis, px (> 0).

    Returns:
        ``(2, 2)`` symmetric positive definite: eigenvalues clamped to ``>= min_std^2``,
        eigenvectors kept, so a covariance that is already wide enough is unchanged.
    """
    c = np.asarray(cov, dtype=np.float64)
    c = 0.5 * (c + c.T)
    evals, evecs = np.linalg.eigh(c)
    evals = np.maximum(evals, float(min_std) ** 2)
    out = evecs @ np.diag(evals) @ evecs.T
    # Round away the eigen-decomposition's ~1e-15 noise (a floored circle is exactly diagonal).
    return np.round(0.5 * (out + out.T), 9) + 0.0  # + 0.0: no "-0.0" in reward.json


def mahalanobis(xy: np.ndarray, mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Mahalanobis distance of locations to a Gaussian.

    Args:
        xy: ``(N, 2)`` px.
        mean: ``(2,)`` px.
        cov: ``(2, 2)`` px^2, positive definite.

    Returns:
        ``(N,)`` float64, in standard deviations.
    """
    d = np.asarray(xy, dtype=np.float64).reshape(-1, 2) - np.asarray(mean, dtype=np.float64)
    sol = np.linalg.solve(np.asarray(cov, dtype=np.float64), d.T).T  # (N, 2)
    with np.errstate(over="ignore"):  # a distance too large for a float is inf: reward 0
        return np.sqrt(np.maximum((d * sol).sum(axis=1), 0.0))


def term_value(distance: np.ndarray, present: np.ndarray) -> np.ndarray:
    """``r = exp(-d^2 / (2 * 3^2))`` where present, else 0. Shapes ``(N,)`` -> ``(N,)``."""
    d = np.asarray(distance, dtype=np.float64)
    r = np.exp(-0.5 * (d / REWARD_SIGMA) ** 2)
    return np.where(np.asarray(present, dtype=bool), r, 0.0)


def build_reward_spec(
    goal: GoalSpec, detectors: Mapping[str, str], min_std_px: float | None = None
) -> RewardSpec:
    """The reward spec of a goal spec: one term per relevant object with a known goal.

    Args:
        goal: The goal spec.
        detectors: Object name -> detector checkpoint path relative to the spec's folder;
            only the relevant objects' entries are kept.
        min_std_px: Floor on goal standard deviations (px); default `default_min_std`.
    """
    floor = default_min_std(goal.frame_size) if min_std_px is None else float(min_std_px)
    terms = []
    for name in goal.relevant_objects:
        o = goal.objects[name]
        g = o.frame_goal  # the image-frame goal, or the offsets to the reference
        if g is None:  # relevant implies both ends were found somewhere, so g exists
            continue
        cov = floor_cov(np.array(g.cov), floor)
        terms.append(
            RewardTerm(
                object=name,
                mean=g.mean,
                cov=((float(cov[0, 0]), float(cov[0, 1])), (float(cov[0, 1]), float(cov[1, 1]))),
                weight=1.0,
                relative_to=o.relative_to,
            )
        )
    # an object whose motion is unknown is `extract`'s error (ExtractError), not this warning
    if not terms and all(o.motion_px is not None for o in goal.objects.values()):
        logger.warning("task %s has no relevant object: its reward is 0 everywhere", goal.task)
    needed = list(dict.fromkeys([t.object for t in terms] + reference_objects(terms)))
    return RewardSpec(
        task=goal.task,
        frame_size=goal.frame_size,
        detectors={n: detectors[n] for n in needed},
        terms=terms,
        min_std_px=floor,
        sigma=REWARD_SIGMA,
    )


def reference_objects(terms: Sequence[RewardTerm]) -> list[str]:
    """The reference objects of relative terms, in term order, each once."""
    return list(dict.fromkeys(t.relative_to for t in terms if t.relative_to is not None))


def needed_objects(spec: RewardSpec) -> list[str]:
    """Every object the reward detects: the terms' objects, then their references."""
    return list(dict.fromkeys([t.object for t in spec.terms] + reference_objects(spec.terms)))


@dataclass(frozen=True)
class RewardResult:
    """The reward of N frames and what it is made of.

    Attributes:
        reward: ``(N,) float64`` in [0, 1].
        terms: Object -> ``(N,) float64`` term ``r_i`` in [0, 1].
        success: ``(N,) bool``.
        xy: Object -> ``(N, 2) float64`` detected location in demo-frame pixels (the terms'
            objects, then their reference objects).
        present: Object -> ``(N,) bool`` (the same objects).
        distance: Object -> ``(N,) float64`` Mahalanobis distance to the goal (std units;
            of the offset to the reference for a relative term).
    """

    reward: np.ndarray
    terms: dict[str, np.ndarray]
    success: np.ndarray
    xy: dict[str, np.ndarray]
    present: dict[str, np.ndarray]
    distance: dict[str, np.ndarray]


class RewardFunction:
    """A dense reward and a success test from a reward spec and its detectors.

    ``rf(image) -> float``, ``rf.terms(image)``, ``rf.success(image)`` for one
    ``(H, W, 3) uint8`` RGB image; ``rf.rewards``, ``rf.terms_batch``, ``rf.success_batch``
    and ``rf.evaluate`` for ``(N, H, W, 3)``. Images of another size than the spec's
    ``frame_size`` are fine: locations are mapped to the demo frame's pixels. Images of
    another aspect ratio are most likely another camera's, where the goal is somewhere else:
    they are scored too, with one warning (the first such image's size).

    Two backends give the same values: ``"torch"`` (the `Detector` objects) and ``"onnx"``
    (one exported graph run by onnxruntime, `lfd_nemo.onnx_backend`; see `from_spec`).

    Args:
        spec: The reward spec.
        detectors: Object -> its detector (torch backend); may be empty with `graph`.
        graph: An exported reward graph holding every term's detector (onnx backend).
    """

    def __init__(
        self,
        spec: RewardSpec,
        detectors: Mapping[str, Detector],
        graph: OnnxGraph | None = None,
    ) -> None:
        have = detectors if graph is None else graph.detectors
        missing = [n for n in needed_objects(spec) if n not in have]
        if missing:
            raise InputError(f"no detector given for reward term '{missing[0]}'")
        self.spec = spec
        self.detectors = dict(detectors)
        self.graph = graph
        self.backend = "torch" if graph is None else "onnx"
        self._means = {t.object: np.array(t.mean, dtype=np.float64) for t in spec.terms}
        self._covs = {t.object: np.array(t.cov, dtype=np.float64) for t in spec.terms}
        self._weights = {t.object: float(t.weight) for t in spec.terms}
        self._refs = {t.object: t.relative_to for t in spec.terms}
        self._aspect_said = False  # `_check_aspect` warns once

    @classmethod
    def from_spec(
        cls,
        path: str | Path,
        backend: str = "torch",
        *,
        graph: str | Path | None = None,
        threads: int | None = None,
    ) -> RewardFunction:
        """Load reward.json and the detectors it names (paths relative to its folder).

        Args:
            path: The reward spec.
            backend: ``"torch"``: the detectors' ``.pt`` files; ``"onnx"``: the graph that
                ``lfd-nemo export reward.json -o reward.onnx`` wrote, run by onnxruntime
                (``pip install 'lfd-nemo[onnx]'``); both give the same rewards.
            graph: The onnx backend's graph; default the spec's name with ``.onnx``
                (``reward.json`` -> ``reward.onnx``).
            threads: The onnx backend's onnxruntime threads (None: ``$OMP_NUM_THREADS``
                where set, else onnxruntime's default).

        Raises:
            InputError: Missing or invalid spec, missing detector file or graph, a graph
                exported from other detectors, onnxruntime missing, an unknown backend.
        """
        p = Path(path)
        if backend not in ("torch", "onnx"):
            raise InputError(f"reward backend must be 'torch' or 'onnx', got {backend!r}")
        if graph is not None and backend != "onnx":
            raise InputError(f"an ONNX graph ('{graph}') is for backend='onnx', not {backend!r}")
        spec = RewardSpec.load(p)
        if backend == "onnx":
            from lfd_nemo.onnx_backend import load_reward_graph

            return cls(spec, {}, load_reward_graph(p, spec, graph, threads))
        from lfd_nemo.detector import Detector

        detectors = {}
        for name in needed_objects(spec):
            det_path = p.parent / spec.detectors[name]
            if not det_path.is_file():
                raise InputError(
                    f"reward spec '{p}': detector '{det_path}' of object '{name}' not found: "
                    f"run 'lfd-nemo extract' again or fix 'detectors.{name}'"
                )
            det = Detector.load(det_path)
            want = spec.detector_fingerprints.get(name)
            have = det.metadata.get("fingerprint")
            if want is not None and have != want:
                raise InputError(
                    f"reward spec '{p}' was made with detector {str(want)[:12]} of object "
                    f"'{name}' but '{det_path}' is detector {str(have)[:12]}: the folder "
                    f"mixes two runs; run 'lfd-nemo extract' again"
                )
            detectors[name] = det
        return cls(spec, detectors)

    @property
    def objects(self) -> list[str]:
        """The relevant objects, one reward term each."""
        return [t.object for t in self.spec.terms]

    def from_locations(
        self, xy: Mapping[str, np.ndarray], present: Mapping[str, np.ndarray]
    ) -> RewardResult:
        """The reward of detected locations (already in demo-frame pixels).

        Args:
            xy: Object -> ``(N, 2)`` px, for the terms' objects and their references.
            present: Object -> ``(N,)`` bool, the same objects.
        """
        n = len(next(iter(present.values()))) if present else 0
        terms, dist = {}, {}
        total = np.zeros(n)
        success = np.ones(n, dtype=bool) if self.spec.terms else np.zeros(n, dtype=bool)
        for name in self.objects:
            pres = np.asarray(present[name], dtype=bool)
            p = np.asarray(xy[name], dtype=np.float64).reshape(-1, 2)
            ref = self._refs[name]
            if ref is not None:  # the offset from the reference, detected in the same image
                pres = pres & np.asarray(present[ref], dtype=bool)
                p = p - np.asarray(xy[ref], dtype=np.float64).reshape(-1, 2)
            dist[name] = mahalanobis(p, self._means[name], self._covs[name])
            terms[name] = term_value(dist[name], pres)
            total += self._weights[name] * terms[name]
            success &= pres & (dist[name] <= self.spec.sigma)
        wsum = sum(self._weights.values())
        reward = total / wsum if wsum > 0 else total
        return RewardResult(
            reward=reward,
            terms=terms,
            success=success,
            xy={k: np.asarray(xy[k], dtype=np.float64) for k in needed_objects(self.spec)},
            present={k: np.asarray(present[k], dtype=bool) for k in needed_objects(self.spec)},
            distance=dist,
        )

    def evaluate(self, images: np.ndarray) -> RewardResult:
        """Detect the relevant objects and compute reward, terms and success.

        Args:
            images: ``(N, H, W, 3) uint8`` RGB (or one ``(H, W, 3)`` image, treated as N=1).
        """
        imgs = np.asarray(images)
        if imgs.ndim == 3:
            imgs = imgs[None]
        if imgs.ndim != 4 or imgs.shape[-1] != 3:
            raise InputError(f"reward needs RGB images (N, H, W, 3), got shape {imgs.shape}")
        h, w = imgs.shape[1:3]
        if h == 0 or w == 0:
            raise InputError(f"reward needs images of at least 1x1 pixels, got shape {imgs.shape}")
        self._check_aspect(w, h)
        n = len(imgs)
        if not self.objects or n == 0:
            empty = {k: np.zeros(n) for k in self.objects}
            return RewardResult(
                np.zeros(n),
                dict(empty),
                np.zeros(n, dtype=bool),
                {k: np.zeros((n, 2)) for k in self.objects},
                {k: np.zeros(n, dtype=bool) for k in self.objects},
                dict(empty),
            )
        sx = self.spec.frame_size.width / w
        sy = self.spec.frame_size.height / h
        found = self._detect(imgs)
        xy, present = {}, {}
        for name in needed_objects(self.spec):
            parts = found[name]
            p = np.concatenate([d.xy for d in parts]).astype(np.float64)  # (N, 2) image px
            # Pixel centres scale about the frame's corner: x' + 0.5 = (x + 0.5) * W' / W.
            xy[name] = np.stack([(p[:, 0] + 0.5) * sx - 0.5, (p[:, 1] + 0.5) * sy - 0.5], axis=1)
            present[name] = np.concatenate([d.present for d in parts]).astype(bool)
        return self.from_locations(xy, present)

    def _check_aspect(self, w: int, h: int) -> None:
        """Warn, once per reward function (a robot's loop, random crops), where `w` x `h`
        has another aspect ratio than the demonstrations' frames (`coords.other_aspect`)."""
        if self._aspect_said:
            return
        fw, fh = self.spec.frame_size.width, self.spec.frame_size.height
        if other_aspect((w, h), (fw, fh)):
            self._aspect_said = True
            logger.warning(
                "reward of task %s: %dx%d images, but its demonstrations are %dx%d (another "
                "aspect ratio: another camera, or a crop?): the goal is in the demonstrations' "
                "camera frame, so score images of that camera",
                self.spec.task,
                w,
                h,
                fw,
                fh,
            )

    def _detect(self, imgs: np.ndarray) -> dict[str, list[Detections]]:
        """Object -> its detections of `imgs`, `BATCH` frames at a time, on this backend."""
        needed = needed_objects(self.spec)
        found: dict[str, list[Detections]] = {k: [] for k in needed}
        for i in range(0, len(imgs), BATCH):
            chunk = imgs[i : i + BATCH]
            if self.graph is not None:  # one run of the graph detects every object
                dets = self.graph.detect(chunk)
            else:
                dets = {k: self.detectors[k].detect(chunk) for k in needed}
            for k in needed:
                found[k].append(dets[k])
        return found

    def _one(self, image: np.ndarray, batched: str) -> RewardResult:
        """`evaluate` of exactly one ``(H, W, 3)`` image; a batch is an error, not frame 0."""
        img = np.asarray(image)
        if img.ndim == 4:
            raise InputError(
                f"this takes one (H, W, 3) RGB image, got shape {img.shape}: for a batch "
                f"(N, H, W, 3) use rf.{batched}(frames) or rf.evaluate(frames)"
            )
        if img.ndim == 3 and img.shape[0] == 3 and img.shape[-1] != 3:
            raise InputError(
                f"this takes one (H, W, 3) RGB image, got shape {img.shape}: channels first? "
                f"use image.transpose(1, 2, 0)"
            )
        if img.ndim != 3 or img.shape[-1] != 3:
            raise InputError(
                f"this takes one (H, W, 3) RGB image, got shape {img.shape}: convert it to RGB "
                f"(a grey image: cv2.cvtColor(image, cv2.COLOR_GRAY2RGB); RGBA: image[..., :3])"
            )
        return self.evaluate(img)

    def __call__(self, image: np.ndarray) -> float:
        """Reward of one ``(H, W, 3) uint8`` RGB image, in [0, 1] (batches: `rewards`)."""
        return float(self._one(image, "rewards").reward[0])

    def terms(self, image: np.ndarray) -> dict[str, float]:
        """Per relevant object, its term ``r_i`` in [0, 1] for one image (`terms_batch`)."""
        res = self._one(image, "terms_batch")
        return {k: float(v[0]) for k, v in res.terms.items()}

    def success(self, image: np.ndarray) -> bool:
        """Every relevant object detected and inside its 3-sigma goal ellipse (one image;
        batches: `success_batch`)."""
        return bool(self._one(image, "success_batch").success[0])

    def rewards(self, images: np.ndarray) -> np.ndarray:
        """``(N,) float64`` rewards of ``(N, H, W, 3) uint8`` images."""
        return self.evaluate(images).reward

    def terms_batch(self, images: np.ndarray) -> dict[str, np.ndarray]:
        """Object -> ``(N,) float64`` terms of ``(N, H, W, 3) uint8`` images."""
        return self.evaluate(images).terms

    def success_batch(self, images: np.ndarray) -> np.ndarray:
        """``(N,) bool`` success of ``(N, H, W, 3) uint8`` images."""
        return self.evaluate(images).success
