"""Study: Cycles settings for this scene, time per frame against quality.

Quality is measured on the target's pixels (the reference render's mask) against a
high-sample reference of the same frames: mean absolute error in 8-bit grey levels and
PSNR. Each variant renders the same lit frames of the mini plan; time is the median per
frame. Writes a markdown table to stdout and a plot to docs/figures/cycles_study.png.
Usage: python scripts/study_cycles.py [--size 128] [--frames 6] [--ref-samples 1024]
"""
from __future__ import annotations

import argparse
import os
import time
from dataclasses import replace

import numpy as np

from generator.blender_scene import H2AScene
from generator.config import RenderConfig, load_preset
from generator.plan import plan_frames, table_to_frame

VARIANTS = [
    ("4 spp", {"samples": 4}, {}),
    ("8 spp", {"samples": 8}, {}),
    ("16 spp", {"samples": 16}, {}),
    ("32 spp", {"samples": 32}, {}),
    ("64 spp", {"samples": 64}, {}),
    ("16 spp + OIDN denoise", {"samples": 16, "denoise": True}, {}),
    ("4 spp + OIDN denoise", {"samples": 4, "denoise": True}, {}),
    ("16 spp, 1 bounce", {"samples": 16, "max_bounces": 1}, {}),
    ("16 spp, 8 bounces", {"samples": 16, "max_bounces": 8}, {}),
    ("adaptive 0.05, 8-64 spp", {"samples": 64, "adaptive_threshold": 0.05, "adaptive_min_samples": 8}, {}),
    ("adaptive 0.1, 8-32 spp", {"samples": 32, "adaptive_threshold": 0.1, "adaptive_min_samples": 8}, {}),
    ("16 spp, persistent data off", {"samples": 16}, {"persistent": False}),
    ("16 spp, 1 thread", {"samples": 16, "threads": 1}, {}),
]


def render_set(render: RenderConfig, size: int, rows, extra: dict):
    scene = H2AScene(render, size, size)
    if extra.get("persistent") is False:
        scene.scene.render.use_persistent_data = False
    scene.apply(rows[0])
    scene.render()  # warm-up: kernels, BVH
    images, times = [], []
    for r in rows:
        scene.apply(r)
        t0 = time.perf_counter()
        fr = scene.render()
        times.append(time.perf_counter() - t0)
        images.append((fr.rgb.astype(np.float64), fr.mask > 0))
    scene.close()
    return images, float(np.median(times))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--ref-samples", type=int, default=1024)
    ap.add_argument("--plot", default="docs/figures/cycles_study.png")
    args = ap.parse_args()
    cfg = load_preset("mini", {"camera": {"width": args.size, "height": args.size}})
    df = table_to_frame(plan_frames(cfg))
    lit = df[(~df.in_eclipse) & (df.sun_dir_cam.apply(lambda s: s[2]) < 0)]  # sun behind the camera: lit side
    rows = [r for _, r in lit.iloc[np.linspace(0, len(lit) - 1, args.frames).astype(int)].iterrows()]
    base = replace(cfg.render, denoise=False)
    ref, ref_t = render_set(replace(base, samples=args.ref_samples, max_bounces=8), args.size, rows, {})
    results = []
    for name, over, extra in VARIANTS:
        imgs, t = render_set(replace(base, **over), args.size, rows, extra)
        mae, psnr = [], []
        for (a, _), (b, m) in zip(imgs, ref):
            d = a[m] - b[m]
            mae.append(np.mean(np.abs(d)))
            mse = np.mean(d * d)
            psnr.append(10 * np.log10(255.0**2 / max(mse, 1e-12)))
        results.append((name, t, float(np.mean(mae)), float(np.mean(psnr))))
        print(f"{name}: {t:.3f} s, MAE {np.mean(mae):.2f}, PSNR {np.mean(psnr):.1f} dB", flush=True)
    print(f"\nmachine: {os.cpu_count()} cores; {args.size}x{args.size}, {len(rows)} lit frames of the mini plan; "
          f"reference: {args.ref_samples} spp, 8 bounces ({ref_t:.2f} s/frame)\n")
    print("| variant | s / frame (median) | MAE on target (grey levels) | PSNR on target (dB) |")
    print("|---|---:|---:|---:|")
    for name, t, mae, psnr in results:
        print(f"| {name} | {t:.3f} | {mae:.2f} | {psnr:.1f} |")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for name, t, mae, psnr in results:
        ax.scatter(t, psnr)
        ax.annotate(name, (t, psnr), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_xlabel("seconds per frame (median, log scale)")
    ax.set_ylabel(f"PSNR on target pixels vs {args.ref_samples} spp (dB)")
    ax.set_title(f"Cycles settings for the H2A scene, {args.size}² px, {os.cpu_count()} CPU cores")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    os.makedirs(os.path.dirname(args.plot), exist_ok=True)
    fig.savefig(args.plot, dpi=120)
    print(f"\nplot: {args.plot}")


if __name__ == "__main__":
    main()
