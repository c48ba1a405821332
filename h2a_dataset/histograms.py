"""RGB histograms and the paper's Eq. (1) Bhattacharyya distance (Table 1, Figure 7).

The paper compares real and rendered images of its micro-satellite mock-up by the per-channel
RGB histograms of the whole image ("Overall") and of regions of interest (MLI, solar panel),
before and after the post-processing augmentation, with

    d(H1, H2) = sqrt(1 - 1 / sqrt(mean(H1) mean(H2) N^2) * sum_i sqrt(H1(i) H2(i)))     (1)

N is the number of bins. Since mean(H) * N = sum(H), this is exactly what OpenCV's
``compareHist(..., HISTCMP_BHATTACHARYYA)`` computes (the tests check it): 0 for identical
distributions, 1 for disjoint ones, independent of the pixel counts, so images of different
sizes compare fine. Lower is better.

``compare_histograms_main`` is the ``h2a compare-histograms`` command.
"""
from __future__ import annotations

import argparse
import math
import os
import re
import sys
from typing import NamedTuple, Sequence

import cv2
import numpy as np

__all__ = [
    "ROI",
    "ChannelDistances",
    "parse_roi",
    "rgb_histograms",
    "bhattacharyya",
    "bhattacharyya_rgb",
    "compare_rois",
    "format_table",
    "plot_histograms",
    "compare_histograms_main",
]

_FLT_EPSILON = float(np.finfo(np.float32).eps)


class ROI(NamedTuple):
    """A named box in pixels: top-left (x, y), width w, height h (OpenCV's x,y,w,h)."""

    name: str
    x: int
    y: int
    w: int
    h: int


_ROI_RE = re.compile(r"^\s*([^=]+?)\s*=\s*(-?\d+)\s*,\s*(-?\d+)\s*,\s*(-?\d+)\s*,\s*(-?\d+)\s*$")


def parse_roi(text: str) -> ROI:
    """Parse ``NAME=x,y,w,h`` (integers, w and h > 0, x and y >= 0)."""
    m = _ROI_RE.match(text)
    if not m:
        raise ValueError(f"--roi {text!r}: expected NAME=x,y,w,h with integer pixels, "
                         "e.g. MLI=120,40,64,32")
    name = m.group(1)
    x, y, w, h = (int(g) for g in m.groups()[1:])
    if x < 0 or y < 0 or w <= 0 or h <= 0:
        raise ValueError(f"--roi {text!r}: x and y must be >= 0 and w, h > 0")
    return ROI(name, x, y, w, h)


def _as_rgb_uint8(image, what: str = "image") -> np.ndarray:
    """HxWx3 uint8 view/copy: uint8 as is, floats in [0, 1] rounded to the 256 PNG levels,
    grey (HxW or HxWx1) replicated to three channels."""
    a = np.asarray(image)
    if a.ndim == 2:
        a = a[..., None]
    if a.ndim != 3 or a.shape[2] not in (1, 3, 4):
        raise ValueError(f"{what} shape {np.shape(image)} is not allowed: expected HxW or HxWxC "
                         "with C in (1, 3, 4) (RGB[A] channels last)")
    if a.shape[2] == 4:
        a = a[..., :3]
    if a.dtype != np.uint8:
        if a.dtype.kind != "f":
            raise ValueError(f"{what} dtype {a.dtype} is not allowed: expected uint8 or float in [0, 1]")
        lo, hi = (float(a.min()), float(a.max())) if a.size else (0.0, 0.0)
        if not (lo >= 0.0 and hi <= 1.0):   # also catches NaN
            raise ValueError(f"{what} float values span [{lo:g}, {hi:g}]: expected finite "
                             "values in [0, 1]")
        a = np.rint(a * 255.0).astype(np.uint8)
    if a.shape[2] == 1:
        a = np.repeat(a, 3, axis=2)
    return np.ascontiguousarray(a)


def _crop(a: np.ndarray, roi: ROI | tuple | None, what: str) -> np.ndarray:
    if roi is None:
        return a
    if not isinstance(roi, ROI):
        x, y, w, h = roi
        roi = ROI("roi", int(x), int(y), int(w), int(h))
    H, W = a.shape[:2]
    if roi.x < 0 or roi.y < 0 or roi.w <= 0 or roi.h <= 0 or roi.x + roi.w > W or roi.y + roi.h > H:
        raise ValueError(f"ROI {roi.name!r} = {roi.x},{roi.y},{roi.w},{roi.h} (x,y,w,h) lies outside "
                         f"{what} of {W}x{H} (WxH)")
    return a[roi.y:roi.y + roi.h, roi.x:roi.x + roi.w]


def rgb_histograms(image, roi: ROI | tuple | None = None, bins: int = 256) -> np.ndarray:
    """Pixel counts per channel: float64 array (3, bins), rows R, G, B, over [0, 256) levels.

    ``roi`` is (x, y, w, h) or an :class:`ROI`; None is the whole image. Images are treated as
    RGB (the dataset's PNGs are RGB; convert BGR from cv2.imread first).
    """
    if isinstance(bins, bool) or not isinstance(bins, (int, np.integer)) or not 1 <= bins <= 256:
        raise ValueError(f"bins={bins!r} is not allowed: expected an integer in [1, 256]")
    a = _crop(_as_rgb_uint8(image), roi, "the image")
    return np.stack([cv2.calcHist([a], [c], None, [int(bins)], [0, 256])[:, 0]
                     for c in range(3)]).astype(np.float64)


def bhattacharyya(h1, h2) -> float:
    """Eq. (1) for two histograms of N bins (any non-negative weights; not normalised).

    Empty histograms follow OpenCV: when sum(H1) * sum(H2) <= FLT_EPSILON the normaliser is
    1, so the distance is 1 (nothing in common).
    """
    a = np.asarray(h1, dtype=np.float64).ravel()
    b = np.asarray(h2, dtype=np.float64).ravel()
    if a.shape != b.shape or a.size == 0:
        raise ValueError(f"histograms of shapes {np.shape(h1)} and {np.shape(h2)}: expected the "
                         "same, non-zero number of bins")
    if not (np.isfinite(a).all() and np.isfinite(b).all()) or (a < 0).any() or (b < 0).any():
        raise ValueError("histograms must hold finite, non-negative counts")
    n = a.size
    # mean(H1) * mean(H2) * N^2 == sum(H1) * sum(H2)
    denom = a.mean() * b.mean() * n * n
    scale = 1.0 / math.sqrt(denom) if denom > _FLT_EPSILON else 1.0
    return math.sqrt(max(1.0 - scale * float(np.sqrt(a * b).sum()), 0.0))


class ChannelDistances(NamedTuple):
    r: float
    g: float
    b: float

    @property
    def mean(self) -> float:
        """Table 1's "mean": the mean of the three channel distances."""
        return (self.r + self.g + self.b) / 3.0


def bhattacharyya_rgb(image1, image2, roi: ROI | tuple | None = None,
                      bins: int = 256) -> ChannelDistances:
    """Per-channel Eq. (1) distances between two images over the same ROI (or whole images)."""
    h1 = rgb_histograms(image1, roi, bins)
    h2 = rgb_histograms(image2, roi, bins)
    return ChannelDistances(*(bhattacharyya(h1[c], h2[c]) for c in range(3)))


def compare_rois(real, render, rois: Sequence[ROI] = (), bins: int = 256
                 ) -> dict[str, tuple[ChannelDistances, np.ndarray, np.ndarray]]:
    """{"Overall": ..., roi.name: ...} -> (distances, real histograms, render histograms).

    "Overall" (the whole image) always comes first. ROI coordinates apply to both images.
    """
    out = {}
    for roi in [None, *rois]:
        name = "Overall" if roi is None else roi.name
        h1 = rgb_histograms(real, roi, bins)
        h2 = rgb_histograms(render, roi, bins)
        out[name] = (ChannelDistances(*(bhattacharyya(h1[c], h2[c]) for c in range(3))), h1, h2)
    return out


def format_table(pre: dict, post: dict | None = None) -> str:
    """Table 1's layout as markdown: one column per ROI, rows Pre RGB / Pre mean [/ Post ...]."""
    names = list(pre)
    rows = [["Histogram", *names], ["---"] * (len(names) + 1)]

    def add(label, res):
        rows.append([f"{label} RGB", *(", ".join(f"{v:.2f}" for v in res[n][0]) for n in names)])
        rows.append([f"{label} mean", *(f"{res[n][0].mean:.3f}" for n in names)])

    add("Pre", pre)
    if post is not None:
        add("Post", post)
    return "\n".join("| " + " | ".join(r) + " |" for r in rows)


def plot_histograms(path: str, pre: dict, post: dict | None = None, title: str = "") -> None:
    """Figure 7-style PNG: a column per ROI; top row before, bottom row after augmentation.

    Each panel overlays the R, G, B histograms (fraction of the ROI's pixels per level) of the
    real image (solid) and the render (dashed). Uses the Agg canvas directly, so it neither
    needs a display nor changes matplotlib's global backend.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = [("before augmentation", pre)] + ([("after augmentation", post)] if post else [])
    names = list(pre)
    fig = Figure(figsize=(4.0 * len(names), 3.0 * len(rows)), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(rows), len(names), squeeze=False)
    colours = ("tab:red", "tab:green", "tab:blue")
    for i, (label, res) in enumerate(rows):
        for j, name in enumerate(names):
            ax = axes[i][j]
            d, h_real, h_render = res[name]
            bins = h_real.shape[1]
            x = (np.arange(bins) + 0.5) * (256.0 / bins)
            for c, col in enumerate(colours):
                ax.plot(x, h_real[c] / max(h_real[c].sum(), 1.0), color=col, lw=1.0)
                ax.plot(x, h_render[c] / max(h_render[c].sum(), 1.0), color=col, lw=1.0, ls="--")
            ax.set_xlim(0, 256)
            ax.set_title(f"{name}, {label}\nd = {d.r:.2f}, {d.g:.2f}, {d.b:.2f} "
                         f"(mean {d.mean:.3f})", fontsize=9)
            if i == len(rows) - 1:
                ax.set_xlabel("intensity level")
            if j == 0:
                ax.set_ylabel("fraction of pixels")
    axes[0][0].plot([], [], color="k", lw=1.0, label="real")
    axes[0][0].plot([], [], color="k", lw=1.0, ls="--", label="render")
    axes[0][0].legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, format="png")


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------

PROG = "h2a compare-histograms"


class _UsageError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse would print usage and sys.exit(2)
        raise _UsageError(message)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog=PROG,
        description="Per-channel Bhattacharyya distances (paper Eq. 1, Table 1) between the RGB "
                    "histograms of a real image and a render, for the whole image ('Overall') "
                    "and named ROIs, optionally before and after the paper's augmentation.")
    p.add_argument("real", metavar="REAL", help="real image (PNG/JPEG, read as RGB)")
    p.add_argument("render", metavar="RENDER", help="rendered image (read as RGB)")
    p.add_argument("--roi", action="append", default=[], metavar="NAME=x,y,w,h",
                   help="region of interest in pixels (top-left x, y, width, height), applied "
                        "to both images; repeatable")
    p.add_argument("--augment", action="store_true",
                   help="also compare after h2a_dataset.augment.PaperAugment, applied to both "
                        "images as in the paper (independent draws per image)")
    p.add_argument("--augment-render-only", action="store_true",
                   help="with --augment: augment only RENDER and compare it with the raw REAL")
    p.add_argument("--seed", type=int, default=0, help="augmentation seed (default 0)")
    p.add_argument("--distance-m", type=float, default=50.0,
                   help="target distance for the augmentation's blur/bloom scaling (default 50)")
    p.add_argument("--bins", type=int, default=256, help="histogram bins per channel (default 256)")
    p.add_argument("--out", metavar="PLOT.png", help="write a Figure 7-style plot")
    return p


def _load_rgb(path: str, what: str) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError

    if not os.path.isfile(path):
        raise _UsageError(f"{what}: no such file: {path}")
    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"))
    except (UnidentifiedImageError, OSError) as exc:
        raise _UsageError(f"{what}: cannot read {path} as an image ({exc})") from None


def compare_histograms_main(argv: list[str] | None = None) -> int:
    """``h2a compare-histograms REAL RENDER [--roi NAME=x,y,w,h ...] [--augment] [--seed S]
    [--distance-m D] [--out PLOT.png]``.

    Prints Table 1's layout (markdown) to stdout and returns 0; on a usage or input error
    prints one ``h2a compare-histograms: error: ...`` line to stderr and returns 2.

    "Post" follows the paper: PaperAugment is applied to both REAL and RENDER, each with its
    own stream from ``SeedSequence(seed).spawn(2)`` (equal draws would put identical polygons
    and noise in both and flatter the distance); ``--augment-render-only`` compares the
    augmented RENDER with the untouched REAL instead.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:          # --help
        return int(exc.code or 0)
    except _UsageError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    try:
        rois = [parse_roi(t) for t in args.roi]
        seen = {"Overall"}
        for r in rois:
            if r.name in seen:
                raise _UsageError(f"--roi {r.name!r}: duplicate name ('Overall' is reserved "
                                  "for the whole image)")
            seen.add(r.name)
        if args.augment_render_only and not args.augment:
            raise _UsageError("--augment-render-only needs --augment")
        if not (math.isfinite(args.distance_m) and args.distance_m >= 0):
            raise _UsageError(f"--distance-m {args.distance_m}: expected a finite number >= 0")
        if args.seed < 0:
            raise _UsageError(f"--seed {args.seed}: expected an integer >= 0")
        if not 1 <= args.bins <= 256:
            raise _UsageError(f"--bins {args.bins}: expected an integer in [1, 256]")
        if args.out and not os.path.isdir(os.path.dirname(os.path.abspath(args.out))):
            raise _UsageError(f"--out {args.out}: directory does not exist")
        real = _load_rgb(args.real, "REAL")
        render = _load_rgb(args.render, "RENDER")
        for r in rois:
            for what, img in (("REAL", real), ("RENDER", render)):
                _crop(img, r, f"{what} {os.path.basename(getattr(args, what.lower()))}")
        pre = compare_rois(real, render, rois, args.bins)
        post = None
        if args.augment:
            from .augment import PaperAugment

            aug = PaperAugment()
            s_real, s_render = np.random.SeedSequence(args.seed).spawn(2)
            aug_render = aug(render, distance_m=args.distance_m, seed=s_render)
            aug_real = (real if args.augment_render_only
                        else aug(real, distance_m=args.distance_m, seed=s_real))
            post = compare_rois(aug_real, aug_render, rois, args.bins)
    except (_UsageError, ValueError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    print(format_table(pre, post))
    if post is not None:
        which = "RENDER only" if args.augment_render_only else "both REAL and RENDER"
        print(f"\nPost: PaperAugment(seed={args.seed}, distance_m={args.distance_m:g}) applied to "
              f"{which}; Eq. (1) Bhattacharyya distance, {args.bins} bins, lower is better.")
    if args.out:
        try:
            plot_histograms(args.out, pre, post,
                            title=f"{os.path.basename(args.real)} (solid) vs "
                                  f"{os.path.basename(args.render)} (dashed)")
        except OSError as exc:
            print(f"{PROG}: error: --out {args.out}: {exc}", file=sys.stderr)
            return 2
        print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(compare_histograms_main())
