#!/usr/bin/env python
"""Reproduce the paper's Table 3 protocol at a chosen budget and record it in docs/REPRODUCTION.md.

Protocol (paper section 4): train on sun cases A and B (the dataset's train split), validate and
test on the unseen sun case C (validation / test splits), report the RMSE of the in-plane (θ_in)
and out-of-plane (θ_out) angle per tumble config. We train one network on config ``all`` (or
one per config with ``--per-config``), evaluate on ``test`` per config, and write a section
between ``<!-- table3:start -->`` and ``<!-- table3:end -->`` of docs/REPRODUCTION.md with our
RMSE, the paper's value and a train-mean baseline, plus preset, epochs, wall time and device.

    python scripts/reproduce_paper.py --data /tmp/h2a_mini --epochs 30 --base-width 32
"""
from __future__ import annotations

import argparse
import json
import platform
import re
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from h2a_dataset.train import TrainConfig, evaluate, train  # noqa: E402

START, END = "<!-- table3:start -->", "<!-- table3:end -->"


def _preset(data: Path) -> str:
    for name in ("manifest.json", "plan.json"):
        f = data / name
        if f.is_file():
            try:
                d = json.loads(f.read_text())
                for k in ("preset", "name", "config_name"):
                    if isinstance(d.get(k), str):
                        return d[k]
                if isinstance(d.get("config"), dict) and isinstance(d["config"].get("name"), str):
                    return d["config"]["name"]
            except (ValueError, OSError):
                pass
    card = data / "README.md"
    if card.is_file():
        m = re.search(r"preset[^\w]*[`*]*(\w+)", card.read_text(), re.I)
        if m:
            return m.group(1)
    return "unknown"


def replace_section(doc: Path, body: str) -> None:
    text = doc.read_text() if doc.is_file() else "# Reproduction\n\n"
    block = f"{START}\n{body.rstrip()}\n{END}"
    if START in text and END in text:
        pre, rest = text.split(START, 1)
        post = rest.split(END, 1)[1]
        text = pre + block + post
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    doc.parent.mkdir(parents=True, exist_ok=True)
    doc.write_text(text)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True)
    p.add_argument("--epochs", type=int, default=25)
    p.add_argument("--batch-size", type=int, default=16)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--input-size", type=int, default=64)
    p.add_argument("--base-width", type=int, default=64)
    p.add_argument("--workers", type=int, default=0)
    p.add_argument("--augment", action=argparse.BooleanOptionalAction, default=True)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="auto")
    p.add_argument("--per-config", action="store_true", help="one network per tumble config instead of 'all'")
    p.add_argument("--out", default="runs/reproduce")
    p.add_argument("--doc", default=str(ROOT / "docs" / "REPRODUCTION.md"))
    a = p.parse_args(argv)

    data = Path(a.data)
    configs = ["flatspin_a", "flatspin_b", "conic"] if a.per_config else ["all"]
    rows, figures, devices, aug = [], [], set(), set()
    t0 = time.perf_counter()
    for cfg_name in configs:
        run = Path(a.out) / cfg_name
        res = train(TrainConfig(data=str(data), config=cfg_name, epochs=a.epochs, batch_size=a.batch_size,
                                lr=a.lr, input_size=a.input_size, base_width=a.base_width, workers=a.workers,
                                augment=a.augment, seed=a.seed, out=str(run), device=a.device, progress=False))
        rep = evaluate(run / "last", str(data), cfg_name, "test", run / "eval-test", device=a.device)
        rows += rep["rows"]
        figures += [str(Path(rep["out"]) / f) for f in rep["figures"]]
        devices.add(rep["device"])
        last = res["history"][-1] if res["history"] else {}
        print(f"{cfg_name}: last epoch {json.dumps(last)}", file=sys.stderr)
    wall = time.perf_counter() - t0
    from h2a_dataset.checkpoint import read_sidecar
    aug = {read_sidecar(Path(a.out) / c / "last")["extra"].get("augment") for c in configs}

    def f(v):
        return "—" if v is None or v != v else f"{v:.2f}"

    lines = [
        "## Table 3 (our run)",
        "",
        f"- dataset: `{data}` (preset **{_preset(data)}**), train on sun cases A+B, test on C",
        f"- training: config{'s' if len(configs) > 1 else ''} {', '.join(configs)}; **{a.epochs} epochs**, "
        f"batch {a.batch_size}, Adam lr {a.lr:g}, input {a.input_size}x{a.input_size}, "
        f"PoseNet base width {a.base_width}, seed {a.seed}, augmentation: {', '.join(sorted(aug))}",
        f"- wall time {wall / 60:.1f} min (train + evaluate) on {', '.join(sorted(devices))} "
        f"({platform.processor() or platform.machine()}, torch threads {__import__('torch').get_num_threads()})",
        f"- command: `python scripts/reproduce_paper.py --data {a.data} --epochs {a.epochs} "
        f"--base-width {a.base_width}{' --per-config' if a.per_config else ''}`",
        "",
        "| config | angle | n test | ours RMSE (°) | paper RMSE (°) | train-mean RMSE (°) |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['config']} | {r['angle']} | {r['n']} | {f(r['rmse_deg'])} | "
                     f"{f(r['paper_rmse_deg'])} | {f(r['train_mean_rmse_deg'])} |")
    lines += ["", "RMSE is wrap-aware (θ is an image-line angle, period 180°). The train-mean baseline predicts "
              "the circular mean of each config's train labels for every test frame.", "",
              "Figures (Figs. 14-15 style): " + ", ".join(f"`{x}`" for x in figures)]
    replace_section(Path(a.doc), "\n".join(lines))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
