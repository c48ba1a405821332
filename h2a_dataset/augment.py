"""The paper's post-processing image augmentation (section 3, "Post Processing Image Augmentation").

The paper applies seven physics- and sensor-motivated corruptions, in this order, to both the
renders and the real images so that a pose network learns geometry instead of material texture:

1. :class:`Contrast`          intensities < 0.1 are set to 0 (removes backdrop geometry)
2. :class:`GaussianBlur`      slight defocus, sigma and kernel size proportional to the distance
3. :class:`ColumnBloom`       1-D vertical blur of intensities > 0.78 (CCD charge overflow)
4. :class:`RandomArtefacts`   five passes, each adding a random polygon with probability 0.5
5. :class:`SaturatedBloom`    gradient corona around high-intensity regions
6. :class:`SpeckleNoise`      MATLAB ``imnoise(I, 'speckle', v)``: J = I + n*I, n ~ U, var v
7. :class:`SensorSaturation`  global intensity increase drawn from [0, 0.3], then clip to [0, 1]

:class:`PaperAugment` chains them (a :class:`Compose`). Everything is deterministic given a
``numpy.random.Generator`` (``rng=``) or an explicit integer ``seed=``; nothing here touches a
global random state, so a training run is reproducible and DataLoader workers never share a
stream (see :func:`hf_transform`, :func:`worker_init_fn`, :func:`worker_rng`).

Images may be numpy ``HxW`` / ``HxWxC`` (uint8, or float in [0, 1]), torch ``CxHxW`` / ``HxW``
tensors (uint8 or float) or PIL ``L``/``RGB`` images, C in {1, 3}; the result has the same type,
dtype, layout and range. Internally a pipeline call converts once to float32 HxWxC in [0, 1].

Speed (docs/augment.md, scripts/bench_augment.py): the pipeline should cost no more than
decoding the same PNG. Book-keeping makes that possible without changing results:

* ``Work.support``: a rectangle outside which every pixel is exactly 0. Renders are a small
  bright object on black space; after :class:`Contrast` the blur, bloom and noise only need to
  touch that rectangle (blur of zeros is zero; speckle is multiplicative, 0 * n = 0).
  Artefacts far from the target become separate rectangles (``Work.islands``) rather than
  stretching it.
* deferred clipping / offset: speckle can exceed 1 and the sensor-saturation offset is global;
  both are folded into the single final conversion (``cv2.convertScaleAbs`` for uint8), instead
  of full-image passes of their own. A transform that reads pixels after them flushes first.
"""
from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import cv2
import numpy as np
from PIL import Image as _PILImage

__all__ = [
    "HOLD_POINT_M",
    "REFERENCE_WIDTH_PX",
    "MIN_SIGMA_PX",
    "ISLAND_MIN_PIXELS",
    "Work",
    "Transform",
    "Contrast",
    "GaussianBlur",
    "ColumnBloom",
    "RandomArtefacts",
    "Polygon",
    "SaturatedBloom",
    "SpeckleNoise",
    "SensorSaturation",
    "Compose",
    "PaperAugment",
    "HFTransform",
    "hf_transform",
    "worker_init_fn",
    "worker_rng",
    "gaussian_kernel_size",
]

#: Default target distance (m): the V-bar hold point of the presets (camera.hold_distance_m).
HOLD_POINT_M = 50.0
#: Image width (px) at which the pixel-valued defaults apply (the paper preset renders 512 px).
REFERENCE_WIDTH_PX = 512
#: Images smaller than this keep artefacts in the one support rectangle: below ~180x180 the
#: extra per-rectangle OpenCV calls cost more than the black pixels they would skip.
ISLAND_MIN_PIXELS = 1 << 15
#: Blurs narrower than this are skipped as no-ops: below sigma = 0.26 px a sampled Gaussian's
#: neighbour weight exp(-1/(2 sigma^2)) is < 0.061 %, so a 2-D blur moves a pixel by at most
#: 0.25 % of the local contrast (one 8-bit level at an isolated maximum, none in smooth
#: areas). A 128 px image at the 50 m hold point has a 0.25 px defocus.
MIN_SIGMA_PX = 0.26

_U8_TO_F = np.float32(1.0 / 255.0)
_U8_LUT = (np.arange(256, dtype=np.uint8) * _U8_TO_F).astype(np.float32)


# --------------------------------------------------------------------------------------------
# validation helpers: every bad value raises ValueError naming the argument, value and range
# --------------------------------------------------------------------------------------------

def _real(name: str, value: Any, lo: float | None = None, hi: float | None = None,
          lo_open: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name}={value!r} is not allowed: expected a real number")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name}={value!r} is not allowed: expected a finite number")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        op = ">" if lo_open else ">="
        raise ValueError(f"{name}={value!r} is not allowed: expected {op} {lo}"
                         + (f" and <= {hi}" if hi is not None else ""))
    if hi is not None and v > hi:
        raise ValueError(f"{name}={value!r} is not allowed: expected <= {hi}"
                         + (f" and >= {lo}" if lo is not None else ""))
    return v


def _int(name: str, value: Any, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
        raise ValueError(f"{name}={value!r} is not allowed: expected an integer >= {lo}")
    return int(value)


def _range(name: str, value: Any, lo: float, hi: float) -> tuple[float, float]:
    try:
        a, b = value
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} is not allowed: expected a pair (low, high)") from None
    a = _real(f"{name}[0]", a, lo, hi)
    b = _real(f"{name}[1]", b, lo, hi)
    if a > b:
        raise ValueError(f"{name}={value!r} is not allowed: expected low <= high within [{lo}, {hi}]")
    return a, b


def _check_distance(distance_m: Any) -> float:
    if isinstance(distance_m, bool) or not isinstance(distance_m, (int, float, np.integer, np.floating)):
        raise ValueError(f"distance_m={distance_m!r} is not allowed: the target distance must be a "
                         "finite number of metres >= 0")
    d = float(distance_m)
    if not math.isfinite(d) or d < 0:
        raise ValueError(f"distance_m={distance_m!r} is not allowed: the target distance must be a "
                         "finite number of metres >= 0")
    return d


def _resolve_rng(rng: Any, seed: Any) -> np.random.Generator:
    if rng is not None and seed is not None:
        raise ValueError(f"rng={rng!r}, seed={seed!r}: pass exactly one of rng= or seed=")
    if rng is not None:
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng={rng!r} is not allowed: expected a numpy.random.Generator "
                             "(e.g. numpy.random.default_rng(0))")
        return rng
    if seed is None:
        raise ValueError("rng=None, seed=None: random augmentations need an explicit "
                         "numpy.random.Generator (rng=) or an integer seed (seed=); "
                         "global random state is never used")
    if isinstance(seed, np.random.SeedSequence):
        return np.random.default_rng(seed)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed={seed!r} is not allowed: expected a non-negative integer "
                         "or a numpy.random.SeedSequence")
    return np.random.default_rng(int(seed))


def gaussian_kernel_size(sigma_px: float) -> int:
    """MATLAB ``imgaussfilt``'s default filter size, ``2*ceil(2*sigma)+1``.

    Using MATLAB's rule keeps the paper's statement "sigma and filter size were scaled
    proportionally to the target distance" true by construction: the size follows sigma.
    """
    return 2 * int(math.ceil(2.0 * sigma_px)) + 1


def _scaled_px(per_m: float, distance_m: float, width: int, ref_width: int | None) -> float:
    """``per_m * distance_m``, rescaled from the reference width to this image's width.

    Scaling with the width keeps a 128-px preview and a 512-px render of the same scene
    looking alike (a blur of 1 px at 512 px is 0.25 px at 128 px).
    """
    s = per_m * distance_m
    return s * (width / ref_width) if ref_width else s


# --------------------------------------------------------------------------------------------
# the working image
# --------------------------------------------------------------------------------------------

Rect = tuple  # (y0, y1, x0, x1), half-open; None = empty


def _cv(a: np.ndarray) -> np.ndarray:
    """View an HxWxC block as OpenCV wants it (2-D for C == 1; cv2 drops a trailing 1)."""
    return a[..., 0] if a.shape[2] == 1 else a


def _bbox(mask: np.ndarray, channels: int, y0: int, x0: int) -> Rect | None:
    """Bounding rectangle of the non-zero entries of an (h, w*C) uint8 mask, in pixels.

    cv2.boundingRect has the least call overhead on small masks; on large ones two numpy
    max-reductions (the second only over the occupied rows) are about twice as fast.
    """
    if mask.size <= 1 << 17:
        x, y, bw, bh = cv2.boundingRect(mask)
        if bw == 0:
            return None
        return (y0 + y, y0 + y + bh, x0 + x // channels, x0 + (x + bw - 1) // channels + 1)
    rows = mask.max(axis=1).nonzero()[0]
    if rows.size == 0:
        return None
    ya, yb = int(rows[0]), int(rows[-1]) + 1
    cols = mask[ya:yb].max(axis=0).nonzero()[0]
    xa, xb = int(cols[0]) // channels, int(cols[-1]) // channels + 1
    return (y0 + ya, y0 + yb, x0 + xa, x0 + xb)


def _union(a: Rect | None, b: Rect | None) -> Rect | None:
    if a is None:
        return b
    if b is None:
        return a
    return (min(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), max(a[3], b[3]))


def _grow(r: Rect, dy: int, dx: int, h: int, w: int) -> Rect:
    return (max(r[0] - dy, 0), min(r[1] + dy, h), max(r[2] - dx, 0), min(r[3] + dx, w))


def _meets(a: Rect, b: Rect) -> bool:
    return a[0] < b[1] and b[0] < a[1] and a[2] < b[3] and b[2] < a[3]


def _clip(r: Rect, h: int, w: int) -> Rect | None:
    r = (max(r[0], 0), min(r[1], h), max(r[2], 0), min(r[3], w))
    return r if r[0] < r[1] and r[2] < r[3] else None


class Work:
    """The image being augmented, plus book-keeping shared by the transforms of one call.

    ``img``        float32 HxWxC, C-contiguous. Only the ``support`` rectangle and the
                   ``islands`` hold valid pixels; everything else is *logically* 0 but may
                   physically hold stale memory (the buffer is ``np.empty``: zeroing a 512x512x3
                   float image every call would cost a sixth of the whole pipeline).
    ``support``    (y0, y1, x0, x1) half-open, or None when it is empty
    ``islands``    further valid rectangles, disjoint from the support and each other: the
                   random artefacts far from the target, kept apart so that the pointwise
                   steps after them (speckle, output) do not process the black between
    ``offset``     pending global additive offset (sensor saturation), applied with the clip
    ``over_one``   pending clip at 1 (speckle may exceed 1)
    ``rng``        the call's numpy Generator (None for deterministic pipelines)
    ``distance_m`` target distance in metres
    ``track``      False disables support tracking (every pixel is processed; for testing)

    Rules for a transform: call :meth:`settle` before reading pixels (applies a pending offset
    or clip and merges the islands into the support, unless the transform handles islands);
    read and write only inside the valid rectangles; call :meth:`grow` with any rectangle
    before writing outside them (it zeroes the newly covered area); call :meth:`shrink` when a
    step provably zeroed everything outside a smaller rectangle. :meth:`pixels` returns the
    full, valid image for code that needs all of it.
    """

    __slots__ = ("img", "support", "islands", "offset", "over_one", "rng", "distance_m", "track")

    def __init__(self, img: np.ndarray, support: Rect | None, rng, distance_m: float,
                 track: bool = True):
        self.img = img
        self.support = support
        self.islands: list = []
        self.offset = 0.0
        self.over_one = False
        self.rng = rng
        self.distance_m = distance_m
        self.track = track
        if not track:
            self.grow(self.full())

    @property
    def height(self) -> int:
        return self.img.shape[0]

    @property
    def width(self) -> int:
        return self.img.shape[1]

    @property
    def channels(self) -> int:
        return self.img.shape[2]

    def full(self) -> Rect:
        return (0, self.img.shape[0], 0, self.img.shape[1])

    def region(self, r: Rect) -> np.ndarray:
        return self.img[r[0]:r[1], r[2]:r[3]]

    def rects(self) -> list:
        """All valid rectangles: the support (if any) first, then the islands."""
        return ([self.support] if self.support is not None else []) + self.islands

    def grow(self, r: Rect | None, fill: float = 0.0) -> None:
        """Extend the support to cover ``r`` (clipped to the image), zeroing what it adds.

        Islands the grown support reaches are absorbed (their pixels are kept). ``fill``
        replaces 0 as the value written into the added area (used by :meth:`pixels`).
        """
        if r is None:
            return
        r = _clip(r, *self.img.shape[:2])
        if r is None:
            return
        ry0, ry1, rx0, rx1 = r
        img = self.img
        old = self.support
        if old is not None:
            oy0, oy1, ox0, ox1 = old
            if ry0 >= oy0 and ry1 <= oy1 and rx0 >= ox0 and rx1 <= ox1:
                return
            new = (min(oy0, ry0), max(oy1, ry1), min(ox0, rx0), max(ox1, rx1))
        else:
            new = r
        kept = []
        while self.islands:            # absorbing an island can widen the box further
            hit = [q for q in self.islands if _meets(q, new)]
            if not hit:
                break
            for q in hit:
                self.islands.remove(q)
                kept.append((q, self.region(q).copy()))
                new = _union(new, q)
        y0, y1, x0, x1 = new
        if old is None:
            img[y0:y1, x0:x1] = fill
        else:
            # zero the bands the bounding box adds around the old rectangle
            if y0 < oy0:
                img[y0:oy0, x0:x1] = fill
            if oy1 < y1:
                img[oy1:y1, x0:x1] = fill
            if x0 < ox0:
                img[oy0:oy1, x0:ox0] = fill
            if ox1 < x1:
                img[oy0:oy1, ox1:x1] = fill
        for q, data in kept:
            self.region(q)[...] = data
        self.support = new

    def add_island(self, r: Rect | None) -> None:
        """Make ``r`` valid (zeroed) as a separate island, or grow the support if they meet."""
        if r is None:
            return
        r = _clip(r, *self.img.shape[:2])
        if r is None:
            return
        h, w = self.img.shape[:2]
        if (not self.track or self.support is None or h * w < ISLAND_MIN_PIXELS
                or _meets(r, self.support)):
            self.grow(r)
            return
        kept = []
        while True:
            hit = [q for q in self.islands if _meets(q, r)]
            if not hit:
                break
            for q in hit:
                self.islands.remove(q)
                kept.append((q, self.region(q).copy()))
                r = _union(r, q)
        if _meets(r, self.support):
            self.islands.extend(q for q, _ in kept)   # put back; grow() absorbs them all
            self.grow(r)
            return
        self.region(r)[...] = 0.0
        for q, data in kept:
            self.region(q)[...] = data
        self.islands.append(r)

    def consolidate(self) -> None:
        """Merge the islands into the support rectangle."""
        for q in list(self.islands):
            self.grow(q)

    def shrink(self, r: Rect | None) -> None:
        """Declare that everything outside ``r`` (within the support) is now exactly 0."""
        if self.track and not self.islands:
            self.support = r

    def settle(self, islands: bool = False) -> np.ndarray:
        """Apply a pending offset (over the whole image) and pending clip; return ``img``.

        ``islands=False`` (what a transform that only knows ``support`` wants) first merges
        the islands into the support.
        """
        if self.islands and not islands:
            self.consolidate()
        if self.offset:
            self.grow(self.full())
            np.add(self.img, np.float32(self.offset), out=self.img)
            self.offset = 0.0
            self.over_one = True
        if self.over_one:
            for y0, y1, x0, x1 in self.rects():
                flat = self.img[y0:y1, x0:x1].reshape(y1 - y0, -1)
                cv2.threshold(flat, 1.0, 1.0, cv2.THRESH_TRUNC, dst=flat)
            self.over_one = False
        return self.img

    def pixels(self) -> np.ndarray:
        """The full image, valid everywhere, pending offset and clip applied (in place)."""
        if self.offset:
            # Offset and clip the valid rectangles, then write the rest directly as
            # min(offset, 1) (it is 0 + offset): one pass over the black instead of two.
            offset, self.offset = np.float32(self.offset), 0.0
            for y0, y1, x0, x1 in self.rects():
                flat = self.img[y0:y1, x0:x1].reshape(y1 - y0, -1)
                np.add(flat, offset, out=flat)
                cv2.threshold(flat, 1.0, 1.0, cv2.THRESH_TRUNC, dst=flat)
            self.over_one = False
            self.grow(self.full(), fill=min(float(offset), 1.0))
            return self.img
        self.grow(self.full())
        return self.settle()


# --------------------------------------------------------------------------------------------
# transforms
# --------------------------------------------------------------------------------------------

class Transform:
    """Base class: a seeded callable on images; subclasses implement :meth:`apply` on a Work.

    ``t(image, distance_m=..., rng=... | seed=...)`` runs the single transform with the same
    conversions and checks as a :class:`Compose`.
    """

    #: Whether :meth:`apply` draws random numbers (then rng= or seed= is required).
    random: ClassVar[bool] = True

    def apply(self, work: Work) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def __call__(self, image, *, distance_m: float | None = None,
                 rng: np.random.Generator | None = None, seed: int | None = None):
        return _run((self,), image, distance_m, rng, seed, HOLD_POINT_M, self.random)


@dataclass(frozen=True)
class Contrast(Transform):
    """Step 1: channel values below ``threshold`` (default 0.1) become exactly 0.

    Why: the renders' faint backdrop geometry (and the real images' dark-room clutter) is
    texture the network should not learn from; it also makes the black background exactly 0,
    which the rest of the pipeline exploits (``Work.support``). Applied per channel value;
    values equal to the threshold are kept ("< 0.1 set to 0").
    """

    threshold: float = 0.1
    random: ClassVar[bool] = False

    def __post_init__(self):
        _real("threshold", self.threshold, 0.0, 1.0)
        t = np.float32(self.threshold)
        # cv2 THRESH_TOZERO keeps x > thresh; the float32 just below t keeps x >= t.
        object.__setattr__(self, "_below", float(np.nextafter(t, np.float32(-np.inf))))
        # uint8 fast path: u is zeroed iff float32(u) * (1/255) < t, the exact float test.
        levels = np.arange(256, dtype=np.uint8) * _U8_TO_F
        object.__setattr__(self, "_u8_max_zeroed", int(np.count_nonzero(levels < t)) - 1)

    def apply(self, work: Work) -> None:
        img = work.settle()
        if work.support is None:
            return
        y0, y1, x0, x1 = work.support
        flat = img[y0:y1, x0:x1].reshape(y1 - y0, -1)
        cv2.threshold(flat, self._below, 0.0, cv2.THRESH_TOZERO, dst=flat)
        work.shrink(_bbox(cv2.compare(flat, 0.0, cv2.CMP_GT), work.channels, y0, x0))

    def apply_uint8(self, u8: np.ndarray) -> tuple[np.ndarray, Rect | None]:
        """Same result on a uint8 HxWxC array with 4x less memory traffic: (new array, support).

        Used by :class:`Compose` when the pipeline starts with Contrast and the input is uint8.
        """
        h = u8.shape[0]
        t = self._u8_max_zeroed
        if t < 0:
            out = u8.copy()
        else:
            out = cv2.threshold(u8.reshape(h, -1), t, 0, cv2.THRESH_TOZERO)[1].reshape(u8.shape)
        return out, _bbox(out.reshape(h, -1), u8.shape[2], 0, 0)


@dataclass(frozen=True)
class GaussianBlur(Transform):
    """Step 2: isotropic Gaussian defocus, ``sigma_px = sigma_per_m * distance_m * W / 512``.

    The paper used MATLAB ``imgaussfilt`` with sigma and filter size proportional to the target
    distance; we use the same kernel-size rule (``2*ceil(2*sigma)+1``) and the same 'replicate'
    border. Default 0.02 px/m: a 1 px blur at the 50 m hold point on a 512 px wide image.
    ``reference_width_px=None`` disables the width scaling (sigma then is in pixels as given).
    """

    sigma_per_m: float = 0.02
    reference_width_px: int | None = REFERENCE_WIDTH_PX
    random: ClassVar[bool] = False

    def __post_init__(self):
        _real("sigma_per_m", self.sigma_per_m, 0.0)
        if self.reference_width_px is not None:
            _int("reference_width_px", self.reference_width_px, 1)

    def sigma_px(self, distance_m: float, width: int) -> float:
        return _scaled_px(self.sigma_per_m, distance_m, width, self.reference_width_px)

    def apply(self, work: Work) -> None:
        sigma = self.sigma_px(work.distance_m, work.width)
        work.settle()
        if sigma < MIN_SIGMA_PX or work.support is None:
            return
        k = gaussian_kernel_size(sigma)
        # Zeros blur to zeros: blur only the support grown by the kernel radius. The grown rim
        # is all zeros, so 'replicate' at the crop edge equals the true (zero) neighbours.
        r = _grow(work.support, k // 2, k // 2, work.height, work.width)
        work.grow(r)
        view = _cv(work.region(r))
        cv2.GaussianBlur(view, (k, k), sigma, dst=view, sigmaY=sigma,
                         borderType=cv2.BORDER_REPLICATE)


@dataclass(frozen=True)
class ColumnBloom(Transform):
    """Step 3: artificial (anti-blooming drain) bloom, a 1-D Gaussian blur along image columns.

    Why: a saturated CCD cell overflows into its neighbours along the readout column. The
    per-channel part of the image above ``threshold`` (default 0.78) is replaced by its vertical
    (axis 0) Gaussian blur, the rest is kept, the sum is clipped at 1:
    ``out = min(1, (I - B) + blur_y(B))`` with ``B = I * (I > threshold)``. Charge is conserved
    within each column (until clipping), nothing moves sideways, and an image with no value
    above the threshold is returned unchanged. ``sigma_px = sigma_per_m * distance_m * W/512``
    (default 0.06 px/m: 3 px at 50 m on 512 px), kernel size ``2*ceil(2*sigma)+1`` as for the
    blur; charge past the top/bottom sensor edge is lost (zero border).
    """

    threshold: float = 0.78
    sigma_per_m: float = 0.06
    reference_width_px: int | None = REFERENCE_WIDTH_PX
    random: ClassVar[bool] = False

    def __post_init__(self):
        _real("threshold", self.threshold, 0.0, 1.0)
        _real("sigma_per_m", self.sigma_per_m, 0.0)
        if self.reference_width_px is not None:
            _int("reference_width_px", self.reference_width_px, 1)
        object.__setattr__(self, "_t", float(np.float32(self.threshold)))

    def sigma_px(self, distance_m: float, width: int) -> float:
        return _scaled_px(self.sigma_per_m, distance_m, width, self.reference_width_px)

    def apply(self, work: Work) -> None:
        sigma = self.sigma_px(work.distance_m, work.width)
        img = work.settle()
        if sigma < MIN_SIGMA_PX or work.support is None:
            return
        y0, y1, x0, x1 = work.support
        c = work.channels
        b = _bbox(cv2.compare(img[y0:y1, x0:x1].reshape(y1 - y0, -1), self._t, cv2.CMP_GT),
                  c, y0, x0)
        if b is None:
            return
        k = gaussian_kernel_size(sigma)
        rows = _grow(b, k // 2, 0, work.height, work.width)
        work.grow(rows)
        # The bright part B lives inside b, so thresholding the taller block (b plus the
        # kernel radius above and below) gives B already zero-padded for the spread; then
        # I - B in place (TOZERO_INV keeps exactly the values <= threshold).
        block = img[rows[0]:rows[1], b[2]:b[3]].reshape(rows[1] - rows[0], -1)
        bright = cv2.threshold(block, self._t, 0.0, cv2.THRESH_TOZERO)[1]
        cv2.threshold(block, self._t, 0.0, cv2.THRESH_TOZERO_INV, dst=block)
        # Filtering the (h, w*C) view with a 1-tap horizontal kernel mixes nothing across
        # columns or channels; the zero border drops charge past the sensor's top/bottom.
        spread = cv2.sepFilter2D(bright, -1, _ONE_TAP, cv2.getGaussianKernel(k, sigma, cv2.CV_32F),
                                 borderType=cv2.BORDER_CONSTANT)
        cv2.add(block, spread, dst=block)
        cv2.threshold(block, 1.0, 1.0, cv2.THRESH_TRUNC, dst=block)


_ONE_TAP = np.ones((1, 1), np.float32)


class Polygon(NamedTuple):
    """One random artefact: vertices (n, 2) as (x, y) pixels, and the fill value per channel."""

    points: np.ndarray
    fill: tuple


@dataclass(frozen=True)
class RandomArtefacts(Transform):
    """Step 4: ``passes`` (5) independent chances, each with probability ``p`` (0.5), to paint an
    arbitrary polygon.

    Why: occluding random regions stops the network relying on any single image region. Each
    polygon is star-shaped (so never self-intersecting) with ``vertices`` (3..8) corners around
    a uniformly placed centre, radius ``radius_frac`` (0.03..0.15) of the shorter image side,
    filled with one grey value from ``fill`` ([0, 1]) or, with ``colour=True``, one value per
    channel. All draws of one call come from a single ``rng.random((passes, 8 + 2*vmax))``
    block, whatever is accepted, so the stream is cheap and stable. :meth:`sample` lists the
    polygons a call paints.
    """

    passes: int = 5
    p: float = 0.5
    vertices: tuple = (3, 8)
    radius_frac: tuple = (0.03, 0.15)
    fill: tuple = (0.0, 1.0)
    colour: bool = False

    def __post_init__(self):
        _int("passes", self.passes, 0)
        _real("p", self.p, 0.0, 1.0)
        lo, hi = _range("vertices", self.vertices, 3, 64)
        if lo != int(lo) or hi != int(hi):
            raise ValueError(f"vertices={self.vertices!r} is not allowed: expected two integers")
        object.__setattr__(self, "vertices", (int(lo), int(hi)))
        object.__setattr__(self, "radius_frac", _range("radius_frac", self.radius_frac, 0.0, 1.0))
        object.__setattr__(self, "fill", _range("fill", self.fill, 0.0, 1.0))

    def _draw(self, rng: np.random.Generator, height: int, width: int, channels: int):
        """[(vertices as [(x, y), ...], fill tuple), ...] in plain Python floats.

        For <= 5 polygons of <= 8 vertices, Python arithmetic beats numpy's per-call overhead.
        """
        vmin, vmax = self.vertices
        rlo, rhi = self.radius_frac
        flo, fhi = self.fill
        side = min(height, width)
        out = []
        for row in rng.random((self.passes, 8 + 2 * vmax)).tolist():
            if row[0] >= self.p:
                continue
            n = vmin + min(int(row[1] * (vmax - vmin + 1)), vmax - vmin)
            cx, cy = row[2] * width, row[3] * height
            radius = (rlo + (rhi - rlo) * row[4]) * side
            pts = []
            for a, r in zip(sorted(row[8:8 + n]), row[8 + vmax:8 + vmax + n]):
                rr = radius * (0.35 + 0.65 * r)
                pts.append((cx + rr * math.cos(_TAU * a), cy + rr * math.sin(_TAU * a)))
            vals = row[5:5 + channels] if self.colour else [row[5]] * channels
            out.append((pts, tuple(flo + (fhi - flo) * v for v in vals)))
        return out

    def sample(self, rng: np.random.Generator, height: int, width: int,
               channels: int = 3) -> list[Polygon]:
        """The polygons one call paints on a height x width image (at most ``passes``).

        Consumes exactly the draws :meth:`apply` consumes, so with equal generators the
        polygons listed here are the ones painted.
        """
        return [Polygon(np.array(pts), fill) for pts, fill in
                self._draw(rng, height, width, channels)]

    def apply(self, work: Work) -> None:
        polys = self._draw(work.rng, work.height, work.width, work.channels)
        if not polys:
            return
        work.settle(islands=True)
        for pts, fill in polys:
            xs = [p[0] for p in pts]
            ys = [p[1] for p in pts]
            work.add_island((math.floor(min(ys)) - 1, math.ceil(max(ys)) + 2,
                             math.floor(min(xs)) - 1, math.ceil(max(xs)) + 2))
            # 4 fractional bits: sub-pixel vertex placement.
            fixed = np.array([(round(x * 16), round(y * 16)) for x, y in pts], np.int32)
            cv2.fillPoly(_cv(work.img), [fixed], fill, cv2.LINE_8, 4)


_TAU = 2.0 * math.pi


@dataclass(frozen=True)
class SaturatedBloom(Transform):
    """Step 5: a gradient corona around high-intensity regions (the real images' glare).

    Pixels with any channel >= ``threshold`` (0.95) are glare sources. The source mask S is
    spread by a point-spread function P that reaches R = ``radius_px`` * W / 512 (default
    12 px at 512 px): two passes of a (2h+1)-wide box filter, h = ceil(R/2), a smooth,
    Gaussian-like kernel with exactly finite support that costs far less than a 25-tap
    Gaussian. The corona is ``c = s * min(1, 2 (P * S))``: strength s at the edge of a large
    source, a smooth gradient falling to 0 at 2h >= R, and fainter glare around small sources
    (glare energy grows with the saturated area). The image is screen-blended with grey:
    ``out = I + c (1 - I)`` (never darkens, never exceeds 1). The strength s is drawn per call
    from ``strength`` (0.2..0.6). The corona is optical (lens and sensor glare), so R does not
    depend on the target distance.
    """

    threshold: float = 0.95
    radius_px: float = 12.0
    strength: tuple = (0.2, 0.6)
    reference_width_px: int | None = REFERENCE_WIDTH_PX

    def __post_init__(self):
        _real("threshold", self.threshold, 0.0, 1.0, lo_open=True)
        _real("radius_px", self.radius_px, 0.0, lo_open=True)
        object.__setattr__(self, "strength", _range("strength", self.strength, 0.0, 1.0))
        if self.reference_width_px is not None:
            _int("reference_width_px", self.reference_width_px, 1)
        t = np.float32(self.threshold)
        object.__setattr__(self, "_t", float(t))
        object.__setattr__(self, "_below", float(np.nextafter(t, np.float32(-np.inf))))

    def radius(self, width: int) -> float:
        return _scaled_px(self.radius_px, 1.0, width, self.reference_width_px)

    def apply(self, work: Work) -> None:
        lo, hi = self.strength
        s = lo + (hi - lo) * work.rng.random()
        img = work.settle(islands=True)
        if s == 0:
            return
        c = work.channels
        found = []
        for y0, y1, x0, x1 in work.rects():
            b = _bbox(cv2.compare(img[y0:y1, x0:x1].reshape(y1 - y0, -1), self._t, cv2.CMP_GE),
                      c, y0, x0)
            if b is not None:
                found.append(b)
        if not found:
            return
        if len(found) > 1:
            # sources in several rectangles (a bright artefact): one box over all of them, so
            # every source's glare is computed exactly once
            work.consolidate()
        src = found[0]
        for b in found[1:]:
            src = _union(src, b)
        in_support = work.support is not None and _meets(src, work.support)
        h = max(1, math.ceil(self.radius(work.width) / 2.0))
        e = _grow(src, 2 * h, 2 * h, work.height, work.width)
        if in_support:
            work.grow(e)
        else:                         # glare around an artefact far from the target
            work.add_island(e)
        block = _cv(work.region(e))
        # S: 255 where any channel reaches the threshold; P * S on 8 bits = 255 (P * S)
        spread = cv2.bitwise_not(cv2.inRange(block, (-1.0,) * c, (self._below,) * c))
        for _ in range(2):
            spread = cv2.blur(spread, (2 * h + 1, 2 * h + 1), borderType=cv2.BORDER_CONSTANT)
        # Two 256-entry tables give the blend weights (1 - c) and c; cv2.blendLinear computes
        # (w1 I + w2 * 1) / (w1 + w2) in one pass, i.e. I (1 - c) + c. The weights are scaled by
        # 1e6 so blendLinear's 1e-5 guard in the denominator is far below float32 resolution.
        glow_lut = _GLARE * np.float32(s * 1e6)
        w_glow = cv2.LUT(spread, glow_lut)
        w_keep = cv2.LUT(spread, np.float32(1e6) - glow_lut)
        cv2.blendLinear(block, _ones(block.shape), w_keep, w_glow, dst=block)


#: min(1, 2 (P * S)) on the 256 levels of the 8-bit spread source mask (SaturatedBloom).
_GLARE = np.minimum(1.0, 2.0 * np.arange(256) / 255.0).astype(np.float32)


_ONES: dict = {}


def _ones(shape: tuple) -> np.ndarray:
    """A read-only float32 array of ones of ``shape`` (a view of a cached, grown buffer)."""
    h, w = shape[:2]
    key = shape[2:]
    buf = _ONES.get(key)
    if buf is None or buf.shape[0] < h or buf.shape[1] < w:
        old = (0, 0) if buf is None else buf.shape[:2]
        buf = np.ones((max(h, old[0]), max(w, old[1]), *key), np.float32)
        buf.flags.writeable = False
        _ONES[key] = buf
    return buf[:h, :w]


@dataclass(frozen=True)
class SpeckleNoise(Transform):
    """Step 6: multiplicative speckle as MATLAB ``imnoise(I, 'speckle', v)``, then clip to [0, 1].

    ``J = I + n*I`` with n uniform, mean 0, variance ``variance`` (MATLAB's default 0.05), i.e.
    ``n = sqrt(12 v) * (u - 1/2)``, independent per pixel and channel. For speed u is drawn on
    256 levels ``(k + 1/2)/256`` from raw generator bytes and the amplitude is rescaled by
    ``1/sqrt(1 - 256**-2)`` so the variance is exactly v (the mean is exactly 0). Black stays
    black (0 * n = 0), so only ``Work.support`` is noised (the draws therefore depend on the
    support's size). The clip at 1 is deferred to the pipeline's final conversion
    (``Work.over_one``); for v > 1/3, 1 + n could go negative and is clamped at 0 (J >= 0),
    like MATLAB's clip.
    """

    variance: float = 0.05

    def __post_init__(self):
        _real("variance", self.variance, 0.0)
        a = math.sqrt(12.0 * self.variance / (1.0 - 2.0 ** -16))
        k = (np.arange(256, dtype=np.float64) + 0.5) / 256.0 - 0.5
        object.__setattr__(self, "_lut", np.maximum(1.0 + a * k, 0.0).astype(np.float32))

    def apply(self, work: Work) -> None:
        img = work.settle(islands=True)
        if self.variance == 0:
            return
        raw = work.rng.bit_generator.random_raw
        for y0, y1, x0, x1 in work.rects():
            flat = img[y0:y1, x0:x1].reshape(y1 - y0, -1)
            n = flat.size
            u8 = raw((n + 7) // 8).view(np.uint8)[:n]
            cv2.multiply(flat, cv2.LUT(u8.reshape(flat.shape), self._lut), dst=flat)
        work.over_one = True


@dataclass(frozen=True)
class SensorSaturation(Transform):
    """Step 7: a global intensity increase drawn uniformly from [0, ``max_increase``] (0.3),
    then clip to [0, 1].

    Why: exposure/gain variation between cameras; the network must not key on absolute
    brightness. The offset is recorded on the Work and fused into the final conversion.
    """

    max_increase: float = 0.3

    def __post_init__(self):
        _real("max_increase", self.max_increase, 0.0, 1.0)

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.random() * self.max_increase)

    def apply(self, work: Work) -> None:
        work.offset += self.draw(work.rng)


# --------------------------------------------------------------------------------------------
# conversion in and out (once per call)
# --------------------------------------------------------------------------------------------

_FLOATS = (np.float16, np.float32, np.float64)
_ALLOWED = ("numpy HxW or HxWxC with C in (1, 3), torch CxHxW or HxW with C in (1, 3), "
            "or a PIL 'L'/'RGB' image; dtype uint8 or float in [0, 1]")


class _Spec(NamedTuple):
    kind: str          # "numpy" | "torch" | "pil"
    dtype: Any         # numpy dtype of the result (torch tensors: the matching numpy dtype)
    two_d: bool
    device: Any = None
    mode: str | None = None


def _torch():
    return sys.modules.get("torch")


def _check_float(a: np.ndarray) -> None:
    lo, hi = float(a.min()), float(a.max())
    if math.isnan(lo) or math.isnan(hi):
        raise ValueError("image contains NaN: allowed are finite floats in [0, 1] (or uint8)")
    if lo < 0.0 or hi > 1.0:
        raise ValueError(f"image values span [{lo:g}, {hi:g}]: float images must lie in [0, 1] "
                         "(scale uint8 data by 1/255 or pass it as uint8)")


def _ingest(image) -> tuple[_Spec, np.ndarray]:
    """Return (how to restore the type, an HxWxC uint8 or float32 C-contiguous array).

    A uint8 result may be the caller's array (it is never written); a float one is a copy.
    """
    t = _torch()
    if isinstance(image, np.ndarray):
        a = image
        if a.ndim == 2:
            a = a[..., None]
        elif a.ndim != 3 or a.shape[2] not in (1, 3):
            hint = (" (channels first? numpy arrays must be channels last)"
                    if a.ndim == 3 and a.shape[0] in (1, 3) else "")
            raise ValueError(f"image shape {image.shape} is not allowed{hint}: expected {_ALLOWED}")
        spec = _Spec("numpy", image.dtype, image.ndim == 2)
    elif t is not None and isinstance(image, t.Tensor):
        np_dtype = {t.uint8: np.uint8, t.float16: np.float16, t.float32: np.float32,
                    t.float64: np.float64}.get(image.dtype)
        if np_dtype is None:
            raise ValueError(f"image tensor dtype {image.dtype} is not allowed: expected "
                             "torch.uint8 or torch.float16/32/64 in [0, 1]")
        if image.ndim == 2:
            a = image.detach().cpu().numpy()[..., None]
        elif image.ndim == 3 and image.shape[0] in (1, 3):
            a = image.detach().permute(1, 2, 0).contiguous().cpu().numpy()
        else:
            raise ValueError(f"image tensor shape {tuple(image.shape)} is not allowed: "
                             f"expected {_ALLOWED}")
        spec = _Spec("torch", np.dtype(np_dtype), image.ndim == 2, image.device)
    elif isinstance(image, _PILImage.Image):
        if image.mode not in ("L", "RGB"):
            raise ValueError(f"image PIL mode {image.mode!r} is not allowed: expected {_ALLOWED} "
                             "(convert('RGB') first)")
        a = np.asarray(image)
        a = a[..., None] if a.ndim == 2 else a
        spec = _Spec("pil", np.dtype(np.uint8), image.mode == "L", mode=image.mode)
    else:
        raise ValueError(f"image of type {type(image).__name__} is not allowed: expected {_ALLOWED}")
    if a.shape[0] == 0 or a.shape[1] == 0:
        raise ValueError(f"image shape {a.shape[:2]} is not allowed: height and width must be >= 1")
    if a.dtype == np.uint8:
        return spec, (a if a.flags.c_contiguous else np.ascontiguousarray(a))
    if a.dtype.type not in _FLOATS:
        raise ValueError(f"image dtype {a.dtype} is not allowed: expected uint8 or "
                         "float16/float32/float64 in [0, 1]")
    _check_float(a)
    return spec, np.array(a, dtype=np.float32, order="C", copy=True)


def _emit(work: Work, spec: _Spec | None):
    """Convert the Work back to the input's type; ``spec=None``: float32 HxWxC in [0, 1]."""
    if spec is None:
        return work.pixels()
    if spec.dtype == np.uint8:
        img = work.img
        h, w, c = img.shape
        # round(255 * (x + offset)) saturated to [0, 255] in one pass over the support; outside
        # it, x = 0 so the value is the same constant cv2 computes for 0.
        beta = 255.0 * work.offset
        zero = cv2.convertScaleAbs(_ZERO_PX, alpha=255.0, beta=beta)[0, 0]
        out = np.full((h, w, c), zero, np.uint8)
        for y0, y1, x0, x1 in work.rects():
            cv2.convertScaleAbs(img[y0:y1, x0:x1].reshape(y1 - y0, -1),
                                dst=out[y0:y1, x0:x1].reshape(y1 - y0, -1), alpha=255.0, beta=beta)
    else:
        out = work.pixels().astype(spec.dtype, copy=False)
    if spec.kind == "numpy":
        return out[..., 0] if spec.two_d else out
    if spec.kind == "pil":
        return _PILImage.fromarray(out[..., 0] if spec.two_d else out, mode=spec.mode)
    t = _torch()
    ten = t.from_numpy(out[..., 0] if spec.two_d else out.transpose(2, 0, 1).copy())
    return ten.to(spec.device) if spec.device.type != "cpu" else ten


_ZERO_PX = np.zeros((1, 1), np.float32)


def _run(transforms, image, distance_m, rng, seed, default_distance_m, needs_rng,
         as_float: bool = False, track: bool = True):
    if isinstance(image, Mapping):
        if "image" not in image:
            raise ValueError(f"sample keys {sorted(image)!r}: a sample dict needs an 'image' key")
        sample = dict(image)
        if distance_m is None and sample.get("target_distance_m") is not None:
            distance_m = sample["target_distance_m"]
        sample["image"] = _run(transforms, sample["image"], distance_m, rng, seed,
                               default_distance_m, needs_rng, as_float, track)
        return sample
    if distance_m is None:
        if default_distance_m is None:
            raise ValueError("distance_m=None: this pipeline has no default distance; pass "
                             "distance_m= or a sample with 'target_distance_m'")
        distance_m = default_distance_m
    d = _check_distance(distance_m)
    gen = _resolve_rng(rng, seed) if needs_rng else rng
    spec, a = _ingest(image)
    h, w, c = a.shape
    if a.dtype == np.uint8:
        fast = getattr(transforms[0], "apply_uint8", None) if transforms else None
        if fast is not None and track:
            a, support = fast(a)
            transforms = transforms[1:]
        else:
            support = (0, h, 0, w)
        img = np.empty((h, w, c), np.float32)   # outside the support: never read (see Work)
        if support is not None:
            y0, y1, x0, x1 = support
            # table lookup: bit-identical to u * float32(1/255), twice as fast as np.multiply
            cv2.LUT(a[y0:y1, x0:x1].reshape(y1 - y0, -1), _U8_LUT,
                    dst=img[y0:y1, x0:x1].reshape(y1 - y0, -1))
    else:
        img, support = a, (0, h, 0, w)
    work = Work(img, support, gen, d, track)
    for t in transforms:
        t.apply(work)
    return _emit(work, None if as_float else spec)


# --------------------------------------------------------------------------------------------
# composition
# --------------------------------------------------------------------------------------------

class Compose:
    """Apply transforms in order with one conversion in and out.

    ``aug(image, distance_m=None, rng=None, seed=None)``; ``image`` may also be a sample dict
    (a dataset row): its ``'image'`` is augmented, ``'target_distance_m'`` gives the distance
    unless ``distance_m`` is passed, and a shallow copy of the dict is returned. Without any
    distance, ``default_distance_m`` (the 50 m hold point) is used; set it to None to require
    one. All transforms share the call's generator in order, so removing one changes the draws
    of those after it. ``track_support=False`` processes every pixel instead of the non-black
    rectangle (slower; identical results except for speckle's draws; used by the tests).
    """

    def __init__(self, transforms, default_distance_m: float | None = HOLD_POINT_M,
                 track_support: bool = True):
        self.transforms = tuple(transforms)
        for t in self.transforms:
            if not isinstance(t, Transform):
                raise ValueError(f"transforms: {t!r} is not an h2a_dataset.augment.Transform")
        if default_distance_m is not None:
            _check_distance(default_distance_m)
        self.default_distance_m = default_distance_m
        self.track_support = bool(track_support)

    @property
    def random(self) -> bool:
        return any(t.random for t in self.transforms)

    def __call__(self, image, *, distance_m: float | None = None,
                 rng: np.random.Generator | None = None, seed: int | None = None):
        return _run(self.transforms, image, distance_m, rng, seed, self.default_distance_m,
                    self.random, track=self.track_support)

    def to_float(self, image, *, distance_m: float | None = None,
                 rng: np.random.Generator | None = None, seed: int | None = None) -> np.ndarray:
        """Like calling, but return float32 HxWxC in [0, 1] without re-quantising to uint8."""
        return _run(self.transforms, image, distance_m, rng, seed, self.default_distance_m,
                    self.random, as_float=True, track=self.track_support)

    def for_batch(self, seed: int, **kwargs) -> "HFTransform":
        """A ``datasets.Dataset.set_transform`` callable; see :func:`hf_transform`."""
        return hf_transform(self, seed, **kwargs)

    def __repr__(self) -> str:
        inner = ",\n  ".join(repr(t) for t in self.transforms)
        return (f"{type(self).__name__}([\n  {inner}\n], "
                f"default_distance_m={self.default_distance_m})")


_DEFAULT = object()


class PaperAugment(Compose):
    """The paper's seven steps in the paper's order, each with its documented defaults.

    Pass a transform instance to override a step's parameters, or None to drop the step, e.g.
    ``PaperAugment(blur=GaussianBlur(sigma_per_m=0.04), speckle=None)``.
    """

    STEPS = ("contrast", "blur", "bloom", "artefacts", "corona", "speckle", "saturation")

    def __init__(self, contrast=_DEFAULT, blur=_DEFAULT, bloom=_DEFAULT, artefacts=_DEFAULT,
                 corona=_DEFAULT, speckle=_DEFAULT, saturation=_DEFAULT,
                 default_distance_m: float | None = HOLD_POINT_M, track_support: bool = True):
        defaults = (Contrast, GaussianBlur, ColumnBloom, RandomArtefacts, SaturatedBloom,
                    SpeckleNoise, SensorSaturation)
        given = (contrast, blur, bloom, artefacts, corona, speckle, saturation)
        steps = {}
        for name, cls, value in zip(self.STEPS, defaults, given):
            value = cls() if value is _DEFAULT else value
            if value is not None and not isinstance(value, Transform):
                raise ValueError(f"{name}={value!r} is not allowed: expected a Transform "
                                 f"(e.g. {cls.__name__}(...)) or None to skip the step")
            steps[name] = value
        self.steps = steps
        super().__init__([t for t in steps.values() if t is not None], default_distance_m,
                         track_support)


# --------------------------------------------------------------------------------------------
# Hugging Face datasets and torch DataLoader integration
# --------------------------------------------------------------------------------------------

_WORKER_ID: list = [None]        # set in a DataLoader worker by worker_init_fn
_WORKER_RNGS: dict = {}


def worker_init_fn(worker_id: int) -> None:
    """``DataLoader(worker_init_fn=worker_init_fn)``: record this worker's id.

    Augmentation streams (:class:`HFTransform`, :func:`worker_rng`) are keyed on
    (seed, epoch, worker id), so each worker draws a distinct stream and a rerun with the same
    seed, epoch and num_workers draws the same ones. HFTransform also asks
    ``torch.utils.data.get_worker_info()``, so the hook is belt and braces there, but it is
    what makes :func:`worker_rng` distinct per worker in a plain (non-torch-aware) dataset.
    It does not touch torch's, numpy's or Python's global RNGs.
    """
    _WORKER_ID[0] = int(worker_id)
    _WORKER_RNGS.clear()


def _worker_id() -> int:
    if _WORKER_ID[0] is not None:
        return _WORKER_ID[0]
    t = _torch()
    if t is not None:
        info = t.utils.data.get_worker_info()
        if info is not None:
            return int(info.id)
    return -1


def _stream(seed: int, epoch: int, worker: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(epoch, worker + 1)))


def worker_rng(seed: int, epoch: int = 0) -> np.random.Generator:
    """The generator for (seed, epoch, current DataLoader worker), created once per process.

    For a custom torch Dataset: ``aug(img, distance_m=d, rng=worker_rng(seed, epoch))``.
    The main process is worker -1.
    """
    seed = _int("seed", seed, 0)
    key = (seed, _int("epoch", epoch, 0), _worker_id())
    g = _WORKER_RNGS.get(key)
    if g is None:
        g = _WORKER_RNGS[key] = _stream(*key)
    return g


class HFTransform:
    """Callable for ``datasets.Dataset.set_transform``: augments the batch's images.

    Receives ``{"image": [PIL, ...], "target_distance_m": [float, ...], ...}`` and returns a
    copy with the images replaced (other columns untouched). Output per ``output``:
    ``"pil"`` (default, PIL in the input mode), ``"numpy"`` (HxWxC) or ``"torch"`` (CxHxW),
    with ``dtype`` ``"uint8"`` or ``"float32"`` ([0, 1], not re-quantised) for the latter two.
    Rows without a distance use the augment's ``default_distance_m``.

    Random stream: ``SeedSequence(seed, spawn_key=(epoch, worker_id + 1))``, created lazily in
    each process, so DataLoader workers (fork or spawn) each get their own reproducible stream;
    call :meth:`set_epoch` before each epoch to vary the draws between epochs (new workers
    pick up the new epoch; with ``persistent_workers=True`` each worker's stream just goes on).
    """

    def __init__(self, augment: Compose, seed: int, *, image_key: str = "image",
                 distance_key: str = "target_distance_m", output: str = "pil",
                 dtype: str = "uint8"):
        if not isinstance(augment, (Compose, Transform)):
            raise ValueError(f"augment={augment!r} is not allowed: expected a Compose/PaperAugment")
        if output not in ("pil", "numpy", "torch"):
            raise ValueError(f"output={output!r} is not allowed: expected 'pil', 'numpy' or 'torch'")
        if dtype not in ("uint8", "float32") or (output == "pil" and dtype != "uint8"):
            raise ValueError(f"dtype={dtype!r} is not allowed: expected 'uint8' or 'float32' "
                             "(PIL output is uint8)")
        self.augment = augment if isinstance(augment, Compose) else Compose([augment])
        self.seed = _int("seed", seed, 0)
        self.image_key = image_key
        self.distance_key = distance_key
        self.output = output
        self.dtype = dtype
        self.epoch = 0
        self._key = None
        self._rng = None

    def set_epoch(self, epoch: int) -> None:
        self.epoch = _int("epoch", epoch, 0)

    def rng(self) -> np.random.Generator:
        """The stream for the current (seed, epoch, worker)."""
        key = (self.seed, self.epoch, _worker_id())
        if key != self._key:
            self._key, self._rng = key, _stream(*key)
        return self._rng

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_key"] = state["_rng"] = None
        return state

    def __call__(self, batch: Mapping) -> dict:
        if self.image_key not in batch:
            raise ValueError(f"batch keys {sorted(batch)!r}: no image column {self.image_key!r}")
        images = batch[self.image_key]
        n = len(images)
        dists = batch.get(self.distance_key)
        if dists is None:
            dists = [None] * n
        elif len(dists) != n:
            raise ValueError(f"batch[{self.distance_key!r}] has {len(dists)} values for {n} images")
        rng = self.rng()
        aug = self.augment
        out = []
        for img, d in zip(images, dists):
            if isinstance(img, _PILImage.Image) and img.mode not in ("L", "RGB"):
                img = img.convert("RGB")
            if self.output != "pil" and isinstance(img, _PILImage.Image):
                img = np.asarray(img)
            if self.dtype == "float32":
                res = aug.to_float(img, distance_m=d, rng=rng)
                if isinstance(img, np.ndarray) and img.ndim == 2:
                    res = res[..., 0]
            else:
                res = aug(img, distance_m=d, rng=rng)
            if self.output == "torch" and isinstance(res, np.ndarray):
                import torch
                ten = torch.from_numpy(res)
                res = ten if ten.ndim == 2 else ten.permute(2, 0, 1).contiguous()
            out.append(res)
        new = dict(batch)
        new[self.image_key] = out
        return new


def hf_transform(augment: Compose, seed: int, *, image_key: str = "image",
                 distance_key: str = "target_distance_m", output: str = "pil",
                 dtype: str = "uint8") -> HFTransform:
    """``ds.set_transform(hf_transform(PaperAugment(), seed=0, output="torch"))``.

    See :class:`HFTransform`. Use ``set_transform(..., columns=None)`` (the default) or include
    the distance column, else every row falls back to the 50 m default distance.
    """
    return HFTransform(augment, seed, image_key=image_key, distance_key=distance_key,
                       output=output, dtype=dtype)
