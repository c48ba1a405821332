"""A public release withholds the benchmark split's answers and still loads everywhere."""
import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

pytest.importorskip("bpy", reason="the render extra (bpy==5.0.1) is not installed")

from generator.release import release  # noqa: E402
from h2a_dataset import scoring  # noqa: E402
from h2a_dataset.validate import validate_dataset  # noqa: E402


@pytest.fixture(scope="module")
def public(tiny_dataset, tmp_path_factory):
    base = tmp_path_factory.mktemp("release")
    res = release(tiny_dataset, base / "public", base / "private" / "labels.parquet")
    return res


def test_public_release_validates_and_loads(public, tiny_dataset):
    import datasets

    out = public["out"]
    assert validate_dataset(out) == []
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["labels_withheld"] == ["test"]
    assert "labels of the test split(s) are withheld" in (out / "README.md").read_text()
    for config in ("all", "conic", "flatspin_a", "flatspin_b"):
        ds = datasets.load_dataset(str(out), config)
        test = ds["test"]
        assert all(q is None or np.all(np.isnan(q)) for q in test["q_cam_from_body"])
        assert all(v is None for v in test["theta_in_deg"]) and all(m is None for m in test["mask"])
        assert test[0]["image"] is not None  # the images stay
        assert not np.any(np.isnan(np.asarray(ds["train"]["q_cam_from_body"], dtype=float)))


def test_labels_file_scores_the_truth_at_zero(public, tiny_dataset):
    labels = scoring.load_labels(public["labels"])
    assert len(labels) == public["frames_withheld"]
    sub = labels[["frame_id"]].copy()
    q = np.stack(labels["q_cam_from_body"])
    sub["qw"], sub["qx"], sub["qy"], sub["qz"] = q.T
    r = scoring.score(sub, labels)
    assert r["overall"]["axis_error_deg_mean"] == 0.0


def test_validate_catches_a_leak(public, tmp_path):
    import shutil

    leak = tmp_path / "leak"
    shutil.copytree(public["out"], leak)
    manifest = json.loads((leak / "manifest.json").read_text())
    rec = next(r for r in manifest["shards"] if r["split"] == "test")
    t = pq.read_table(leak / rec["path"])
    i = t.schema.get_field_index("theta_in_deg")
    t = t.set_column(i, t.schema.field(i), pa.array(np.ones(t.num_rows)))
    pq.write_table(t, leak / rec["path"])
    problems = validate_dataset(leak)
    assert any("theta_in_deg should be withheld" in p for p in problems), problems


def test_release_refuses_a_second_release_and_a_busy_folder(public, tiny_dataset, tmp_path):
    with pytest.raises(ValueError, match="already a public release"):
        release(public["out"], tmp_path / "again", tmp_path / "l.parquet")
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "x").write_text("x")
    with pytest.raises(ValueError, match="not empty"):
        release(tiny_dataset, busy, tmp_path / "l.parquet")
