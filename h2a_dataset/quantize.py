"""INQ retraining of a trained 32-bit PoseNet to b bits (paper section 5, Algorithm 1, Table 5).

Procedure (:func:`quantize`, ``h2a quantize``):

1. load the full-precision checkpoint (``h2a train`` output; :class:`CheckpointError` on anything
   foreign) and build :class:`~h2a_dataset.inq.INQ` on it: n1 of every conv/linear weight is fixed
   from these pre-trained weights, once;
2. for every accumulated portion σ_k of the schedule: ``inq.step()`` quantizes and freezes the
   largest-|w| free weights of each layer up to σ_k (Algorithm 1 lines 6-8), then the remaining free
   weights (and biases / BN) are retrained for ``epochs_per_step`` epochs on the train split with the
   Eq. (2) loss (lines 9-10). The learning rate restarts at every partition step ("update learning
   rate and policy", line 5) and follows a cosine decay inside it. INQ is attached to the optimizer, so
   after every ``optimizer.step()`` the frozen weights are written back on their levels and their
   optimizer state (momentum / Adam moments) is zeroed: the whole update, weight decay included, is
   masked. :meth:`INQ.check_frozen` runs after every optimizer step;
3. a checkpoint (weights, optimizer, INQ masks/n1/stage) is written after every completed partition
   step (``OUT/step-KK`` and ``OUT/last``); ``resume=True`` continues after the last completed one;
4. the final 100 % step leaves no free weight (no retraining after it); the packed low-bit file
   ``OUT/model-<b>bit.h2aq`` (safetensors, docs/model.md §5) is written with
   ``pack_model(..., n1=inq)``, reloaded with ``load_packed_model`` and checked ``torch.equal``
   against the fake-quantized model on a batch; the packed model is evaluated on the test split
   (Eq. (2) loss, θ_in/θ_out RMSE, predictions.csv, Figs. 14-15 style plots).

Nothing here uses a global RNG: shuffling uses per-epoch ``torch.Generator`` seeds, augmentation
uses ``augment.worker_rng``.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from safetensors.torch import save_file

from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .inq import ALLOWED_BITS, INQ, SCHEDULES, check_bits, is_on_levels, quantizable_layers
from .loss import LossSchedule, pose_loss
from .model import PoseNet, normalise_targets
from .packing import PackingError, describe_packed, load_packed_model, pack_model
from .train import (FrameDataset, resolve_device, drop_eclipse, make_loader, make_augment, labels_array, predict,
                    table3_metrics, train_mean_prediction, write_evaluation)

__all__ = [
    "PAPER_TABLE5",
    "PAPER_SIZES_MB",
    "DEFAULT_SCHEDULES",
    "QuantizeConfig",
    "QuantizeError",
    "quantize",
    "evaluate_model",
    "file_sizes",
    "quantize_main",
]

#: Table 5 of the paper (conic config; testing loss = Eq. (2), angle errors in degrees).
PAPER_TABLE5 = {
    32: {"test_loss": 435.1, "theta_in_deg": 1.89, "theta_out_deg": 0.88},
    4: {"test_loss": 567.1, "theta_in_deg": 1.83, "theta_out_deg": 0.93},
    2: {"test_loss": 1047.6, "theta_in_deg": 3.04, "theta_out_deg": 1.99},
}
#: The paper's theoretical sizes (≈11 M parameters · b / 8).
PAPER_SIZES_MB = {32: 44.0, 4: 5.5, 2: 2.75}
#: Default schedule per bit-width (Zhou et al. ResNet-18 portions; 3 bits from their paper).
DEFAULT_SCHEDULES: dict[int, str | tuple[float, ...]] = {
    2: "inq-2bit",
    3: (0.2, 0.4, 0.6, 0.7, 0.8, 0.9, 0.95, 1.0),
    4: "inq-4bit",
    5: "inq-5bit",
}
#: Loss weights used for retraining and for the test loss: the end point of the training schedule.
_LOSS = LossSchedule()
RETRAIN_WEIGHTS = tuple(float(v) for v in _LOSS.weights(0, 1))  # (α, β, γ) at t = 1: (10, 1, 1)


class QuantizeError(ValueError):
    """Bad arguments or a run directory that does not fit the requested quantization."""


@dataclass
class QuantizeConfig:
    checkpoint: str = "runs/train/last"
    data: str = "h2a"
    config: str = "conic"
    bits: int = 4
    schedule: str | None = None  # None: DEFAULT_SCHEDULES[bits]
    epochs_per_step: int = 1
    epochs: int = 750  # only for schedule "paper-neglog": total epochs (one step every epochs_per_step)
    strategy: str = "pruning"
    optimizer: str = "sgd"  # "sgd" (momentum + weight decay) or "adam"
    lr: float = 1e-3
    lr_min_factor: float = 0.1  # cosine decay inside a partition step down to lr·factor
    momentum: float = 0.9
    weight_decay: float = 5e-4
    batch_size: int = 16
    workers: int = 0
    augment: bool = True
    seed: int = 0
    out: str = "runs/quantize"
    resume: bool = False
    device: str = "auto"
    progress: bool = True
    plots: bool = True
    wrap_image_angles: bool = True
    max_steps_per_epoch: int | None = None


def _check(cfg: QuantizeConfig) -> None:
    try:
        check_bits(cfg.bits)
    except ValueError:
        raise QuantizeError(f"--bits must be one of {', '.join(map(str, ALLOWED_BITS))} "
                            f"(the paper uses 4 and 2), got {cfg.bits!r}") from None
    if cfg.epochs_per_step < 1:
        raise QuantizeError(f"epochs_per_step must be >= 1, got {cfg.epochs_per_step}")
    if cfg.optimizer not in ("sgd", "adam"):
        raise QuantizeError(f"optimizer must be 'sgd' or 'adam', got {cfg.optimizer!r}")
    if cfg.lr <= 0 or cfg.batch_size < 1 or cfg.workers < 0 or not 0 < cfg.lr_min_factor <= 1:
        raise QuantizeError("lr > 0, 0 < lr_min_factor <= 1, batch_size >= 1 and workers >= 0 required")
    if cfg.schedule is not None and isinstance(cfg.schedule, str) and cfg.schedule not in (
            *SCHEDULES, "paper-neglog"):
        raise QuantizeError(f"unknown schedule {cfg.schedule!r}; presets: "
                            f"{', '.join(sorted(SCHEDULES) + ['paper-neglog'])}")


def _schedule(cfg: QuantizeConfig):
    return cfg.schedule if cfg.schedule is not None else DEFAULT_SCHEDULES[cfg.bits]


def _make_inq(model: PoseNet, cfg: QuantizeConfig, opt=None) -> INQ:
    sched = _schedule(cfg)
    kw = {}
    if sched == "paper-neglog":
        kw = {"num_epochs": cfg.epochs, "step_every": cfg.epochs_per_step}
    return INQ(model, cfg.bits, sched, strategy=cfg.strategy, optimizer=opt, seed=cfg.seed, **kw)


def _make_optimizer(model: PoseNet, cfg: QuantizeConfig) -> torch.optim.Optimizer:
    if cfg.optimizer == "adam":
        return torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    return torch.optim.SGD(model.parameters(), lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay)


def _epochs_for_step(cfg: QuantizeConfig, portion: float) -> int:
    """Retraining epochs after a partition step: none once everything is frozen (Mxbonn / Zhou)."""
    return 0 if portion >= 1.0 else cfg.epochs_per_step


def _lr_at(cfg: QuantizeConfig, epoch_in_step: int, n_epochs: int) -> float:
    if n_epochs <= 1:
        return cfg.lr
    lo = cfg.lr * cfg.lr_min_factor
    return lo + (cfg.lr - lo) * 0.5 * (1.0 + math.cos(math.pi * epoch_in_step / n_epochs))


# ---------------------------------------------------------------------------------- evaluation
@torch.no_grad()
def evaluate_model(model: PoseNet, dsd, config: str, split: str = "test", *, batch_size: int = 64,
                   device="cpu", out=None, plots: bool = False, meta: dict | None = None) -> dict[str, Any]:
    """Eq. (2) loss (retraining weights, wrap-aware) + Table 3 metrics of ``model`` on ``split``.

    Returns {"test_loss_mean", "test_loss_sum", "n", "rmse_theta_in_deg", "rmse_theta_out_deg",
    "metrics", "pred_deg", "true_deg", "time_s", "frame_ids"}; with ``out`` also writes
    predictions.csv, table3.json/.md and (``plots``) Figs. 14-15 via :func:`train.write_evaluation`.
    """
    if split not in dsd:
        raise QuantizeError(f"dataset config {config} has no {split!r} split (has {sorted(dsd)})")
    ds = drop_eclipse(dsd[split])
    fds = FrameDataset(ds, model.input_size, model.in_channels)
    pred = predict(model, fds, batch_size=batch_size, device=device)
    true = fds.labels_deg
    p_n = torch.from_numpy(normalise_targets(pred)).double()
    t_n = torch.from_numpy(normalise_targets(true)).double()
    losses = pose_loss(p_n, t_n, *RETRAIN_WEIGHTS, wrap_image_angles=True, reduction="none").numpy() \
        if len(pred) else np.zeros(0)
    m = table3_metrics(pred, true)
    res = {"n": int(len(pred)), "test_loss_mean": float(losses.mean()) if len(losses) else float("nan"),
           "test_loss_sum": float(losses.sum()), "rmse_theta_in_deg": m["rmse_theta_in_deg"],
           "rmse_theta_out_deg": m["rmse_theta_out_deg"], "metrics": m, "pred_deg": pred, "true_deg": true,
           "time_s": np.asarray(list(ds["time_s"]), dtype=np.float64), "frame_ids": list(ds["frame_id"])}
    if out is not None:
        configs = list(ds["tumble"]) if "tumble" in ds.column_names else [config] * len(ds)
        train_means = {}
        if "train" in dsd:
            tr = drop_eclipse(dsd["train"])
            tc = np.asarray(list(tr["tumble"]) if "tumble" in tr.column_names else [config] * len(tr), dtype=object)
            tl = labels_array(tr)
            for name in set(configs):
                if (tc == name).any():
                    train_means[name] = train_mean_prediction(tl[tc == name])
        write_evaluation(out, res["frame_ids"], configs, res["time_s"], pred, true, train_means, split=split,
                         plots=plots, meta={**(meta or {}), "test_loss_mean": res["test_loss_mean"],
                                            "test_loss_sum": res["test_loss_sum"]})
        res["out"] = str(out)
    return res


def file_sizes(model: PoseNet, packed_path, out_dir, bits: int) -> dict[str, Any]:
    """Measured sizes: fp32 safetensors of the state dict vs the packed file vs params·b/8."""
    out_dir = Path(out_dir)
    fp32 = out_dir / "model-32bit.safetensors"
    save_file({k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}, str(fp32))
    params = sum(p.numel() for p in model.parameters())
    info = describe_packed(packed_path)
    theo = params * bits / 8
    return {"params": params, "quantized_params": info["quantized_params"], "fp32_bytes": fp32.stat().st_size,
            "fp32_theoretical_bytes": params * 4, "packed_bytes": info["file_bytes"],
            "packed_expected_bytes": info["expected_file_bytes"], "theoretical_bytes": theo,
            "ratio_packed_to_theoretical": info["file_bytes"] / theo,
            "compression_vs_fp32": fp32.stat().st_size / info["file_bytes"], "packed_detail": info}


# ---------------------------------------------------------------------------------- main loop
def quantize(cfg: QuantizeConfig | None = None, *, dataset_dict=None, log: Callable[[str], None] | None = None,
             **overrides) -> dict[str, Any]:
    """Run INQ (Algorithm 1) from ``cfg.checkpoint``; returns a summary dict (also OUT/summary.json).

    Keys: "packed" (path), "sizes" (:func:`file_sizes`), "test" (:func:`evaluate_model` minus arrays),
    "history" (per-epoch retraining metrics), "inq" (the INQ object), "model" (fake-quantized,
    eval mode), "packed_model", "identical" (torch.equal check), "wall_s".
    """
    from .data import load_dataset

    cfg = QuantizeConfig(**{**asdict(cfg or QuantizeConfig()), **overrides})
    log = log or (lambda s: print(s, file=sys.stderr))
    _check(cfg)
    t_start = time.perf_counter()
    device = resolve_device(cfg.device)
    out = Path(cfg.out)
    ck = load_checkpoint(cfg.checkpoint)  # CheckpointError on a foreign / corrupt checkpoint
    model = ck.model
    source = {"checkpoint": str(ck.sidecar), "epoch": ck.epoch, "model": model.config()}
    dsd = dataset_dict if dataset_dict is not None else load_dataset(cfg.data, cfg.config)
    if "train" not in dsd:
        raise QuantizeError(f"{cfg.data} config {cfg.config} has no train split")
    aug, aug_note = make_augment(cfg.augment)
    train_ds = FrameDataset(drop_eclipse(dsd["train"]), model.input_size, model.in_channels, augment=aug,
                            seed=cfg.seed)
    if len(train_ds) == 0:
        raise QuantizeError(f"{cfg.data} config {cfg.config}: empty train split")

    model.to(device)
    opt = _make_optimizer(model, cfg)
    inq = _make_inq(model, cfg)  # n1 from the pre-trained weights
    inq.attach(opt)
    history: list[dict] = []
    stage_done = 0
    if cfg.resume:
        last = out / "last"
        rk = load_checkpoint(last, model=model, optimizer=opt)  # CheckpointError: other architecture etc.
        meta = rk.extra.get("inq")
        if not isinstance(meta, dict):
            raise QuantizeError(f"{rk.sidecar}: not an h2a quantize checkpoint (no INQ state)")
        if int(meta["bits"]) != cfg.bits or list(meta["portions"]) != list(inq.portions):
            raise QuantizeError(f"{rk.sidecar}: run is {meta['bits']}-bit with portions {meta['portions']}, "
                                f"asked for {cfg.bits}-bit with {list(inq.portions)}")
        inq.load_state_dict(meta, rk.extra_tensors)
        inq.reimpose()
        inq.check_frozen()
        stage_done = inq.stage
        history = list(rk.extra.get("history", []))
        log(f"h2a quantize: resumed {last} after partition step {stage_done}/{len(inq.portions)} "
            f"(portion {inq.portion:.4g})")

    n_steps = len(inq.portions)
    total_epochs = sum(_epochs_for_step(cfg, p) for p in inq.portions)
    epoch_global = sum(_epochs_for_step(cfg, p) for p in inq.portions[:stage_done])
    pin = device.type == "cuda"
    bar = None
    if cfg.progress:
        from tqdm import tqdm

        per_epoch = math.ceil(len(train_ds) / cfg.batch_size)
        if cfg.max_steps_per_epoch is not None:
            per_epoch = min(per_epoch, cfg.max_steps_per_epoch)
        bar = tqdm(total=total_epochs * per_epoch, initial=epoch_global * per_epoch,
                   desc=f"INQ {cfg.bits}-bit", file=sys.stderr, leave=False)
    run_extra = {"quantize_config": {**asdict(cfg), "resume": False}, "source": source, "augment": aug_note,
                 "device": str(device), "loss_weights": list(RETRAIN_WEIGHTS)}
    try:
        for k in range(stage_done, n_steps):
            portion = inq.step()  # Algorithm 1 lines 6-8: update A_l, A_l^q, T_l; quantize A_l^q
            inq.check_frozen()
            n_ep = _epochs_for_step(cfg, portion)
            for e in range(n_ep):  # lines 9-10: feed-forward loss, gradient descent on A_l
                lr = _lr_at(cfg, e, n_ep)
                for g in opt.param_groups:
                    g["lr"] = lr
                train_ds.epoch = epoch_global
                loader = make_loader(train_ds, cfg.batch_size, True, cfg.workers, cfg.seed, epoch_global, pin)
                model.train()
                t0, seen, total = time.perf_counter(), 0, 0.0
                for it, (x, y, _) in enumerate(loader):
                    if cfg.max_steps_per_epoch is not None and it >= cfg.max_steps_per_epoch:
                        break
                    x, y = x.to(device, non_blocking=pin), y.to(device, non_blocking=pin)
                    loss = pose_loss(model(x), y, *RETRAIN_WEIGHTS, wrap_image_angles=cfg.wrap_image_angles)
                    opt.zero_grad(set_to_none=True)
                    loss.backward()
                    opt.step()  # INQ's post-step hook re-imposes frozen levels
                    inq.check_frozen()
                    seen += len(x)
                    total += float(loss.detach()) * len(x)
                    if bar is not None:
                        bar.set_postfix(step=f"{k + 1}/{n_steps}", portion=f"{portion:.3g}",
                                        loss=f"{float(loss.detach()):.4f}")
                        bar.update(1)
                epoch_global += 1
                history.append({"step": k + 1, "portion": portion, "epoch": epoch_global, "lr": lr,
                                "train_loss": total / max(seen, 1), "epoch_s": time.perf_counter() - t0})
            h = history[-1] if history and history[-1]["step"] == k + 1 else {"step": k + 1, "portion": portion}
            meta, tensors = inq.state_dict()
            extra = {**run_extra, "inq": meta, "history": history}
            for stem in (out / f"step-{k + 1:02d}", out / "last"):  # "last" written last: resume point
                save_checkpoint(stem, model, epoch=epoch_global, metrics=h, optimizer=opt, extra=extra,
                                extra_tensors=tensors)
            log(f"h2a quantize: step {k + 1}/{n_steps} portion {portion:.4g} frozen "
                f"{inq.frozen_fraction():.4f}" + (f" train_loss {h['train_loss']:.4g}" if "train_loss" in h else "")
                + f"; checkpoint {out / f'step-{k + 1:02d}'}")
    finally:
        if bar is not None:
            bar.close()

    # ------------------------------------------------------------------ final model, pack, verify
    if not inq.fully_quantized():
        raise QuantizeError("schedule finished without quantizing every weight (last portion must be 1.0)")
    inq.check_frozen()
    model.eval()
    fq_state = inq.fake_quantized_state()
    for name, _ in quantizable_layers(model):
        if not is_on_levels(fq_state[name], inq.n1[name], cfg.bits):
            raise QuantizeError(f"{name}: not on its {cfg.bits}-bit level set after INQ")
    fq_model = PoseNet.from_config(model.config())
    fq_model.load_state_dict(fq_state, strict=True)
    fq_model.eval()
    packed_path = out / f"model-{cfg.bits}bit.h2aq"
    pack_model(fq_model, cfg.bits, packed_path, n1=inq, state_dict=fq_state)
    packed = load_packed_model(packed_path)
    test_ds = drop_eclipse(dsd["test"]) if "test" in dsd else None
    probe_src = test_ds if test_ds is not None and len(test_ds) else drop_eclipse(dsd["train"])
    probe = FrameDataset(probe_src, model.input_size, model.in_channels)
    xb = torch.stack([probe[i][0] for i in range(min(len(probe), cfg.batch_size))])
    with torch.no_grad():
        identical = bool(torch.equal(packed(xb), fq_model(xb)))
    if not identical:
        raise PackingError(f"{packed_path}: reloaded packed model differs from the fake-quantized model")
    sizes = file_sizes(fq_model, packed_path, out, cfg.bits)
    test = None
    if test_ds is not None:
        res = evaluate_model(packed, dsd, cfg.config, "test", device=device, out=out / "eval-test",
                             plots=cfg.plots, meta={"packed": str(packed_path), "bits": cfg.bits})
        test = {k: v for k, v in res.items() if not isinstance(v, np.ndarray) and k not in ("frame_ids",)}
    wall = time.perf_counter() - t_start
    summary = {"bits": cfg.bits, "schedule": _schedule(cfg) if isinstance(_schedule(cfg), str) else list(_schedule(cfg)),
               "portions": list(inq.portions), "n1": inq.n1, "packed": str(packed_path), "identical": identical,
               "sizes": {k: v for k, v in sizes.items()}, "test": test, "history": history, "source": source,
               "wall_s": wall, "config": {**asdict(cfg)}}
    (out / "summary.json").write_text(json.dumps(summary, indent=1, allow_nan=True, default=str))
    return {**summary, "inq": inq, "model": fq_model, "packed_model": packed}


# ---------------------------------------------------------------------------------- CLI
class _CliError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # return exit code 2 with our message instead of sys.exit inside argparse
        raise _CliError(message)


def _parser() -> _Parser:
    d = QuantizeConfig()
    p = _Parser(prog="h2a quantize", description="INQ (Zhou et al. 2017) of a trained PoseNet checkpoint to b bits; "
                                                 "writes OUT/model-<b>bit.h2aq and evaluates it on the test split.")
    p.add_argument("--checkpoint", required=True, help="trained 32-bit checkpoint stem, e.g. RUN_DIR/last")
    p.add_argument("--bits", required=True, help=f"bit-width: {', '.join(map(str, ALLOWED_BITS))} (paper: 4, 2)")
    p.add_argument("--schedule", default=None,
                   help=f"{', '.join(sorted(SCHEDULES) + ['paper-neglog'])} (default inq-<b>bit)")
    p.add_argument("--data", default=d.data, help="dataset folder or Hub id")
    p.add_argument("--config", default=d.config, help="tumble config (the paper: conic)")
    p.add_argument("--epochs-per-step", type=int, default=d.epochs_per_step,
                   help="retraining epochs after each partition step (paper-neglog: epochs between steps)")
    p.add_argument("--epochs", type=int, default=d.epochs, help="paper-neglog only: total epochs (paper: 750)")
    p.add_argument("--strategy", default=d.strategy, choices=["pruning", "random"])
    p.add_argument("--optimizer", default=d.optimizer, choices=["sgd", "adam"])
    p.add_argument("--lr", type=float, default=d.lr)
    p.add_argument("--momentum", type=float, default=d.momentum)
    p.add_argument("--weight-decay", type=float, default=d.weight_decay)
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--workers", type=int, default=d.workers)
    p.add_argument("--augment", action=argparse.BooleanOptionalAction, default=d.augment)
    p.add_argument("--max-steps-per-epoch", type=int, default=None)
    p.add_argument("--out", default=None, help="run directory (default runs/quantize-<b>bit)")
    p.add_argument("--resume", action="store_true", help="continue after the last completed partition step")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--device", default=d.device, choices=["auto", "cpu", "cuda"])
    p.add_argument("--no-progress", action="store_true")
    p.add_argument("--no-plots", action="store_true")
    return p


def _fmt_bytes(n: float) -> str:
    return f"{n:,.0f} B ({n / 1e6:.3f} MB)"


def quantize_main(argv: Sequence[str] | None = None) -> int:
    try:
        a = _parser().parse_args(argv)
    except _CliError as exc:
        print(f"h2a quantize: error: {exc}", file=sys.stderr)
        return 2
    try:
        bits = int(a.bits)
    except ValueError:
        bits = a.bits
    if bits not in ALLOWED_BITS:
        print(f"h2a quantize: error: --bits must be one of {', '.join(map(str, ALLOWED_BITS))} "
              f"(the paper uses 4 and 2), got {a.bits!r}", file=sys.stderr)
        return 2
    cfg = QuantizeConfig(checkpoint=a.checkpoint, data=a.data, config=a.config, bits=bits, schedule=a.schedule,
                         epochs_per_step=a.epochs_per_step, epochs=a.epochs, strategy=a.strategy,
                         optimizer=a.optimizer, lr=a.lr, momentum=a.momentum, weight_decay=a.weight_decay,
                         batch_size=a.batch_size, workers=a.workers, augment=a.augment, seed=a.seed,
                         out=a.out or f"runs/quantize-{bits}bit", resume=a.resume, device=a.device,
                         progress=not a.no_progress, plots=not a.no_plots,
                         max_steps_per_epoch=a.max_steps_per_epoch)
    try:
        res = quantize(cfg)
    except CheckpointError as exc:
        print(f"h2a quantize: cannot use checkpoint: {exc}", file=sys.stderr)
        return 2
    except (QuantizeError, PackingError, ValueError, FileNotFoundError) as exc:
        print(f"h2a quantize: error: {exc}", file=sys.stderr)
        return 2
    s = res["sizes"]
    print(f"h2a quantize: {bits}-bit INQ done ({len(res['portions'])} partition steps, {res['wall_s']:.1f} s)")
    print(f"  packed file   {res['packed']}  (reload torch.equal to fake-quantized: {res['identical']})")
    print(f"  32-bit safetensors  {_fmt_bytes(s['fp32_bytes'])}")
    print(f"  {bits}-bit packed       {_fmt_bytes(s['packed_bytes'])}")
    print(f"  theoretical params·{bits}/8 = {s['params']:,}·{bits}/8 = {_fmt_bytes(s['theoretical_bytes'])}")
    print(f"  ratio packed/theoretical {s['ratio_packed_to_theoretical']:.4f}; "
          f"32-bit/packed {s['compression_vs_fp32']:.2f}x")
    t = res["test"]
    if t:
        print(f"  test ({t['n']} frames): Eq.(2) loss mean {t['test_loss_mean']:.4g} (sum {t['test_loss_sum']:.4g}), "
              f"RMSE θ_in {t['rmse_theta_in_deg']:.2f}°, θ_out {t['rmse_theta_out_deg']:.2f}°")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(quantize_main())
