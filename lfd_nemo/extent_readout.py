"""The extent head's readout in numpy: the object's centre and box from the head's maps.

The half of `lfd_nemo.extent.read_extent` that needs no torch, so that the torch and ONNX
backends (`lfd_nemo.onnx_backend`) read boxes with the same code: the object is the
connected part of the head's mask at the location map's peak, with the object's other
pieces where that part is too small to be the whole object (`object_part`); its
probability-weighted centroid is the centre and its extent the box (`read_extent_at`).
"""

from __future__ import annotations

import cv2
import numpy as np

from lfd_nemo.motion import mask_box

MASK_LEVEL = 0.5  # the head's probability above which a cell belongs to the object
SEARCH_RADIUS = 2  # cells around the location map's peak searched for the object's mask
GROWTH_LIMIT = 1.5  # the part may grow (hysteresis, pieces) up to this times the typical size
EDGE_INSET = 0.5  # cells: the part's outermost cells are only partly the object (`part_edges`)
SPLIT_LEVELS = (0.6, 0.7, 0.8, 0.9, 0.95)  # a seed larger than the object is split at these


def object_part(
    prob: np.ndarray,
    peak: tuple[int, int],
    weak_level: float = MASK_LEVEL,
    size: tuple[float, float] | None = None,
) -> np.ndarray | None:
    """The object's cells in the head's mask: hysteresis from the peak, then its pieces.

    The part of ``prob > MASK_LEVEL`` at the peak (or the one with the most probability
    within `SEARCH_RADIUS` cells of it) is the seed; the object is the connected part of
    ``prob > weak_level`` that holds it, so clothes the head is less sure of (they match the
    wall) still join the head and legs it is sure of. Given the object's typical size, a
    seed larger than the object ever is is split at higher levels (`split_seed`: the hand
    holding it) or, where no level splits it, cut to the largest the object is
    (`crop_seed`: a neighbour the head is as sure of); a part grown larger than the object
    falls back to the seed, and a part (or seed) too small in height or width to be the
    object gathers its other pieces (`join_pieces`).

    Args:
        prob: ``(h, w)`` the head's mask probabilities.
        peak: ``(row, col)`` of the location map's strongest cell.
        weak_level: The hysteresis level (`readout_level`); `MASK_LEVEL`: none.
        size: The object's typical ``(rows, cols)`` (`ExtentFit.box_cells`): a part grown
            beyond `GROWTH_LIMIT` times it falls back to the seed; None: no limit and no
            pieces joined.

    Returns:
        ``(h, w) bool``, or None when no seed is found.
    """
    count, strong = cv2.connectedComponents((prob > MASK_LEVEL).astype(np.uint8), 8)
    if count <= 1:
        return None
    seed = _part_at(strong, prob, peak)
    if seed is None:
        return None
    if size is not None and size[0] > 0 and not _fits(mask_box(seed), size, GROWTH_LIMIT):
        seed = split_seed(prob, seed, peak, size)
        if not _fits(mask_box(seed), size, GROWTH_LIMIT):
            seed = crop_seed(prob, seed, peak, size)
    level = min(weak_level, MASK_LEVEL)
    _, weak = cv2.connectedComponents((prob > level).astype(np.uint8), 8)
    part = weak == weak[seed][0]
    if size is None or size[0] <= 0:
        return part
    if not _fits(mask_box(part), size, GROWTH_LIMIT):
        part = seed  # grown onto a neighbour or a shadow: larger than the object ever is
    return join_pieces(part, weak, strong, size)


def _part_at(labels: np.ndarray, prob: np.ndarray, peak: tuple[int, int]) -> np.ndarray | None:
    """The part of ``labels`` (connected parts, 0: none) at the peak, else the one with the
    most probability within `SEARCH_RADIUS` cells of it; None when none is that near."""
    r, c = peak
    k = int(labels[r, c])
    if k == 0:
        win = np.s_[
            max(0, r - SEARCH_RADIUS) : r + SEARCH_RADIUS + 1,
            max(0, c - SEARCH_RADIUS) : c + SEARCH_RADIUS + 1,
        ]
        near, p = labels[win].ravel(), prob[win].ravel()
        if not (near > 0).any():
            return None
        k = int(np.bincount(near, weights=p * (near > 0)).argmax())
    return labels == k


def split_seed(
    prob: np.ndarray, seed: np.ndarray, peak: tuple[int, int], size: tuple[float, float]
) -> np.ndarray:
    """A seed larger than the object ever is (`GROWTH_LIMIT` times its typical size), cut
    down to the part at the peak at the lowest of `SPLIT_LEVELS` where that part is within
    the object's sizes (typical size divided by and times `GROWTH_LIMIT`).

    The head puts some mask on what touches the object, the hand holding it or a neighbour
    in a heap, less surely than on the object: at a higher level the two come apart. Where
    no level separates them, or the part at the peak is already smaller than the object
    (a person's legs cut from their shadow on the floor), the seed stays whole.
    """
    for level in SPLIT_LEVELS:
        _, labels = cv2.connectedComponents((seed & (prob > level)).astype(np.uint8), 8)
        part = _part_at(labels, prob, peak)
        if part is None or _below(mask_box(part), size):
            break
        if _fits(mask_box(part), size, GROWTH_LIMIT):
            return part
    return seed


def crop_seed(
    prob: np.ndarray, seed: np.ndarray, peak: tuple[int, int], size: tuple[float, float]
) -> np.ndarray:
    """A seed that `split_seed` left whole and whose box is larger in area than the object's
    ever is (`GROWTH_LIMIT` squared times the typical box's), cut to the window of the
    largest the object is (`GROWTH_LIMIT` times its typical size) that holds the peak and
    the most of the seed's probability.

    The head can be as sure of a neighbour touching the object as of the object: in a heap,
    a cow's head and the white cap of the marker lying against it are one seed above 0.95.
    The object holds the peak and is no larger than the window, so the window that holds
    the peak and the most of the seed keeps the object and leaves out what lies beyond it.
    Only a box larger in area is cut: an object turned from how the training video showed
    it is taller or wider than its typical size, not larger (the tabletop cow standing
    across the table: 56 px tall against its typical 32, in 434 of 898 test frames with the
    seed cut by its height alone). A seed the window would empty (one found near the peak,
    not at it) is kept whole.
    """
    r0, c0, r1, c1 = mask_box(seed)
    if (r1 - r0 + 1) * (c1 - c0 + 1) <= GROWTH_LIMIT**2 * size[0] * size[1]:
        return seed
    cut = window_at(prob, seed, peak, size)
    return cut if cut.any() else seed


def window_at(
    prob: np.ndarray, seed: np.ndarray, peak: tuple[int, int], size: tuple[float, float]
) -> np.ndarray:
    """``seed`` cut to the window of `GROWTH_LIMIT` times ``size`` that holds ``peak`` and
    the most of the seed's probability (`crop_seed`); all of it where the frame is smaller."""
    h, w = prob.shape
    rows, cols = (min(n, max(1, int(GROWTH_LIMIT * s))) for n, s in zip((h, w), size, strict=True))
    top = np.arange(max(0, peak[0] - rows + 1), min(peak[0], h - rows) + 1)  # window origins
    left = np.arange(max(0, peak[1] - cols + 1), min(peak[1], w - cols) + 1)
    total = cv2.integral(np.where(seed, prob, 0.0))  # (h + 1, w + 1) float64 sums
    r, c = np.ix_(top, left)
    mass = total[r + rows, c + cols] - total[r, c + cols] - total[r + rows, c] + total[r, c]
    i, j = np.unravel_index(int(mass.argmax()), mass.shape)
    cut = np.zeros_like(seed)
    cut[top[i] : top[i] + rows, left[j] : left[j] + cols] = True
    return seed & cut


def _below(box: tuple[int, int, int, int], size: tuple[float, float]) -> bool:
    """Cells ``box`` are below the object's sizes (typical / `GROWTH_LIMIT`) in height or
    width: too small to be the whole object."""
    r0, c0, r1, c1 = box
    return r1 - r0 + 1 < size[0] / GROWTH_LIMIT or c1 - c0 + 1 < size[1] / GROWTH_LIMIT


def _fits(box: tuple[int, int, int, int], size: tuple[float, float], times: float) -> bool:
    """Cells ``box = (row0, col0, row1, col1)`` are at most `times` the size ``(rows, cols)``."""
    r0, c0, r1, c1 = box
    return r1 - r0 + 1 <= times * size[0] and c1 - c0 + 1 <= times * size[1]


def join_pieces(
    part: np.ndarray, weak: np.ndarray, strong: np.ndarray, size: tuple[float, float]
) -> np.ndarray:
    """A part too small in height or width to be the whole object, joined by the other
    pieces of the head's mask that fit with it in the largest the object is.

    The object's extent in each direction lies between its typical size divided by and times
    `GROWTH_LIMIT` (the bound the hysteresis already has). The head can be sure of an object
    in pieces: a person's head and legs, with a light shirt on the white wall between them
    that it never saw on the training visitors. The part at the peak is then one piece (the
    head; or the legs, as wide as the person but a third of their height), and its centre is
    a piece's centre. A part below the object's sizes in height or width gathers the other
    pieces: parts of ``prob > weak_level`` holding cells above `MASK_LEVEL`, like the part;
    the nearest join first, each only while the whole still fits in `GROWTH_LIMIT` times the
    typical size, so the mask the head puts on other things (a window, an object across the
    table) stays out. A part within the object's sizes is left alone (docs/method.md,
    "Joining an object's pieces").

    Args:
        part: ``(h, w) bool`` the part at the peak (`object_part`).
        weak: ``(h, w)`` int labels of the parts of ``prob > weak_level``.
        strong: ``(h, w)`` int labels of the parts of ``prob > MASK_LEVEL``.
        size: The object's typical ``(rows, cols)``.

    Returns:
        ``(h, w) bool``: the part and the pieces joined to it.
    """
    if not _below(mask_box(part), size):
        return part  # within the sizes the object takes: the whole of it
    return gather_pieces(part, weak, strong, size)


def gather_pieces(
    part: np.ndarray, weak: np.ndarray, strong: np.ndarray, size: tuple[float, float]
) -> np.ndarray:
    """`part` and the head's other pieces, nearest first (gap between the boxes, in cells),
    each joined only while the whole fits in `GROWTH_LIMIT` times the typical `size`; the
    arguments as `join_pieces`, which asks this of a part too small to be the object."""
    r0, c0, r1, c1 = mask_box(part)
    pieces = []
    for k in np.unique(weak[(strong > 0) & (weak > 0) & ~part]):
        piece = weak == k
        box = mask_box(piece)
        pr0, pc0, pr1, pc1 = box
        gap = max(pr0 - r1, r0 - pr1, 0) + max(pc0 - c1, c0 - pc1, 0)
        pieces.append((gap, int(k), box, piece))
    out = part.copy()
    for _, _, (pr0, pc0, pr1, pc1), piece in sorted(pieces, key=lambda g: g[:2]):
        joined = (min(r0, pr0), min(c0, pc0), max(r1, pr1), max(c1, pc1))
        if _fits(joined, size, GROWTH_LIMIT):
            out |= piece
            r0, c0, r1, c1 = joined
    return out


def part_edges(part: np.ndarray) -> np.ndarray:
    """The box of a part in cell units ``(left, top, right, bottom)``: through the centres of
    its outermost cells, not around them.

    A cell joins the object's mask when the object covers enough of it to change its colour
    (`lfd_nemo.motion.foreground` works at the network's resolution, and the head learns
    those masks), so the part's outermost cells are partly background: the object's edge
    lies inside them, half a cell in on average (`EDGE_INSET`). The outer cell edges made
    every box about a cell too wide and tall (tabletop, docs/method.md "Box edges through
    the outermost cells' centres"). A part one cell across keeps the middle half of it.

    Args:
        part: ``(h, w) bool``, not empty.

    Returns:
        ``(4,) float64`` edges in cells from the top-left corner of the map.
    """
    r0, c0, r1, c1 = mask_box(part)
    rows, cols = r1 - r0 + 1, c1 - c0 + 1
    dr, dc = min(EDGE_INSET, rows / 4), min(EDGE_INSET, cols / 4)
    return np.array([c0 + dc, r0 + dr, c1 + 1 - dc, r1 + 1 - dr], dtype=np.float64)


def read_extent_at(
    peak: np.ndarray,
    out: np.ndarray,
    weak_level: float = MASK_LEVEL,
    size: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`read_extent` given the location map's strongest cells: the numpy half that the
    torch and ONNX backends share (`lfd_nemo.onnx_backend`).

    Args:
        peak: ``(N,)`` int, the strongest cell of each location map, ``row * w + col``.
        out: ``(N, 7, h, w)`` float32 `ExtentHead` outputs.
        weak_level, size: As `read_extent`.
    """
    n, _, h, w = out.shape
    if n == 0:
        return np.zeros((0, 2)), np.zeros((0, 4)), np.zeros(0, dtype=bool)
    out = np.asarray(out, dtype=np.float32)
    with np.errstate(over="ignore"):  # exp(-logit) of a very negative logit is inf: prob 0
        prob = 1 / (1 + np.exp(-out[:, 0]))  # (N, h, w)
    rows, cols = np.mgrid[0:h, 0:w] + 0.5  # cell centres, in cell units from the top-left edge
    scale = np.array([w, h, w, h], dtype=np.float64)
    centre = np.empty((n, 2))
    box = np.empty((n, 4))
    found = np.zeros(n, dtype=bool)
    for i in range(n):
        r, c = divmod(int(peak[i]), w)
        part = object_part(prob[i], (r, c), weak_level, size)
        if part is not None:
            weight = prob[i][part] / prob[i][part].sum()  # (K,)
            xy = np.array([(cols[part] * weight).sum(), (rows[part] * weight).sum()])
            edges = part_edges(part)
            found[i] = True
        else:
            win = np.s_[max(0, r - 1) : r + 2, max(0, c - 1) : c + 2]
            o = out[i][:, win[0], win[1]]  # (7, <=3, <=3)
            x, y = cols[win], rows[win]
            d = np.exp(o[1:5])  # left, top, right, bottom
            edges = np.array(
                [(x - d[0]).mean(), (y - d[1]).mean(), (x + d[2]).mean(), (y + d[3]).mean()]
            )
            # the regression extrapolates; the object the detector sees is in the frame
            edges = np.clip(edges, 0, [w, h, w, h])
            xy = np.clip([(x + o[5]).mean(), (y + o[6]).mean()], edges[:2], edges[2:])
        box[i] = edges * 2 / scale - 1
        centre[i] = xy * 2 / scale[:2] - 1
    return centre, box, found
