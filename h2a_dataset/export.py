"""Exports of an h2a folder to the layouts existing toolchains read, from the same rows.

SPEED+/SPNv2 (SLAB): `camera.json` and per-split JSON lists of {filename, q_vbs2tango_true,
r_Vo2To_vbs_true}. SLAB maps body points to the camera as p_cam = DCM(q)ᵀ p_body + r with
the passive DCM of q, which makes their q the active body→camera rotation: our
`q_cam_from_body`, scalar-first, unchanged; r is `t_cam_body_m`.

BOP: per sequence a scene folder with rgb/, mask_visib/, scene_gt.json (cam_R_m2c row-major,
cam_t_m2c in mm), scene_camera.json (cam_K), scene_gt_info.json; models/ in millimetres.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from .fileio import atomic_write_text
from .rotations import quat_to_matrix

__all__ = ["export_speedplus", "export_bop", "iter_rows", "SPEEDPLUS_PIXEL_PITCH_M"]

#: SPEED+'s camera has 5.86 µm pixels; only the ratio f/pitch matters to its tools.
SPEEDPLUS_PIXEL_PITCH_M = 5.86e-6


def iter_rows(root: Path, config: str | None = None):
    """(split, row dict) for every frame of the folder, in shard order."""
    manifest = json.loads((Path(root) / "manifest.json").read_text())
    for rec in manifest["shards"]:
        if config and rec["config"] != config:
            continue
        table = pq.read_table(Path(root) / rec["path"])
        cols = {n: table.column(n).to_pylist() for n in table.schema.names}
        for i in range(table.num_rows):
            yield rec["split"], {k: v[i] for k, v in cols.items()}


def _write_json(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps(obj, indent=1))


def _read_ascii_ply(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of the ASCII PLY the generator writes next to the shards."""
    lines = path.read_text().splitlines()
    n_v = int(next(x for x in lines if x.startswith("element vertex")).split()[-1])
    n_f = int(next(x for x in lines if x.startswith("element face")).split()[-1])
    body = lines.index("end_header") + 1
    v = np.loadtxt(lines[body:body + n_v], dtype=np.float64).reshape(-1, 3)
    f = np.loadtxt(lines[body + n_v:body + n_v + n_f], dtype=np.int64).reshape(-1, 4)[:, 1:]
    return v, f


def export_speedplus(root: Path, out: Path, config: str | None = None) -> Path:
    out = Path(out)
    per_split: dict[str, list] = {}
    cam = None
    for split, row in iter_rows(root, config):
        name = f"{row['frame_id']}.png"
        (out / "images").mkdir(parents=True, exist_ok=True)
        (out / "images" / name).write_bytes(row["image"]["bytes"])
        per_split.setdefault(split, []).append({
            "filename": name, "q_vbs2tango_true": list(row["q_cam_from_body"]),
            "r_Vo2To_vbs_true": list(row["t_cam_body_m"]),
        })
        if cam is None:
            p = SPEEDPLUS_PIXEL_PITCH_M
            cam = {"Nu": row["width"], "Nv": row["height"], "ppx": p, "ppy": p,
                   "fx": row["fx_px"] * p, "fy": row["fy_px"] * p, "ccx": row["cx_px"], "ccy": row["cy_px"],
                   "cameraMatrix": [[row["fx_px"], 0, row["cx_px"]], [0, row["fy_px"], row["cy_px"]], [0, 0, 1]],
                   "distCoeffs": [0.0, 0.0, 0.0, 0.0, 0.0]}
    if cam is None:
        raise ValueError(f"no frames to export from {root} (config={config!r})")
    _write_json(out / "camera.json", cam)
    for split, items in per_split.items():
        _write_json(out / f"{split}.json", items)
    return out


def export_bop(root: Path, out: Path, config: str | None = None) -> Path:
    """BOP layout; scene ids number the sequences in order of appearance, per split."""
    out = Path(out)
    scenes: dict[tuple[str, str], dict] = {}
    for split, row in iter_rows(root, config):
        key = (split, row["sequence_id"])
        if key not in scenes:
            scenes[key] = {"id": sum(1 for k in scenes if k[0] == split), "gt": {}, "cam": {}, "info": {}}
        sc = scenes[key]
        im_id = row["frame_index"]
        d = out / split / f"{sc['id']:06d}"
        (d / "rgb").mkdir(parents=True, exist_ok=True)
        (d / "rgb" / f"{im_id:06d}.png").write_bytes(row["image"]["bytes"])
        if row.get("mask"):
            (d / "mask_visib").mkdir(exist_ok=True)
            (d / "mask_visib" / f"{im_id:06d}_000000.png").write_bytes(row["mask"]["bytes"])
        r = quat_to_matrix(np.asarray(row["q_cam_from_body"]))
        sc["gt"][str(im_id)] = [{"cam_R_m2c": r.ravel().tolist(),
                                 "cam_t_m2c": (np.asarray(row["t_cam_body_m"]) * 1000.0).tolist(), "obj_id": 1}]
        sc["cam"][str(im_id)] = {"cam_K": [row["fx_px"], 0.0, row["cx_px"], 0.0, row["fy_px"], row["cy_px"], 0.0, 0.0, 1.0],
                                 "depth_scale": 1.0}
        x0, y0, x1, y1 = row["bbox_xyxy_px"]
        sc["info"][str(im_id)] = [{"bbox_obj": [x0, y0, x1 - x0, y1 - y0], "visib_fract": row["visible_fraction"]}]
        sc["dir"] = d
    for sc in scenes.values():
        _write_json(sc["dir"] / "scene_gt.json", sc["gt"])
        _write_json(sc["dir"] / "scene_camera.json", sc["cam"])
        _write_json(sc["dir"] / "scene_gt_info.json", sc["info"])
    models = out / "models"
    models.mkdir(parents=True, exist_ok=True)
    v, f = _read_ascii_ply(Path(root) / "model" / "h2a_stage.ply")
    v = v * 1000.0  # BOP models are in millimetres
    with open(models / "obj_000001.ply", "w") as fh:
        fh.write(f"ply\nformat ascii 1.0\nelement vertex {len(v)}\nproperty float x\nproperty float y\n"
                 f"property float z\nelement face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
        np.savetxt(fh, v, fmt="%.3f")
        np.savetxt(fh, np.concatenate([np.full((len(f), 1), 3), f], axis=1), fmt="%d")
    lo, hi = v.min(axis=0), v.max(axis=0)
    sample = v[:: max(1, len(v) // 2000)]
    diameter = float(np.max(np.linalg.norm(sample[:, None] - sample[None], axis=-1)))
    _write_json(models / "models_info.json", {"1": {"diameter": diameter, "min_x": lo[0], "min_y": lo[1], "min_z": lo[2],
                                                    "size_x": hi[0] - lo[0], "size_y": hi[1] - lo[1],
                                                    "size_z": hi[2] - lo[2]}})
    kp = json.loads((Path(root) / "model" / "keypoints.json").read_text())
    _write_json(models / "keypoints_mm.json", {"names": kp["names"],
                                               "points_mm": (np.asarray(kp["points_m"]) * 1000).round(3).tolist()})
    return out
