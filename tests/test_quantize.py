"""h2a quantize: INQ retraining of a tiny trained checkpoint on the tiny rendered dataset."""
import json
import math

import pytest
import torch

from h2a_dataset.checkpoint import CheckpointError, read_sidecar, save_checkpoint
from h2a_dataset.data import load_dataset
from h2a_dataset.inq import is_on_levels, level_set, quantizable_layers
from h2a_dataset.model import PoseNet
from h2a_dataset.packing import describe_packed, load_packed_model, packed_nbytes, read_packed
from h2a_dataset.quantize import QuantizeConfig, quantize, quantize_main
from h2a_dataset.train import FrameDataset, TrainConfig, train

FAST = dict(batch_size=4, augment=False, progress=False, plots=False, max_steps_per_epoch=2, epochs_per_step=1,
            seed=0, device="cpu")
SHORT = (0.5, 1.0)  # a two-step schedule keeps the CLI tests fast


@pytest.fixture(scope="module")
def dsd(tiny_dataset):
    return load_dataset(tiny_dataset, "conic")


@pytest.fixture(scope="module")
def ckpt(tiny_dataset, dsd, tmp_path_factory):
    out = tmp_path_factory.mktemp("fp32")
    train(TrainConfig(data=str(tiny_dataset), config="conic", epochs=1, out=str(out), input_size=32, base_width=4,
                      batch_size=4, augment=False, progress=False, max_steps_per_epoch=3), dataset_dict=dsd)
    return out / "last"


@pytest.fixture(scope="module", params=[4, 2])
def result(request, tiny_dataset, dsd, ckpt, tmp_path_factory):
    bits = request.param
    out = tmp_path_factory.mktemp(f"q{bits}")
    res = quantize(QuantizeConfig(checkpoint=str(ckpt), data=str(tiny_dataset), bits=bits, out=str(out), **FAST),
                   dataset_dict=dsd, log=lambda s: None)
    return bits, out, res


def test_every_quantized_weight_is_on_its_level_set(result):
    bits, out, res = result
    inq, model = res["inq"], res["model"]
    assert inq.fully_quantized() and inq.stage == len(inq.portions) == (6 if bits == 4 else 10)
    layers = quantizable_layers(model)
    assert len(layers) == len(inq.layers) > 10
    for name, w in layers:
        n1 = inq.n1[name]
        assert is_on_levels(w, n1, bits), name
        levels = level_set(n1, bits)
        assert len(levels) == 2 ** (bits - 1) + 1
        assert bool(torch.isin(w.detach(), levels).all()), name
    inq.check_frozen()
    # the retraining really happened between the partition steps
    assert [h["step"] for h in res["history"]] == list(range(1, len(inq.portions)))
    side = read_sidecar(out / "last")
    assert side["extra"]["inq"]["stage"] == len(inq.portions) and side["extra"]["inq"]["bits"] == bits


def test_packed_file_reloads_to_identical_outputs_and_its_size_is_the_format_size(result, dsd):
    bits, out, res = result
    path = out / f"model-{bits}bit.h2aq"
    assert res["identical"] and res["packed"] == str(path)
    packed = load_packed_model(path)
    fq = res["model"]
    fds = FrameDataset(dsd["test"], fq.input_size)
    x = torch.stack([fds[i][0] for i in range(min(6, len(fds)))])
    with torch.no_grad():
        assert torch.equal(packed(x), fq(x))
    state, config, b = read_packed(path)
    assert b == bits and config == fq.config()
    for name, w in quantizable_layers(fq):
        assert torch.equal(state[name], w.detach())
    info = describe_packed(path)
    assert info["file_bytes"] == path.stat().st_size == info["expected_file_bytes"] == res["sizes"]["packed_bytes"]
    assert info["code_bytes"] == sum(packed_nbytes(w.numel(), bits) for _, w in quantizable_layers(fq))
    params = sum(p.numel() for p in fq.parameters())
    assert res["sizes"]["theoretical_bytes"] == params * bits / 8
    assert res["sizes"]["fp32_bytes"] > res["sizes"]["packed_bytes"]
    t = res["test"]
    assert t["n"] == len(fds) and math.isfinite(t["test_loss_mean"]) and math.isfinite(t["rmse_theta_in_deg"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["identical"] and summary["bits"] == bits


def test_resume_continues_from_the_last_completed_step(tiny_dataset, dsd, ckpt, tmp_path):
    cfg = QuantizeConfig(checkpoint=str(ckpt), data=str(tiny_dataset), bits=4, schedule="inq-4bit",
                         out=str(tmp_path / "a"), **FAST)

    class Stop(Exception):
        pass

    def stop_after_two(msg):
        if "step 2/" in msg:
            raise Stop

    with pytest.raises(Stop):
        quantize(cfg, dataset_dict=dsd, log=stop_after_two)
    side = read_sidecar(tmp_path / "a" / "last")
    assert side["extra"]["inq"]["stage"] == 2 and side["epoch"] == 2
    assert not (tmp_path / "a" / "step-03.json").exists()
    logs = []
    resumed = quantize(cfg, dataset_dict=dsd, log=logs.append, resume=True)
    assert any("resumed" in s and "step 2/6" in s for s in logs), logs
    assert not any("step 1/6" in s or "step 2/6 portion" in s for s in logs)
    assert [h["epoch"] for h in resumed["history"]] == [1, 2, 3, 4, 5]
    straight = quantize(cfg, dataset_dict=dsd, log=lambda s: None, out=str(tmp_path / "b"))
    for (name, w1), (_, w2) in zip(quantizable_layers(resumed["model"]), quantizable_layers(straight["model"])):
        assert torch.equal(w1, w2), name  # the resumed run is the uninterrupted run


def test_cli_runs_and_prints_sizes(tiny_dataset, ckpt, tmp_path, capsys, monkeypatch):
    import h2a_dataset.quantize as q

    monkeypatch.setitem(q.DEFAULT_SCHEDULES, 2, SHORT)
    rc = quantize_main(["--checkpoint", str(ckpt), "--bits", "2", "--data", str(tiny_dataset), "--out",
                        str(tmp_path), "--no-progress", "--no-plots", "--no-augment", "--max-steps-per-epoch", "1",
                        "--batch-size", "4", "--device", "cpu"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "32-bit safetensors" in out and "2-bit packed" in out and "theoretical params·2/8" in out
    assert "ratio packed/theoretical" in out
    assert (tmp_path / "model-2bit.h2aq").is_file()


@pytest.mark.parametrize("bits", ["8", "1", "four"])
def test_cli_rejects_unsupported_bits(bits, ckpt, tmp_path, capsys):
    rc = quantize_main(["--checkpoint", str(ckpt), "--bits", bits, "--data", str(tmp_path), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "--bits must be one of 2, 3, 4, 5" in err and repr(bits) in err


def test_cli_rejects_unknown_schedule(ckpt, tmp_path, capsys):
    rc = quantize_main(["--checkpoint", str(ckpt), "--bits", "4", "--schedule", "fast", "--data", str(tmp_path)])
    assert rc == 2 and "unknown schedule 'fast'" in capsys.readouterr().err


def test_cli_rejects_a_foreign_checkpoint(tiny_dataset, ckpt, tmp_path, capsys):
    side = read_sidecar(ckpt)  # a checkpoint whose sidecar names another model
    side["model"]["name"] = "OtherNet"
    (tmp_path / "foreign.safetensors").write_bytes((ckpt.parent / "last.safetensors").read_bytes())
    (tmp_path / "foreign.json").write_text(json.dumps(side))
    rc = quantize_main(["--checkpoint", str(tmp_path / "foreign"), "--bits", "4", "--data", str(tiny_dataset),
                        "--out", str(tmp_path / "q")])
    err = capsys.readouterr().err
    assert rc == 2 and "cannot use checkpoint" in err and "OtherNet" in err
    rc = quantize_main(["--checkpoint", str(tmp_path / "missing"), "--bits", "4", "--data", str(tiny_dataset)])
    assert rc == 2 and "sidecar not found" in capsys.readouterr().err


def test_resume_with_a_checkpoint_of_another_architecture_is_refused(tiny_dataset, ckpt, tmp_path, capsys,
                                                                     monkeypatch):
    import h2a_dataset.quantize as q

    monkeypatch.setitem(q.DEFAULT_SCHEDULES, 4, SHORT)
    common = ["--bits", "4", "--data", str(tiny_dataset), "--out", str(tmp_path / "run"), "--no-progress",
              "--no-plots", "--no-augment", "--max-steps-per-epoch", "1", "--batch-size", "4", "--device", "cpu"]
    assert quantize_main(["--checkpoint", str(ckpt), *common]) == 0
    other = PoseNet((32, 32), base_width=8, seed=1)
    save_checkpoint(tmp_path / "wide", other, epoch=1)
    capsys.readouterr()
    rc = quantize_main(["--checkpoint", str(tmp_path / "wide"), *common, "--resume"])
    err = capsys.readouterr().err
    assert rc == 2 and "another architecture" in err and "base_width" in err
