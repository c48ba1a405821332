"""`h2a release`: a public copy of a dataset folder whose benchmark split carries no answers.

The withheld split keeps every column and the schema (so `datasets.load_dataset` still loads
every config: all splits of a config must share features), but the pose and everything derived
from it (`h2a_dataset.scoring.HIDDEN_COLUMNS`, the mask included) are null. The labels go to a
separate file for the scorer. The manifest records what was withheld; `h2a validate` knows.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from h2a_dataset.fileio import atomic_write_text, sha256_file
from h2a_dataset.scoring import HIDDEN_COLUMNS, write_labels

from .card import write_card
from .config import load_config

__all__ = ["release"]


def _null_column(n: int, typ: pa.DataType) -> pa.Array:
    """Withheld values. Scalars and images are null; fixed-size lists hold NaN (integer lists:
    0, which no quadrant bit takes): pyarrow 25 cannot read null fixed-size-list entries back
    from Parquet ("Expected all lists to be of size=4")."""
    if pa.types.is_fixed_size_list(typ):
        return pa.FixedSizeListArray.from_arrays(_filler(n * typ.list_size, typ.value_type), typ.list_size)
    return pa.nulls(n, type=typ)


def _filler(n: int, typ: pa.DataType) -> pa.Array:
    if pa.types.is_fixed_size_list(typ):
        return pa.FixedSizeListArray.from_arrays(_filler(n * typ.list_size, typ.value_type), typ.list_size)
    return pa.array([float("nan")] * n if pa.types.is_floating(typ) else [0] * n, type=typ)


def _withhold(table: pa.Table) -> pa.Table:
    cols = [_null_column(table.num_rows, f.type) if f.name in HIDDEN_COLUMNS else table.column(f.name)
            for f in table.schema]
    return pa.Table.from_arrays(cols, schema=table.schema)


def release(root: Path, out: Path, labels: Path, splits: tuple[str, ...] = ("test",)) -> dict:
    root, out = Path(root), Path(out)
    manifest = json.loads((root / "manifest.json").read_text())
    if manifest.get("labels_withheld"):
        raise ValueError(f"{root} is already a public release (labels withheld: {manifest['labels_withheld']})")
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"output folder {out} is not empty; choose a new --out")
    out.mkdir(parents=True, exist_ok=True)
    for name in ("camera.json", "model"):
        src = root / name
        (shutil.copytree if src.is_dir() else shutil.copy2)(src, out / name)
    held = []
    for rec in manifest["shards"]:
        dest = out / rec["path"]
        dest.parent.mkdir(parents=True, exist_ok=True)
        if rec["split"] in splits:
            table = pq.read_table(root / rec["path"])
            held.append(table.drop_columns(["image", "mask"]))
            tmp = dest.with_name(dest.name + ".tmp")
            pq.write_table(_withhold(table), tmp, row_group_size=100, compression="zstd", write_page_index=True)
            tmp.replace(dest)
            rec["sha256"], rec["bytes"] = sha256_file(dest), dest.stat().st_size
        else:
            shutil.copy2(root / rec["path"], dest)
    if not held:
        raise ValueError(f"{root} has no shards of split(s) {', '.join(splits)}")
    labels_path = write_labels(pa.concat_tables(held), Path(labels))
    manifest["labels_withheld"] = list(splits)
    manifest["labels_sha256"] = sha256_file(labels_path)
    atomic_write_text(out / "manifest.json", json.dumps(manifest, indent=1))
    cfg = load_config(manifest["config"])
    write_card(cfg, out, manifest["counts"], manifest)
    return {"out": out, "labels": labels_path, "frames_withheld": sum(t.num_rows for t in held)}
