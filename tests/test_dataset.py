"""The written folder: datasets.load_dataset, pyarrow, validate, resume, determinism, bad inputs."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pyarrow.parquet as pq
import pytest

pytest.importorskip("bpy", reason="the render extra (bpy==5.0.1) is not installed")

from generator.generate import GenerateError, generate, shard_list  # noqa: E402
from generator.plan import plan_frames  # noqa: E402
from h2a_dataset.validate import validate_dataset  # noqa: E402


def test_loads_with_plain_datasets_for_every_config(tiny_dataset):
    import datasets

    manifest = json.loads((tiny_dataset / "manifest.json").read_text())
    for config in ("all", "flatspin_a", "flatspin_b", "conic"):
        ds = datasets.load_dataset(str(tiny_dataset), config)
        for split in ("train", "validation", "test"):
            want = (sum(c[split] for c in manifest["counts"].values()) if config == "all"
                    else manifest["counts"][config][split])
            assert len(ds[split]) == want
    row = ds["test"][0]
    from PIL import Image

    assert isinstance(row["image"], Image.Image) and row["image"].size == (32, 32)
    assert isinstance(row["mask"], Image.Image)
    assert len(row["q_cam_from_body"]) == 4 and len(row["keypoints_2d_px"]) == 16


def test_wrapper_and_pyarrow_and_pandas(tiny_dataset, monkeypatch):
    from h2a_dataset.data import load_dataset

    ds = load_dataset(tiny_dataset, "conic")
    assert set(ds) == {"train", "validation", "test"}
    monkeypatch.chdir(tiny_dataset.parent)
    assert len(load_dataset(config="flatspin_a", split="train")) > 0  # default ./h2a
    with pytest.raises(FileNotFoundError, match="h2a generate"):
        load_dataset("no_such_folder")
    t = pq.read_table(next((tiny_dataset / "data" / "conic").glob("test-*.parquet")))
    df = t.to_pandas()
    assert df["image"].iloc[0]["bytes"][:8] == b"\x89PNG\r\n\x1a\n"
    assert t.schema.field("image").type.names == ["bytes", "path"]


def test_validate_passes_then_finds_a_corrupt_shard(tiny_dataset, tmp_path):
    assert validate_dataset(tiny_dataset) == []
    copy = tmp_path / "copy"
    shutil.copytree(tiny_dataset, copy)
    shard = sorted((copy / "data" / "conic").glob("train-*.parquet"))[0]
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    problems = validate_dataset(copy)
    assert any(str(shard.relative_to(copy)) in p and "checksum" in p for p in problems), problems


def test_same_seed_same_labels_and_pixels(tiny_cfg, tiny_dataset, tmp_path):
    # render two shards again into a new folder and compare with the session dataset
    out = tmp_path / "again"
    shards = shard_list(tiny_cfg, plan_frames(tiny_cfg))
    for i in (0, len(shards) - 1):
        generate(tiny_cfg, out, shard=i, progress=False)
        a = pq.read_table(out / shards[i].relpath)
        b = pq.read_table(tiny_dataset / shards[i].relpath)
        assert a.drop(["image", "mask"]).equals(b.drop(["image", "mask"]))
        # CPU Cycles with a fixed seed is deterministic: pixels identical (tolerance 0 here, ≤1 level stated)
        from PIL import Image
        import io

        for x, y in zip(a.column("image").to_pylist(), b.column("image").to_pylist()):
            pa_ = np.asarray(Image.open(io.BytesIO(x["bytes"])), dtype=int)
            pb_ = np.asarray(Image.open(io.BytesIO(y["bytes"])), dtype=int)
            assert np.max(np.abs(pa_ - pb_)) <= 1
    assert "missing" in validate_dataset(out)[0]  # incomplete: not finalized, shards listed


def test_interrupted_generation_resumes_to_the_same_result(tiny_cfg, tiny_dataset, tmp_path):
    from generator.config import config_to_dict

    out = tmp_path / "killed"
    cfg_path = tmp_path / "cfg.json"
    cfg_path.write_text(json.dumps(config_to_dict(tiny_cfg)))
    code = ("import json,sys; from generator.config import load_config; from generator.generate import generate;"
            f"generate(load_config(json.load(open({str(cfg_path)!r}))), __import__('pathlib').Path({str(out)!r}), progress=False)")
    proc = subprocess.Popen([sys.executable, "-c", code])
    # kill once at least one shard is complete, i.e. part-way through the run
    deadline = time.time() + 120
    state = out / ".h2a" / "shards"
    while time.time() < deadline and proc.poll() is None:
        if state.exists() and list(state.glob("*.json")):
            break
        time.sleep(0.1)
    assert proc.poll() is None, "generation finished before it could be interrupted"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "manifest.json").exists()
    generate(tiny_cfg, out, progress=False)
    assert validate_dataset(out) == []
    a = json.loads((out / "manifest.json").read_text())
    b = json.loads((tiny_dataset / "manifest.json").read_text())
    assert a["counts"] == b["counts"]
    for ra, rb in zip(a["shards"], b["shards"]):
        ta, tb = pq.read_table(out / ra["path"]), pq.read_table(tiny_dataset / rb["path"])
        assert ta.drop(["image", "mask"]).equals(tb.drop(["image", "mask"]))
    assert not list(out.rglob("*.tmp"))


def test_bad_output_folders(tiny_cfg, tmp_path):
    other = tmp_path / "other"
    other.mkdir()
    (other / "thesis.pdf").write_text("not a dataset")
    with pytest.raises(GenerateError, match="not an h2a dataset"):
        generate(tiny_cfg, other, progress=False)
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(GenerateError, match="is a file"):
        generate(tiny_cfg, f, progress=False)
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o500)
        with pytest.raises(GenerateError, match="cannot write"):
            generate(tiny_cfg, ro / "ds", progress=False)
    with pytest.raises(GenerateError, match="cannot write"):
        generate(tiny_cfg, __import__("pathlib").Path("/proc/h2a_ds"), progress=False)


def test_missing_bpy_gives_install_hint(tmp_path):
    code = ("import sys; sys.modules['bpy'] = None\n"
            "from generator.cli import main\n"
            f"sys.exit(main(['generate', '--out', {str(tmp_path / 'x')!r}]))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 2
    assert "pip install 'h2a-dataset[render]'" in r.stderr


def test_a_half_written_shard_of_a_killed_run_is_cleaned_up(tiny_cfg, tmp_path):
    # a kill during the Parquet write leaves '<shard>.<pid>.tmp'; the rerun must not leave it behind
    out = tmp_path / "stale"
    shards = shard_list(tiny_cfg, plan_frames(tiny_cfg))
    generate(tiny_cfg, out, shard=0, progress=False)
    stale = out / (shards[1].relpath + ".99999.tmp")
    stale.parent.mkdir(parents=True, exist_ok=True)
    stale.write_bytes(b"PAR1 half a shard")
    generate(tiny_cfg, out, shard=1, progress=False)
    assert not stale.exists()
    assert validate_dataset(out)[0].startswith(str(out))  # still incomplete, nothing else broken
