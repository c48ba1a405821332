"""Benchmark: resident memory of one Blender process over a long render loop.

Renders N frames of the mini plan in one process (the scene built once, as `generate` does)
and samples VmRSS and the peak VmHWM every 50 frames, to decide whether workers must be
restarted (render.restart_every_shards). Usage: python scripts/bench_memory.py [--frames 600]
"""
from __future__ import annotations

import argparse
import time

from generator.blender_scene import H2AScene
from generator.config import load_preset
from generator.plan import plan_frames, table_to_frame


def _mem_mb() -> tuple[float, float]:
    vals = {}
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(("VmRSS", "VmHWM")):
                k, v = line.split(":")
                vals[k] = int(v.split()[0]) / 1024
    return vals["VmRSS"], vals["VmHWM"]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--size", type=int, default=64)
    args = ap.parse_args()
    cfg = load_preset("mini", {"camera": {"width": args.size, "height": args.size}})
    rows = [r for _, r in table_to_frame(plan_frames(cfg)).iterrows()]
    scene = H2AScene(cfg.render, args.size, args.size)
    print("| frames rendered | RSS (MB) | peak RSS (MB) |")
    print("|---:|---:|---:|")
    rss0, _ = _mem_mb()
    print(f"| 0 | {rss0:.0f} | {_mem_mb()[1]:.0f} |", flush=True)
    t0 = time.perf_counter()
    for i in range(args.frames):
        scene.apply(rows[i % len(rows)])
        scene.render()
        if (i + 1) % 50 == 0:
            rss, hwm = _mem_mb()
            print(f"| {i + 1} | {rss:.0f} | {hwm:.0f} |", flush=True)
    rss, hwm = _mem_mb()
    print(f"\n{args.frames} frames at {args.size}² in {time.perf_counter() - t0:.0f} s; "
          f"RSS grew {rss - rss0:+.0f} MB ({(rss - rss0) / args.frames * 1000:.1f} kB/frame), peak {hwm:.0f} MB")


if __name__ == "__main__":
    main()
