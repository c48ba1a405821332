#!/usr/bin/env python
"""Reproduce the paper's Table 3 protocol at a chosen budget and record it in docs/REPRODUCTION.md.

Protocol (paper section 4): train on sun cases A and B (the dataset's train split), validate and
test on the unseen sun case C (validation / test splits), report the RMSE of the in-plane (θ_in)
and out-of-plane (θ_out) angle per tumble config. We train one network on config ``all`` (or
one per config with ``--per-config``), evaluate on ``test`` per config, and write a section
between ``<!-- table3:start -->`` and ``<!-- table3:end -->`` of docs/REPRODUCTION.md with our
RMSE, the paper's value and a train-mean baseline, plus preset, epochs, wall time and device.

    python scripts/reproduce_paper.py --data /tmp/h2a_mini --epochs 30 --base-width 32

Table 5 / Tables 6-7 (``--table5``; ``--skip-table3`` to run only them): train a 32-bit network on
the conic config (or reuse ``--fp32-checkpoint``), INQ-quantize it to 4 and 2 bits
(:func:`h2a_dataset.quantize.quantize`), evaluate all three on the conic test split (Eq. (2) test
loss, θ_in/θ_out RMSE, measured file sizes) and fit Eq. (5) (:func:`motion.fit_sinusoid`) to the
ground truth and each network's predictions. Written between ``<!-- table5:start/end -->`` and
``<!-- table67:start/end -->``.

    python scripts/reproduce_paper.py --data /tmp/h2a_inq --skip-table3 --table5 --epochs 40 \
        --base-width 32 --epochs-per-step 3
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


def publish_figures(paths, prefix: str, doc: Path) -> list[str]:
    """Copy run figures next to the doc (docs/figures/<prefix>_<name>) and return markdown
    image links, so the committed page shows them instead of pointing into a scratch folder."""
    import shutil

    fig_dir = Path(doc).parent / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    links = []
    for p in map(Path, paths):
        if p.exists():
            dest = fig_dir / f"{prefix}_{p.name}"
            shutil.copy2(p, dest)
            links.append(f"![{p.stem}](figures/{dest.name})")
    return links


def replace_section(doc: Path, body: str, start: str = START, end: str = END) -> None:
    text = doc.read_text() if doc.is_file() else "# Reproduction\n\n"
    block = f"{start}\n{body.rstrip()}\n{end}"
    if start in text and end in text:
        pre, rest = text.split(start, 1)
        post = rest.split(end, 1)[1]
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
    p.add_argument("--table5", action="store_true", help="also run the Table 5 / Tables 6-7 INQ step (conic)")
    p.add_argument("--skip-table3", action="store_true", help="do not run the Table 3 step")
    p.add_argument("--fp32-checkpoint", default=None, help="Table 5: reuse this trained conic checkpoint")
    p.add_argument("--epochs-per-step", type=int, default=3, help="Table 5: INQ retraining epochs per partition step")
    p.add_argument("--inq-optimizer", default="sgd", choices=["sgd", "adam"])
    p.add_argument("--inq-lr", type=float, default=1e-3)
    p.add_argument("--resume", action="store_true",
                   help="Table 5: continue each INQ run from OUT/table5/inq-<b>bit/last where it exists")
    a = p.parse_args(argv)
    if not a.skip_table3:
        _table3(a)
    if a.table5:
        _table5(a)
    return 0


def _table3(a) -> None:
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
              "Figures (Figs. 14-15 style, first 200 test frames):", ""] + publish_figures(figures, "table3", Path(a.doc))
    replace_section(Path(a.doc), "\n".join(lines))
    print("\n".join(lines))


# ------------------------------------------------------------------------------------ Table 5, Tables 6-7
T5_START, T5_END = "<!-- table5:start -->", "<!-- table5:end -->"
T67_START, T67_END = "<!-- table67:start -->", "<!-- table67:end -->"
#: Tables 6 (θ_in) and 7 (θ_out) of the paper: a [deg], 1/b [s], R², RMSE [deg].
PAPER_TABLE67 = {
    "theta_in": {"gt": (30.5, 660.6, None, None), 32: (30.6, 659.2, 0.99, 1.8), 4: (30.3, 660.1, 0.99, 1.8),
                 2: (30.2, 659.6, 0.98, 3.0)},
    "theta_out": {"gt": (30.6, 571.4, None, None), 32: (31.0, 571.1, 1.00, 0.8), 4: (30.3, 571.1, 1.00, 0.9),
                  2: (29.5, 572.1, 0.99, 1.8)},
}


def _fit(t, y):
    from h2a_dataset.motion import fit_sinusoid

    try:
        f = fit_sinusoid(t, y, unwrap_period_deg=180.0)
        return {"a": f.a_deg, "inv_b": f.inv_b_s, "r2": f.r2, "rmse": f.rmse_deg}
    except (RuntimeError, ValueError) as exc:
        return {"error": str(exc)}


def _table5(a) -> None:
    import numpy as np
    import torch

    from h2a_dataset.checkpoint import load_checkpoint
    from h2a_dataset.data import load_dataset
    from h2a_dataset.packing import describe_packed
    from h2a_dataset.quantize import (PAPER_SIZES_MB, PAPER_TABLE5, QuantizeConfig, RETRAIN_WEIGHTS, evaluate_model,
                                      quantize)
    from safetensors.torch import save_file

    data = Path(a.data)
    out = Path(a.out) / "table5"
    t0 = time.perf_counter()
    dsd = load_dataset(str(data), "conic")
    if a.fp32_checkpoint:
        ckpt = Path(a.fp32_checkpoint)
        fp32_note = f"reused `{ckpt}`"
    else:
        run = out / "fp32"
        train(TrainConfig(data=str(data), config="conic", epochs=a.epochs, batch_size=a.batch_size, lr=a.lr,
                          input_size=a.input_size, base_width=a.base_width, workers=a.workers, augment=a.augment,
                          seed=a.seed, out=str(run), device=a.device, progress=False), dataset_dict=dsd)
        ckpt = run / "last"
        fp32_note = f"trained here: {a.epochs} epochs Adam lr {a.lr:g} on conic train"
    t_fp32 = time.perf_counter() - t0
    ck = load_checkpoint(ckpt)
    model = ck.model.eval()
    dev = "cuda" if a.device in ("auto", "cuda") and torch.cuda.is_available() else "cpu"
    res = {32: evaluate_model(model, dsd, "conic", "test", device=dev, out=out / "eval-32bit", plots=True)}
    fp32_file = out / "model-32bit.safetensors"
    save_file({k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}, str(fp32_file))
    params = sum(p.numel() for p in model.parameters())
    sizes = {32: {"bytes": fp32_file.stat().st_size, "theoretical": params * 4}}
    qinfo, times = {}, {}
    for bits in (4, 2):
        tq = time.perf_counter()
        q = quantize(QuantizeConfig(checkpoint=str(ckpt), data=str(data), config="conic", bits=bits,
                                    epochs_per_step=a.epochs_per_step, optimizer=a.inq_optimizer, lr=a.inq_lr,
                                    batch_size=a.batch_size, workers=a.workers, augment=a.augment, seed=a.seed,
                                    out=str(out / f"inq-{bits}bit"), device=a.device, progress=False, plots=True,
                                    resume=a.resume and (out / f"inq-{bits}bit" / "last.json").is_file()),
                     dataset_dict=dsd)
        times[bits] = time.perf_counter() - tq
        res[bits] = evaluate_model(q["packed_model"], dsd, "conic", "test", device=dev)
        info = describe_packed(q["packed"])
        sizes[bits] = {"bytes": info["file_bytes"], "theoretical": params * bits / 8, "path": q["packed"]}
        qinfo[bits] = {"steps": len(q["portions"]), "epochs": len(q["history"]), "identical": q["identical"],
                       "schedule": q["schedule"]}
    wall = time.perf_counter() - t0

    def f(v, d=2):
        return "—" if v is None or (isinstance(v, float) and v != v) else f"{v:.{d}f}"

    n = res[32]["n"]
    lines = [
        "## Table 5 (our run): quantized network, single-image prediction (conic)",
        "",
        f"- dataset: `{data}` (preset **{_preset(data)}**), config conic, train on sun cases A+B, test on C "
        f"(**{n} test frames**)",
        f"- 32-bit network: {fp32_note}; PoseNet base width {model.base_width}, input "
        f"{model.input_size[0]}x{model.input_size[1]}, {params:,} parameters",
        f"- INQ: from that checkpoint, pruning-inspired partition, schedules inq-4bit (6 steps) / inq-2bit "
        f"(10 steps), **{a.epochs_per_step} retraining epoch(s) per partition step** "
        f"({qinfo[4]['epochs']} / {qinfo[2]['epochs']} epochs), {a.inq_optimizer.upper()} lr {a.inq_lr:g} "
        f"(restarted each step, cosine inside), Eq. (2) weights (α, β, γ) = {tuple(RETRAIN_WEIGHTS)}; "
        f"packed file reloads `torch.equal` to the fake-quantized model: 4-bit {qinfo[4]['identical']}, "
        f"2-bit {qinfo[2]['identical']}",
        f"- wall time {wall / 60:.1f} min in all (32-bit {t_fp32 / 60:.1f} min, INQ 4-bit {times[4] / 60:.1f} min, "
        f"2-bit {times[2] / 60:.1f} min) on {dev} ({platform.processor() or platform.machine()}, torch threads "
        f"{torch.get_num_threads()})",
        f"- command: `python scripts/reproduce_paper.py --data {a.data} --skip-table3 --table5 --epochs {a.epochs} "
        f"--base-width {a.base_width} --input-size {a.input_size} --epochs-per-step {a.epochs_per_step}"
        + (f" --fp32-checkpoint {a.fp32_checkpoint}" if a.fp32_checkpoint else "")
        + (" --resume" if a.resume else "") + "`"
        + (" (resumed the INQ runs after an interruption; wall time counts only this invocation)" if a.resume else ""),
        "",
        "| case | 32 bit ours | 32 bit paper | 4 bit ours | 4 bit paper | 2 bit ours | 2 bit paper |",
        "|---|---:|---:|---:|---:|---:|---:|",
        "| test loss Eq. (2), mean per frame | " + " | ".join(
            f"{f(res[b]['test_loss_mean'], 4)} | {PAPER_TABLE5[b]['test_loss']}" for b in (32, 4, 2)) + " |",
        "| test loss Eq. (2), sum over test split | " + " | ".join(
            f"{f(res[b]['test_loss_sum'], 3)} | {PAPER_TABLE5[b]['test_loss']}" for b in (32, 4, 2)) + " |",
        "| θ_in RMSE (°) | " + " | ".join(
            f"{f(res[b]['rmse_theta_in_deg'])} | {PAPER_TABLE5[b]['theta_in_deg']:.2f}" for b in (32, 4, 2)) + " |",
        "| θ_out RMSE (°) | " + " | ".join(
            f"{f(res[b]['rmse_theta_out_deg'])} | {PAPER_TABLE5[b]['theta_out_deg']:.2f}" for b in (32, 4, 2)) + " |",
        "",
        "Measured file sizes (this network) next to the paper's theoretical sizes (≈11 M parameters · b/8):",
        "",
        "| bits | file | measured bytes | params·b/8 | measured / theoretical | paper (theoretical) |",
        "|---:|---|---:|---:|---:|---:|",
    ]
    for b in (32, 4, 2):
        s = sizes[b]
        name = fp32_file.name if b == 32 else Path(s["path"]).name
        lines.append(f"| {b} | `{name}` | {s['bytes']:,} | {s['theoretical']:,.0f} | {s['bytes'] / s['theoretical']:.4f} "
                     f"| {PAPER_SIZES_MB[b]} MB |")
    lines += [
        "",
        "**Caveat.** This is a budget run, not the paper's: a small CPU-sized dataset, a narrow network, tens of epochs "
        "instead of 750 and a few retraining epochs per partition step. The paper's testing-loss units are not "
        "stated (its values look like a sum over the test set with its own weights), so only the trend between "
        "columns is comparable. The point of the table is the pipeline: INQ to 4 and 2 bits, a genuinely packed "
        "file, and the same evaluation for all three networks. Figures (conic test predictions, 32 / 4 / 2 bit):",
        "",
    ] + [link for b, d in ((32, "eval-32bit"), (4, "inq-4bit/eval-test"), (2, "inq-2bit/eval-test"))
         for link in publish_figures([out / d / "fig14_conic_predictions.png"], f"table5_{b}bit", Path(a.doc))]
    replace_section(Path(a.doc), "\n".join(lines), T5_START, T5_END)
    print("\n".join(lines))

    t = res[32]["time_s"]
    fits = {}
    for col, i in (("theta_in", 0), ("theta_out", 1)):
        fits[col] = {"gt": _fit(t, res[32]["true_deg"][:, i])}
        for b in (32, 4, 2):
            fits[col][b] = _fit(t, res[b]["pred_deg"][:, i])
    span = float(np.ptp(t)) if len(t) else 0.0
    lines = [
        "## Tables 6-7 (our run): Eq. (5) sinusoid fit to the conic test predictions",
        "",
        f"- `motion.fit_sinusoid` (Lomb–Scargle start + curve_fit, unwrap period 180°) on the {n} conic test "
        f"frames (t span {span:.0f} s) of the Table 5 run above: ground truth and each network's predictions",
        "- R² and RMSE are of the fit to that series (as in the paper), not against the ground truth",
        "",
    ]
    for col, title in (("theta_in", "Table 6: θ_in"), ("theta_out", "Table 7: θ_out")):
        lines += [f"**{title}** (ours / paper)", "",
                  "| fit value | GT | 32 bit | 4 bit | 2 bit |", "|---|---:|---:|---:|---:|"]
        for key, label, d, pi in (("a", "a [°]", 1, 0), ("inv_b", "1/b [s]", 1, 1), ("r2", "R²", 2, 2),
                                  ("rmse", "RMSE [°]", 1, 3)):
            cells = []
            for who in ("gt", 32, 4, 2):
                fit = fits[col][who]
                ours = "fit failed" if "error" in fit else f(fit[key], d)
                paper = PAPER_TABLE67[col][who][pi]
                if who == "gt" and key in ("r2", "rmse"):
                    cells.append(f"{ours} / —")
                else:
                    cells.append(f"{ours} / {f(paper, d) if paper is not None else '—'}")
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    lines.append("**Caveat.** Same budget run as Table 5; with a short test span the frequency is poorly "
                 "constrained, so 1/b can differ a lot from the paper's 660.6 s / 571.4 s (which come from the "
                 "paper's own tumble and sampling).")
    replace_section(Path(a.doc), "\n".join(lines), T67_START, T67_END)
    print("\n".join(lines))
    (out / "table5.json").write_text(json.dumps({
        "results": {str(b): {k: v for k, v in r.items() if k in ("n", "test_loss_mean", "test_loss_sum",
                                                                  "rmse_theta_in_deg", "rmse_theta_out_deg")}
                    for b, r in res.items()},
        "sizes": {str(b): v for b, v in sizes.items()}, "fits": {c: {str(k): v for k, v in d.items()}
                                                                  for c, d in fits.items()},
        "wall_s": wall}, indent=1, default=str))


if __name__ == "__main__":
    raise SystemExit(main())
