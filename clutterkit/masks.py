"""Masks: compressed RLE through pycocotools, boxes, convex hulls and occlusion measures.

Conventions: a mask is a boolean (or 0/1 uint8) array of shape (H, W), row = y, column = x,
pixel (x, y) covering [x, x+1) × [y, y+1). Boxes are COCO ``[x, y, w, h]`` in pixels unless
a name says ``xyxy``. Areas are pixel counts of rasterised regions.

Overlap of sum (OoS), seed ``002_5fee67a01e17e683.txt`` Eq. 1: for regions C_1..C_n of an
image, ``OoS = 1 - |∪ C_i| / Σ |C_i|`` for n > 0 and 0 for n = 0. The seed (after Pose2Seg)
takes C_i as the bounding box or the convex hull of each *annotated* (visible) region; we
also compute it over the amodal masks, the exact occlusion measure a generator can afford.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
from pycocotools import mask as mask_utils


def _ones(mask: np.ndarray) -> np.ndarray:
    """A (H, W) mask as uint8 0/1: a view of a bool mask (same layout), else a new array."""
    return mask.view(np.uint8) if mask.dtype == bool else (mask != 0).view(np.uint8)


def rle_bytes(rle: dict) -> dict:
    """A compressed RLE with the bytes counts pycocotools' C functions take (str or bytes
    counts in; the same dict back when they are bytes already)."""
    counts = rle["counts"]
    if isinstance(counts, str):
        return {"size": list(rle["size"]), "counts": counts.encode("ascii")}
    return rle


def parse_rle_counts(counts: str | bytes) -> np.ndarray:
    """Run lengths of a compressed COCO RLE ``counts`` string: int64 (K,), checked.

    The format is pycocotools' (``maskApi.c`` ``rleToString``): each number is written in
    5-bit groups, least significant first, as the characters ``chr(48 + group)``, with
    0x20 set on every group but a number's last and 0x10 of the last group its sign; from
    the fourth number on, each is stored as its difference to the number two places earlier.
    Runs alternate 0s and 1s in column-major order, starting with 0s.

    Raises ``ValueError`` naming the first problem: a character outside ``'0'..'o'``, a
    number cut off at the end, a number of more than 7 groups, or a negative run. Pure
    numpy, so a malformed string fails here in microseconds instead of sending
    pycocotools' C parser past the end of the string.
    """
    raw = counts.encode("ascii", "replace") if isinstance(counts, str) else bytes(counts)
    runs, _bounds, problems = _parse_counts([raw])
    if problems[0]:
        raise ValueError(problems[0])
    return runs


def _parse_counts(strings: Sequence[bytes]) -> tuple[np.ndarray, np.ndarray, list[str | None]]:
    """Decode many counts strings in one pass of array operations.

    Returns the runs of all strings concatenated (int64; a malformed string's runs are
    left out or meaningless), the offsets (n + 1,) of each string's runs in them, and per
    string None or its first problem.
    """
    problems: list[str | None] = [None] * len(strings)
    if not strings:
        return np.zeros(0, np.int64), np.zeros(1, np.int64), problems
    lengths = np.array([len(raw) for raw in strings], np.int64)
    string_end = np.cumsum(lengths)
    chars = np.frombuffer(b"".join(strings), np.uint8) - np.uint8(48)  # wraps below '0'
    for where in np.flatnonzero(chars > 63):
        k = int(np.searchsorted(string_end, where, side="right"))
        at = int(where - string_end[k] + lengths[k])
        problems[k] = problems[k] or (f"character {strings[k][at:at + 1]!r} at {at} is not "
                                      "an RLE character ('0'..'o')")
    nonempty = np.flatnonzero(lengths)
    for k in nonempty[chars[string_end[nonempty] - 1] & 0x20 != 0]:
        problems[k] = problems[k] or "the last number is cut off (its last character continues it)"
    if any(problems):  # drop the malformed strings, so every kept string ends a number
        keep = np.repeat(np.array([p is None for p in problems]), lengths)
        chars = chars[keep]
        lengths = np.where([p is None for p in problems], lengths, 0)
        string_end = np.cumsum(lengths)
    ends = np.flatnonzero(chars & 0x20 == 0)
    if ends.size == 0:  # only empty or malformed strings
        return np.zeros(0, np.int64), np.zeros(len(strings) + 1, np.int64), problems
    starts = np.concatenate(([0], ends[:-1] + 1))
    digits = ends - starts + 1
    groups = chars & 0x1F
    values = groups[starts].astype(np.int64)
    for place in range(1, min(int(digits.max(initial=1)), 8)):
        longer = np.flatnonzero(digits > place)
        values[longer] |= groups[starts[longer] + place].astype(np.int64) << (5 * place)
    negative = (groups[ends] & 0x10) != 0
    values[negative] -= np.left_shift(1, 5 * np.minimum(digits[negative], 8))
    bounds = np.searchsorted(ends, np.concatenate(([0], string_end)))  # numbers per string
    # The k-th number of a string (k = 0, 1, …) is a difference to number k - 2 for k > 2,
    # so each parity chain of a string's runs is a cumulative sum.
    runs = values
    for lo, hi in zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True):
        np.cumsum(values[lo + 1:hi:2], out=runs[lo + 1:hi:2])
        np.cumsum(values[lo + 2:hi:2], out=runs[lo + 2:hi:2])
    for at in np.flatnonzero(digits > 7):
        k = int(np.searchsorted(bounds, at, side="right")) - 1
        problems[k] = "a number of more than 7 characters (at most 7 fit a run)"
    for at in np.flatnonzero(runs < 0):
        k = int(np.searchsorted(bounds, at, side="right")) - 1
        problems[k] = problems[k] or "a run is negative"
    return runs, bounds, problems


def rle_problems(rles: Sequence[object], size: tuple[int, int], *,
                 parse_counts: bool = True) -> list[str | None]:
    """What is wrong with each of ``rles`` as the compressed RLE of an (H, W) = ``size``
    mask: per RLE None (valid) or a one-line problem.

    A valid one is ``{"size": [H, W], "counts": str}`` whose counts parse
    (:func:`parse_rle_counts`) into runs covering exactly H·W pixels. Checked without
    pycocotools and in one pass of array operations for all of them, so it is cheap and
    safe to call on untrusted input before pycocotools sees it. ``parse_counts=False``
    checks only the dict, the size and that counts is a str: for RLEs that pycocotools
    itself encoded a moment ago.
    """
    problems: list[str | None] = []
    strings = []
    for rle in rles:
        problems.append(_rle_shape_problem(rle, size))
        if problems[-1] is None:
            strings.append(rle["counts"].encode("ascii", "replace"))
    if not parse_counts:
        return problems
    runs, bounds, parsed = _parse_counts(strings)
    covered = np.diff(np.concatenate(([0], np.cumsum(runs)))[bounds])
    want = size[0] * size[1]
    found = iter(zip(parsed, covered, strict=True))
    for k, problem in enumerate(problems):
        if problem is None:
            counts_problem, pixels = next(found)
            if counts_problem:
                problems[k] = f"counts are malformed: {counts_problem}"
            elif int(pixels) != want:
                problems[k] = (f"counts cover {int(pixels)} pixels, not {size[0]}x{size[1]} "
                               f"= {want}")
    return problems


def rle_problem(rle: object, size: tuple[int, int]) -> str | None:
    """:func:`rle_problems` for one RLE."""
    return rle_problems([rle], size)[0]


def _rle_shape_problem(rle: object, size: tuple[int, int]) -> str | None:
    if not isinstance(rle, dict):
        return f"is not an RLE object ({type(rle).__name__})"
    if not isinstance(rle.get("counts"), str):
        return "is not compressed RLE with str counts"
    rle_size = rle.get("size")
    if (not isinstance(rle_size, (list, tuple)) or len(rle_size) != 2
            or not all(isinstance(v, int) and not isinstance(v, bool) for v in rle_size)):
        return f"size {str(rle_size)[:40]} is not [height, width]"
    if list(rle_size) != list(size):
        return f"mask size {list(rle_size)} != image {list(size)}"
    return None


def encode_rle(mask: np.ndarray) -> dict:
    """Compressed COCO RLE of a (H, W) mask: ``{"size": [H, W], "counts": str}``.

    A Fortran-ordered bool mask is encoded without a copy (pycocotools reads columns).
    """
    rle = mask_utils.encode(np.asfortranarray(_ones(mask)))
    rle["counts"] = rle["counts"].decode("ascii")
    return rle


def rle_areas_and_boxes(rles: Sequence[dict]) -> tuple[list[int], list[list[float]]]:
    """Pixel counts and tight COCO boxes ``[x, y, w, h]`` of compressed RLEs (str or bytes
    counts), in one pycocotools call each."""
    if not rles:
        return [], []
    raw = [rle_bytes(r) for r in rles]
    return ([int(a) for a in mask_utils.area(raw)],
            [[float(v) for v in box] for box in mask_utils.toBbox(raw)])


def decode_rle(rle: dict) -> np.ndarray:
    """Decode a COCO RLE (compressed with str/bytes counts, or uncompressed) to bool (H, W)."""
    if isinstance(rle.get("counts"), list):
        rle = mask_utils.frPyObjects(rle, *rle["size"])
    return mask_utils.decode(rle_bytes(rle)).astype(bool)


def rle_area(rle: dict) -> int:
    """Pixel count of a compressed RLE (str or bytes counts)."""
    return int(mask_utils.area(rle_bytes(rle)))


def rle_bbox(rle: dict) -> list[float]:
    """Tight COCO box ``[x, y, w, h]`` of a compressed RLE (str or bytes counts)."""
    return [float(v) for v in mask_utils.toBbox(rle_bytes(rle))]


def mask_bbox(mask: np.ndarray) -> list[float]:
    """Tight COCO box ``[x, y, w, h]`` (pixels) of a (H, W) mask; ``[0, 0, 0, 0]`` when empty.

    OpenCV's ``boundingRect`` of the non-zero pixels; a Fortran-ordered mask is read as its
    (C-ordered) transpose rather than copied.
    """
    ones = _ones(mask)
    if ones.size == 0:
        return [0.0, 0.0, 0.0, 0.0]
    if ones.flags.f_contiguous and not ones.flags.c_contiguous:
        y, x, h, w = cv2.boundingRect(ones.T)
    else:
        rows_ok = ones.strides[1] == 1 and ones.strides[0] > 0
        x, y, w, h = cv2.boundingRect(ones if rows_ok else np.ascontiguousarray(ones))
    return [float(x), float(y), float(w), float(h)]


def convex_hull_points(mask: np.ndarray) -> np.ndarray | None:
    """Convex hull (K, 2) int32 ``(x, y)`` of all pixels of a mask, or None when empty.

    The hull is taken over pixel corners' centres as OpenCV sees them (its contours), and
    spans every part of a mask split in several pieces.
    """
    contours, _ = cv2.findContours(_ones(mask), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    return cv2.convexHull(np.concatenate(contours, axis=0)).reshape(-1, 2)


def convex_hull_mask(mask: np.ndarray) -> np.ndarray:
    """The rasterised convex hull of a full-frame mask, bool (H, W); it contains the mask."""
    crop, y, x = crop_of(mask)
    out = np.zeros(mask.shape, bool)
    out[y:y + crop.shape[0], x:x + crop.shape[1]] = hull_crop(crop)
    return out


Crop = tuple[np.ndarray, int, int]
"""A mask given as ``(crop, y0, x0)``: bool (h, w) placed with its top-left at row y0, col x0."""


def crop_of(mask: np.ndarray) -> Crop:
    """The tight crop of a full-frame mask (an empty mask gives a 0×0 crop at 0, 0)."""
    x, y, w, h = (int(v) for v in mask_bbox(mask))
    return mask[y:y + h, x:x + w].astype(bool), y, x


def oos_from_areas(union_px: int, total_px: int) -> float:
    """Eq. 1 from pixel counts: ``1 - |∪ C_i| / Σ |C_i|``, 0 when ``Σ |C_i|`` is 0."""
    return 1.0 - union_px / total_px if total_px else 0.0


def oos_from_crops(crops: Sequence[Crop], shape: tuple[int, int]) -> float:
    """Eq. 1 over rasterised regions given as crops on an (H, W) canvas."""
    total = sum(np.count_nonzero(c) for c, _, _ in crops)
    if total == 0:
        return 0.0
    union = np.zeros(shape, bool)
    for crop, y, x in crops:
        union[y:y + crop.shape[0], x:x + crop.shape[1]] |= crop
    return oos_from_areas(np.count_nonzero(union), total)


def oos_from_regions(regions: Sequence[np.ndarray]) -> float:
    """Eq. 1 over rasterised full-frame regions (bool (H, W) each): ``1 - |∪| / Σ areas``."""
    if not regions:
        return 0.0
    return oos_from_crops([crop_of(r) for r in regions], regions[0].shape)


def oos_bbox(boxes: Sequence[Sequence[float]], shape: tuple[int, int]) -> float:
    """Eq. 1 over COCO ``[x, y, w, h]`` boxes rasterised on an (H, W) canvas.

    A box covers the pixels ``x <= col < x + w``, ``y <= row < y + h`` (integer boxes, as the
    tight boxes of masks are). Empty boxes count zero area.
    """
    height, width = shape
    total = 0
    union = np.zeros(shape, bool)
    for x, y, w, h in boxes:
        x0, y0 = max(int(round(x)), 0), max(int(round(y)), 0)
        x1, y1 = min(int(round(x + w)), width), min(int(round(y + h)), height)
        if x1 > x0 and y1 > y0:
            total += (y1 - y0) * (x1 - x0)
            union[y0:y1, x0:x1] = True
    return oos_from_areas(np.count_nonzero(union), total)


def hull_crop(crop: np.ndarray) -> np.ndarray:
    """The rasterised convex hull of a crop, same shape (a hull stays inside its mask's box)."""
    out = np.zeros(crop.shape, np.uint8)
    hull = convex_hull_points(crop)
    if hull is not None:
        cv2.fillConvexPoly(out, hull, 1)
    return out.view(bool) | crop


OOS_METRICS = ("bbox", "convex", "amodal")


def oos_crops(metric: str, visible: Sequence[Crop], amodal: Sequence[Crop],
              shape: tuple[int, int]) -> float:
    """One OoS variant (``"bbox"``, ``"convex"`` or ``"amodal"``) of an image from crops.

    ``bbox`` and ``convex`` use the visible masks (what an annotator sees, so the numbers
    compare with the seed's Table 1 for COCO and others); ``amodal`` uses the full shapes.
    Crops need not be tight.
    """
    if metric == "amodal":
        return oos_from_crops(list(amodal), shape)
    shown = [(crop, y, x) for crop, y, x in visible if crop.any()]
    if metric == "bbox":
        boxes = []
        for crop, y, x in shown:
            bx, by, bw, bh = mask_bbox(crop)
            boxes.append([bx + x, by + y, bw, bh])
        return oos_bbox(boxes, shape)
    if metric == "convex":
        return oos_from_crops([(hull_crop(crop), y, x) for crop, y, x in shown], shape)
    raise ValueError(f"unknown OoS metric {metric!r}; expected one of {OOS_METRICS}")


def oos_all_crops(visible: Sequence[Crop], amodal: Sequence[Crop],
                  shape: tuple[int, int]) -> dict[str, float]:
    """The three OoS variants of an image from crops: ``{"bbox", "convex", "amodal"}``
    (see :func:`oos_crops`)."""
    return {metric: oos_crops(metric, visible, amodal, shape) for metric in OOS_METRICS}


def oos_all(visible: Sequence[np.ndarray], amodal: Sequence[np.ndarray]) -> dict[str, float]:
    """:func:`oos_all_crops` for full-frame bool (H, W) masks."""
    shape = visible[0].shape if visible else (1, 1)
    return oos_all_crops([crop_of(m) for m in visible], [crop_of(a) for a in amodal], shape)


def hidden_owner_map(visible: Sequence[np.ndarray], amodal: Sequence[np.ndarray]) -> np.ndarray:
    """Which instance is hidden at each pixel: int32 (H, W).

    0 = nothing hidden, k + 1 = only instance k is hidden there, -1 = two or more are.
    A pixel is hidden for instance k when it is in k's amodal mask but not its visible one.
    """
    owner = np.zeros(amodal[0].shape, np.int32)
    for k, (vis, amo) in enumerate(zip(visible, amodal, strict=True)):
        hidden = amo & ~vis
        owner[hidden] = np.where(owner[hidden] == 0, k + 1, -1)
    return owner


def occlusion_patches_from_owner(owner: np.ndarray) -> tuple[int, int]:
    """Count ``(n_normal, n_complex)`` patches from a :func:`hidden_owner_map`."""
    hidden_any = owner != 0
    rows = np.flatnonzero(hidden_any.any(axis=1))
    if rows.size == 0:
        return 0, 0
    cols = np.flatnonzero(hidden_any.any(axis=0))
    owner = owner[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
    hidden_any = hidden_any[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
    n_labels, labels = cv2.connectedComponents(hidden_any.view(np.uint8), connectivity=8)
    patch = labels[hidden_any]
    owners = owner[hidden_any].astype(np.int64)
    # A multi-owner pixel (-1) makes its patch complex; otherwise compare min and max owner.
    owners_lo = np.where(owners < 0, -1, owners)
    owners_hi = np.where(owners < 0, np.iinfo(np.int32).max, owners)
    lo = np.full(n_labels, np.iinfo(np.int64).max, np.int64)
    hi = np.full(n_labels, np.iinfo(np.int64).min, np.int64)
    np.minimum.at(lo, patch, owners_lo)
    np.maximum.at(hi, patch, owners_hi)
    is_complex = hi[1:] != lo[1:]
    return int((~is_complex).sum()), int(is_complex.sum())


def occlusion_patches(visible: Sequence[np.ndarray],
                      amodal: Sequence[np.ndarray]) -> tuple[int, int]:
    """Count normal and complex occlusion patches (seed 002, section 3.1).

    An occlusion patch is an 8-connected group of hidden pixels (pixels of an instance's
    amodal mask that are not in its visible mask). A patch is *complex* when parts of more
    than one instance are hidden in it, *normal* when only one instance is hidden there.
    Returns ``(n_normal, n_complex)``.
    """
    if not amodal:
        return 0, 0
    return occlusion_patches_from_owner(hidden_owner_map(visible, amodal))


def level_from_patches(n_normal: int, n_complex: int) -> str:
    """``"complex"`` with any complex patch, ``"normal"`` with only normal ones, else ``"none"``."""
    if n_complex:
        return "complex"
    return "normal" if n_normal else "none"


def occlusion_level(visible: Sequence[np.ndarray], amodal: Sequence[np.ndarray]) -> str:
    """``"complex"`` with any complex patch, ``"normal"`` with only normal ones, else ``"none"``."""
    return level_from_patches(*occlusion_patches(visible, amodal))
