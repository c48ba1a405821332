#!/usr/bin/env python
"""Table 1 / Figures 7-8 study: Bhattacharyya distance (Eq. 1) of RGB histograms.

The paper (section 3, "Augmented Render to Real Comparison") compared *real* images of its
micro-satellite mock-up with renders, before and after the post-processing augmentation.
We have no real images of the H-IIA upper stage, so this script has two modes:

Dataset mode (default) -- how far PaperAugment moves a render's histograms::

    python scripts/histogram_study.py --data /tmp/h2a_cpu [--frames 50] [--seed 0] \
        [--config NAME] [--doc docs/REPRODUCTION.md] [--plot docs/figures/histogram_study.png]

  N test-split frames are drawn with ``numpy.random.default_rng(seed)`` (without replacement,
  from every config's test shards, or only ``--config``'s). Each clean render is compared with
  its own PaperAugment-ed copy (distance = the row's ``target_distance_m``; one
  ``SeedSequence(seed).spawn(N)`` child per frame) over three ROIs:

  * ``Overall``    the whole image;
  * ``Target``     the row's ``bbox_xyxy_px`` box (floor/ceil to whole pixels, clipped);
  * ``Background`` a FIXED corner box, the top-left (W//4) x (H//4) corner (16x16 px at 64x64).
    The image minus the target box is not a box, so a fixed corner stands in for it; a quarter
    of each side keeps clear of the centred target on most frames (the top-left *quadrant*
    overlapped the target box on every frame); the report counts frames where it overlaps.

  The mean +- std over frames is written in Table 1's layout to ``--doc`` between the
  ``<!-- table1:start -->`` / ``<!-- table1:end -->`` markers, next to the paper's Table 1,
  and a Figure 7-style plot (pooled histograms, clean solid vs augmented dashed) to ``--plot``.

Real-image mode -- exactly the paper's protocol on a user pair::

    python scripts/histogram_study.py --real REAL.png --render RENDER.png \
        [--roi NAME=x,y,w,h ...] [--seed 0] [--distance-m 50] [--plot PLOT.png] [--doc FILE]

  pre = real vs render; post = augmented real vs augmented render (the paper augmented both;
  independent streams from ``SeedSequence(seed).spawn(2)``, as ``h2a compare-histograms``).
  Prints the table; writes the doc section only when ``--doc`` is given.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import glob
import io
import math
import os
import shlex
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from h2a_dataset.histograms import (  # noqa: E402
    ROI,
    ChannelDistances,
    bhattacharyya_rgb,
    compare_rois,
    format_table,
    parse_roi,
    plot_histograms,
    rgb_histograms,
)

START = "<!-- table1:start -->"
END = "<!-- table1:end -->"
ROI_NAMES = ("Overall", "Target", "Background")

#: The paper's Table 1 (micro-satellite mock-up, real vs render), per channel R, G, B and mean.
PAPER_TABLE1 = {
    "Pre": {"Overall": ((.32, .30, .25), 0.291), "MLI": ((.33, .37, .39), 0.359),
            "Solar Panel": ((.45, .34, .30), 0.362)},
    "Post": {"Overall": ((.23, .17, .13), 0.176), "MLI": ((.11, .11, .23), 0.148),
             "Solar Panel": ((.29, .25, .22), 0.254)},
}


# --------------------------------------------------------------------------------------------
# Doc section
# --------------------------------------------------------------------------------------------

def replace_section(text: str, body: str) -> str:
    """Replace what lies between the table1 markers by ``body``; append the section if absent.

    Everything outside the markers is kept byte for byte.
    """
    block = f"{START}\n{body.strip(chr(10))}\n{END}"
    i = text.find(START)
    j = text.find(END, i + len(START)) if i >= 0 else -1
    if i >= 0 and j >= 0:
        return text[:i] + block + text[j + len(END):]
    if text and not text.endswith("\n"):
        text += "\n"
    return text + ("\n" if text else "") + block + "\n"


def write_section(doc: str | os.PathLike, body: str) -> None:
    """Read-modify-write ``doc`` just now, touching only the table1 section."""
    p = Path(doc)
    text = p.read_text() if p.exists() else ""
    new = replace_section(text, body)
    tmp = p.with_name(p.name + ".table1.tmp")
    tmp.write_text(new)
    os.replace(tmp, p)


def paper_table() -> str:
    names = list(PAPER_TABLE1["Pre"])
    rows = [["Histogram", *names], ["---"] * (len(names) + 1)]
    for label, res in PAPER_TABLE1.items():
        rows.append([f"{label} RGB", *(", ".join(f"{v:.2f}".lstrip("0") for v in res[n][0])
                                       for n in names)])
        rows.append([f"{label} mean", *(f"{res[n][1]:.3f}" for n in names)])
    return "\n".join("| " + " | ".join(r) + " |" for r in rows)


# --------------------------------------------------------------------------------------------
# Real-image mode
# --------------------------------------------------------------------------------------------

def load_rgb(path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def real_image_study(real_path, render_path, rois=(), seed: int = 0, distance_m: float = 50.0,
                     bins: int = 256, plot: str | None = None):
    """The paper's Table 1 protocol. Returns (pre, post, markdown table)."""
    from h2a_dataset.augment import PaperAugment

    rois = [r if isinstance(r, ROI) else parse_roi(r) for r in rois]
    names = ["Overall", *(r.name for r in rois)]
    if len(set(names)) != len(names):
        raise ValueError(f"ROI names must be unique and not 'Overall': {names}")
    real, render = load_rgb(real_path), load_rgb(render_path)
    pre = compare_rois(real, render, rois, bins)
    aug = PaperAugment()
    s_real, s_render = np.random.SeedSequence(seed).spawn(2)
    aug_real = aug(real, distance_m=distance_m, rng=np.random.default_rng(s_real))
    aug_render = aug(render, distance_m=distance_m, rng=np.random.default_rng(s_render))
    post = compare_rois(aug_real, aug_render, rois, bins)
    if plot:
        plot_histograms(plot, pre, post, title=f"{os.path.basename(str(real_path))} (solid) vs "
                                               f"{os.path.basename(str(render_path))} (dashed)")
    return pre, post, format_table(pre, post)


# --------------------------------------------------------------------------------------------
# Dataset mode
# --------------------------------------------------------------------------------------------

def load_test_rows(data: str, config: str | None = None):
    """(frame_id, image PNG bytes, target_distance_m, bbox_xyxy_px) of every test row."""
    import pyarrow.parquet as pq

    pattern = os.path.join(data, "data", config or "*", "test-*.parquet")
    files = sorted(glob.glob(pattern))
    if not files:
        raise FileNotFoundError(f"no test shards match {pattern}")
    rows = []
    for f in files:
        t = pq.read_table(f, columns=["frame_id", "image", "target_distance_m", "bbox_xyxy_px"])
        d = t.to_pydict()
        for fid, img, dist, bb in zip(d["frame_id"], d["image"], d["target_distance_m"],
                                      d["bbox_xyxy_px"]):
            rows.append((fid, img["bytes"], dist, bb))
    return rows


def bbox_roi(bbox, width: int, height: int) -> ROI | None:
    """The target box in whole pixels (floor/ceil, clipped), or None when empty/invalid."""
    if bbox is None or len(bbox) != 4 or not all(v is not None and math.isfinite(v) for v in bbox):
        return None
    x0, y0 = max(0, math.floor(bbox[0])), max(0, math.floor(bbox[1]))
    x1, y1 = min(width, math.ceil(bbox[2])), min(height, math.ceil(bbox[3]))
    if x1 <= x0 or y1 <= y0:
        return None
    return ROI("Target", x0, y0, x1 - x0, y1 - y0)


def background_roi(width: int, height: int) -> ROI:
    return ROI("Background", 0, 0, max(1, width // 4), max(1, height // 4))


def _overlaps(a: ROI, b: ROI) -> bool:
    return a.x < b.x + b.w and b.x < a.x + a.w and a.y < b.y + b.h and b.y < a.y + a.h


def dataset_study(data: str, frames: int = 50, seed: int = 0, config: str | None = None,
                  bins: int = 256) -> dict:
    """Clean render vs its PaperAugment-ed copy over N seeded test frames."""
    from PIL import Image

    from h2a_dataset.augment import PaperAugment

    rows = load_test_rows(data, config)
    n = min(int(frames), len(rows))
    rng = np.random.default_rng(seed)
    picks = np.sort(rng.choice(len(rows), size=n, replace=False))
    children = np.random.SeedSequence(seed).spawn(n)
    aug = PaperAugment()
    dists = {k: [] for k in ROI_NAMES}
    hists = {k: [np.zeros((3, bins)), np.zeros((3, bins))] for k in ROI_NAMES}
    overlap = no_target = 0
    frame_ids, sizes = [], set()
    for child, idx in zip(children, picks):
        fid, png, dist_m, bbox = rows[int(idx)]
        with Image.open(io.BytesIO(png)) as im:
            clean = np.asarray(im.convert("RGB"))
        h, w = clean.shape[:2]
        sizes.add((w, h))
        augmented = aug(clean, distance_m=float(dist_m), rng=np.random.default_rng(child))
        bg = background_roi(w, h)
        tgt = bbox_roi(bbox, w, h)
        if tgt is None:
            no_target += 1
        elif _overlaps(tgt, bg):
            overlap += 1
        for name, roi in (("Overall", None), ("Target", tgt), ("Background", bg)):
            if name == "Target" and tgt is None:
                continue
            dists[name].append(tuple(bhattacharyya_rgb(clean, augmented, roi, bins)))
            hists[name][0] += rgb_histograms(clean, roi, bins)
            hists[name][1] += rgb_histograms(augmented, roi, bins)
        frame_ids.append(fid)
    stats = {}
    for name in ROI_NAMES:
        a = np.asarray(dists[name], dtype=np.float64).reshape(-1, 3)
        means = a.mean(axis=1) if len(a) else np.zeros(0)
        stats[name] = {
            "n": len(a),
            "rgb_mean": a.mean(axis=0) if len(a) else np.full(3, np.nan),
            "rgb_std": a.std(axis=0) if len(a) else np.full(3, np.nan),
            "mean_mean": float(means.mean()) if len(a) else float("nan"),
            "mean_std": float(means.std()) if len(a) else float("nan"),
        }
    return {"stats": stats, "hists": hists, "frames": n, "pool": len(rows), "seed": seed,
            "config": config, "frame_ids": frame_ids, "overlap": overlap,
            "no_target": no_target, "sizes": sorted(sizes), "bins": bins}


def dataset_table(res: dict) -> str:
    st = res["stats"]
    rows = [["Histogram", *ROI_NAMES], ["---"] * (len(ROI_NAMES) + 1)]
    rows.append(["Render vs augmented RGB (mean ± std)",
                 *(", ".join(f"{m:.2f} ± {s:.2f}" for m, s in zip(st[k]["rgb_mean"],
                                                                  st[k]["rgb_std"]))
                   for k in ROI_NAMES)])
    rows.append(["Render vs augmented mean (mean ± std)",
                 *(f"{st[k]['mean_mean']:.3f} ± {st[k]['mean_std']:.3f}" for k in ROI_NAMES)])
    rows.append(["frames", *(str(st[k]["n"]) for k in ROI_NAMES)])
    return "\n".join("| " + " | ".join(r) + " |" for r in rows)


def plot_dataset(path: str, res: dict) -> None:
    """Figure 7-style: one panel per ROI, pooled over the frames; clean solid, augmented dashed."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.0 * len(ROI_NAMES), 3.2), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, len(ROI_NAMES), squeeze=False)[0]
    colours = ("tab:red", "tab:green", "tab:blue")
    bins = res["bins"]
    x = (np.arange(bins) + 0.5) * (256.0 / bins)
    for ax, name in zip(axes, ROI_NAMES):
        clean, augd = res["hists"][name]
        st = res["stats"][name]
        for c, col in enumerate(colours):
            ax.semilogy(x, clean[c] / max(clean[c].sum(), 1.0) + 1e-6, color=col, lw=1.0)
            ax.semilogy(x, augd[c] / max(augd[c].sum(), 1.0) + 1e-6, color=col, lw=1.0, ls="--")
        ax.set_xlim(0, 256)
        ax.set_xlabel("intensity level")
        ax.set_title(f"{name} (n={st['n']})\nd = {st['mean_mean']:.3f} ± {st['mean_std']:.3f}",
                     fontsize=9)
    axes[0].set_ylabel("fraction of pixels (log)")
    axes[0].plot([], [], color="k", lw=1.0, label="clean render")
    axes[0].plot([], [], color="k", lw=1.0, ls="--", label="PaperAugment-ed")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"H-IIA renders vs their augmentation: {res['frames']} test frames, "
                 f"seed {res['seed']} (no real images)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, format="png")


def dataset_section(res: dict, command: str, plot: str | None) -> str:
    st = res["stats"]
    sizes = ", ".join(f"{w}x{h}" for w, h in res["sizes"])
    lines = [
        "## Table 1: Bhattacharyya distance of RGB histograms (paper Eq. 1)",
        "",
        f"Command: `{command}` — run on {_dt.date.today().isoformat()}. "
        f"Code: `scripts/histogram_study.py`, `h2a_dataset/histograms.py`.",
        "",
        "**This is a different comparison from the paper's.** The paper measured its "
        "micro-satellite mock-up's *real* images against renders, before (Pre) and after (Post) "
        "augmenting both. We have no real images of the H-IIA upper stage, so below we measure "
        "how far `PaperAugment` moves a *render's* histograms: each clean render vs its own "
        "augmented copy. A value here is not a render-to-real gap; it shows how strongly the "
        "augmentation changes the image statistics (0 = unchanged, 1 = disjoint).",
        "",
        f"Ours: {res['frames']} frames drawn with `numpy.random.default_rng({res['seed']})` "
        f"without replacement from {res['pool']} test-split rows "
        f"({'config ' + res['config'] if res['config'] else 'all configs'}; image size {sizes}); "
        f"augmentation at the row's `target_distance_m`, one `SeedSequence({res['seed']})` child "
        f"per frame; {res['bins']} bins per channel; mean ± std over frames (std of the "
        "per-frame values, ddof 0). ROIs: **Overall** = whole image; **Target** = the row's "
        "`bbox_xyxy_px` (floor/ceil to whole pixels); **Background** = fixed top-left corner box "
        "`(x, y, w, h) = (0, 0, W//4, H//4)` (the image minus the target box is not a box; the "
        "top-left quadrant overlapped the centred target on every frame), which still overlaps the "
        f"target box on {res['overlap']} of {res['frames']} frames"
        + (f"; {res['no_target']} frames had no target box" if res["no_target"] else "") + ".",
        "",
        dataset_table(res),
        "",
        "Paper's Table 1 (micro-satellite mock-up, **real vs render**, Pre = before, Post = after "
        "augmenting both; MLI and Solar Panel are ROIs on that satellite — not comparable "
        "numbers):",
        "",
        paper_table(),
        "",
    ]
    if plot:
        rel = os.path.relpath(os.path.abspath(plot), ROOT / "docs")
        lines += [f"![histograms of clean vs augmented renders]({rel})", "",
                  f"Figure (`{os.path.relpath(os.path.abspath(plot), ROOT)}`): histograms "
                  "pooled over the frames, log scale; solid = clean render, dashed = augmented. "
                  "The augmentation zeroes values < 0.1, then lifts the whole image by a random "
                  "offset in [0, 0.3] and spreads it with speckle, so the black space (most of "
                  "Overall and Background) moves most: on each frame the sky lands on one level "
                  "in [0, 76] (the spikes), disjoint from the clean 0, hence d ≈ 1 with 256 "
                  "exact-level bins.", ""]
    lines += [f"Real-image mode (the paper's protocol, for a real/render pair): "
              "`python scripts/histogram_study.py --real REAL.png --render RENDER.png "
              "--roi NAME=x,y,w,h ...`."]
    return "\n".join(lines)


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", help="rendered dataset folder (dataset mode)")
    p.add_argument("--config", help="only this config's test shards (default: all)")
    p.add_argument("--frames", type=int, default=50)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--bins", type=int, default=256)
    p.add_argument("--real", help="real image (real-image mode)")
    p.add_argument("--render", help="render (real-image mode)")
    p.add_argument("--roi", action="append", default=[], metavar="NAME=x,y,w,h")
    p.add_argument("--distance-m", type=float, default=50.0, help="real-image mode distance")
    p.add_argument("--doc", default=None,
                   help="markdown file for the table1 section (dataset mode default: "
                        "docs/REPRODUCTION.md; real-image mode: none)")
    p.add_argument("--no-doc", action="store_true", help="do not write the doc section")
    p.add_argument("--plot", default=None,
                   help="figure path (dataset mode default docs/figures/histogram_study.png)")
    args = p.parse_args(argv)
    command = "python scripts/histogram_study.py " + shlex.join(argv)
    if args.seed < 0 or args.frames <= 0:
        p.error("--seed must be >= 0 and --frames > 0")
    if args.real or args.render:
        if not (args.real and args.render):
            p.error("real-image mode needs both --real and --render")
        pre, post, table = real_image_study(args.real, args.render, args.roi, args.seed,
                                            args.distance_m, args.bins, args.plot)
        print(table)
        if args.doc and not args.no_doc:
            body = "\n".join([
                "## Table 1: Bhattacharyya distance of RGB histograms (paper Eq. 1)", "",
                f"Command: `{command}` — run on {_dt.date.today().isoformat()}.", "",
                f"Real `{args.real}` vs render `{args.render}`; Post = PaperAugment on both "
                f"(seed {args.seed}, {args.distance_m:g} m).", "", table, "",
                "Paper's Table 1 (micro-satellite mock-up, real vs render):", "", paper_table()])
            write_section(args.doc, body)
        return 0
    if not args.data:
        p.error("give --data DIR (dataset mode) or --real/--render (real-image mode)")
    doc = None if args.no_doc else (args.doc or str(ROOT / "docs" / "REPRODUCTION.md"))
    plot = args.plot or str(ROOT / "docs" / "figures" / "histogram_study.png")
    res = dataset_study(args.data, args.frames, args.seed, args.config, args.bins)
    plot_dataset(plot, res)
    section = dataset_section(res, command, plot)
    print(dataset_table(res))
    print(f"\nwrote {plot}")
    if doc:
        write_section(doc, section)
        print(f"wrote the table1 section of {doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
