"""Shards as the unit of work: job arrays, a local pool that survives a dead worker, Ray."""
import json

import pyarrow.parquet as pq
import pytest

pytest.importorskip("bpy", reason="the render extra (bpy==5.0.1) is not installed")

from generator.executors import FAULT_ENV  # noqa: E402
from generator.generate import generate, shard_list  # noqa: E402
from generator.plan import plan_frames  # noqa: E402
from h2a_dataset.validate import validate_dataset  # noqa: E402


def _same_as(out, ref):
    a = json.loads((out / "manifest.json").read_text())
    b = json.loads((ref / "manifest.json").read_text())
    assert a["counts"] == b["counts"]
    assert [r["path"] for r in a["shards"]] == [r["path"] for r in b["shards"]]
    for r in a["shards"]:
        ta, tb = pq.read_table(out / r["path"]), pq.read_table(ref / r["path"])
        assert ta.drop(["image", "mask"]).equals(tb.drop(["image", "mask"])), r["path"]
        assert ta.column("mask").equals(tb.column("mask")), r["path"]


def test_job_array_shards_equal_one_full_run(tiny_cfg, tiny_dataset, tmp_path):
    out = tmp_path / "array"
    n = len(shard_list(tiny_cfg, plan_frames(tiny_cfg)))
    for i in range(n):  # as `--array=0-(n-1)` would, one invocation per shard
        generate(tiny_cfg, out, shard=i, num_shards=n, progress=False)
        if i == 0:
            problems = validate_dataset(out)
            assert len(problems) == 1 and "missing" in problems[0]
            assert shard_list(tiny_cfg, plan_frames(tiny_cfg))[1].relpath in problems[0]  # named
    assert validate_dataset(out) == []
    _same_as(out, tiny_dataset)


def test_wrong_shard_arguments_are_refused(tiny_cfg, tmp_path):
    from generator.generate import GenerateError

    with pytest.raises(GenerateError, match="does not match"):
        generate(tiny_cfg, tmp_path / "x", shard=0, num_shards=999, progress=False)
    with pytest.raises(GenerateError, match="out of range"):
        generate(tiny_cfg, tmp_path / "x", shard=999, progress=False)


def test_pool_redoes_only_the_killed_workers_shards(tiny_cfg, tiny_dataset, tmp_path, monkeypatch, capsys):
    out = tmp_path / "pool"
    n = len(shard_list(tiny_cfg, plan_frames(tiny_cfg)))
    monkeypatch.setenv(FAULT_ENV, str(n // 2))
    generate(tiny_cfg, out, workers=2, progress=True)
    err = capsys.readouterr()
    assert (out / ".h2a" / f"fault-{n // 2}").exists()  # the worker really died
    text = err.out + err.err
    assert "a render worker died; retrying" in text
    retried = int(text.split("retrying ")[1].split()[0])
    assert 1 <= retried < n
    assert validate_dataset(out) == []
    _same_as(out, tiny_dataset)


def test_ray_executor_renders_and_retries(tiny_cfg, tiny_dataset, tmp_path, monkeypatch):
    ray = pytest.importorskip("ray", reason="the 'ray' extra is not installed")
    monkeypatch.setenv(FAULT_ENV, "1")  # before init: Ray workers take the driver's environment then
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        out = tmp_path / "ray"
        generate(tiny_cfg, out, executor="ray", progress=False)
        assert (out / ".h2a" / "fault-1").exists()
        assert validate_dataset(out) == []
        _same_as(out, tiny_dataset)
    finally:
        ray.shutdown()
