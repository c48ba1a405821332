"""PoseNet, Eq. (2) loss, loss schedule, angle errors and checkpoints."""
from __future__ import annotations

import inspect
import json
import math

import numpy as np
import pytest
import torch
from torch import nn

from h2a_dataset import checkpoint as ckpt_mod
from h2a_dataset.checkpoint import CheckpointError, checkpoint_paths, load_checkpoint, save_checkpoint
from h2a_dataset.loss import LossSchedule, PoseLoss, angle_error_deg, pose_loss
from h2a_dataset.model import PoseNet, denormalise, normalise_targets, paper_vector_to_array

TINY = dict(input_size=(64, 64), base_width=8, bottleneck_channels=8, hidden=32)


def tiny(seed=0, **kw):
    return PoseNet(**{**TINY, **kw}, seed=seed)


def batch(n=4, hw=(64, 64), seed=1):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, 3, *hw, generator=g)


# ------------------------------------------------------------------ model
def test_parameter_count_default_size():
    m = PoseNet()
    b = m.parameter_breakdown()
    assert 11_200_000 <= b["total"] <= 11_700_000
    assert b["backbone"] == 11_176_512  # torchvision resnet18 (11,689,512) minus its fc (513,000)
    assert b["head"] == 512 * 32 + 2 * 32 + (32 * 4 * 4) * 512 + 512 + 512 * 8 + 8
    assert b["total"] == b["backbone"] + b["head"] == sum(p.numel() for p in m.parameters())
    out = m.eval()(torch.zeros(1, 3, 128, 128))
    assert out.shape == (1, 8)


def test_topology_no_global_pooling_linear_output():
    m = PoseNet(input_size=(64, 96), base_width=8, bottleneck_channels=4, hidden=16)
    assert not any(isinstance(x, (nn.AdaptiveAvgPool2d, nn.AvgPool2d, nn.AdaptiveMaxPool2d)) for x in m.modules())
    assert sum(isinstance(x, nn.MaxPool2d) for x in m.modules()) == 1
    assert [len(s) for s in (m.layer1, m.layer2, m.layer3, m.layer4)] == [2, 2, 2, 2]
    fc1 = m.head[4]
    assert isinstance(fc1, nn.Linear) and fc1.in_features == 4 * (64 // 32) * (96 // 32)
    assert isinstance(m.head[-1], nn.Linear) and m.head[-1].out_features == 8
    y = m(batch(3, (64, 96)))
    assert y.shape == (3, 8)
    assert (y < 0).any() and (y > 0).any()  # no final activation clips the output


def test_bad_sizes_raise():
    with pytest.raises(ValueError, match="multiples of 32"):
        PoseNet(input_size=(100, 128))
    with pytest.raises(ValueError, match="expects input"):
        tiny()(torch.zeros(1, 3, 96, 64))
    with pytest.raises(ValueError, match="in_channels"):
        PoseNet(in_channels=0)


def test_init_is_seeded_and_leaves_global_rng_alone():
    before = torch.random.get_rng_state()
    a, b, c = tiny(seed=3), tiny(seed=3), tiny(seed=4)
    assert torch.equal(torch.random.get_rng_state(), before)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    assert not torch.equal(sa["conv1.weight"], sc["conv1.weight"])


def test_normalise_denormalise():
    y = np.array([[90.0, -45.0, 30.0, 180.0, -90.0, 1, -1, 1]])
    n = normalise_targets(y)
    np.testing.assert_allclose(n, [[1, -0.5, 1 / 3, 1, -0.5, 1, -1, 1]])
    np.testing.assert_allclose(denormalise(n), y)
    t = normalise_targets(torch.tensor(y, dtype=torch.float32))
    assert t.dtype == torch.float32 and torch.allclose(denormalise(t), torch.tensor(y, dtype=torch.float32))
    with pytest.raises(ValueError):
        normalise_targets(np.zeros((2, 7)))
    vec = {"theta_in_deg": np.array([10.0]), "theta_out_deg": np.array([20.0]), "pitch_deg": np.array([30.0]),
           "roll_deg": np.array([40.0]), "yaw_deg": np.array([50.0]), "quadrant": np.array([[1, -1, 1]], np.int8)}
    np.testing.assert_array_equal(paper_vector_to_array(vec), [[10, 20, 30, 40, 50, 1, -1, 1]])


# ------------------------------------------------------------------ loss
def test_eq2_hand_computed():
    target = torch.zeros(2, 8)
    pred = torch.tensor([[1.0, 2.0, 1.0, 1.0, 1.0, 0.0, 0.0, 3.0], [0.0] * 8])
    # sample 1: 2/2·(1+4) + 3/3·(1+1+1) + 6/3·9 = 5 + 3 + 18 = 26; sample 2: 0 -> batch mean 13
    assert pose_loss(pred, target, 2.0, 3.0, 6.0).item() == pytest.approx(13.0)
    assert pose_loss(pred, target, 2.0, 3.0, 6.0, reduction="none").tolist() == pytest.approx([26.0, 0.0])
    assert PoseLoss(1.0, 1.0, 1.0)(pred, target).item() == pytest.approx((2.5 + 1.0 + 3.0) / 2)
    _, terms = pose_loss(pred, target, return_terms=True)
    assert terms["image"].item() == pytest.approx(1.25) and terms["quadrant"].item() == pytest.approx(1.5)
    with pytest.raises(ValueError):
        pose_loss(pred[:, :7], target[:, :7])


def test_wrap_aware_residual():
    pred = torch.zeros(1, 8)
    target = torch.zeros(1, 8)
    pred[0, 0], target[0, 0] = 0.99, -0.99  # θ_in 89.1° vs −89.1°: the same image line, 1.8° apart
    plain = pose_loss(pred, target)
    wrapped = pose_loss(pred, target, wrap_image_angles=True)
    assert plain.item() == pytest.approx(1.98 ** 2 / 2)
    assert wrapped.item() == pytest.approx(0.02 ** 2 / 2, rel=1e-4)
    pred2, target2 = torch.zeros(1, 8), torch.zeros(1, 8)
    pred2[0, 3], target2[0, 3] = 0.99, -0.99  # roll 178.2° vs −178.2°
    pred2[0, 2], target2[0, 2] = 0.99, -0.99  # pitch never wraps
    got = pose_loss(pred2, target2, wrap_euler=True).item()
    assert got == pytest.approx((1.98 ** 2 + 0.02 ** 2) / 3, rel=1e-4)


def test_loss_schedule_endpoints():
    s = LossSchedule()
    assert s.weights(0, 25) == pytest.approx((1.0, 1.0, 10.0))
    assert s.weights(24, 25) == pytest.approx((10.0, 1.0, 1.0))
    assert s.weights(12, 25) == pytest.approx((5.5, 1.0, 5.5))
    c = LossSchedule(mode="cosine")
    assert c.weights(0, 5) == pytest.approx((1, 1, 10)) and c.weights(4, 5) == pytest.approx((10, 1, 1))
    assert c.weights(1, 5)[0] == pytest.approx(1 + 9 * (1 - math.cos(math.pi / 4)) / 2)
    with pytest.raises(ValueError):
        s.weights(25, 25)
    with pytest.raises(ValueError):
        LossSchedule(mode="step")


def test_angle_error_deg():
    assert angle_error_deg(89.0, -89.0) == pytest.approx(2.0)
    assert angle_error_deg(179.0, -179.0, period=360) == pytest.approx(2.0)
    assert angle_error_deg(89.0, -89.0, period=None) == pytest.approx(178.0)
    t = angle_error_deg(torch.tensor([10.0, -85.0]), torch.tensor([20.0, 85.0]))
    assert torch.allclose(t, torch.tensor([10.0, 10.0]))


def test_few_training_steps_reduce_loss():
    m = tiny()
    x = batch(8)
    g = torch.Generator().manual_seed(2)
    y = torch.rand(8, 8, generator=g) * 2 - 1
    opt = torch.optim.Adam(m.parameters(), lr=3e-3)
    losses = []
    for _ in range(25):
        opt.zero_grad()
        loss = pose_loss(m(x), y, 1.0, 1.0, 10.0)
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert losses[-1] < 0.3 * losses[0]


# ------------------------------------------------------------------ checkpoints
def _trained(opt_cls, **kw):
    m = tiny()
    opt = opt_cls(m.parameters(), **kw)
    x = batch(4)
    for _ in range(2):
        opt.zero_grad()
        m(x).square().mean().backward()
        opt.step()
    return m, opt


def test_checkpoint_roundtrip_identical_outputs(tmp_path):
    m, opt = _trained(torch.optim.SGD, lr=0.01, momentum=0.9, weight_decay=1e-4)
    side = save_checkpoint(tmp_path / "e002", m, epoch=2, metrics={"val_loss": 0.5}, optimizer=opt,
                           extra={"note": "x"}, extra_tensors={"mask": torch.ones(3, dtype=torch.uint8)})
    assert side == tmp_path / "e002.json"
    assert json.loads(side.read_text())["optimizer"]["class"] == "SGD"
    ck = load_checkpoint(tmp_path / "e002.safetensors")
    x = batch(2, seed=5)
    assert torch.equal(m.eval()(x), ck.model.eval()(x))
    assert ck.epoch == 2 and ck.metrics == {"val_loss": 0.5} and ck.extra == {"note": "x"}
    assert torch.equal(ck.extra_tensors["mask"], torch.ones(3, dtype=torch.uint8))
    # into an existing model + optimizer: the next step is identical too
    m2 = tiny(seed=9)
    opt2 = torch.optim.SGD(m2.parameters(), lr=0.01, momentum=0.9, weight_decay=1e-4)
    load_checkpoint(tmp_path / "e002", m2, opt2)
    m.train(), m2.train()
    for model, o in ((m, opt), (m2, opt2)):
        o.zero_grad()
        model(batch(4)).square().mean().backward()
        o.step()
    assert all(torch.equal(a, b) for a, b in zip(m.state_dict().values(), m2.state_dict().values()))


def test_checkpoint_adam_state_roundtrip(tmp_path):
    m, opt = _trained(torch.optim.Adam, lr=1e-3)
    save_checkpoint(tmp_path / "a", m, epoch=1, optimizer=opt)
    m2 = tiny(seed=5)
    opt2 = torch.optim.Adam(m2.parameters(), lr=1e-3)
    load_checkpoint(tmp_path / "a", m2, opt2)
    p, p2 = next(iter(m.parameters())), next(iter(m2.parameters()))
    assert torch.equal(opt.state[p]["exp_avg_sq"], opt2.state[p2]["exp_avg_sq"])
    assert float(opt2.state[p2]["step"]) == 2.0
    with pytest.raises(CheckpointError, match="optimizer state is for Adam"):
        load_checkpoint(tmp_path / "a", tiny(), torch.optim.SGD(tiny().parameters(), lr=0.1))


def test_corrupted_checkpoint_raises(tmp_path):
    m = tiny()
    save_checkpoint(tmp_path / "c", m, epoch=0)
    paths = checkpoint_paths(tmp_path / "c")
    raw = bytearray(paths["weights"].read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    paths["weights"].write_bytes(bytes(raw))
    with pytest.raises(CheckpointError, match=r"c\.safetensors.*corrupt.*sha256"):
        load_checkpoint(tmp_path / "c")
    paths["weights"].write_bytes(bytes(raw[:100]))
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(tmp_path / "c")
    paths["sidecar"].write_text("{not json")
    with pytest.raises(CheckpointError, match=r"c\.json.*corrupt JSON"):
        load_checkpoint(tmp_path / "c")
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "missing")


def test_foreign_checkpoint_raises(tmp_path):
    save_checkpoint(tmp_path / "f", tiny(), epoch=0)
    with pytest.raises(CheckpointError, match="another architecture.*base_width"):
        load_checkpoint(tmp_path / "f", tiny(base_width=16))
    side_path = checkpoint_paths(tmp_path / "f")["sidecar"]
    side = json.loads(side_path.read_text())
    # weights of one architecture behind a sidecar claiming another -> shape mismatch
    side["model"]["hidden"] = 64
    side_path.write_text(json.dumps(side))
    with pytest.raises(CheckpointError, match=r"f\.safetensors.*shape mismatch"):
        load_checkpoint(tmp_path / "f")
    side["model"]["name"] = "torchvision.resnet18"
    side_path.write_text(json.dumps(side))
    with pytest.raises(CheckpointError, match="checkpoint is for model 'torchvision.resnet18'"):
        load_checkpoint(tmp_path / "f")
    with pytest.raises(CheckpointError, match="needs a PoseNet"):
        save_checkpoint(tmp_path / "g", nn.Linear(2, 2))


def test_no_pickle_in_checkpoint_code():
    src = inspect.getsource(ckpt_mod)
    assert "torch.load(" not in src and "import pickle" not in src and "torch.save(" not in src
