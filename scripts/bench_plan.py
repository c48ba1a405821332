"""Benchmark: planning the whole `paper` preset (RK4 at 0.1 s for every sequence).

Reports the median over repeats of (a) the compiled RK4 alone per sequence and (b) the full
plan per sequence (orbit, sun, camera, labels), against a pure-Python RK4 loop over the
same steps measured in the same run on a slice (ratio = speed-up). One core (the work is
single-threaded). Usage: python scripts/bench_plan.py [--repeats 3]
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from generator.config import load_preset
from generator.plan import _tumble_states, plan_sequence


def python_rk4(q, w, inertia, dt, steps):
    q = list(q)
    w = list(w)
    i1, i2, i3 = inertia

    def f(q, w):
        dw = ((i2 - i3) * w[1] * w[2] / i1, (i3 - i1) * w[2] * w[0] / i2, (i1 - i2) * w[0] * w[1] / i3)
        qw, qx, qy, qz = q
        wx, wy, wz = w
        dq = (0.5 * (-qx * wx - qy * wy - qz * wz), 0.5 * (qw * wx + qy * wz - qz * wy),
              0.5 * (qw * wy - qx * wz + qz * wx), 0.5 * (qw * wz + qx * wy - qy * wx))
        return dq, dw

    for _ in range(steps):
        k1 = f(q, w)
        k2 = f([a + 0.5 * dt * b for a, b in zip(q, k1[0])], [a + 0.5 * dt * b for a, b in zip(w, k1[1])])
        k3 = f([a + 0.5 * dt * b for a, b in zip(q, k2[0])], [a + 0.5 * dt * b for a, b in zip(w, k2[1])])
        k4 = f([a + dt * b for a, b in zip(q, k3[0])], [a + dt * b for a, b in zip(w, k3[1])])
        q = [a + dt / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(q, k1[0], k2[0], k3[0], k4[0])]
        w = [a + dt / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(w, k1[1], k2[1], k3[1], k4[1])]
        n = sum(x * x for x in q) ** 0.5
        q = [x / n for x in q]
    return q, w


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    cfg = load_preset("paper")
    conic = cfg.tumble("conic")
    stride = int(round(conic.frame_step_s / cfg.simulation.dt_s))
    steps = stride * (conic.num_frames - 1)
    _tumble_states(cfg, conic, 2, 1)  # compile outside the timing
    rk4, full = [], []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        _tumble_states(cfg, conic, conic.num_frames, stride)
        rk4.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for tumble in cfg.tumbles:
            for si in range(len(cfg.sun_cases)):
                plan_sequence(cfg, tumble, si)
        full.append((time.perf_counter() - t0) / (len(cfg.tumbles) * len(cfg.sun_cases)))
    q0, w0, _ = _tumble_states(cfg, conic, 2, 1)
    n_py = 20000
    py = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        python_rk4(q0, w0, cfg.simulation.inertia, cfg.simulation.dt_s, n_py)
        py.append((time.perf_counter() - t0) * steps / n_py)
    print(f"machine: {os.cpu_count()} cores; paper preset: {cfg.num_frames} frames, "
          f"{len(cfg.tumbles) * len(cfg.sun_cases)} sequences; longest sequence {steps} RK4 steps")
    print("| what | median s per sequence |")
    print("|---|---:|")
    print(f"| compiled RK4, conic (3 orbits, {steps} steps) | {np.median(rk4):.4f} |")
    print(f"| pure-Python RK4, same steps (extrapolated from {n_py}) | {np.median(py):.2f} |")
    print(f"| full plan per sequence (mean of 9), all columns | {np.median(full):.3f} |")
    print(f"speed-up of the compiled RK4 over pure Python: {np.median(py) / np.median(rk4):.0f}x")


if __name__ == "__main__":
    main()
