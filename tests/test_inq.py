"""INQ levels, partition, frozen weights under retraining, and the bit-packed file."""
from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from torch import nn

from h2a_dataset.inq import (
    INQ, SCHEDULES, FrozenWeightError, compute_n1, level_set, n2_from_n1, neglog_schedule,
    quantizable_layers, quantize_tensor, resolve_schedule,
)
from h2a_dataset.model import PoseNet
from h2a_dataset.packing import (
    PackingError, decode_codes, encode_codes, load_packed, load_packed_model,
    pack_bits, pack_model, unpack_bits,
)

TINY = dict(input_size=(64, 64), base_width=8, bottleneck_channels=8, hidden=32)


def tiny(seed=0):
    return PoseNet(**TINY, seed=seed)


def batch(n=4, seed=1):
    return torch.randn(n, 3, 64, 64, generator=torch.Generator().manual_seed(seed))


# ------------------------------------------------------------------ levels
def test_n1_boundaries():
    assert compute_n1(torch.tensor([0.75])) == 0  # 4·0.75/3 = 1
    assert compute_n1(torch.tensor([0.7499])) == -1
    assert compute_n1(torch.tensor([1.4999, -0.1])) == 0
    assert compute_n1(torch.tensor([-1.5])) == 1
    assert compute_n1(torch.tensor([0.02])) == math.floor(math.log2(4 * 0.02 / 3))
    with pytest.raises(ValueError, match="all weights"):
        compute_n1(torch.zeros(3))


def test_ternary_levels_b2():
    n1 = compute_n1(torch.tensor([0.9]))
    assert n1 == 0 and n2_from_n1(n1, 2) == 0
    assert level_set(n1, 2).tolist() == [-1.0, 0.0, 1.0]
    w = torch.tensor([0.9, -0.7, 0.5, 0.4999, -0.3, 0.0, 1.2, -3.0])
    assert quantize_tensor(w, n1, 2).tolist() == [1.0, -1.0, 1.0, 0.0, 0.0, 0.0, 1.0, -1.0]


def test_nine_levels_b4():
    n1 = 0
    assert n2_from_n1(n1, 4) == -3
    lv = level_set(n1, 4).tolist()
    assert lv == [-1, -0.5, -0.25, -0.125, 0, 0.125, 0.25, 0.5, 1] and len(lv) == 9
    w = torch.tensor([0.0624, 0.0625, 0.18749, 0.1875, 0.3, -0.74, -0.75, 1.49, 7.0, -7.0])
    assert quantize_tensor(w, n1, 4).tolist() == [0.0, 0.125, 0.125, 0.25, 0.25, -0.5, -1.0, 1.0, 1.0, -1.0]
    assert len(level_set(-2, 5)) == 17 and len(level_set(-2, 3)) == 5


def test_clamp_not_zero_for_grown_weights():
    lin = nn.Linear(4, 1, bias=False)
    with torch.no_grad():
        lin.weight.copy_(torch.tensor([[0.9, 0.3, -0.2, 0.05]]))
    inq = INQ(lin, 4, [0.5, 1.0])
    assert inq.n1 == {"weight": 0}
    with torch.no_grad():
        lin.weight.copy_(torch.tensor([[0.9, 0.3, -5.0, 2.0]]))  # grew far past 1.5·2^n1 during retraining
    inq.step()
    inq.step()
    assert lin.weight.tolist() == [[1.0, 0.25, -1.0, 1.0]]
    assert inq.n1 == {"weight": 0}  # n1 fixed at construction


def test_bad_bits_raise():
    for bits in (1, 6, 8, "4", 4.0, True):
        with pytest.raises(ValueError, match="bits must be one of"):
            INQ(nn.Linear(2, 2), bits)
    with pytest.raises(ValueError, match="bits must be one of"):
        level_set(0, 32)
    with pytest.raises(ValueError, match="unknown schedule"):
        INQ(nn.Linear(2, 2), 4, "inq-7bit")
    with pytest.raises(ValueError, match="non-decreasing"):
        INQ(nn.Linear(2, 2), 4, [0.5, 0.3, 1.0])


def test_all_conv_and_linear_quantized_bn_bias_not():
    m = tiny()
    names = [n for n, _ in quantizable_layers(m)]
    assert names[0] == "conv1.weight" and names[-1] == "head.6.weight"
    assert "head.0.weight" in names and "layer2.0.downsample.0.weight" in names
    assert len(names) == 1 + 16 + 3 + 1 + 2  # stem, 8 blocks x 2, 3 downsample, bottleneck, 2 FC
    assert not any("bn" in n or n.endswith("bias") for n in names)
    inq = INQ(m, 2, [1.0])
    before = {k: v.clone() for k, v in m.state_dict().items()}
    inq.step()
    after = m.state_dict()
    for k in before:
        if k in names:
            assert set(after[k].unique().tolist()) <= {-(2.0 ** inq.n1[k]), 0.0, 2.0 ** inq.n1[k]}
        else:
            assert torch.equal(before[k], after[k]), k


# ------------------------------------------------------------------ partition
def test_partition_picks_largest_magnitudes_and_exact_portions():
    m = tiny()
    orig = {n: p.detach().clone() for n, p in quantizable_layers(m)}
    inq = INQ(m, 4, "inq-4bit")
    assert inq.step() == 0.3
    masks1 = inq.frozen_masks()
    for name, w in orig.items():
        f = masks1[name]
        assert int(f.sum()) == round(0.3 * f.numel())
        a = w.abs()
        assert a[f].min() >= a[~f].max(), name
    inq.step()
    masks2 = inq.frozen_masks()
    for name, f in masks2.items():
        assert int(f.sum()) == round(0.5 * f.numel())
        assert bool((masks1[name] <= f).all())  # never unfreezes
    while inq.steps_remaining:
        inq.step()
    assert inq.fully_quantized() and inq.frozen_fraction() == 1.0
    with pytest.raises(RuntimeError, match="exhausted"):
        inq.step()


def test_random_strategy_is_seeded():
    a, b = tiny(), tiny()
    ia, ib = INQ(a, 4, [0.4, 1.0], strategy="random", seed=7), INQ(b, 4, [0.4, 1.0], strategy="random", seed=7)
    ia.step(), ib.step()
    ma, mb = ia.frozen_masks(), ib.frozen_masks()
    assert all(torch.equal(ma[k], mb[k]) for k in ma)
    assert int(ma["head.4.weight"].sum()) == round(0.4 * ma["head.4.weight"].numel())


def test_schedules():
    assert SCHEDULES["inq-4bit"] == (0.3, 0.5, 0.8, 0.9, 0.95, 1.0)
    assert SCHEDULES["inq-2bit"] == (0.2, 0.4, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95, 0.975, 1.0)
    assert SCHEDULES["inq-5bit"] == (0.5, 0.75, 0.875, 1.0)
    p = resolve_schedule("paper-neglog")
    assert len(p) == 750 and p[-1] == 1.0
    assert p[99] == pytest.approx(0.4, abs=1e-9)  # after epoch 100
    assert all(b > a for a, b in zip(p, p[1:]))
    assert p[0] > 100 / 750 / 100 and p[374] > 0.5  # concave: ahead of a linear ramp
    coarse = neglog_schedule(750, 100, 0.4, step_every=50)
    assert len(coarse) == 15 and coarse[1] == pytest.approx(0.4)


# ------------------------------------------------------------------ frozen weights under retraining
def _train(m, opt, steps=3):
    x = batch(4)
    y = torch.randn(4, 8, generator=torch.Generator().manual_seed(3))
    for _ in range(steps):
        opt.zero_grad()
        (m(x) - y).square().mean().backward()
        opt.step()


OPTIMIZERS = {
    "sgd-momentum-wd": lambda p: torch.optim.SGD(p, lr=0.05, momentum=0.9, weight_decay=0.05),
    "adam-l2": lambda p: torch.optim.Adam(p, lr=1e-2, weight_decay=0.05),
    "adamw": lambda p: torch.optim.AdamW(p, lr=1e-2, weight_decay=0.1),
}


@pytest.mark.parametrize("opt_name", sorted(OPTIMIZERS))
def test_frozen_weights_stay_on_levels_through_retraining(opt_name):
    m = tiny()
    opt = OPTIMIZERS[opt_name](m.parameters())
    _train(m, opt, 1)  # the optimizer already holds momentum/moments when INQ starts
    inq = INQ(m, 4, "inq-4bit", optimizer=opt)
    inq.step()
    frozen_vals = {n: p.detach().clone() for n, p in quantizable_layers(m)}
    _train(m, opt, 3)
    assert inq.check_frozen() == sum(int(f.sum()) for f in inq.frozen_masks().values())
    masks = inq.frozen_masks()
    for name, p in quantizable_layers(m):
        f = masks[name]
        assert torch.equal(p.detach()[f], frozen_vals[name][f])
        assert not torch.equal(p.detach()[~f], frozen_vals[name][~f]), f"{name}: free weights did not train"
        for v in opt.state[p].values():
            if isinstance(v, torch.Tensor) and v.shape == p.shape:
                assert not v[f].any(), f"{name}: optimizer state not cleared at frozen entries"
    inq.step()
    _train(m, opt, 2)
    inq.check_frozen()


def test_check_frozen_detects_drift_without_hooks():
    m = tiny()
    opt = torch.optim.SGD(m.parameters(), lr=0.05, momentum=0.9, weight_decay=0.05)
    inq = INQ(m, 4, "inq-4bit", optimizer=opt)
    inq.step()
    inq.detach()
    _train(m, opt, 2)
    with pytest.raises(FrozenWeightError, match="left their level"):
        inq.check_frozen()


def test_inq_state_roundtrip():
    m = tiny()
    inq = INQ(m, 2, "inq-2bit")
    inq.step(), inq.step()
    meta, tensors = inq.state_dict()
    json.dumps(meta)
    m2 = tiny(seed=1)
    m2.load_state_dict(m.state_dict())
    inq2 = INQ(m2, 2, "inq-2bit")
    inq2.load_state_dict(meta, tensors)
    assert inq2.stage == 2 and inq2.n1 == inq.n1 and inq2.check_frozen() == inq.check_frozen()


# ------------------------------------------------------------------ packing
def test_bit_layout_low_bits_first():
    assert pack_bits(np.array([1, 2, 3, 0]), 2).tolist() == [1 | 2 << 2 | 3 << 4]
    assert pack_bits(np.array([1, 8, 5]), 4).tolist() == [0x81, 0x05]
    g = torch.Generator().manual_seed(0)
    for bits in (2, 3, 4, 5):
        codes = torch.randint(0, 2 ** (bits - 1) + 1, (1001,), generator=g).numpy().astype(np.uint8)
        packed = pack_bits(codes, bits)
        assert packed.dtype == np.uint8 and packed.size == math.ceil(1001 * bits / 8)
        assert np.array_equal(unpack_bits(packed, bits, 1001), codes)


def test_codes_cover_level_set():
    for bits in (2, 3, 4, 5):
        lv = level_set(-3, bits)
        codes = encode_codes(lv, -3, bits)
        assert sorted(codes.tolist()) == list(range(2 ** (bits - 1) + 1))
        assert torch.equal(decode_codes(codes, -3, bits, lv.shape), lv)
    assert encode_codes(torch.tensor([0.0, 1.0, -1.0]), 0, 2).tolist() == [0, 1, 2]
    with pytest.raises(PackingError, match="not on the 4-bit levels"):
        encode_codes(torch.tensor([0.3]), 0, 4)
    with pytest.raises(PackingError, match="invalid 2-bit code"):
        decode_codes(np.array([3], np.uint8), 0, 2, (1,))


@pytest.mark.parametrize("bits", [2, 3, 4, 5])
def test_pack_unpack_lossless_and_size(tmp_path, bits):
    m = tiny()
    inq = INQ(m, bits, [0.6, 1.0])
    inq.step()
    fq = inq.fake_quantized_state()  # 60 % frozen, the rest rounded now
    path = tmp_path / f"m{bits}.safetensors"
    info = pack_model(m, bits, path, n1=inq, state_dict=fq)
    state = load_packed(path)
    assert set(state) == set(fq)
    assert all(torch.equal(state[k], fq[k]) and state[k].dtype == fq[k].dtype for k in fq)
    # size the format says: 8-byte length + JSON header + codes + one int8 n1 per layer + raw rest
    qnames = {n for n, _ in quantizable_layers(m)}
    codes = sum(math.ceil(fq[n].numel() * bits / 8) for n in qnames)
    rest = sum(v.numel() * v.element_size() for k, v in fq.items() if k not in qnames)
    with open(path, "rb") as fh:
        header = int.from_bytes(fh.read(8), "little")
    assert path.stat().st_size == 8 + header + codes + len(qnames) + rest
    assert info["file_bytes"] == info["expected_file_bytes"] == path.stat().st_size
    assert info["code_bytes"] == codes and info["rest_bytes"] == rest


def test_rebuilt_model_matches_fake_quantized(tmp_path):
    m = tiny()
    _train(m, torch.optim.SGD(m.parameters(), lr=0.01), 1)  # non-trivial BN running stats
    inq = INQ(m, 4, "inq-4bit")
    while inq.steps_remaining:
        inq.step()
    pack_model(m, 4, tmp_path / "p.safetensors", n1=inq)
    rebuilt = load_packed_model(tmp_path / "p.safetensors")
    x = batch(3, seed=8)
    assert torch.equal(rebuilt(x), m.eval()(x))
    # without n1 it is recomputed from the quantized weights: still lossless
    pack_model(m, 4, tmp_path / "q.safetensors")
    assert torch.equal(load_packed_model(tmp_path / "q.safetensors")(x), m(x))


def test_packing_errors(tmp_path):
    m = tiny()
    with pytest.raises(PackingError, match="not on the 4-bit levels"):
        pack_model(m, 4, tmp_path / "x.safetensors")
    with pytest.raises(ValueError, match="bits must be one of"):
        pack_model(m, 8, tmp_path / "x.safetensors", quantize=True)
    info = pack_model(m, 2, tmp_path / "ok.safetensors", quantize=True)
    assert info["bits"] == 2
    raw = (tmp_path / "ok.safetensors").read_bytes()
    (tmp_path / "trunc.safetensors").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(PackingError, match="trunc.safetensors"):
        load_packed(tmp_path / "trunc.safetensors")
    from safetensors.torch import save_file
    save_file({"a": torch.zeros(2)}, str(tmp_path / "plain.safetensors"))
    with pytest.raises(PackingError, match="not an h2a-inq-packed file"):
        load_packed(tmp_path / "plain.safetensors")


def test_default_model_packed_within_5_percent_of_theoretical(tmp_path):
    m = PoseNet()
    params = sum(p.numel() for p in m.parameters())
    for bits in (4, 2):
        info = pack_model(m, bits, tmp_path / f"d{bits}.safetensors", quantize=True)
        theoretical = params * bits / 8
        assert info["file_bytes"] == (tmp_path / f"d{bits}.safetensors").stat().st_size
        assert 1.0 <= info["file_bytes"] / theoretical < 1.05, (bits, info)
