"""`h2a generate`: plan → shards → render → Parquet, atomically and resumably.

A shard is a pure function of (config, shard index): its rows, seeds and file name follow
from the plan alone. A finished shard is renamed into place and recorded in a sidecar with
its checksum, so a rerun skips it; a killed run loses at most the shard in flight.
"""
from __future__ import annotations

import hashlib
import io
import json
import math
import os
import platform
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import h2a_dataset
from h2a_dataset.fileio import atomic_write_text, sha256_file
from h2a_dataset.schema import CONFIGS, PLAN_COLUMNS, SPLITS, arrow_schema

from . import geometry
from .config import DatasetConfig, config_to_dict
from .executors import run_local, run_pool, run_ray
from .plan import plan_frames

__all__ = ["Shard", "shard_list", "generate", "render_shard", "finalize", "GenerateError"]

STATE_DIR = ".h2a"


class GenerateError(RuntimeError):
    pass


@dataclass(frozen=True)
class Shard:
    index: int
    config: str
    split: str
    part: int
    of: int
    rows: tuple[int, ...]  # row positions in the plan table

    @property
    def relpath(self) -> str:
        return f"data/{self.config}/{self.split}-{self.part:05d}-of-{self.of:05d}.parquet"


def config_digest(cfg: DatasetConfig) -> str:
    return hashlib.sha256(json.dumps(config_to_dict(cfg), sort_keys=True).encode()).hexdigest()[:16]


def shard_list(cfg: DatasetConfig, table: pa.Table) -> list[Shard]:
    """Shards in a fixed order: config, split, then contiguous frame blocks."""
    tumble = np.asarray(table.column("tumble").to_pylist(), dtype=object)
    split = np.asarray(table.column("split").to_pylist(), dtype=object)
    shards: list[Shard] = []
    for config in [t.name for t in cfg.tumbles]:
        for s in SPLITS:
            rows = np.flatnonzero((tumble == config) & (split == s))
            if len(rows) == 0:
                continue
            n = math.ceil(len(rows) / cfg.render.frames_per_shard)
            for part, block in enumerate(np.array_split(rows, n)):
                shards.append(Shard(len(shards), config, s, part, n, tuple(int(i) for i in block)))
    return shards


def _png_bytes(arr: np.ndarray) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG", compress_level=6)
    return buf.getvalue()


def _row_dicts(table: pa.Table, rows) -> list[dict]:
    sub = table.take(pa.array(rows, type=pa.int64()))
    cols = {name: sub.column(name).to_pylist() for name in sub.schema.names}
    return [{k: v[i] for k, v in cols.items()} for i in range(sub.num_rows)]


def _measured_labels(mask: np.ndarray, row: dict) -> tuple[list[float], float]:
    """bbox and visible fraction from the rendered mask (plan values when nothing is visible)."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return row["bbox_xyxy_px"], 0.0
    bbox = [float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1)]
    return bbox, row["visible_fraction"]


def render_shard(cfg: DatasetConfig, table: pa.Table, shard: Shard, out: Path, scene=None, progress=None) -> dict:
    """Render one shard and move it into place; returns its record for the manifest."""
    from .blender_scene import H2AScene

    own = scene is None
    if own:
        scene = H2AScene(cfg.render, cfg.camera.width, cfg.camera.height)
    rows = _row_dicts(table, shard.rows)
    images, masks, times = [], [], []
    t_start = time.perf_counter()
    for row in rows:
        scene.apply(row)
        fr = scene.render()
        images.append({"bytes": _png_bytes(fr.rgb), "path": f"{row['frame_id']}.png"})
        masks.append({"bytes": _png_bytes(fr.mask), "path": f"{row['frame_id']}_mask.png"} if cfg.render.mask else None)
        row["bbox_xyxy_px"], row["visible_fraction"] = _measured_labels(fr.mask, row)
        times.append(fr.seconds)
        if progress is not None:
            progress(1)
    wall = time.perf_counter() - t_start
    schema = arrow_schema(with_images=True, with_mask=True)
    cols = {"image": images, "mask": masks}
    cols.update({name: [r[name] for r in rows] for name in PLAN_COLUMNS})
    arrays = [pa.array(cols[f.name], type=f.type) for f in schema]
    tab = pa.Table.from_arrays(arrays, schema=schema)
    dest = out / shard.relpath
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(dest.name + f".{os.getpid()}.tmp")
    pq.write_table(tab, tmp, row_group_size=100, compression="zstd", write_page_index=True)
    os.replace(tmp, dest)
    record = {
        "path": shard.relpath, "index": shard.index, "config": shard.config, "split": shard.split,
        "num_frames": len(rows), "sha256": sha256_file(dest), "bytes": dest.stat().st_size,
        "render_s_median": float(np.median(times)) if times else 0.0, "wall_s": wall,
        "first_frame": rows[0]["frame_id"], "last_frame": rows[-1]["frame_id"],
    }
    state = out / STATE_DIR / "shards"
    state.mkdir(parents=True, exist_ok=True)
    atomic_write_text(state / f"{shard.index:05d}.json", json.dumps(record, indent=1))
    if own:
        scene.close()
    return record


def _done(out: Path, shard: Shard) -> dict | None:
    rec_path = out / STATE_DIR / "shards" / f"{shard.index:05d}.json"
    dest = out / shard.relpath
    if not (rec_path.exists() and dest.exists()):
        return None
    rec = json.loads(rec_path.read_text())
    if rec.get("path") != shard.relpath or rec.get("bytes") != dest.stat().st_size:
        return None
    return rec


def _remove_stale_temporaries(out: Path, shards) -> None:
    """Half-written files of a killed run, for the shards this run is about to redo (only
    those: another job-array task may be writing its own shard right now)."""
    for shard in shards:
        dest = out / shard.relpath
        if dest.parent.exists():
            for tmp in dest.parent.glob(dest.name + ".*.tmp"):
                tmp.unlink(missing_ok=True)


def _prepare_out(cfg: DatasetConfig, out: Path, overwrite: bool) -> None:
    digest = config_digest(cfg)
    marker = out / STATE_DIR / "config.json"
    if out.exists() and not out.is_dir():
        raise GenerateError(f"output path {out} is a file; pass --out with a folder path")
    if out.exists() and any(out.iterdir()):
        if not marker.exists():
            raise GenerateError(f"output folder {out} already holds files that are not an h2a dataset; "
                                "choose an empty or new folder with --out")
        old = json.loads(marker.read_text())
        if old.get("digest") != digest and not overwrite:
            raise GenerateError(f"output folder {out} holds a dataset of another config "
                                f"({old.get('name')!r}, digest {old.get('digest')}); pass --overwrite or another --out")
        if old.get("digest") != digest:
            import shutil

            for sub in ("data", STATE_DIR):
                shutil.rmtree(out / sub, ignore_errors=True)
    try:
        (out / STATE_DIR).mkdir(parents=True, exist_ok=True)
        probe = out / STATE_DIR / ".write-test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as exc:
        raise GenerateError(f"cannot write to output folder {out}: {exc.strerror}; choose a writable --out") from None
    marker.write_text(json.dumps({"name": cfg.name, "digest": digest, "config": config_to_dict(cfg)}, indent=1))


def generate(cfg: DatasetConfig, out: Path, shard: int | None = None, num_shards: int | None = None,
             workers: int = 1, overwrite: bool = False, progress: bool = True, executor: str = "local",
             ray_address: str | None = None, retries: int = 2) -> Path:
    """Render every missing shard (or just ``shard``), then finalize when all are present."""
    from .blender_scene import import_bpy

    out = Path(out)
    import_bpy()  # fail before any work when the render extra is missing
    _prepare_out(cfg, out, overwrite)
    table = plan_frames(cfg)
    shards = shard_list(cfg, table)
    # the expected shards, so `h2a validate` can name the missing ones without the generator
    atomic_write_text(out / STATE_DIR / "shards.json", json.dumps([s.relpath for s in shards]))
    if num_shards is not None and num_shards != len(shards):
        raise GenerateError(f"--num-shards {num_shards} does not match this config, which has {len(shards)} shards "
                            f"(0..{len(shards) - 1})")
    if shard is not None:
        if not 0 <= shard < len(shards):
            raise GenerateError(f"--shard {shard} is out of range: this config has shards 0..{len(shards) - 1}")
        todo_all = [shards[shard]]
    else:
        todo_all = shards
    todo = [s for s in todo_all if _done(out, s) is None]
    _remove_stale_temporaries(out, todo)
    n_frames = sum(len(s.rows) for s in todo)
    if progress:
        print(f"h2a generate: preset {cfg.name}, {table.num_rows} frames in {len(shards)} shards; "
              f"{len(todo_all) - len(todo)} already complete, {len(todo)} to render ({n_frames} frames) "
              f"with {workers} worker(s) -> {out}", flush=True)
    bar = None
    if progress and n_frames:
        from tqdm import tqdm

        bar = tqdm(total=n_frames, unit="frame", dynamic_ncols=True, smoothing=0.1)
    try:
        if executor == "ray":
            run_ray(cfg, todo, out, address=ray_address, retries=retries, bar=bar)
        elif executor != "local":
            raise GenerateError(f"--executor {executor!r} is unknown; choose 'local' or 'ray'")
        elif workers <= 1 or len(todo) <= 1:
            run_local(cfg, table, todo, out, bar=bar)
        else:
            run_pool(cfg, todo, out, workers, retries=retries, bar=bar,
                     log=(bar.write if bar else (print if progress else (lambda *_: None))))
    finally:
        if bar:
            bar.close()
    missing = [s for s in shards if _done(out, s) is None]
    if missing:
        if progress:
            print(f"h2a generate: {len(shards) - len(missing)}/{len(shards)} shards complete; "
                  "the card and manifest are written once all shards are present", flush=True)
        return out
    finalize(cfg, out, table, shards)
    if progress:
        print(_counts_text(out), flush=True)
        print(f"dataset card: {out / 'README.md'}", flush=True)
    return out


# ---------------------------------------------------------------------------- finalize


def _versions() -> dict:
    v = {"h2a_dataset": h2a_dataset.__version__, "python": platform.python_version(), "numpy": np.__version__,
         "pyarrow": pa.__version__}
    try:
        import bpy

        v["bpy"] = bpy.app.version_string
    except ImportError:
        pass
    try:
        import sgp4

        v["sgp4"] = sgp4.__version__
    except (ImportError, AttributeError):
        pass
    return v


def finalize(cfg: DatasetConfig, out: Path, table: pa.Table, shards: list[Shard]) -> None:
    """Manifest, card, camera.json and model files from the complete shards only."""
    from .card import write_card

    records = [_done(out, s) for s in shards]
    if any(r is None for r in records):
        missing = [s.relpath for s, r in zip(shards, records) if r is None]
        raise GenerateError(f"cannot finalize: {len(missing)} shard(s) missing: {', '.join(missing[:10])}")
    counts: dict[str, dict[str, int]] = {}
    for r in records:
        counts.setdefault(r["config"], {}).setdefault(r["split"], 0)
        counts[r["config"]][r["split"]] += r["num_frames"]
    manifest = {
        "name": cfg.name, "config_digest": config_digest(cfg), "config": config_to_dict(cfg), "seed": cfg.seed,
        "versions": _versions(), "counts": counts, "num_frames": sum(r["num_frames"] for r in records),
        "render": {"engine": "CYCLES", "samples": cfg.render.samples, "view_transform": cfg.render.view_transform,
                   "exposure": cfg.render.exposure, "sun_irradiance_w_m2": cfg.render.sun_irradiance_w_m2,
                   "eclipse": cfg.render.eclipse, "cpu_count": os.cpu_count()},
        "shards": records,
    }
    atomic_write_text(out / "manifest.json", json.dumps(manifest, indent=1))
    row0 = {k: table.column(k)[0].as_py() for k in ("fx_px", "fy_px", "cx_px", "cy_px", "width", "height")}
    camera = {
        "convention": "OpenCV pinhole; pixel (0,0) covers [0,1)x[0,1)", **row0,
        "cameraMatrix": [[row0["fx_px"], 0, row0["cx_px"]], [0, row0["fy_px"], row0["cy_px"]], [0, 0, 1]],
        "distCoeffs": [0.0, 0.0, 0.0, 0.0, 0.0], "fov_x_deg": cfg.camera.fov_deg,
    }
    atomic_write_text(out / "camera.json", json.dumps(camera, indent=1))
    model = out / "model"
    model.mkdir(exist_ok=True)
    geometry.write_ply(model / "h2a_stage.ply")
    atomic_write_text(model / "keypoints.json", geometry.keypoints_json())
    write_card(cfg, out, counts, manifest)


def _counts_text(out: Path) -> str:
    m = json.loads((out / "manifest.json").read_text())
    lines = [f"{m['num_frames']} frames:"]
    for config in CONFIGS:
        if config in m["counts"]:
            c = m["counts"][config]
            lines.append(f"  {config:<11} " + "  ".join(f"{s}={c.get(s, 0)}" for s in SPLITS))
    return "\n".join(lines)
