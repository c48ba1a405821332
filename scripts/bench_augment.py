#!/usr/bin/env python
"""Throughput of PaperAugment vs PIL PNG decoding of the same images, on one core.

The target (issue #4) is that augmenting an image costs no more than decoding its PNG, so
on-the-fly augmentation never becomes the data loader's bottleneck. Both are timed in the same
process, interleaved image by image (so a noisy neighbour hits both alike); we report the
median per-image time over all repeats x images, the ratio augment / decode (<= 1 is the
goal), and the ratio of the fastest repeats (the least contended).

Test images look like the renders: black space, a bright elongated body with shading and
render noise, a saturated highlight (exercises bloom and corona), RGB uint8. Each repeat
decodes and augments the same set of distinct images.

    python scripts/bench_augment.py                    # 128 and 512, markdown table
    python scripts/bench_augment.py --sizes 128,512 --images 16 --repeats 15 --cpu 0
"""
from __future__ import annotations

import argparse
import io
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from h2a_dataset.augment import PaperAugment  # noqa: E402


def render_like(n: int, seed: int) -> np.ndarray:
    """A render-like RGB uint8 image of n x n: dark background, bright elongated object."""
    rng = np.random.default_rng(seed)
    img = np.zeros((n, n, 3), np.float32)
    angle = float(rng.uniform(0, 180))
    centre = (n / 2 + rng.uniform(-0.1, 0.1) * n, n / 2 + rng.uniform(-0.1, 0.1) * n)
    body = np.zeros((n, n), np.uint8)
    cv2.ellipse(body, (int(centre[0]), int(centre[1])), (int(0.30 * n), int(0.10 * n)), angle,
                0, 360, 255, -1)
    # sun-lit shading across the body: bright on one side, dark on the other
    yy, xx = np.mgrid[0:n, 0:n].astype(np.float32)
    t = np.deg2rad(angle + 90)
    shade = 0.35 + 0.55 * np.clip(0.5 + ((xx - centre[0]) * np.cos(t) + (yy - centre[1]) * np.sin(t))
                                  / (0.2 * n), 0, 1)
    img[body > 0] = (shade[body > 0, None] * np.array([1.0, 0.97, 0.93], np.float32))
    hl = np.zeros((n, n), np.uint8)
    cv2.rectangle(hl, (int(centre[0] - n / 14), int(centre[1] - n / 28)),
                  (int(centre[0] + n / 14), int(centre[1] + n / 28)), 255, -1)
    img[hl > 0] = 1.0
    img += (rng.normal(0, 0.02, img.shape) * (body > 0)[..., None]).astype(np.float32)
    return (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)


def png_bytes(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG")   # PIL default compression, like the writer
    return buf.getvalue()


def bench(size: int, n_images: int, repeats: int, distance_m: float) -> dict:
    images = [render_like(size, seed) for seed in range(n_images)]
    blobs = [png_bytes(a) for a in images]
    aug = PaperAugment()
    rng = np.random.default_rng(0)

    def decode(i):
        Image.open(io.BytesIO(blobs[i])).load()

    def augment(i):
        aug(images[i], distance_m=distance_m, rng=rng)

    def augment_float(i):
        aug.to_float(images[i], distance_m=distance_m, rng=rng)

    jobs = {"decode": decode, "augment": augment, "augment_float": augment_float}
    for i in range(n_images):         # warm-up: caches, allocator, lazy imports
        for f in jobs.values():
            f(i)
    times = {k: [] for k in jobs}
    clock = time.perf_counter
    per_repeat = {k: [] for k in jobs}
    for _ in range(repeats):
        # interleaved image by image, so contention from other processes hits all three alike
        acc = dict.fromkeys(jobs, 0.0)
        for i in range(n_images):
            for k, f in jobs.items():
                t0 = clock()
                f(i)
                dt = clock() - t0
                times[k].append(dt)
                acc[k] += dt
        for k in jobs:
            per_repeat[k].append(acc[k] / n_images)
    # median over all timed calls (repeats x images): one preempted call cannot move it
    med = {k: statistics.median(v) for k, v in times.items()}
    best = {f"{k}_best": min(v) for k, v in per_repeat.items()}
    return {"size": size, "png_kib": sum(map(len, blobs)) / len(blobs) / 1024, **med, **best}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", default="128,512", help="comma-separated square sizes (px)")
    p.add_argument("--images", type=int, default=16, help="distinct images per size")
    p.add_argument("--repeats", type=int, default=15, help="timed repeats (median reported)")
    p.add_argument("--distance-m", type=float, default=50.0)
    p.add_argument("--cpu", type=int, default=None,
                   help="pin the process to this CPU (default: the first allowed one)")
    args = p.parse_args(argv)

    cv2.setNumThreads(1)              # one core: no OpenCV worker threads
    if hasattr(os, "sched_setaffinity"):
        cpu = args.cpu if args.cpu is not None else min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {cpu})
    rows = [bench(int(s), args.images, args.repeats, args.distance_m) for s in args.sizes.split(",")]

    print(f"PaperAugment vs PIL PNG decode, one core ({platform.processor() or platform.machine()}, "
          f"Python {platform.python_version()}, numpy {np.__version__}, OpenCV {cv2.__version__}, "
          f"Pillow {Image.__version__}); median per image over {args.repeats} repeats x "
          f"{args.images} images, "
          f"distance {args.distance_m:g} m.\n")
    print("| size | PNG size | PIL decode | PaperAugment (uint8 out) | ratio augment/decode "
          "| PaperAugment.to_float (float32 out) | ratio |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        d, a, f = r["decode"], r["augment"], r["augment_float"]
        print(f"| {r['size']}x{r['size']} | {r['png_kib']:.0f} KiB "
              f"| {d * 1e6:.0f} us ({1 / d:,.0f} img/s) "
              f"| {a * 1e6:.0f} us ({1 / a:,.0f} img/s) | {a / d:.2f} "
              f"| {f * 1e6:.0f} us ({1 / f:,.0f} img/s) | {f / d:.2f} |")
    print("\nBest-of-repeats ratios (the least-contended repeat of each), augment/decode: "
          + "; ".join(f"{r['size']}x{r['size']}: {r['augment_best'] / r['decode_best']:.2f} "
                      f"(to_float {r['augment_float_best'] / r['decode_best']:.2f})" for r in rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
