"""A genuinely low-bit file for an INQ-quantized PoseNet (safetensors, U8 bit-packed codes).

Per quantized weight (every conv/linear weight), a b-bit code:

    code = 0                                   the weight is 0
    code = 1 + offset + sign·2^(b−2)           the weight is (−1)^sign · 2^(n1 − offset),
                                               offset = n1 − e in [0, 2^(b−2) − 1]

i.e. code − 1 holds the sign in bit b−2 and the exponent offset in bits 0…b−3. Codes run
0…2^(b−1): b = 2 -> {0, 1, 2} (0, +2^n1, −2^n1), b = 4 -> 0…8 (9 levels; 9…15 unused and
rejected on load). Codes are bit-packed little-endian: code i occupies bits i·b … i·b+b−1 of
the layer's byte string, bit j being bit (j mod 8) of byte j // 8 — so for b = 4 two codes per
byte, the first in the LOW nibble; for b = 2 four per byte, the first in bits 0-1. Each layer is
padded with zero bits to a whole byte: ceil(numel·b/8) bytes.

safetensors contents (see docs/model.md for the byte layout):

* ``codes.<name>``: U8 [ceil(numel·b/8)] per quantized layer, in ``layers`` order;
* ``inq.n1``: I8 [L], the n1 of each quantized layer in ``layers`` order;
* ``rest.<name>``: every other state-dict entry at its own dtype (biases, BN weight/bias and
  running stats as F32, ``num_batches_tracked`` as I64);
* metadata (strings): ``format`` = "h2a-inq-packed", ``format_version`` = "1", ``bits``,
  ``model`` (PoseNet config JSON), ``layers`` (JSON list of {name, shape}).
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from .inq import INQ, check_bits, compute_n1, n2_from_n1, quantizable_layers, quantize_tensor
from .model import MODEL_NAME, PoseNet

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "PackingError",
    "encode_codes",
    "decode_codes",
    "pack_bits",
    "unpack_bits",
    "packed_nbytes",
    "pack_model",
    "read_packed",
    "load_packed",
    "load_packed_model",
    "describe_packed",
    "measure_sizes",
]

FORMAT = "h2a-inq-packed"
FORMAT_VERSION = "1"


class PackingError(ValueError):
    """Bad input to the packer, or a packed file that is corrupt / not in this format."""


# ---------------------------------------------------------------------------- codes
def encode_codes(w: torch.Tensor, n1: int, bits: int) -> np.ndarray:
    """Flat uint8 codes of ``w`` (which must lie exactly on the (n1, bits) levels)."""
    bits = check_bits(bits)
    n2 = n2_from_n1(n1, bits)
    q = w.detach().reshape(-1).to(torch.float64)
    a = q.abs()
    m, e = torch.frexp(a)
    k = e - 1  # exponent when a is a power of two (m == 0.5)
    zero = a == 0
    ok = zero | ((m == 0.5) & (k >= n2) & (k <= n1))
    if not bool(ok.all()):
        bad = int((~ok).sum())
        raise PackingError(f"{bad} of {q.numel()} weights are not on the {bits}-bit levels of n1={n1}")
    offset = (int(n1) - k).clamp(min=0)
    code = 1 + offset + (q < 0).to(offset.dtype) * (2 ** (bits - 2))
    code = torch.where(zero, torch.zeros_like(code), code)
    return code.to(torch.uint8).numpy()


def decode_codes(codes: np.ndarray, n1: int, bits: int, shape, dtype=torch.float32) -> torch.Tensor:
    """Inverse of :func:`encode_codes`; raises PackingError on codes outside 0…2^(b−1)."""
    bits = check_bits(bits)
    c = torch.from_numpy(np.ascontiguousarray(codes, dtype=np.uint8)).to(torch.int32)
    if c.numel() and int(c.max()) > 2 ** (bits - 1):
        raise PackingError(f"invalid {bits}-bit code {int(c.max())} (max {2 ** (bits - 1)})")
    r = (c - 1).clamp(min=0)
    half = 2 ** (bits - 2)
    sign = r // half
    offset = r % half
    mag = torch.ldexp(torch.ones(c.shape, dtype=dtype), (int(n1) - offset).to(torch.int32)).to(dtype)
    val = torch.where(sign > 0, -mag, mag)
    val = torch.where(c == 0, torch.zeros_like(val), val)
    return val.reshape(tuple(shape))


def packed_nbytes(numel: int, bits: int) -> int:
    return (int(numel) * int(bits) + 7) // 8


def pack_bits(codes: np.ndarray, bits: int) -> np.ndarray:
    """Little-endian bit packing of b-bit codes into uint8 (see module docstring)."""
    bits = check_bits(bits)
    codes = np.asarray(codes, dtype=np.uint8).reshape(-1)
    n = codes.size
    if 8 % bits == 0:
        per = 8 // bits
        padded = np.zeros(-(-n // per) * per, dtype=np.uint8)
        padded[:n] = codes
        padded = padded.reshape(-1, per)
        out = np.zeros(padded.shape[0], dtype=np.uint8)
        for j in range(per):
            out |= (padded[:, j] << np.uint8(j * bits)).astype(np.uint8)
        return out
    bitplanes = ((codes[:, None] >> np.arange(bits, dtype=np.uint8)) & 1).astype(np.uint8)
    return np.packbits(bitplanes.reshape(-1), bitorder="little")


def unpack_bits(data: np.ndarray, bits: int, count: int) -> np.ndarray:
    """Inverse of :func:`pack_bits`: the first ``count`` codes."""
    bits = check_bits(bits)
    data = np.asarray(data, dtype=np.uint8).reshape(-1)
    if data.size != packed_nbytes(count, bits):
        raise PackingError(f"packed layer has {data.size} bytes, expected {packed_nbytes(count, bits)}")
    if 8 % bits == 0:
        per = 8 // bits
        mask = np.uint8((1 << bits) - 1)
        cols = [(data >> np.uint8(j * bits)) & mask for j in range(per)]
        return np.stack(cols, axis=1).reshape(-1)[:count]
    flat = np.unpackbits(data, bitorder="little", count=count * bits).reshape(count, bits)
    return (flat.astype(np.uint8) << np.arange(bits, dtype=np.uint8)).sum(axis=1, dtype=np.uint8)


# ---------------------------------------------------------------------------- files
def _resolve_n1(n1, names, state) -> dict[str, int]:
    if isinstance(n1, INQ):
        n1 = n1.n1
    if n1 is None:
        return {name: compute_n1(state[name]) for name in names}
    missing = [name for name in names if name not in n1]
    if missing:
        raise PackingError(f"n1 missing for layers {missing[:3]}{'…' if len(missing) > 3 else ''}")
    return {name: int(n1[name]) for name in names}


def pack_model(model: PoseNet, bits: int, path, *, n1: Mapping[str, int] | INQ | None = None,
               state_dict: Mapping[str, torch.Tensor] | None = None, quantize: bool = False) -> dict[str, Any]:
    """Write ``model`` (or ``state_dict``, e.g. ``inq.fake_quantized_state()``) as a packed file.

    Every conv/linear weight must already be on the b-bit levels (lossless; else PackingError)
    unless ``quantize=True`` rounds them first. ``n1`` per layer: pass the INQ object (or its
    ``.n1``) so the level set is the one INQ used; by default it is recomputed from the weights.
    Returns :func:`describe_packed` of the written file.
    """
    bits = check_bits(bits)
    if not isinstance(model, PoseNet):
        raise PackingError(f"pack_model needs a PoseNet, got {type(model).__name__}")
    state = {k: v.detach() for k, v in (state_dict if state_dict is not None else model.state_dict()).items()}
    names = [name for name, _ in quantizable_layers(model)]
    missing = [n for n in names if n not in state]
    if missing:
        raise PackingError(f"state dict lacks quantized layers {missing[:3]}")
    layer_n1 = _resolve_n1(n1, names, state)
    tensors: dict[str, torch.Tensor] = {}
    layers = []
    for name in names:
        w = state[name]
        if quantize:
            w = quantize_tensor(w, layer_n1[name], bits)
        if not -128 <= layer_n1[name] <= 127:
            raise PackingError(f"{name}: n1={layer_n1[name]} does not fit int8")
        try:
            codes = encode_codes(w, layer_n1[name], bits)
        except PackingError as exc:
            raise PackingError(f"{name}: {exc} (quantize first, pass quantize=True, or pass the INQ's n1)") from None
        tensors[f"codes.{name}"] = torch.from_numpy(pack_bits(codes, bits))
        layers.append({"name": name, "shape": list(w.shape)})
    tensors["inq.n1"] = torch.tensor([layer_n1[n] for n in names], dtype=torch.int8)
    qset = set(names)
    for key, v in state.items():
        if key not in qset:
            tensors[f"rest.{key}"] = v.contiguous().clone()
    metadata = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "bits": str(bits),
        "model": json.dumps(model.config(), sort_keys=True),
        "layers": json.dumps(layers),
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(path), metadata=metadata)
    return describe_packed(path)


def _open(path):
    path = Path(path)
    if not path.is_file():
        raise PackingError(f"{path}: no such packed file")
    try:
        f = safe_open(str(path), framework="pt")
        meta = f.metadata() or {}
    except Exception as exc:  # safetensors raises its own error types
        raise PackingError(f"{path}: not a readable safetensors file ({exc})") from None
    if meta.get("format") != FORMAT:
        raise PackingError(f"{path}: not an {FORMAT} file (format={meta.get('format')!r})")
    if meta.get("format_version") != FORMAT_VERSION:
        raise PackingError(f"{path}: unsupported format_version {meta.get('format_version')!r}")
    return f, meta


def read_packed(path) -> tuple[dict[str, torch.Tensor], dict[str, Any], int]:
    """(dequantized fp32 state dict, model config, bits) from a packed file."""
    f, meta = _open(path)
    try:
        bits = check_bits(int(meta["bits"]))
        config = json.loads(meta["model"])
        layers = json.loads(meta["layers"])
        n1 = f.get_tensor("inq.n1").to(torch.int64).tolist()
        if len(n1) != len(layers):
            raise PackingError(f"{path}: {len(n1)} n1 values for {len(layers)} layers")
        state: dict[str, torch.Tensor] = {}
        for layer, ln1 in zip(layers, n1):
            shape = tuple(layer["shape"])
            numel = math.prod(shape)
            data = f.get_tensor(f"codes.{layer['name']}").numpy()
            codes = unpack_bits(data, bits, numel)
            state[layer["name"]] = decode_codes(codes, ln1, bits, shape)
        for key in f.keys():
            if key.startswith("rest."):
                state[key[len("rest."):]] = f.get_tensor(key)
    except PackingError as exc:
        msg = str(exc)
        raise PackingError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
    except Exception as exc:  # KeyError, JSON errors, safetensors errors, bad shapes
        raise PackingError(f"{path}: corrupt packed file ({type(exc).__name__}: {exc})") from None
    return state, config, bits


def load_packed(path) -> dict[str, torch.Tensor]:
    """The dequantized state dict (weights exactly on their levels; rest as stored)."""
    return read_packed(path)[0]


def load_packed_model(path) -> PoseNet:
    """Rebuild a PoseNet from a packed file, in eval mode."""
    state, config, _ = read_packed(path)
    if config.get("name") != MODEL_NAME:
        raise PackingError(f"{path}: packed model is {config.get('name')!r}, not {MODEL_NAME!r}")
    try:
        model = PoseNet.from_config(config)
        model.load_state_dict(state, strict=True)
    except (RuntimeError, ValueError) as exc:
        raise PackingError(f"{path}: packed state does not fit its PoseNet config ({exc})") from None
    return model.eval()


def describe_packed(path) -> dict[str, int]:
    """Byte accounting of a packed file: header, codes, n1, rest, and the size the format implies."""
    path = Path(path)
    f, meta = _open(path)
    with open(path, "rb") as fh:
        header_len = int.from_bytes(fh.read(8), "little")
    bits = int(meta["bits"])
    layers = json.loads(meta["layers"])
    code_bytes = sum(packed_nbytes(math.prod(layer["shape"]), bits) for layer in layers)
    n1_bytes = len(layers)
    rest_bytes = 0
    for key in f.keys():
        if key.startswith("rest."):
            t = f.get_slice(key)
            rest_bytes += math.prod(t.get_shape()) * torch.empty((), dtype=_DTYPES[t.get_dtype()]).element_size()
    quantized_params = sum(math.prod(layer["shape"]) for layer in layers)
    return {
        "file_bytes": os.path.getsize(path),
        "header_bytes": 8 + header_len,
        "code_bytes": code_bytes,
        "n1_bytes": n1_bytes,
        "rest_bytes": rest_bytes,
        "expected_file_bytes": 8 + header_len + code_bytes + n1_bytes + rest_bytes,
        "quantized_params": quantized_params,
        "bits": bits,
    }


_DTYPES = {"F32": torch.float32, "F16": torch.float16, "BF16": torch.bfloat16, "F64": torch.float64,
           "I64": torch.int64, "I32": torch.int32, "I16": torch.int16, "I8": torch.int8, "U8": torch.uint8,
           "BOOL": torch.bool}


def measure_sizes(out_dir, model: PoseNet | None = None) -> list[dict[str, Any]]:
    """Write fp32 safetensors + 4-bit and 2-bit packed files of ``model`` (default PoseNet) and
    return rows {what, bytes, theoretical_bytes, ratio}. Weights are rounded directly (no
    retraining): the size does not depend on the values."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    model = model if model is not None else PoseNet()
    params = sum(p.numel() for p in model.parameters())
    fp32 = out_dir / "posenet_fp32.safetensors"
    save_file({k: v.contiguous() for k, v in model.state_dict().items()}, str(fp32))
    rows = [{"what": "fp32 safetensors", "bits": 32, "bytes": fp32.stat().st_size, "theoretical_bytes": params * 4}]
    for bits in (4, 2):
        inq = INQ(model, bits, [1.0], mask_gradients=False)
        path = out_dir / f"posenet_inq{bits}.safetensors"
        info = pack_model(model, bits, path, n1=inq, state_dict=inq.fake_quantized_state())
        rows.append({"what": f"INQ {bits}-bit packed", "bits": bits, "bytes": info["file_bytes"],
                     "theoretical_bytes": params * bits // 8, "detail": info})
    for r in rows:
        r["ratio"] = r["bytes"] / r["theoretical_bytes"]
    return rows


if __name__ == "__main__":  # python -m h2a_dataset.packing OUT_DIR  -> markdown table of sizes
    import sys
    import tempfile

    target = sys.argv[1] if len(sys.argv) > 1 else tempfile.mkdtemp(prefix="h2a_sizes_")
    m = PoseNet()
    print(f"params: {m.parameter_breakdown()}")
    print("| file | bytes | theoretical (params·b/8) | ratio |")
    print("|---|---:|---:|---:|")
    for r in measure_sizes(target, m):
        print(f"| {r['what']} | {r['bytes']:,} | {r['theoretical_bytes']:,} | {r['ratio']:.4f} |")
        if "detail" in r:
            print(f"  {r['detail']}", file=sys.stderr)
