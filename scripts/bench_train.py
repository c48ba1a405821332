#!/usr/bin/env python
"""Training throughput of ``h2a_dataset.train.train`` vs a bare torch loop, and inference speed.

Same model (PoseNet, --base-width), batch size and input size in one process:

* train() path: one epoch of ``train`` (HF dataset decode -> tensor, DataLoader, Eq. (2) loss
  with schedule weights, Adam), capped at --steps steps; images/s as train() measures it
  (the epoch loop only: validation and checkpointing excluded);
* bare loop: the same number of forward/backward/Adam steps on one pre-stacked batch of the
  same real images (no data pipeline): the ceiling for the loop;
* inference: eval-mode, no_grad forward on that batch.

Medians over --repeats. Prints a markdown table.

    python scripts/bench_train.py --data /tmp/h2a_mini --batch-size 16 --input-size 64 --base-width 32
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402

from h2a_dataset.data import load_dataset  # noqa: E402
from h2a_dataset.loss import pose_loss  # noqa: E402
from h2a_dataset.model import PoseNet  # noqa: E402
from h2a_dataset.train import FrameDataset, TrainConfig, train  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True)
    p.add_argument("--config", default="all")
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--input-size", type=int, default=64)
    p.add_argument("--base-width", type=int, default=32)
    p.add_argument("--steps", type=int, default=0, help="steps per epoch (0 = whole epoch, so epoch 2 reads cached images)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--workers", type=int, default=0)
    p.add_argument("--augment", action=argparse.BooleanOptionalAction, default=False)
    a = p.parse_args(argv)

    dsd = load_dataset(a.data, a.config)
    size = (a.input_size, a.input_size)
    fds = FrameDataset(dsd["train"], size)
    n = a.batch_size
    x = torch.stack([fds[i % len(fds)][0] for i in range(n)])
    y = fds.targets[[i % len(fds) for i in range(n)]]

    path, bare, infer = [], [], []
    for r in range(a.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            # two epochs; the second is the steady state (torch warmed up, decoded images cached)
            res = train(TrainConfig(data=a.data, config=a.config, epochs=2, batch_size=n, input_size=a.input_size,
                                    base_width=a.base_width, workers=a.workers, augment=a.augment, seed=r,
                                    out=tmp, progress=False, max_steps_per_epoch=a.steps or None),
                        dataset_dict=dsd, log=lambda s: None)
        path.append(res["history"][-1]["images_per_s"])
        steps = min(a.steps or len(fds) // n, -(-len(fds) // n))
        model = PoseNet(size, base_width=a.base_width, seed=r)
        opt = torch.optim.Adam(model.parameters(), lr=1e-3)
        model.train()
        t0 = time.perf_counter()
        for _ in range(steps):
            loss = pose_loss(model(x), y, 1.0, 1.0, 10.0, wrap_image_angles=True)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        bare.append(steps * n / (time.perf_counter() - t0))
        model.eval()
        with torch.no_grad():
            model(x)
            t0 = time.perf_counter()
            for _ in range(steps):
                model(x)
        infer.append(steps * n / (time.perf_counter() - t0))
    mp, mb, mi = statistics.median(path), statistics.median(bare), statistics.median(infer)
    print(f"PoseNet base width {a.base_width}, input {a.input_size}x{a.input_size}, batch {n}, {a.steps} steps, "
          f"{a.repeats} repeats (median), torch {torch.__version__}, {torch.get_num_threads()} threads, "
          f"augment {'on' if a.augment else 'off'}, workers {a.workers}")
    print()
    print("| measurement | images/s (median) | runs |")
    print("|---|---:|---|")
    print(f"| train() path | {mp:.1f} | {', '.join(f'{v:.1f}' for v in path)} |")
    print(f"| bare torch loop | {mb:.1f} | {', '.join(f'{v:.1f}' for v in bare)} |")
    print(f"| ratio train()/bare | {mp / mb:.2f} | |")
    print(f"| inference (eval, no_grad) | {mi:.1f} | {', '.join(f'{v:.1f}' for v in infer)} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
