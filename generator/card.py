"""The dataset card: YAML that `datasets` checks (configs, dataset_info with real counts) plus
a description, the schema with frames and units, and how the data were made."""
from __future__ import annotations

import os
from pathlib import Path
from string import Template

import yaml

from h2a_dataset.fileio import atomic_write_text
from h2a_dataset.schema import CONFIGS, NUM_KEYPOINTS, PLAN_COLUMNS, SPLITS, arrow_schema

from .config import DatasetConfig

TEMPLATE = Path(__file__).resolve().parents[1] / "cards" / "dataset_card.md"

__all__ = ["write_card", "card_yaml"]


def card_yaml(counts: dict, split_bytes: dict) -> dict:
    import datasets
    from datasets.info import DatasetInfo
    from datasets.splits import SplitDict, SplitInfo

    features = datasets.Features.from_arrow_schema(arrow_schema())
    configs = [c for c in CONFIGS if c in counts]
    meta_configs = [{"config_name": "all", "default": True,
                     "data_files": [{"split": s, "path": f"data/*/{s}-*.parquet"} for s in SPLITS]}]
    meta_configs += [{"config_name": c, "data_files": [{"split": s, "path": f"data/{c}/{s}-*.parquet"}
                                                        for s in SPLITS if counts[c].get(s)]} for c in configs]
    infos = []
    for name in ["all"] + configs:
        members = configs if name == "all" else [name]
        sd = SplitDict()
        for s in SPLITS:
            n = sum(counts[c].get(s, 0) for c in members)
            if n:
                sd.add(SplitInfo(name=s, num_bytes=sum(split_bytes.get((c, s), 0) for c in members), num_examples=n))
        d = DatasetInfo(features=features, splits=sd, config_name=name)._to_yaml_dict()
        infos.append({"config_name": name, **d})
    total = sum(sum(v.values()) for v in counts.values())
    size = "n<1K" if total < 1000 else "1K<n<10K" if total < 10000 else "10K<n<100K"
    return {
        "license": "cc-by-4.0",
        "pretty_name": "h2a: H-IIA upper stage pose and motion",
        "task_categories": ["image-to-3d", "keypoint-detection"],
        "tags": ["space", "pose-estimation", "synthetic", "blender", "debris", "spacecraft"],
        "size_categories": [size],
        "configs": meta_configs,
        "dataset_info": infos,
    }


def _labels_note(manifest: dict) -> str:
    held = manifest.get("labels_withheld")
    if not held:
        return ("All labels are included. A public benchmark release with the test labels withheld is "
                "made with `h2a release DIR --out PUBLIC --labels LABELS.parquet`.")
    return (f"**Benchmark release: the labels of the {', '.join(held)} split(s) are withheld.** Those rows keep "
            "every column, but the pose and everything derived from it (angles, quadrant, keypoints, bounding "
            "box, mask, body-frame sun vector, chaser position, rates) are null. Submit predictions to the "
            "scorer (`h2a score`), which holds the labels.")


def write_card(cfg: DatasetConfig, out: Path, counts: dict, manifest: dict) -> Path:
    split_bytes: dict = {}
    for r in manifest["shards"]:
        key = (r["config"], r["split"])
        split_bytes[key] = split_bytes.get(key, 0) + r["bytes"]
    y = yaml.safe_dump(card_yaml(counts, split_bytes), sort_keys=False, allow_unicode=True, width=120).strip()
    rows = []
    for c in [c for c in CONFIGS if c in counts] + ["all"]:
        cnt = {s: (sum(v.get(s, 0) for v in counts.values()) if c == "all" else counts[c].get(s, 0)) for s in SPLITS}
        rows.append(f"| `{c}` | {cnt['train']} | {cnt['validation']} | {cnt['test']} |")
    fields = ["| `image` | Image (PNG, RGB) | the render, composited over black space |",
              "| `mask` | Image (PNG, L) | 255 where the target covers the pixel (alpha ≥ 0.5 of the same render) |"]
    fields += [f"| `{k}` | {v[0]} | {v[2]} |" for k, v in PLAN_COLUMNS.items()]
    r, cam, sim = cfg.render, cfg.camera, cfg.simulation
    text = Template(TEMPLATE.read_text()).substitute(
        yaml=y, name=cfg.name, bpy_version=manifest["versions"].get("bpy", "?"), samples=r.samples, device=r.device,
        package_version=manifest["versions"]["h2a_dataset"], seed=cfg.seed,
        train_sun=", ".join(cfg.splits.train_sun_cases), eval_sun=", ".join(cfg.splits.eval_sun_cases),
        counts_table="\n".join(rows), load_path=os.path.basename(os.path.abspath(out)) or "h2a",
        fields_table="\n".join(fields), num_keypoints=NUM_KEYPOINTS,
        eclipse_policy="eclipse frames rendered unlit and flagged" if r.eclipse == "render" else "eclipse frames left out",
        dt_s=sim.dt_s, inertia="diag(" + ", ".join(str(x) for x in sim.inertia) + ")", width=cam.width,
        height=cam.height, fov_deg=cam.fov_deg, hold_m=cam.hold_distance_m, range_m=cam.range_amplitude_m,
        irradiance=r.sun_irradiance_w_m2, view_transform=r.view_transform, exposure=r.exposure,
        labels_note=_labels_note(manifest))
    return atomic_write_text(out / "README.md", text)
