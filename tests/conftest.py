"""Shared fixtures: a tiny real rendered dataset, made once per test session."""
from pathlib import Path

import pytest

TINY = {
    "camera": {"width": 32, "height": 32, "pointing_jitter_deg": 2.0},
    "render": {"samples": 4, "frames_per_shard": 6},
}


def tiny_config(extra=None):
    from generator.config import load_config
    import copy
    import tomllib

    from generator.config import PRESET_DIR

    with open(PRESET_DIR / "mini.toml", "rb") as fh:
        d = tomllib.load(fh)
    for t in d["tumbles"]:
        t["num_frames"] = 10
    over = copy.deepcopy(TINY)
    for k, v in (extra or {}).items():
        over.setdefault(k, {}).update(v) if isinstance(v, dict) else over.__setitem__(k, v)
    return load_config(d, over)


@pytest.fixture(scope="session")
def tiny_cfg():
    return tiny_config()


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory, tiny_cfg) -> Path:
    pytest.importorskip("bpy", reason="the render extra (bpy==5.0.1) is not installed")
    from generator.generate import generate

    out = tmp_path_factory.mktemp("ds") / "h2a"
    generate(tiny_cfg, out, progress=False)
    return out
