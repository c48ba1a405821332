"""Checkpoints without pickle: safetensors tensors + a JSON sidecar.

A checkpoint named ``STEM`` (``save_checkpoint("runs/e010", …)`` or ``"runs/e010.safetensors"``)
is up to three files:

* ``STEM.safetensors``: the model state dict (F32 weights/BN, I64 ``num_batches_tracked``);
  its metadata repeats the format tag and the model config, so it is self-describing;
* ``STEM.state.safetensors`` (optional): optimizer per-parameter tensors as
  ``optim.<param index>.<name>`` (momentum buffers, Adam moments and steps) and caller
  tensors as ``extra.<name>`` (e.g. the INQ frozen masks);
* ``STEM.json`` (written last, so its presence means the checkpoint is complete): format tag,
  model config, epoch, metrics, caller ``extra`` JSON, the optimizer class, param_groups and
  non-tensor state, and the sha256 and size of each tensor file.

``torch.load`` is never used. Every failure on load raises :class:`CheckpointError` naming the
file and the problem: missing/corrupt files (sha256 or header), a checkpoint of another model
or architecture (name, config or tensor shape mismatch), an incompatible optimizer.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import torch
from safetensors import safe_open
from safetensors.torch import save_file

from .fileio import sha256_file

from .model import MODEL_NAME, PoseNet

__all__ = ["CHECKPOINT_FORMAT", "CheckpointError", "Checkpoint", "checkpoint_paths", "save_checkpoint",
           "load_checkpoint", "read_sidecar"]

CHECKPOINT_FORMAT = "h2a-checkpoint"
CHECKPOINT_VERSION = 1


class CheckpointError(RuntimeError):
    """A checkpoint cannot be written or loaded; the message names the file and the reason."""


@dataclass
class Checkpoint:
    model: PoseNet
    config: dict
    epoch: int | None
    metrics: dict
    extra: dict
    extra_tensors: dict[str, torch.Tensor] = field(default_factory=dict)
    sidecar: Path | None = None


def checkpoint_paths(path) -> dict[str, Path]:
    p = Path(path)
    stem = p.with_suffix("") if p.suffix in (".safetensors", ".json") else p
    return {
        "weights": stem.with_name(stem.name + ".safetensors"),
        "state": stem.with_name(stem.name + ".state.safetensors"),
        "sidecar": stem.with_name(stem.name + ".json"),
    }


def _atomic_save(tensors: dict, path: Path, metadata: dict | None = None) -> None:
    tmp = path.with_name(path.name + ".tmp")
    save_file(tensors, str(tmp), metadata=metadata)
    os.replace(tmp, path)


def _jsonable(obj, where: str):
    try:
        json.dumps(obj, allow_nan=True)
    except TypeError as exc:
        raise CheckpointError(f"{where} is not JSON-serialisable: {exc}") from None
    return obj


def save_checkpoint(path, model: PoseNet, *, epoch: int | None = None, metrics: Mapping | None = None,
                    optimizer: torch.optim.Optimizer | None = None, extra: Mapping | None = None,
                    extra_tensors: Mapping[str, torch.Tensor] | None = None) -> Path:
    """Write the checkpoint files; returns the sidecar path."""
    if not isinstance(model, PoseNet):
        raise CheckpointError(f"save_checkpoint needs a PoseNet, got {type(model).__name__}")
    paths = checkpoint_paths(path)
    paths["weights"].parent.mkdir(parents=True, exist_ok=True)
    config = model.config()
    state = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    _atomic_save(state, paths["weights"], {"format": CHECKPOINT_FORMAT, "model": json.dumps(config, sort_keys=True)})
    side: dict[str, Any] = {
        "format": CHECKPOINT_FORMAT,
        "format_version": CHECKPOINT_VERSION,
        "model": config,
        "epoch": epoch,
        "metrics": _jsonable(dict(metrics or {}), "metrics"),
        "extra": _jsonable(dict(extra or {}), "extra"),
        "files": {"weights": {"name": paths["weights"].name, "sha256": sha256_file(paths["weights"]),
                              "bytes": paths["weights"].stat().st_size}},
        "optimizer": None,
    }
    aux: dict[str, torch.Tensor] = {}
    if optimizer is not None:
        sd = optimizer.state_dict()
        scalars: dict[str, dict[str, Any]] = {}
        for idx, st in sd["state"].items():
            for name, v in st.items():
                if isinstance(v, torch.Tensor):
                    aux[f"optim.{idx}.{name}"] = v.detach().contiguous().cpu()
                else:
                    scalars.setdefault(str(idx), {})[name] = v
        side["optimizer"] = {
            "class": type(optimizer).__name__,
            "param_groups": _jsonable(sd["param_groups"], "optimizer param_groups"),
            "state_scalars": _jsonable(scalars, "optimizer state"),
            "state_indices": sorted(int(i) for i in sd["state"]),
        }
    for name, v in (extra_tensors or {}).items():
        aux[f"extra.{name}"] = v.detach().contiguous().cpu()
    if aux:
        _atomic_save(aux, paths["state"], {"format": CHECKPOINT_FORMAT})
        side["files"]["state"] = {"name": paths["state"].name, "sha256": sha256_file(paths["state"]),
                                  "bytes": paths["state"].stat().st_size}
    elif paths["state"].exists():
        paths["state"].unlink()
    tmp = paths["sidecar"].with_name(paths["sidecar"].name + ".tmp")
    tmp.write_text(json.dumps(side, indent=1, sort_keys=True))
    os.replace(tmp, paths["sidecar"])
    return paths["sidecar"]


def read_sidecar(path) -> dict:
    """The parsed, format-checked JSON sidecar."""
    sidecar = checkpoint_paths(path)["sidecar"]
    if not sidecar.is_file():
        raise CheckpointError(f"{sidecar}: checkpoint sidecar not found")
    try:
        side = json.loads(sidecar.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{sidecar}: corrupt JSON sidecar ({exc})") from None
    if not isinstance(side, dict) or side.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointError(f"{sidecar}: not an {CHECKPOINT_FORMAT} sidecar")
    if side.get("format_version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"{sidecar}: unsupported format_version {side.get('format_version')!r}")
    if not isinstance(side.get("model"), dict) or not isinstance(side.get("files"), dict):
        raise CheckpointError(f"{sidecar}: sidecar lacks 'model' or 'files'")
    return side


def _read_tensors(path: Path, entry: Mapping | None) -> dict[str, torch.Tensor]:
    if entry is None:
        raise CheckpointError(f"{path}: referenced file is not recorded in the sidecar")
    if not path.is_file():
        raise CheckpointError(f"{path}: checkpoint file missing")
    size = path.stat().st_size
    if size != entry.get("bytes"):
        raise CheckpointError(f"{path}: corrupt (size {size} bytes, sidecar says {entry.get('bytes')})")
    if sha256_file(path) != entry.get("sha256"):
        raise CheckpointError(f"{path}: corrupt (sha256 does not match the sidecar)")
    try:
        with safe_open(str(path), framework="pt") as f:
            return {k: f.get_tensor(k) for k in f.keys()}
    except Exception as exc:  # safetensors' own error types
        raise CheckpointError(f"{path}: unreadable safetensors file ({exc})") from None


def load_checkpoint(path, model: PoseNet | None = None, optimizer: torch.optim.Optimizer | None = None) -> Checkpoint:
    """Load into ``model`` (checked against the stored config) or into a new PoseNet built from it.

    If ``optimizer`` is given, its state is restored too (error if the checkpoint has none or
    it is for another optimizer class / parameter layout).
    """
    paths = checkpoint_paths(path)
    side = read_sidecar(path)
    sidecar = paths["sidecar"]
    config = side["model"]
    if config.get("name") != MODEL_NAME:
        raise CheckpointError(f"{sidecar}: checkpoint is for model {config.get('name')!r}, expected {MODEL_NAME!r}")
    if model is None:
        try:
            model = PoseNet.from_config(config)
        except (TypeError, ValueError) as exc:
            raise CheckpointError(f"{sidecar}: invalid model config ({exc})") from None
    else:
        if not isinstance(model, PoseNet):
            raise CheckpointError(f"{sidecar}: target model is a {type(model).__name__}, not a {MODEL_NAME}")
        mine = model.config()
        diff = sorted(k for k in set(mine) | set(config) if mine.get(k) != config.get(k))
        if diff:
            detail = ", ".join(f"{k}: checkpoint {config.get(k)!r} vs model {mine.get(k)!r}" for k in diff)
            raise CheckpointError(f"{sidecar}: checkpoint of another architecture ({detail})")
    wfile = paths["weights"].with_name(side["files"].get("weights", {}).get("name", paths["weights"].name))
    tensors = _read_tensors(wfile, side["files"].get("weights"))
    expected = model.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    shapes = sorted(k for k in set(expected) & set(tensors) if tuple(expected[k].shape) != tuple(tensors[k].shape))
    if missing or unexpected or shapes:
        parts = []
        if shapes:
            k = shapes[0]
            parts.append(f"{len(shapes)} shape mismatches, e.g. {k}: file {tuple(tensors[k].shape)} vs model "
                         f"{tuple(expected[k].shape)}")
        if missing:
            parts.append(f"missing keys {missing[:3]}")
        if unexpected:
            parts.append(f"unexpected keys {unexpected[:3]}")
        raise CheckpointError(f"{wfile}: weights of another architecture ({'; '.join(parts)})")
    dtypes = sorted(k for k in tensors if tensors[k].dtype != expected[k].dtype)
    if dtypes:
        raise CheckpointError(f"{wfile}: dtype mismatch for {dtypes[:3]}")
    model.load_state_dict(tensors, strict=True)

    aux: dict[str, torch.Tensor] = {}
    if "state" in side["files"]:
        sfile = paths["state"].with_name(side["files"]["state"]["name"])
        aux = _read_tensors(sfile, side["files"]["state"])
    if optimizer is not None:
        _load_optimizer(optimizer, side, aux, sidecar)
    extra_tensors = {k[len("extra."):]: v for k, v in aux.items() if k.startswith("extra.")}
    return Checkpoint(model=model, config=config, epoch=side.get("epoch"), metrics=side.get("metrics", {}),
                      extra=side.get("extra", {}), extra_tensors=extra_tensors, sidecar=sidecar)


def _load_optimizer(optimizer, side, aux, sidecar) -> None:
    info = side.get("optimizer")
    if info is None:
        raise CheckpointError(f"{sidecar}: checkpoint has no optimizer state")
    if info.get("class") != type(optimizer).__name__:
        raise CheckpointError(f"{sidecar}: optimizer state is for {info.get('class')}, not {type(optimizer).__name__}")
    state: dict[int, dict[str, Any]] = {int(i): {} for i in info.get("state_indices", [])}
    for key, v in aux.items():
        if key.startswith("optim."):
            _, idx, name = key.split(".", 2)
            state.setdefault(int(idx), {})[name] = v
    for idx, st in info.get("state_scalars", {}).items():
        state.setdefault(int(idx), {}).update(st)
    try:
        optimizer.load_state_dict({"state": state, "param_groups": info["param_groups"]})
    except (ValueError, KeyError, RuntimeError) as exc:
        raise CheckpointError(f"{sidecar}: optimizer state does not fit this optimizer ({exc})") from None
    for idx, p in enumerate(q for g in optimizer.param_groups for q in g["params"]):
        for name, v in optimizer.state.get(p, {}).items():
            if isinstance(v, torch.Tensor) and v.dim() and v.shape != p.shape:
                raise CheckpointError(f"{sidecar}: optimizer state {name} of param {idx} has shape "
                                      f"{tuple(v.shape)}, param has {tuple(p.shape)}")
