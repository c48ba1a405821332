"""Benchmark: frames/s of `h2a generate` against a bare bpy loop over the same scene.

The bare loop builds the same scene, sets the same transforms and calls Cycles directly
(no plan, no read-back checks, no PNG re-encoding, no Parquet); `generate` is the full path
into a fresh dataset folder (plan, scene build, render, encode, write, finalize). Both
include building the scene, as any script must. Same frames, same settings, same run; medians over repeats.
Usage: python scripts/bench_render.py [--frames 24] [--repeats 3] [--sizes 64,512]
"""
from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

from generator.blender_scene import H2AScene, _frame_with_z, _matrix4_from, _quiet_stdout
from generator.config import load_preset
from generator.generate import generate
from generator.plan import plan_frames, table_to_frame
from h2a_dataset.rotations import quat_to_matrix


def bare_loop(cfg, rows) -> float:
    t0 = time.perf_counter()
    scene = H2AScene(cfg.render, cfg.camera.width, cfg.camera.height)
    bpy = scene.bpy
    scene.scene.render.filepath = os.path.join(scene._tmp.name, "bare.png")
    for r in rows:
        scene.target.matrix_world = _matrix4_from(quat_to_matrix(np.asarray(r["q_cam_from_body"])), r["t_cam_body_m"])
        scene.sun.matrix_world = _matrix4_from(_frame_with_z(r["sun_dir_cam"]), np.zeros(3))
        scene.scene.cycles.seed = int(r["render_seed"])
        with _quiet_stdout():
            bpy.ops.render.render(write_still=True)
    rate = len(rows) / (time.perf_counter() - t0)
    scene.close()
    return rate


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=24)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--sizes", default="64,512")
    ap.add_argument("--samples", type=int, default=None, help="override render.samples")
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores")
    print("| resolution | samples | frames | bare bpy frames/s | h2a generate frames/s | ratio |")
    print("|---|---:|---:|---:|---:|---:|")
    for size in (int(s) for s in args.sizes.split(",")):
        base = load_preset("mini")
        samples = args.samples or (base.render.samples if size <= 128 else 32)
        n_per = max(2, args.frames // 9)
        tumbles = [{"name": t.name, "kind": t.kind, "num_frames": n_per + 1, "frame_step_s": t.frame_step_s,
                    "spin_axis_hill": list(t.spin_axis_hill), "symmetry_axis_hill": list(t.symmetry_axis_hill),
                    "momentum_axis_hill": list(t.momentum_axis_hill)} for t in base.tumbles]
        cfg = load_preset("mini", {"camera": {"width": size, "height": size},
                                   "render": {"samples": samples, "frames_per_shard": 1000,
                                              "eclipse": "render"},
                                   "splits": {"validation_fraction": 0.0}, "tumbles": tumbles})
        rows = [r for _, r in table_to_frame(plan_frames(cfg)).iterrows()]
        bare_loop(cfg, rows[:2])  # warm up (kernel load, module import)
        bare, full = [], []
        for _ in range(args.repeats):
            bare.append(bare_loop(cfg, rows))
            out = Path(tempfile.mkdtemp()) / "ds"
            t0 = time.perf_counter()
            generate(cfg, out, progress=False)
            full.append(len(rows) / (time.perf_counter() - t0))
            shutil.rmtree(out.parent)
        b, f = float(np.median(bare)), float(np.median(full))
        print(f"| {size}×{size} | {samples} | {len(rows)} | {b:.2f} | {f:.2f} | {f / b:.2f} |", flush=True)


if __name__ == "__main__":
    main()
