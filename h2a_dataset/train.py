"""Training and evaluation of the paper's pose network (section 4) on an h2a dataset folder.

API
---
* :func:`train` (``h2a train``): Adam + Eq. (2) loss with the per-epoch :class:`LossSchedule`
  weights, seeded shuffling (a ``torch.Generator`` per epoch, so a resumed run draws the same
  batches), seeded DataLoader workers, the paper augmentations on the train split (when
  :mod:`h2a_dataset.augment` is importable), validation each epoch (loss, θ_in/θ_out RMSE,
  wrap-aware with period 180°), a checkpoint each epoch (``RUN_DIR/epoch-XXX`` and
  ``RUN_DIR/last``) and ``--resume`` from ``RUN_DIR/last``.
* :func:`evaluate` (``h2a evaluate``): predictions.csv, table3.json / table3.md (our RMSE per
  config next to the paper's Table 3 and a train-mean baseline) and Figures 14-15-style plots.
* :func:`angle_rmse_deg`, :func:`table3_metrics`: the RMSE from predictions and labels.

Nothing here uses a global RNG: the model is initialised from its ``seed`` argument, the
shuffling uses an explicit ``torch.Generator`` and the augmentation streams come from
``augment.worker_rng(seed, epoch)``.
"""
from __future__ import annotations

import argparse
import csv
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from .checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from .loss import LossSchedule, angle_error_deg, pose_loss
from .model import PoseNet, denormalise, normalise_targets
from .paper_vector import PAPER_VECTOR_NAMES, axis_from_image_angles

__all__ = [
    "PAPER_TABLE3",
    "TrainConfig",
    "FrameDataset",
    "image_to_tensor",
    "labels_array",
    "angle_rmse_deg",
    "table3_metrics",
    "train_mean_prediction",
    "predict",
    "train",
    "evaluate",
    "write_evaluation",
    "train_main",
    "evaluate_main",
]

#: Table 3 of the paper (RMSE in degrees; the paper reports only these four).
PAPER_TABLE3: dict[str, dict[str, float]] = {
    "flatspin_a": {"theta_in_deg": 16.22},
    "flatspin_b": {"theta_in_deg": 5.52},
    "conic": {"theta_in_deg": 1.79, "theta_out_deg": 1.04},
}
TABLE3_CONFIGS = ("flatspin_a", "flatspin_b", "conic")
_ANGLE_COLS = PAPER_VECTOR_NAMES[:5]
_PERIODS = {"theta_in_deg": 180.0, "theta_out_deg": 180.0, "pitch_deg": None, "roll_deg": 360.0,
            "yaw_deg": 360.0}


# ------------------------------------------------------------------------------------ data
def image_to_tensor(img, size: tuple[int, int] | None = None, channels: int = 3) -> torch.Tensor:
    """PIL / HxW(xC) uint8 or float array -> float32 CxHxW tensor in [0, 1], resized to ``size``."""
    from PIL import Image

    if isinstance(img, torch.Tensor):
        t = img.float()
        if t.dim() == 2:
            t = t[None]
        if not t.is_floating_point() or t.max() > 1.0:
            t = t / 255.0
    else:
        if isinstance(img, Image.Image):
            img = img.convert("RGB" if channels == 3 else "L")
            a = np.asarray(img)
        else:
            a = np.asarray(img)
        a = a.astype(np.float32) / 255.0 if a.dtype == np.uint8 else a.astype(np.float32)
        if a.ndim == 2:
            a = a[:, :, None]
        t = torch.from_numpy(np.ascontiguousarray(a)).permute(2, 0, 1)
    if t.shape[0] != channels:
        t = t.mean(0, keepdim=True) if channels == 1 else t[:1].expand(channels, -1, -1)
    if size is not None and tuple(t.shape[1:]) != tuple(size):
        t = torch.nn.functional.interpolate(t[None], size=tuple(size), mode="bilinear",
                                            align_corners=False, antialias=True)[0]
    return t.clamp_(0.0, 1.0).contiguous()


def labels_array(ds) -> np.ndarray:
    """[N, 8] float64 paper vector (degrees, quadrant ±1) from a dataset's label columns."""
    cols = [np.asarray(list(ds[c]), dtype=np.float64) for c in _ANGLE_COLS]
    quad = np.asarray(list(ds["quadrant"]), dtype=np.float64).reshape(-1, 3)
    return np.concatenate([np.stack(cols, axis=-1), quad], axis=-1)


def drop_eclipse(ds):
    if "in_eclipse" not in ds.column_names:
        return ds
    ecl = np.asarray(list(ds["in_eclipse"]), dtype=bool)
    return ds.select(np.flatnonzero(~ecl).tolist()) if ecl.any() else ds


class FrameDataset(Dataset):
    """Torch view of an h2a split: (image CxHxW float, normalised 8-vector, row index).

    Labels are read once (no image decoding); images are decoded per item. ``augment`` is a
    :class:`augment.Compose` applied with ``worker_rng(seed, epoch)`` (set :attr:`epoch`).
    """

    #: Decoded images are kept in memory (per process) up to this many bytes: PNG decoding
    #: costs as much as a training step of the small network, and every epoch repeats it.
    CACHE_LIMIT_BYTES = 1 << 30

    def __init__(self, ds, input_size: tuple[int, int], channels: int = 3, augment=None, seed: int = 0):
        keep = [c for c in ("image", "target_distance_m") if c in ds.column_names]
        self.labels_deg = labels_array(ds)
        self.targets = torch.from_numpy(normalise_targets(self.labels_deg).astype(np.float32))
        self.ds = ds.select_columns(keep)
        self.input_size = tuple(input_size)
        self.channels = channels
        self.augment = augment
        self.seed = int(seed)
        self.epoch = 0
        self._cache: dict[int, tuple[np.ndarray, float | None]] = {}
        self._cache_bytes = 0

    def __len__(self) -> int:
        return len(self.targets)

    def _decoded(self, i: int) -> tuple[np.ndarray, float | None]:
        hit = self._cache.get(i)
        if hit is not None:
            return hit
        row = self.ds[i]
        img = row["image"]
        arr = np.asarray(img.convert("RGB" if self.channels == 3 else "L")) if hasattr(img, "convert") else np.asarray(img)
        item = (arr, row.get("target_distance_m"))
        if self._cache_bytes + arr.nbytes <= self.CACHE_LIMIT_BYTES:
            self._cache[i] = item
            self._cache_bytes += arr.nbytes
        return item

    def __getitem__(self, i: int):
        img, distance = self._decoded(int(i))
        if self.augment is not None:
            from .augment import worker_rng

            img = self.augment(img, distance_m=distance, rng=worker_rng(self.seed, self.epoch))
        return image_to_tensor(img, self.input_size, self.channels), self.targets[i], int(i)


def _seed_worker(worker_id: int) -> None:
    try:
        from .augment import worker_init_fn
    except Exception:  # augment not available: nothing to seed (torch seeds its own worker RNG)
        return
    worker_init_fn(worker_id)


def _epoch_generator(seed: int, epoch: int) -> torch.Generator:
    return torch.Generator().manual_seed(int(seed) * 1_000_003 + int(epoch))


def make_loader(dataset, batch_size: int, shuffle: bool, workers: int, seed: int, epoch: int, pin: bool):
    return DataLoader(dataset, batch_size=batch_size, shuffle=shuffle, num_workers=workers,
                      generator=_epoch_generator(seed, epoch), worker_init_fn=_seed_worker,
                      pin_memory=pin, drop_last=False, persistent_workers=False)


def make_augment(enabled: bool):
    """(augment or None, reason string)."""
    if not enabled:
        return None, "disabled"
    try:
        from .augment import PaperAugment

        return PaperAugment(), "PaperAugment"
    except Exception as exc:  # another module's work in progress must not break training
        return None, f"unavailable ({type(exc).__name__}: {exc})"


# ------------------------------------------------------------------------------------ metrics
def angle_rmse_deg(pred_deg, true_deg, period: float | None = 180.0) -> float:
    """Wrap-aware RMSE in degrees (period 180 for θ_in/θ_out, 360 roll/yaw, None pitch)."""
    p = np.asarray(pred_deg, dtype=np.float64)
    t = np.asarray(true_deg, dtype=np.float64)
    if p.size == 0:
        return float("nan")
    e = angle_error_deg(p, t, period)
    return float(np.sqrt(np.mean(e ** 2)))


def table3_metrics(pred_deg, true_deg) -> dict[str, float]:
    """RMSE of each angle column (θ_in, θ_out, pitch, roll, yaw) and the quadrant accuracy."""
    p = np.asarray(pred_deg, dtype=np.float64)
    t = np.asarray(true_deg, dtype=np.float64)
    out = {f"rmse_{c}": angle_rmse_deg(p[:, i], t[:, i], _PERIODS[c]) for i, c in enumerate(_ANGLE_COLS)}
    if len(p):
        out["quadrant_accuracy"] = float(np.mean(np.all(np.sign(p[:, 5:8]) == np.sign(t[:, 5:8]), axis=1)))
    out["n"] = int(len(p))
    return out


def _circular_mean(x_deg: np.ndarray, period: float | None) -> float:
    if period is None:
        return float(np.mean(x_deg))
    k = 2.0 * math.pi / period
    return float(math.atan2(np.mean(np.sin(k * x_deg)), np.mean(np.cos(k * x_deg))) / k)


def train_mean_prediction(train_labels_deg: np.ndarray) -> np.ndarray:
    """[8] baseline prediction: the (circular, per-column period) mean of the train labels."""
    y = np.asarray(train_labels_deg, dtype=np.float64)
    angles = [_circular_mean(y[:, i], _PERIODS[c]) for i, c in enumerate(_ANGLE_COLS)]
    quad = np.where(y[:, 5:8].mean(axis=0) < 0, -1.0, 1.0)
    return np.concatenate([np.asarray(angles), quad])


# ------------------------------------------------------------------------------------ training
@dataclass
class TrainConfig:
    data: str = "h2a"
    config: str = "all"
    epochs: int = 25
    batch_size: int = 16
    lr: float = 1e-3
    input_size: int = 64
    base_width: int = 64
    workers: int = 0
    augment: bool = True
    seed: int = 0
    out: str = "runs/train"
    resume: bool = False
    device: str = "auto"
    wrap_image_angles: bool = True
    progress: bool = True
    max_steps_per_epoch: int | None = None


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda was asked for but torch.cuda.is_available() is False")
    return torch.device(name)


@torch.no_grad()
def predict(model: PoseNet, dataset: FrameDataset, batch_size: int = 64, device: torch.device | str = "cpu",
            workers: int = 0) -> np.ndarray:
    """[N, 8] predictions in degrees (quadrant columns as regressed), in dataset order."""
    device = torch.device(device)
    model.eval().to(device)
    out = []
    for x, _, _ in DataLoader(dataset, batch_size=batch_size, shuffle=False, num_workers=workers):
        out.append(denormalise(model(x.to(device))).double().cpu().numpy())
    return np.concatenate(out) if out else np.zeros((0, 8))


@torch.no_grad()
def _validate(model, loader, weights, device, wrap) -> dict[str, float]:
    model.eval()
    losses, preds, trues = [], [], []
    for x, y, _ in loader:
        x, y = x.to(device), y.to(device)
        p = model(x)
        losses.append(float(pose_loss(p, y, *weights, wrap_image_angles=wrap, reduction="sum")))
        preds.append(denormalise(p).double().cpu().numpy())
        trues.append(denormalise(y).double().cpu().numpy())
    if not preds:
        return {}
    p, t = np.concatenate(preds), np.concatenate(trues)
    m = table3_metrics(p, t)
    return {"val_loss": sum(losses) / len(p), "val_rmse_theta_in_deg": m["rmse_theta_in_deg"],
            "val_rmse_theta_out_deg": m["rmse_theta_out_deg"]}


def train(cfg: TrainConfig | None = None, *, dataset_dict=None, log: Callable[[str], None] | None = None,
          **overrides) -> dict[str, Any]:
    """Train (or resume) a run; returns ``{"run_dir", "epoch", "history", "model", "images_per_s"}``.

    ``dataset_dict``: an already loaded DatasetDict (else ``load_dataset(cfg.data, cfg.config)``).
    """
    from .data import load_dataset

    cfg = TrainConfig(**{**asdict(cfg or TrainConfig()), **overrides})
    log = log or (lambda s: print(s, file=sys.stderr))
    if cfg.epochs < 1 or cfg.batch_size < 1 or cfg.lr <= 0 or cfg.workers < 0:
        raise ValueError(f"epochs, batch_size >= 1, lr > 0, workers >= 0 required, got {cfg}")
    device = resolve_device(cfg.device)
    run = Path(cfg.out)
    dsd = dataset_dict if dataset_dict is not None else load_dataset(cfg.data, cfg.config)
    if "train" not in dsd:
        raise ValueError(f"{cfg.data} config {cfg.config} has no train split")
    size = (cfg.input_size, cfg.input_size)
    aug, aug_note = make_augment(cfg.augment)
    if cfg.augment and aug is None:
        log(f"h2a train: augmentation requested but {aug_note}; training without it")
    train_ds = FrameDataset(drop_eclipse(dsd["train"]), size, augment=aug, seed=cfg.seed)
    val_ds = FrameDataset(drop_eclipse(dsd["validation"]), size) if "validation" in dsd else None

    model = PoseNet(input_size=size, in_channels=3, base_width=cfg.base_width, seed=cfg.seed)
    model.to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    start, history = 0, []
    if cfg.resume:
        last = run / "last"
        ck = load_checkpoint(last, model=model, optimizer=opt)  # torch moves the state to the params' device
        start = int(ck.epoch or 0)
        history = list(ck.extra.get("history", []))
        log(f"h2a train: resumed {last} at epoch {start}")
        if start >= cfg.epochs:
            log(f"h2a train: already trained {start} >= {cfg.epochs} epochs; nothing to do")
    schedule = LossSchedule()
    train_mean = train_mean_prediction(train_ds.labels_deg).tolist() if len(train_ds) else None
    pin = device.type == "cuda"
    ips = float("nan")
    for epoch in range(start, cfg.epochs):
        weights = schedule.weights(epoch, cfg.epochs)
        train_ds.epoch = epoch
        loader = make_loader(train_ds, cfg.batch_size, True, cfg.workers, cfg.seed, epoch, pin)
        model.train()
        t0, seen, total = time.perf_counter(), 0, 0.0
        bar = None
        if cfg.progress:
            from tqdm import tqdm

            bar = tqdm(total=len(loader), desc=f"epoch {epoch + 1}/{cfg.epochs}", leave=False, file=sys.stderr)
        for step, (x, y, _) in enumerate(loader):
            if cfg.max_steps_per_epoch is not None and step >= cfg.max_steps_per_epoch:
                break
            x, y = x.to(device, non_blocking=pin), y.to(device, non_blocking=pin)
            loss = pose_loss(model(x), y, *weights, wrap_image_angles=cfg.wrap_image_angles)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            seen += len(x)
            total += float(loss.detach()) * len(x)
            if bar is not None:
                bar.set_postfix(loss=f"{float(loss.detach()):.4f}", img_s=f"{seen / (time.perf_counter() - t0):.1f}")
                bar.update(1)
        if bar is not None:
            bar.close()
        elapsed = time.perf_counter() - t0
        ips = seen / elapsed if elapsed > 0 else float("nan")
        metrics = {"epoch": epoch + 1, "train_loss": total / max(seen, 1), "images_per_s": ips,
                   "epoch_s": elapsed, "alpha": weights[0], "beta": weights[1], "gamma": weights[2]}
        if val_ds is not None and len(val_ds):
            metrics.update(_validate(model, make_loader(val_ds, cfg.batch_size, False, cfg.workers, cfg.seed, 0, pin),
                                     weights, device, cfg.wrap_image_angles))
        history.append(metrics)
        log("h2a train: " + "  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                      for k, v in metrics.items()))
        extra = {"train_config": {**asdict(cfg), "resume": False}, "history": history,
                 "train_mean_deg": train_mean, "augment": aug_note, "device": str(device)}
        stems = [run / f"epoch-{epoch + 1:03d}", run / "last"]
        if _val_score(metrics) <= min(_val_score(h) for h in history):
            stems.append(run / "best")  # early stopping on the validation block (sun C, before the test block)
        for stem in stems:  # tensors are copied to CPU there
            save_checkpoint(stem, model, epoch=epoch + 1, metrics=metrics, optimizer=opt, extra=extra)
    return {"run_dir": run, "epoch": max(start, len(history) and history[-1]["epoch"]), "history": history,
            "model": model, "images_per_s": ips}


def _val_score(metrics: dict) -> float:
    """Mean validation RMSE of θ_in and θ_out (inf without a validation split)."""
    vals = [metrics.get("val_rmse_theta_in_deg"), metrics.get("val_rmse_theta_out_deg")]
    return float(np.mean(vals)) if all(v is not None for v in vals) else float("inf")


# ------------------------------------------------------------------------------------ evaluation
def _fmt(v) -> str:
    return "—" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f}"


def _plots(out: Path, name: str, t_s, pred, true, limit: int = 200) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    order = np.argsort(t_s, kind="stable")[:limit]
    t, p, y = np.asarray(t_s)[order], pred[order], true[order]
    files = []
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for ax, i, lab in zip(axes, (0, 1), ("θ_in (°)", "θ_out (°)")):
        ax.plot(t, y[:, i], "k-", lw=1.2, label="ground truth")
        ax.plot(t, p[:, i], "o", ms=3, color="tab:red", label="prediction")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[0].set_title(f"{name}: predictions vs ground truth (first {len(t)} test frames)")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    f = out / f"fig14_{name}_predictions.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    files.append(f.name)
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for ax, i, lab in zip(axes, (0, 1), ("θ_in error (°)", "θ_out error (°)")):
        err = (np.mod(p[:, i] - y[:, i] + 90.0, 180.0) - 90.0)
        ax.plot(t, err, "o-", ms=3, lw=0.8, color="tab:blue")
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axes[0].set_title(f"{name}: signed prediction error (wrapped to ±90°)")
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    f = out / f"fig15_{name}_errors.png"
    fig.savefig(f, dpi=110)
    plt.close(fig)
    files.append(f.name)
    return files


def write_evaluation(out, frame_ids: Sequence[str], configs: Sequence[str], time_s, pred_deg, true_deg,
                     train_means: dict[str, np.ndarray], *, split: str = "test", plots: bool = True,
                     meta: dict | None = None) -> dict[str, Any]:
    """Write predictions.csv, table3.json/.md and plots from prediction/label arrays (degrees)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    pred = np.asarray(pred_deg, dtype=np.float64).reshape(-1, 8)
    true = np.asarray(true_deg, dtype=np.float64).reshape(-1, 8)
    configs = np.asarray(list(configs), dtype=object)
    time_s = np.asarray(time_s, dtype=np.float64)
    quad = np.where(pred[:, 5:8] < 0, -1, 1)
    axis = axis_from_image_angles(np.radians(pred[:, 0]), np.radians(pred[:, 1]), quad)
    with open(out / "predictions.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["frame_id", "config", "time_s", *_ANGLE_COLS, "quadrant_x", "quadrant_y", "quadrant_z",
                    "axis_x", "axis_y", "axis_z"])
        for i in range(len(pred)):
            w.writerow([frame_ids[i], configs[i], f"{time_s[i]:.3f}", *(f"{v:.6f}" for v in pred[i, :5]),
                        *(int(v) for v in quad[i]), *(f"{v:.6f}" for v in axis[i])])
    rows, figures = [], []
    for name in [c for c in TABLE3_CONFIGS if c in set(configs)] + sorted(set(configs) - set(TABLE3_CONFIGS)):
        sel = configs == name
        ours = table3_metrics(pred[sel], true[sel])
        mean = train_means.get(name)
        base = table3_metrics(np.broadcast_to(mean, true[sel].shape), true[sel]) if mean is not None else {}
        for col, label in (("theta_in_deg", "in-plane"), ("theta_out_deg", "out-plane")):
            rows.append({"config": name, "angle": label, "n": ours["n"], "rmse_deg": ours[f"rmse_{col}"],
                         "paper_rmse_deg": PAPER_TABLE3.get(name, {}).get(col),
                         "train_mean_rmse_deg": base.get(f"rmse_{col}")})
        if plots:
            figures += _plots(out, name, time_s[sel], pred[sel], true[sel])
    report = {"split": split, "rows": rows, "figures": figures, **(meta or {})}
    (out / "table3.json").write_text(json.dumps(report, indent=1, allow_nan=True))
    lines = [f"| config | angle | n ({split}) | ours RMSE (°) | paper RMSE (°) | train-mean RMSE (°) |",
             "|---|---|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['config']} | {r['angle']} | {r['n']} | {_fmt(r['rmse_deg'])} | "
                     f"{_fmt(r['paper_rmse_deg'])} | {_fmt(r['train_mean_rmse_deg'])} |")
    (out / "table3.md").write_text("\n".join(lines) + "\n")
    report["markdown"] = "\n".join(lines)
    return report


def evaluate(checkpoint, data, config: str = "all", split: str = "test", out=None, *, batch_size: int = 64,
             device: str = "auto", plots: bool = True, dataset_dict=None) -> dict[str, Any]:
    """Evaluate a checkpoint on ``split`` of ``config``; writes into ``out`` (default: next to it)."""
    from .data import load_dataset

    ck = load_checkpoint(checkpoint)  # CheckpointError on anything foreign/corrupt
    model = ck.model
    dsd = dataset_dict if dataset_dict is not None else load_dataset(data, config)
    if split not in dsd:
        raise ValueError(f"{data} config {config} has no {split!r} split (has {sorted(dsd)})")
    ds = drop_eclipse(dsd[split])
    fds = FrameDataset(ds, model.input_size, model.in_channels)
    dev = resolve_device(device)
    pred = predict(model, fds, batch_size=batch_size, device=dev)
    configs = list(ds["tumble"]) if "tumble" in ds.column_names else [config] * len(ds)
    train_means: dict[str, np.ndarray] = {}
    if "train" in dsd:
        tr = drop_eclipse(dsd["train"])
        tl = labels_array(tr)
        tc = np.asarray(list(tr["tumble"]) if "tumble" in tr.column_names else [config] * len(tr), dtype=object)
        for name in set(configs):
            if (tc == name).any():
                train_means[name] = train_mean_prediction(tl[tc == name])
    out = Path(out) if out is not None else Path(ck.sidecar).parent / f"eval-{config}-{split}"
    meta = {"checkpoint": str(ck.sidecar), "epoch": ck.epoch, "config": config, "data": str(data),
            "device": str(dev)}
    return write_evaluation(out, list(ds["frame_id"]), configs, list(ds["time_s"]), pred, fds.labels_deg,
                            train_means, split=split, plots=plots, meta=meta) | {"out": str(out)}


# ------------------------------------------------------------------------------------ CLI
def _train_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="h2a train", description="Train the paper's pose network (Eq. 2 loss).")
    d = TrainConfig()
    p.add_argument("--data", default=d.data, help="dataset folder or Hub id")
    p.add_argument("--config", default=d.config, help="all | flatspin_a | flatspin_b | conic")
    p.add_argument("--epochs", type=int, default=d.epochs, help="total epochs (the paper: 25)")
    p.add_argument("--batch-size", type=int, default=d.batch_size)
    p.add_argument("--lr", type=float, default=d.lr, help="Adam learning rate")
    p.add_argument("--input-size", type=int, default=d.input_size, help="square input side, multiple of 32")
    p.add_argument("--base-width", type=int, default=d.base_width, help="ResNet-18 stage-1 width (64 = paper)")
    p.add_argument("--workers", type=int, default=d.workers, help="DataLoader workers")
    p.add_argument("--augment", action=argparse.BooleanOptionalAction, default=d.augment,
                   help="paper augmentations on the train split")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--out", default=d.out, help="run directory (checkpoints epoch-XXX and last)")
    p.add_argument("--resume", action="store_true", help="continue from RUN_DIR/last")
    p.add_argument("--device", default=d.device, choices=["auto", "cpu", "cuda"])
    p.add_argument("--no-progress", action="store_true")
    return p


def train_main(argv: Sequence[str] | None = None) -> int:
    a = _train_parser().parse_args(argv)
    try:
        res = train(TrainConfig(data=a.data, config=a.config, epochs=a.epochs, batch_size=a.batch_size, lr=a.lr,
                                input_size=a.input_size, base_width=a.base_width, workers=a.workers,
                                augment=a.augment, seed=a.seed, out=a.out, resume=a.resume, device=a.device,
                                progress=not a.no_progress))
    except (CheckpointError, ValueError, FileNotFoundError) as exc:
        print(f"h2a train: error: {exc}", file=sys.stderr)
        return 2
    print(f"h2a train: {res['epoch']} epochs done; checkpoint {Path(res['run_dir']) / 'last'}")
    return 0


def evaluate_main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="h2a evaluate", description="Evaluate a checkpoint: Table 3 + Figs 14-15.")
    p.add_argument("--checkpoint", required=True, help="checkpoint stem, e.g. RUN_DIR/last")
    p.add_argument("--data", default="h2a")
    p.add_argument("--config", default="all")
    p.add_argument("--split", default="test")
    p.add_argument("--out", default=None, help="output folder (default RUN_DIR/eval-CONFIG-SPLIT)")
    p.add_argument("--batch-size", type=int, default=64)
    p.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    p.add_argument("--no-plots", action="store_true")
    a = p.parse_args(argv)
    try:
        rep = evaluate(a.checkpoint, a.data, a.config, a.split, a.out, batch_size=a.batch_size, device=a.device,
                       plots=not a.no_plots)
    except CheckpointError as exc:
        print(f"h2a evaluate: cannot use checkpoint: {exc}", file=sys.stderr)
        return 2
    except (ValueError, FileNotFoundError) as exc:
        print(f"h2a evaluate: error: {exc}", file=sys.stderr)
        return 2
    print(rep["markdown"])
    print(f"h2a evaluate: wrote {rep['out']}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(train_main())
