"""Training / evaluation loop on the tiny real rendered dataset (32x32, narrow network)."""
import json

import numpy as np
import pytest
import torch

from h2a_dataset.checkpoint import CheckpointError, load_checkpoint, read_sidecar
from h2a_dataset.data import load_dataset
from h2a_dataset.loss import pose_loss
from h2a_dataset.model import PoseNet
from h2a_dataset.train import (FrameDataset, TrainConfig, angle_rmse_deg, evaluate, evaluate_main, table3_metrics,
                               train, train_main, write_evaluation)

SMALL = dict(input_size=32, base_width=8, batch_size=4, augment=False, progress=False, lr=1e-3, seed=0,
             max_steps_per_epoch=3)


@pytest.fixture(scope="module")
def dsd(tiny_dataset):
    return load_dataset(tiny_dataset, "all")


@pytest.fixture(scope="module")
def run(tiny_dataset, dsd, tmp_path_factory):
    """1 epoch, then resumed to 2: the run directory."""
    out = tmp_path_factory.mktemp("run")
    r1 = train(TrainConfig(data=str(tiny_dataset), epochs=1, out=str(out), **SMALL), dataset_dict=dsd)
    assert r1["epoch"] == 1
    r2 = train(TrainConfig(data=str(tiny_dataset), epochs=2, out=str(out), resume=True, **SMALL), dataset_dict=dsd)
    return out, r2


def test_training_steps_reduce_the_loss_on_a_fixed_batch(dsd):
    fds = FrameDataset(dsd["train"], (32, 32))
    x = torch.stack([fds[i][0] for i in range(8)])
    y = fds.targets[:8]
    assert x.shape == (8, 3, 32, 32) and 0.0 <= float(x.min()) and float(x.max()) <= 1.0
    model = PoseNet((32, 32), base_width=8, seed=0)
    opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    model.train()
    with torch.no_grad():
        before = float(pose_loss(model(x), y))
    for _ in range(15):
        loss = pose_loss(model(x), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        after = float(pose_loss(model(x), y))
    assert after < 0.5 * before, (before, after)


def test_resume_continues_the_epoch_count(run):
    out, res = run
    side = read_sidecar(out / "last")
    assert side["epoch"] == 2
    assert [h["epoch"] for h in side["extra"]["history"]] == [1, 2]
    assert (out / "epoch-001.json").is_file() and (out / "epoch-002.json").is_file()
    assert read_sidecar(out / "epoch-001")["epoch"] == 1
    m = side["metrics"]
    assert np.isfinite(m["train_loss"]) and m["images_per_s"] > 0
    assert "val_rmse_theta_in_deg" in m and 0 <= m["val_rmse_theta_in_deg"] <= 90
    # the resumed epoch uses the schedule of the 2-epoch run: its last epoch has alpha 10, gamma 1
    assert m["epoch"] == 2 and m["alpha"] == 10.0 and m["gamma"] == 1.0


def test_checkpoint_roundtrip_gives_identical_outputs(run, dsd):
    out, res = run
    model = res["model"].cpu().eval()
    x = torch.stack([FrameDataset(dsd["test"], (32, 32))[i][0] for i in range(4)])
    loaded = load_checkpoint(out / "last").model.eval()
    with torch.no_grad():
        assert torch.equal(model(x), loaded(x))


def test_rmse_is_zero_for_ground_truth_and_wraps():
    y = np.array([[89.0, -10.0, 5.0, 170.0, -179.0, 1, -1, 1], [-45.0, 30.0, -5.0, 0.0, 3.0, -1, 1, 1]])
    m = table3_metrics(y, y)
    assert all(m[f"rmse_{c}"] == 0.0 for c in ("theta_in_deg", "theta_out_deg", "pitch_deg", "roll_deg", "yaw_deg"))
    assert m["quadrant_accuracy"] == 1.0
    assert angle_rmse_deg([89.0], [-89.0]) == pytest.approx(2.0)  # image lines: period 180


def test_evaluate_writes_outputs_and_ground_truth_scores_zero(run, dsd, tmp_path):
    out, _ = run
    rep = evaluate(out / "last", None, "all", "test", tmp_path / "ev", dataset_dict=dsd, plots=True)
    ev = tmp_path / "ev"
    for f in ("predictions.csv", "table3.json", "table3.md"):
        assert (ev / f).is_file()
    header = (ev / "predictions.csv").read_text().splitlines()[0].split(",")
    for c in ("frame_id", "theta_in_deg", "quadrant_y", "axis_x", "axis_z"):
        assert c in header
    assert {r["config"] for r in rep["rows"]} == set(dsd["test"]["tumble"])
    assert any(r["paper_rmse_deg"] == 16.22 for r in rep["rows"])
    assert rep["figures"] and all((ev / f).is_file() for f in rep["figures"])
    # ground truth as predictions -> zero error in the same table code path
    from h2a_dataset.train import labels_array
    test = dsd["test"]
    y = labels_array(test)
    gt = write_evaluation(tmp_path / "gt", list(test["frame_id"]), list(test["tumble"]), list(test["time_s"]),
                          y, y, {}, plots=False)
    assert all(r["rmse_deg"] == 0.0 for r in gt["rows"])


def test_corrupt_or_foreign_checkpoint_is_a_clear_error(tmp_path, tiny_dataset, capsys):
    bad = tmp_path / "bad"
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="corrupt JSON sidecar"):
        evaluate(bad, tiny_dataset)
    assert evaluate_main(["--checkpoint", str(bad), "--data", str(tiny_dataset)]) == 2
    assert "cannot use checkpoint" in capsys.readouterr().err
    (tmp_path / "foreign.json").write_text(json.dumps({"format": "something-else"}))
    assert evaluate_main(["--checkpoint", str(tmp_path / "foreign"), "--data", str(tiny_dataset)]) == 2
    assert "not an h2a-checkpoint sidecar" in capsys.readouterr().err


def test_train_cli_parses_and_rejects_bad_values(tmp_path, tiny_dataset):
    assert train_main(["--data", str(tiny_dataset), "--epochs", "0", "--out", str(tmp_path), "--no-progress"]) == 2


def test_best_checkpoint_follows_the_validation_score(tiny_dataset, tmp_path):
    import json

    from h2a_dataset.train import TrainConfig, _val_score, train

    res = train(TrainConfig(data=str(tiny_dataset), config="all", epochs=3, batch_size=8, input_size=32,
                            base_width=8, out=str(tmp_path / "run"), progress=False, augment=False),
                log=lambda s: None)
    hist = res["history"]
    best_epoch = min(range(len(hist)), key=lambda i: (_val_score(hist[i]), -i)) + 1
    side = json.loads((tmp_path / "run" / "best.json").read_text())
    assert side["epoch"] == best_epoch
