"""Incremental Network Quantization (Zhou et al., ICLR 2017) for the pose network.

Rule (per layer l, see docs/model.md and facts-h2a-inq.md §3):

* levels P_l = {0, ±2^n2, …, ±2^n1}, n1 = floor(log2(4·max|W_l|/3)), n2 = n1 + 1 − 2^(b−2)
  (b = 2: ternary {−2^n1, 0, 2^n1}; b = 4: nine levels; b = 5: seventeen);
* nearest-level rounding (Eq. 4): |w| in [0.75·2^k, 1.5·2^k) -> 2^k, |w| < 2^(n2−1) -> 0,
  and |w| >= 1.5·2^n1 (a weight that grew during retraining) is CLAMPED to ±2^n1, not zeroed
  (as the authors' Caffe code does);
* n1 is computed ONCE, from the weights the INQ object is constructed on (the pre-trained
  full-precision model), and never recomputed;
* every conv and linear weight is quantized, first and last layer included; biases and BN
  parameters/buffers stay fp32;
* partition "pruning" (default): at each step the largest-|w| not-yet-frozen weights of every
  layer are quantized and frozen until the accumulated portion is reached; "random": a
  uniformly random subset (private generator);
* frozen weights stay exactly on their level through retraining: their gradient is zeroed by a
  tensor hook, and after every ``optimizer.step()`` a post-step hook re-imposes the quantized
  values and zeroes the optimizer's per-weight state (momentum buffer, Adam moments) at frozen
  entries — weight decay, momentum and Adam therefore cannot move them.
  :meth:`INQ.check_frozen` verifies it.

Only floating-point arithmetic that is exact for powers of two is used (frexp / ldexp), so
levels are reproduced bit for bit.
"""
from __future__ import annotations

import math
from typing import Mapping, Sequence

import torch
from torch import nn

__all__ = [
    "ALLOWED_BITS",
    "SCHEDULES",
    "FrozenWeightError",
    "check_bits",
    "compute_n1",
    "n2_from_n1",
    "level_set",
    "quantize_tensor",
    "is_on_levels",
    "quantizable_layers",
    "neglog_k",
    "neglog_portion",
    "neglog_schedule",
    "resolve_schedule",
    "INQ",
]

ALLOWED_BITS = (2, 3, 4, 5)

#: Accumulated portions of Zhou et al. (ResNet-18 settings), largest-|w| first.
SCHEDULES: dict[str, tuple[float, ...]] = {
    "inq-5bit": (0.5, 0.75, 0.875, 1.0),
    "inq-4bit": (0.3, 0.5, 0.8, 0.9, 0.95, 1.0),
    "inq-2bit": (0.2, 0.4, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95, 0.975, 1.0),
}
#: The paper's "negative pseudo-logarithmic" schedule: 40 % within the first 100 of 750 epochs.
PAPER_NEGLOG = {"num_epochs": 750, "anchor_epoch": 100, "anchor_portion": 0.4}


class FrozenWeightError(AssertionError):
    """A frozen (quantized) weight left its level."""


def check_bits(bits) -> int:
    if isinstance(bits, bool) or not isinstance(bits, int) or bits not in ALLOWED_BITS:
        raise ValueError(f"bits must be one of {ALLOWED_BITS}, got {bits!r}")
    return bits


def _nearest_exponent(a: torch.Tensor) -> torch.Tensor:
    """k with a in [0.75·2^k, 1.5·2^k) for a > 0, exactly (frexp: a = m·2^e, m in [0.5, 1))."""
    m, e = torch.frexp(a)
    return torch.where(m >= 0.75, e, e - 1)


def compute_n1(weight: torch.Tensor) -> int:
    """n1 = floor(log2(4·max|W|/3)), computed exactly. Raises on all-zero or non-finite weights."""
    s = weight.detach().abs().max()
    if not torch.isfinite(s):
        raise ValueError("cannot compute n1: weights contain inf/NaN")
    if s.item() == 0.0:
        raise ValueError("cannot compute n1: all weights of the layer are zero")
    n1 = int(_nearest_exponent(s.to(torch.float64)).item())
    if not -100 <= n1 <= 100:
        raise ValueError(f"n1 = {n1} is outside the supported range [-100, 100]")
    return n1


def n2_from_n1(n1: int, bits: int) -> int:
    """n2 = n1 + 1 − 2^(b−2): 2·(n1 − n2 + 1) = 2^(b−1) nonzero levels."""
    return int(n1) + 1 - 2 ** (check_bits(bits) - 2)


def level_set(n1: int, bits: int, dtype=torch.float32) -> torch.Tensor:
    """Sorted levels {−2^n1, …, −2^n2, 0, 2^n2, …, 2^n1} (2^(b−1) + 1 values)."""
    n2 = n2_from_n1(n1, bits)
    pos = [math.ldexp(1.0, k) for k in range(n2, int(n1) + 1)]
    return torch.tensor(sorted([-p for p in pos] + [0.0] + pos), dtype=dtype)


def quantize_tensor(w: torch.Tensor, n1: int, bits: int) -> torch.Tensor:
    """Nearest-level INQ rounding of ``w`` onto the level set of (n1, bits), clamped at ±2^n1."""
    n2 = n2_from_n1(n1, bits)
    w = w.detach()
    a = w.abs()
    k = _nearest_exponent(a).clamp(min=n2, max=int(n1))
    mag = torch.ldexp(torch.ones_like(w), k.to(torch.int32)).to(w.dtype)
    q = torch.where(w < 0, -mag, mag)
    return torch.where(a < math.ldexp(1.0, n2 - 1), torch.zeros_like(w), q)


def is_on_levels(w: torch.Tensor, n1: int, bits: int) -> bool:
    return bool(torch.equal(quantize_tensor(w, n1, bits), w.detach()))


def quantizable_layers(model: nn.Module) -> list[tuple[str, nn.Parameter]]:
    """(state-dict name, weight) of every conv and linear layer, in module order."""
    out = []
    for mname, m in model.named_modules():
        if isinstance(m, (nn.modules.conv._ConvNd, nn.Linear)) and getattr(m, "weight", None) is not None:
            out.append((f"{mname}.weight" if mname else "weight", m.weight))
    return out


# ---------------------------------------------------------------------------- schedules
def neglog_k(anchor_fraction: float = 100 / 750, anchor_portion: float = 0.4, num_epochs: int = 750) -> float:
    """k of portion(e) = log(1 + k·e) / log(1 + k·E) with portion(anchor_fraction·E) = anchor_portion."""
    if not 0 < anchor_fraction < 1:
        raise ValueError("anchor_fraction must be in (0, 1)")
    if not anchor_fraction < anchor_portion < 1:
        raise ValueError("anchor_portion must be in (anchor_fraction, 1) for a concave schedule")

    def f(u: float) -> float:  # u = k·E; f is increasing from anchor_fraction to 1
        return math.log1p(u * anchor_fraction) / math.log1p(u) - anchor_portion

    lo, hi = -30.0, 60.0  # log(u)
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if f(math.exp(mid)) < 0:
            lo = mid
        else:
            hi = mid
    return math.exp(0.5 * (lo + hi)) / num_epochs


def neglog_portion(epoch: float, k: float, num_epochs: int) -> float:
    """Accumulated portion after ``epoch`` (1-based; portion(num_epochs) = 1)."""
    if epoch >= num_epochs:
        return 1.0
    return math.log1p(k * max(epoch, 0.0)) / math.log1p(k * num_epochs)


def neglog_schedule(num_epochs: int = 750, anchor_epoch: float = 100, anchor_portion: float = 0.4,
                    step_every: int = 1) -> tuple[float, ...]:
    """The paper's schedule discretised: portion(e) at e = step_every, 2·step_every, …, num_epochs.

    With ``step_every=1`` there is one INQ step per epoch (Algorithm 1, line 7): call
    ``inq.step()`` at the start of epoch n (1-based) to quantize σ_n = portion(n).
    For num_epochs ≠ 750 pass anchor_epoch scaled as you wish (the preset uses 100/750·E).
    """
    if num_epochs < 2 or step_every < 1:
        raise ValueError("need num_epochs >= 2 and step_every >= 1")
    k = neglog_k(anchor_epoch / num_epochs, anchor_portion, num_epochs)
    epochs = list(range(step_every, num_epochs + 1, step_every))
    if epochs[-1] != num_epochs:
        epochs.append(num_epochs)
    return tuple(neglog_portion(e, k, num_epochs) for e in epochs)


def resolve_schedule(schedule: str | Sequence[float], num_epochs: int = 750, step_every: int = 1) -> tuple[float, ...]:
    """A preset name ("inq-2bit", "inq-4bit", "inq-5bit", "paper-neglog") or explicit portions."""
    if isinstance(schedule, str):
        if schedule == "paper-neglog":
            anchor = PAPER_NEGLOG["anchor_epoch"] * num_epochs / PAPER_NEGLOG["num_epochs"]
            portions = neglog_schedule(num_epochs, anchor, PAPER_NEGLOG["anchor_portion"], step_every)
        elif schedule in SCHEDULES:
            portions = SCHEDULES[schedule]
        else:
            raise ValueError(f"unknown schedule {schedule!r}; presets: {sorted(SCHEDULES) + ['paper-neglog']}")
    else:
        portions = tuple(float(p) for p in schedule)
    if not portions:
        raise ValueError("schedule is empty")
    for i, p in enumerate(portions):
        if not (0.0 < p <= 1.0) or (i and p < portions[i - 1]):
            raise ValueError(f"schedule must be non-decreasing portions in (0, 1], got {portions}")
    return tuple(portions)


# ---------------------------------------------------------------------------- INQ
class _Layer:
    __slots__ = ("name", "param", "n1", "n2", "frozen", "qvalue")

    def __init__(self, name: str, param: nn.Parameter, n1: int, n2: int):
        self.name, self.param, self.n1, self.n2 = name, param, n1, n2
        self.frozen = torch.zeros_like(param, dtype=torch.bool)
        self.qvalue = torch.zeros_like(param.detach())


class INQ:
    """Incremental quantization driver for every conv/linear weight of ``model``.

    Args:
        model: the pre-trained full-precision network (n1 is taken from it, once).
        bits: 2, 3, 4 or 5.
        schedule: preset name or accumulated portions (see :func:`resolve_schedule`).
        strategy: "pruning" (largest |w| first, default) or "random".
        optimizer: optional; attached as with :meth:`attach`.
        num_epochs, step_every: only for "paper-neglog".
        seed: generator seed for the "random" strategy.
        mask_gradients: also zero gradients at frozen entries (tensor hooks).

    Use: ``inq.step()`` to quantize the next portion (then retrain); after every
    ``optimizer.step()`` the attached hook keeps frozen weights on their levels.
    """

    def __init__(self, model: nn.Module, bits: int, schedule: str | Sequence[float] = "inq-4bit", *,
                 strategy: str = "pruning", optimizer: torch.optim.Optimizer | None = None,
                 num_epochs: int = 750, step_every: int = 1, seed: int = 0, mask_gradients: bool = True):
        self.model = model
        self.bits = check_bits(bits)
        if strategy not in ("pruning", "random"):
            raise ValueError(f"strategy must be 'pruning' or 'random', got {strategy!r}")
        self.strategy = strategy
        self.schedule_name = schedule if isinstance(schedule, str) else None
        self.portions = resolve_schedule(schedule, num_epochs, step_every)
        self.stage = 0
        self.portion = 0.0
        self._gen = torch.Generator().manual_seed(int(seed))
        self.layers: list[_Layer] = []
        for name, p in quantizable_layers(model):
            try:
                n1 = compute_n1(p)
            except ValueError as exc:
                raise ValueError(f"layer {name}: {exc}") from None
            self.layers.append(_Layer(name, p, n1, n2_from_n1(n1, self.bits)))
        if not self.layers:
            raise ValueError("model has no conv/linear weights to quantize")
        self._optimizers: list[torch.optim.Optimizer] = []
        self._handles: list = []
        self._grad_handles = []
        if mask_gradients:
            for layer in self.layers:
                self._grad_handles.append(layer.param.register_hook(self._grad_mask(layer)))
        if optimizer is not None:
            self.attach(optimizer)

    # -------------------------------------------------------------- bookkeeping
    @staticmethod
    def _grad_mask(layer: _Layer):
        def hook(grad):
            return grad.masked_fill(layer.frozen, 0.0)
        return hook

    @property
    def n1(self) -> dict[str, int]:
        return {layer.name: layer.n1 for layer in self.layers}

    @property
    def steps_remaining(self) -> int:
        return len(self.portions) - self.stage

    def frozen_masks(self) -> dict[str, torch.Tensor]:
        return {layer.name: layer.frozen.clone() for layer in self.layers}

    def frozen_fraction(self) -> float:
        n = sum(layer.frozen.numel() for layer in self.layers)
        return sum(int(layer.frozen.sum()) for layer in self.layers) / n

    def fully_quantized(self) -> bool:
        """True when every quantizable weight is frozen on its level."""
        return all(bool(layer.frozen.all()) for layer in self.layers)

    # -------------------------------------------------------------- partition
    def step(self) -> float:
        """Quantize and freeze up to the next accumulated portion of the schedule; returns it."""
        if self.stage >= len(self.portions):
            raise RuntimeError(f"INQ schedule exhausted after {len(self.portions)} steps")
        p = self.portions[self.stage]
        self.set_portion(p)
        self.stage += 1
        return p

    @torch.no_grad()
    def set_portion(self, portion: float) -> None:
        """Freeze weights (per layer) until round(portion·numel) are quantized; never unfreezes."""
        if not 0.0 <= portion <= 1.0:
            raise ValueError(f"portion must be in [0, 1], got {portion}")
        if portion < self.portion:
            raise ValueError(f"portion {portion} is below the current {self.portion}: INQ never unfreezes")
        for layer in self.layers:
            numel = layer.frozen.numel()
            target = numel if portion >= 1.0 else int(round(portion * numel))
            new = target - int(layer.frozen.sum())
            if new <= 0:
                continue
            flat_frozen = layer.frozen.view(-1)
            w = layer.param.detach().reshape(-1)
            if self.strategy == "pruning":
                mag = w.abs().to(torch.float64).masked_fill(flat_frozen, -1.0)
                idx = torch.sort(mag, descending=True, stable=True).indices[:new]
            else:
                free = (~flat_frozen).nonzero().view(-1)
                idx = free[torch.randperm(free.numel(), generator=self._gen)[:new]]
            flat_frozen[idx] = True
            layer.qvalue.view(-1)[idx] = quantize_tensor(w[idx], layer.n1, self.bits)
        self.portion = float(portion)
        self.reimpose()

    # -------------------------------------------------------------- keeping frozen weights frozen
    def attach(self, optimizer: torch.optim.Optimizer) -> None:
        """Re-impose frozen values and clear per-weight optimizer state after every optimizer.step()."""
        if any(o is optimizer for o in self._optimizers):
            return
        self._optimizers.append(optimizer)

        def post_step(opt, args, kwargs):
            self.reimpose()

        self._handles.append(optimizer.register_step_post_hook(post_step))

    def detach(self) -> None:
        """Remove all hooks (optimizer post-step and gradient masks)."""
        for h in self._handles + self._grad_handles:
            h.remove()
        self._handles, self._grad_handles, self._optimizers = [], [], []

    @torch.no_grad()
    def reimpose(self) -> None:
        """Write the quantized values back on frozen entries and zero optimizer state there."""
        for layer in self.layers:
            if not layer.frozen.any():
                continue
            layer.param.copy_(torch.where(layer.frozen, layer.qvalue, layer.param))
            for opt in self._optimizers:
                state = opt.state.get(layer.param)
                if not state:
                    continue
                for v in state.values():
                    if isinstance(v, torch.Tensor) and v.shape == layer.param.shape:
                        v.masked_fill_(layer.frozen, 0)

    def check_frozen(self) -> int:
        """Raise FrozenWeightError unless every frozen weight equals its level; returns the count."""
        count = 0
        for layer in self.layers:
            f = layer.frozen
            if not f.any():
                continue
            w = layer.param.detach()[f]
            q = layer.qvalue[f]
            if not is_on_levels(q, layer.n1, self.bits):
                raise FrozenWeightError(f"{layer.name}: stored quantized values are not on the {self.bits}-bit levels")
            if not torch.equal(w, q):
                off = int((w != q).sum())
                dev = float((w - q).abs().max())
                raise FrozenWeightError(
                    f"{layer.name}: {off} of {int(f.sum())} frozen weights left their level (max |Δ| = {dev:.3g})"
                )
            count += int(f.sum())
        return count

    # -------------------------------------------------------------- exports
    @torch.no_grad()
    def fake_quantized_state(self) -> dict[str, torch.Tensor]:
        """Copy of model.state_dict() with EVERY conv/linear weight on its levels (frozen values kept,
        the rest rounded now with the fixed n1); biases, BN parameters and buffers unchanged."""
        state = {k: v.detach().clone() for k, v in self.model.state_dict().items()}
        for layer in self.layers:
            full = quantize_tensor(layer.param, layer.n1, self.bits)
            state[layer.name] = torch.where(layer.frozen, layer.qvalue, full)
        return state

    def state_dict(self) -> tuple[dict, dict[str, torch.Tensor]]:
        """(JSON-able meta, tensors) to resume: frozen masks as uint8; values come from the weights."""
        meta = {"bits": self.bits, "strategy": self.strategy, "stage": self.stage, "portion": self.portion,
                "portions": list(self.portions), "n1": self.n1}
        tensors = {f"inq.frozen.{layer.name}": layer.frozen.to(torch.uint8) for layer in self.layers}
        return meta, tensors

    @torch.no_grad()
    def load_state_dict(self, meta: Mapping, tensors: Mapping[str, torch.Tensor]) -> None:
        """Restore masks/stage after the model weights were loaded (frozen weights must be on levels)."""
        if int(meta["bits"]) != self.bits:
            raise ValueError(f"INQ state is for {meta['bits']} bits, this INQ has {self.bits}")
        for layer in self.layers:
            key = f"inq.frozen.{layer.name}"
            if key not in tensors or tuple(tensors[key].shape) != tuple(layer.param.shape):
                raise ValueError(f"INQ state lacks a matching mask for {layer.name}")
            layer.n1 = int(meta["n1"][layer.name])
            layer.n2 = n2_from_n1(layer.n1, self.bits)
            layer.frozen.copy_(tensors[key].to(torch.bool))
            layer.qvalue = torch.where(layer.frozen, layer.param.detach(), torch.zeros_like(layer.qvalue))
            if not is_on_levels(layer.qvalue, layer.n1, self.bits):
                raise ValueError(f"{layer.name}: frozen weights in the loaded model are not on their levels")
        self.portions = tuple(float(p) for p in meta["portions"])
        self.stage = int(meta["stage"])
        self.portion = float(meta["portion"])
