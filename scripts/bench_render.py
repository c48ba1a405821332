"""Benchmark: frames/s of `h2a generate` against a bare bpy loop over the same scene.

The bare loop builds the same scene, sets the same transforms and calls Cycles directly
(no plan, no read-back checks, no PNG re-encoding, no Parquet); `generate` is the full path
into a fresh dataset folder (plan, scene build, render, encode, write, finalize). Both
include building the scene, as any script must. Same frames, same settings, same run; medians over repeats.
At 512² the paper preset's render settings are used and the paper's wall time on this
machine is projected from the measured frames/s (eclipse frames render faster, so this
projection is an upper bound). `generate` runs with 1 and with 2 local processes.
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
    r0 = rows[0]
    scene.set_intrinsics(r0["fx_px"], r0["fy_px"], r0["cx_px"], r0["cy_px"])  # same camera as the plan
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
    print("| resolution | render settings | frames | bare bpy frames/s | generate, 1 process | ratio | generate, 2 processes | ratio |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for size in (int(s) for s in args.sizes.split(",")):
        base = load_preset("mini")
        render = load_preset("mini" if size <= 128 else "paper").render
        samples = args.samples or render.samples
        n_per = max(2, args.frames // 9)
        tumbles = [{"name": t.name, "kind": t.kind, "num_frames": n_per + 1, "frame_step_s": t.frame_step_s,
                    "spin_axis_hill": list(t.spin_axis_hill), "symmetry_axis_hill": list(t.symmetry_axis_hill),
                    "momentum_axis_hill": list(t.momentum_axis_hill)} for t in base.tumbles]
        cfg = load_preset("mini", {"camera": {"width": size, "height": size},
                                   "render": {"samples": samples, "frames_per_shard": max(2, n_per),
                                              "adaptive_threshold": render.adaptive_threshold,
                                              "adaptive_min_samples": render.adaptive_min_samples,
                                              "eclipse": "render"},
                                   "splits": {"validation_fraction": 0.0}, "tumbles": tumbles})
        rows = [r for _, r in table_to_frame(plan_frames(cfg)).iterrows()]
        bare_loop(cfg, rows[:2])  # warm up (kernel load, module import)
        bare, full, two = [], [], []
        for _ in range(args.repeats):
            bare.append(bare_loop(cfg, rows))
            for workers, acc in ((1, full), (2, two)):
                out = Path(tempfile.mkdtemp()) / "ds"
                t0 = time.perf_counter()
                generate(cfg, out, progress=False, workers=workers)
                acc.append(len(rows) / (time.perf_counter() - t0))
                shutil.rmtree(out.parent)
        b, f, f2 = (float(np.median(x)) for x in (bare, full, two))
        settings = f"{samples} spp" + (f", adaptive {render.adaptive_threshold}" if render.adaptive_threshold else "")
        print(f"| {size}×{size} | {settings} | {len(rows)} | {b:.2f} | {f:.2f} | {f / b:.2f} | {f2:.2f} | {f2 / b:.2f} |",
              flush=True)
        if size >= 512:
            paper = load_preset("paper").num_frames
            print(f"projected `paper` preset ({paper} frames) on this machine: {paper / max(f, f2) / 3600:.1f} h "
                  f"({'2' if f2 > f else '1'} process(es))", flush=True)


if __name__ == "__main__":
    main()
