"""`h2a validate DIR`: everything a user would otherwise find out the hard way, by shard and row."""
from __future__ import annotations

import io
import json
import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .fileio import sha256_file
from .paper_vector import encode_paper_vector
from .schema import SPLITS, arrow_schema

__all__ = ["validate_dataset"]

_SHARD_RE = re.compile(r"^data/(?P<config>\w+)/(?P<split>\w+)-(?P<part>\d{5})-of-(?P<of>\d{5})\.parquet$")


def _check_rows(rel: str, table, check_images: bool) -> list[str]:
    problems = []
    q = np.asarray(table.column("q_cam_from_body").combine_chunks().flatten()).reshape(-1, 4)
    t = np.asarray(table.column("t_cam_body_m").combine_chunks().flatten()).reshape(-1, 3)
    norm_bad = np.flatnonzero(np.abs(np.linalg.norm(q, axis=1) - 1) > 1e-6)
    for i in norm_bad[:5]:
        problems.append(f"{rel} row {i}: q_cam_from_body is not a unit quaternion")
    d = np.asarray(table.column("target_distance_m"))
    for i in np.flatnonzero(np.abs(np.linalg.norm(t, axis=1) - d) > 1e-6)[:5]:
        problems.append(f"{rel} row {i}: target_distance_m != |t_cam_body_m|")
    if not len(norm_bad):
        v = encode_paper_vector(q)
        for name in ("theta_in_deg", "theta_out_deg", "pitch_deg", "roll_deg"):
            col = np.asarray(table.column(name))
            for i in np.flatnonzero(np.abs(col - v[name]) > 1e-6)[:5]:
                problems.append(f"{rel} row {i}: {name} = {col[i]:.6f} disagrees with q_cam_from_body ({v[name][i]:.6f})")
    if check_images:
        from PIL import Image

        w = np.asarray(table.column("width"))
        h = np.asarray(table.column("height"))
        for col in ("image", "mask"):
            for i, cell in enumerate(table.column(col).to_pylist()):
                if cell is None:
                    continue
                try:
                    with Image.open(io.BytesIO(cell["bytes"])) as im:
                        im.load()
                        if im.size != (w[i], h[i]):
                            problems.append(f"{rel} row {i}: {col} is {im.size}, width/height say {(w[i], h[i])}")
                except Exception as exc:  # any decoder failure is a finding, not a crash
                    problems.append(f"{rel} row {i}: {col} does not decode ({type(exc).__name__})")
    return problems


def _check_withheld(rel: str, table) -> list[str]:
    """A public release's withheld split: the answers must really be gone (null, or NaN / 0
    inside fixed-size lists, see generator/release.py)."""
    from .scoring import HIDDEN_COLUMNS

    problems = []
    for c in HIDDEN_COLUMNS:
        if c not in table.schema.names:
            continue
        col = table.column(c).combine_chunks()
        if col.null_count == len(col):
            continue
        flat = col
        while pa.types.is_fixed_size_list(flat.type):
            flat = flat.flatten()
        vals = np.asarray(flat.to_numpy(zero_copy_only=False), dtype=np.float64)
        gone = np.isnan(vals) if pa.types.is_floating(flat.type) else vals == 0
        if not (pa.types.is_fixed_size_list(col.type) and np.all(gone)):
            problems.append(f"{rel}: column {c} should be withheld but holds values")
    return problems


def validate_dataset(root: Path, check_images: bool = True) -> list[str]:
    root = Path(root)
    problems: list[str] = []
    mpath = root / "manifest.json"
    if not mpath.exists():
        state = root / ".h2a" / "config.json"
        if state.exists():
            from_state = json.loads(state.read_text())
            return [f"{root}: incomplete dataset (no manifest.json yet): {_missing_text(root, from_state)}"]
        return [f"{root}: not an h2a dataset (no manifest.json)"]
    manifest = json.loads(mpath.read_text())
    want = arrow_schema()
    seen_ids: set[str] = set()
    counts: dict[tuple[str, str], int] = {}
    listed = {r["path"]: r for r in manifest["shards"]}
    on_disk = {str(p.relative_to(root)) for p in (root / "data").rglob("*.parquet")} if (root / "data").exists() else set()
    for rel in sorted(set(listed) - on_disk):
        problems.append(f"{rel}: listed in manifest.json but missing")
    for rel in sorted(on_disk - set(listed)):
        problems.append(f"{rel}: not listed in manifest.json")
    for rel in sorted(set(listed) & on_disk):
        rec = listed[rel]
        path = root / rel
        if sha256_file(path) != rec["sha256"]:
            problems.append(f"{rel}: checksum mismatch (file changed or corrupt since generation)")
        try:
            table = pq.read_table(path)
        except Exception as exc:
            problems.append(f"{rel}: unreadable Parquet ({type(exc).__name__}: {exc})")
            continue
        m = _SHARD_RE.match(rel)
        if not m:
            problems.append(f"{rel}: name does not follow data/<config>/<split>-NNNNN-of-NNNNN.parquet")
        if not table.schema.equals(want, check_metadata=False):
            for f in want:
                if f.name not in table.schema.names:
                    problems.append(f"{rel}: column {f.name} missing")
                elif table.schema.field(f.name).type != f.type:
                    problems.append(f"{rel}: column {f.name} has type {table.schema.field(f.name).type}, expected {f.type}")
        if b"huggingface" not in (table.schema.metadata or {}):
            problems.append(f"{rel}: Arrow schema lacks the 'huggingface' features metadata")
        if table.num_rows != rec["num_frames"]:
            problems.append(f"{rel}: {table.num_rows} rows, manifest says {rec['num_frames']}")
        ids = table.column("frame_id").to_pylist() if "frame_id" in table.schema.names else []
        for i, fid in enumerate(ids):
            if fid in seen_ids:
                problems.append(f"{rel} row {i}: duplicate frame_id {fid}")
            seen_ids.add(fid)
        if m and "split" in table.schema.names:
            bad = [i for i, s in enumerate(table.column("split").to_pylist()) if s != m["split"]]
            for i in bad[:5]:
                problems.append(f"{rel} row {i}: split column differs from the file's split {m['split']}")
        withheld = rec["split"] in manifest.get("labels_withheld", [])
        if withheld:
            problems += _check_withheld(rel, table)
        elif all(c in table.schema.names for c in ("q_cam_from_body", "t_cam_body_m", "target_distance_m")):
            problems += _check_rows(rel, table, check_images)
        if m:
            key = (m["config"], m["split"])
            counts[key] = counts.get(key, 0) + table.num_rows
    for config, per_split in manifest["counts"].items():
        for split in SPLITS:
            if per_split.get(split, 0) != counts.get((config, split), 0):
                problems.append(f"data/{config}/{split}: {counts.get((config, split), 0)} frames, "
                                f"manifest/card say {per_split.get(split, 0)}")
    card = root / "README.md"
    if not card.exists():
        problems.append("README.md: dataset card missing")
    else:
        import yaml

        text = card.read_text()
        meta = yaml.safe_load(text.split("---")[1]) if text.startswith("---") else {}
        for info in meta.get("dataset_info", []):
            if info["config_name"] == "all":
                continue
            for s in info.get("splits", []):
                have = counts.get((info["config_name"], s["name"]), 0)
                if s["num_examples"] != have:
                    problems.append(f"README.md: {info['config_name']}/{s['name']} says {s['num_examples']} "
                                    f"examples, the shards hold {have}")
    return problems


def _missing_text(root: Path, state: dict) -> str:
    """Missing shards of an unfinished generation, from the shard list the generator wrote
    (.h2a/shards.json) and its per-shard completion records."""
    listing = root / ".h2a" / "shards.json"
    if not listing.exists():
        return "shards still missing (no shard list: rerun `h2a generate` to resume)"
    expected = json.loads(listing.read_text())
    done = set()
    for rec_path in (root / ".h2a" / "shards").glob("*.json"):
        rec = json.loads(rec_path.read_text())
        if (root / rec["path"]).exists():
            done.add(rec["path"])
    missing = [p for p in expected if p not in done]
    return f"{len(missing)} shard(s) missing: " + ", ".join(missing)
