"""The plan: one pure function from a validated config to the frame table.

Every ground-truth column of the schema except the pixels is decided here; the renderer only
applies rows of this table. Each sequence draws from its own generator seeded by
(global seed, tumble name, sun case name), so reordering or sub-setting sequences, or sharding
the render, never changes a frame.
"""
from __future__ import annotations

import time
import zlib
from datetime import timedelta

import numpy as np
import pyarrow as pa

from h2a_dataset.camera import intrinsics_from_fov, project_body_points
from h2a_dataset.paper_vector import encode_paper_vector
from h2a_dataset.rotations import matrix_to_quat, quat_multiply, quat_to_matrix
from h2a_dataset.schema import PLAN_COLUMNS, arrow_schema

from . import geometry
from .camera import camera_from_hill_matrices, chaser_positions_hill
from .config import DatasetConfig, TumbleConfig, parse_epoch
from .orbit import hill_from_eci_matrix, propagate_teme
from .sun import in_cylindrical_shadow, sun_direction_eci
from .tumble import conic_initial_state, flatspin_initial_state, integrate_rk4

__all__ = ["plan_frames", "plan_sequence", "sequence_seed", "frame_render_seed", "summarize", "table_to_frame"]

# Silhouette sample for bounding boxes: 32 azimuths under-reach a 2 m radius by 1 cm.
_SURFACE = geometry.surface_points(32, max_step_m=0.5)


def _key(name: str) -> int:
    return zlib.crc32(name.encode("utf-8"))


def sequence_seed(seed: int, tumble: str, sun_case: str) -> np.random.SeedSequence:
    return np.random.SeedSequence(seed, spawn_key=(_key(tumble), _key(sun_case)))


def frame_render_seed(seed: int, tumble: str, sun_case: str, frame_index: int) -> int:
    """Cycles seed of one frame, fixed by the frame's identity (not by shard or worker)."""
    ss = np.random.SeedSequence(seed, spawn_key=(_key(tumble), _key(sun_case), int(frame_index), 1))
    return int(ss.generate_state(1, dtype=np.uint32)[0] & 0x7FFFFFFF)


def next_eclipse_exit(line1: str, line2: str, start, resolution_s: float = 1.0):
    """First sunlit instant after the next shadow exit following start (or start if no shadow)."""
    grid = np.arange(0.0, 2 * 6200.0, 10.0)
    r, _ = propagate_teme(line1, line2, start, grid)
    dark = in_cylindrical_shadow(r, sun_direction_eci(start, grid))
    exits = np.flatnonzero(dark[:-1] & ~dark[1:])
    if len(exits) == 0:
        return start
    fine = grid[exits[0]] + np.arange(0.0, 10.0 + resolution_s, resolution_s)
    r, _ = propagate_teme(line1, line2, start, fine)
    lit = ~in_cylindrical_shadow(r, sun_direction_eci(start, fine))
    return start + timedelta(seconds=float(fine[np.argmax(lit)]))


def _tumble_states(cfg: DatasetConfig, t: TumbleConfig, n: int, stride: int):
    sim = cfg.simulation
    if t.kind == "flatspin":
        q0, w0 = flatspin_initial_state(t.spin_axis_hill, t.symmetry_axis_hill, np.radians(t.spin_rate_deg_s))
    else:
        q0, w0 = conic_initial_state(t.momentum_axis_hill, np.radians(t.nutation_deg), t.precession_period_s, sim.inertia)
    return q0, w0, integrate_rk4(q0, w0, sim.inertia, sim.dt_s, n, stride)


def plan_sequence(cfg: DatasetConfig, tumble: TumbleConfig, sun_index: int) -> dict[str, np.ndarray]:
    """All columns of one (tumble, sun case) sequence as numpy arrays."""
    sun = cfg.sun_cases[sun_index]
    sim, cam = cfg.simulation, cfg.camera
    rng = np.random.default_rng(sequence_seed(cfg.seed, tumble.name, sun.name))
    start = parse_epoch(f"sun_cases[{sun_index}].epoch_utc", sun.epoch_utc)
    if sim.start_at_eclipse_exit:
        start = next_eclipse_exit(sim.tle_line1, sim.tle_line2, start)
    n = tumble.num_frames
    stride = int(round(tumble.frame_step_s / sim.dt_s))
    t_s = np.arange(n) * (stride * sim.dt_s)

    r_eci, v_eci = propagate_teme(sim.tle_line1, sim.tle_line2, start, t_s)
    r_hill_from_eci = hill_from_eci_matrix(r_eci, v_eci)

    q0, w0, (q_ref_from_body, omega_body) = _tumble_states(cfg, tumble, n, stride)
    if sim.tumble_frame == "hill":
        q_hill_from_body = q_ref_from_body
        omega_rel_body = omega_body
    else:
        # The initial attitude is given in the Hill frame at t = 0; integrate in TEME.
        q_eci_from_hill0 = matrix_to_quat(r_hill_from_eci[0].T)
        q_eci_from_body0 = quat_multiply(q_eci_from_hill0, q0)
        q_eci_from_body, omega_body = integrate_rk4(q_eci_from_body0, w0, sim.inertia, sim.dt_s, n, stride)
        q_hill_from_body = quat_multiply(matrix_to_quat(r_hill_from_eci), q_eci_from_body)
        w_orbit_hill = np.zeros((n, 3))
        w_orbit_hill[:, 2] = np.linalg.norm(np.cross(r_eci, v_eci), axis=1) / np.sum(r_eci**2, axis=1)
        r_body_from_hill = np.swapaxes(quat_to_matrix(q_hill_from_body), 1, 2)
        omega_rel_body = omega_body - np.einsum("fij,fj->fi", r_body_from_hill, w_orbit_hill)

    phase = rng.uniform(0.0, 2 * np.pi)
    chaser = chaser_positions_hill(cam, t_s, phase)
    jitter = rng.uniform(-1.0, 1.0, size=(n, 2)) * np.radians(cam.pointing_jitter_deg)
    r_cam_from_hill = camera_from_hill_matrices(chaser, jitter)
    r_hill_from_body = quat_to_matrix(q_hill_from_body)
    r_cam_from_body = r_cam_from_hill @ r_hill_from_body
    q_cam_from_body = matrix_to_quat(r_cam_from_body)
    t_cam_body = np.einsum("fij,fj->fi", r_cam_from_hill, -chaser)

    sun_eci = sun_direction_eci(start, t_s)
    sun_hill = np.einsum("fij,fj->fi", r_hill_from_eci, sun_eci)
    sun_cam = np.einsum("fij,fj->fi", r_cam_from_hill, sun_hill)
    sun_body = np.einsum("fji,fj->fi", r_hill_from_body, sun_hill)
    eclipse = in_cylindrical_shadow(r_eci, sun_eci)

    k = intrinsics_from_fov(cam.width, cam.height, cam.fov_deg)
    kp_px, _ = project_body_points(geometry.KEYPOINTS, q_cam_from_body, t_cam_body, **k)
    surf_px, surf_z = project_body_points(_SURFACE, q_cam_from_body, t_cam_body, **k)
    inside = (surf_z > 0) & (surf_px[..., 0] >= 0) & (surf_px[..., 0] < cam.width) \
        & (surf_px[..., 1] >= 0) & (surf_px[..., 1] < cam.height)
    lo = np.clip(surf_px.min(axis=1), 0, [cam.width, cam.height])
    hi = np.clip(surf_px.max(axis=1), 0, [cam.width, cam.height])

    pv = encode_paper_vector(q_cam_from_body)
    frac = cfg.splits.validation_fraction
    if sun.name in cfg.splits.train_sun_cases:
        split = np.full(n, "train", dtype=object)
    elif sun.name in cfg.splits.eval_sun_cases:
        n_val = int(round(frac * n))
        split = np.where(np.arange(n) < n_val, "validation", "test").astype(object)
    else:
        split = np.full(n, "unused", dtype=object)
    seq = f"{tumble.name}-{sun.name}"
    idx = np.arange(n)
    cols = {
        "frame_id": np.array([f"{seq}-{i:06d}" for i in idx], dtype=object),
        "sequence_id": np.full(n, seq, dtype=object),
        "tumble": np.full(n, tumble.name, dtype=object),
        "sun_case": np.full(n, sun.name, dtype=object),
        "split": split,
        "frame_index": idx.astype(np.int32),
        "time_s": t_s,
        "epoch_utc": np.array([start + timedelta(seconds=float(x)) for x in t_s]),
        "q_cam_from_body": q_cam_from_body,
        "t_cam_body_m": t_cam_body,
        "q_hill_from_body": q_hill_from_body,
        "omega_body_rad_s": omega_rel_body,
        "target_distance_m": np.linalg.norm(t_cam_body, axis=1),
        "theta_in_deg": pv["theta_in_deg"],
        "theta_out_deg": pv["theta_out_deg"],
        "pitch_deg": pv["pitch_deg"],
        "roll_deg": pv["roll_deg"],
        "yaw_deg": pv["yaw_deg"],
        "quadrant": pv["quadrant"],
        "sun_dir_cam": sun_cam,
        "sun_dir_body": sun_body,
        "sun_dir_eci": sun_eci,
        "in_eclipse": eclipse,
        "r_eci_m": r_eci,
        "v_eci_m_s": v_eci,
        "chaser_pos_hill_m": chaser,
        "fx_px": np.full(n, k["fx_px"]),
        "fy_px": np.full(n, k["fy_px"]),
        "cx_px": np.full(n, k["cx_px"]),
        "cy_px": np.full(n, k["cy_px"]),
        "width": np.full(n, cam.width, dtype=np.int32),
        "height": np.full(n, cam.height, dtype=np.int32),
        "keypoints_2d_px": kp_px,
        "bbox_xyxy_px": np.concatenate([lo, hi], axis=1),
        "visible_fraction": inside.mean(axis=1),
        "render_samples": np.full(n, cfg.render.samples, dtype=np.int32),
        "render_seed": np.array([frame_render_seed(cfg.seed, tumble.name, sun.name, i) for i in idx], dtype=np.int64),
    }
    if cfg.render.eclipse == "skip":
        keep = ~eclipse
        cols = {name: v[keep] for name, v in cols.items()}
    return cols


def _to_arrow(name: str, values: np.ndarray, typ: pa.DataType) -> pa.Array:
    if pa.types.is_fixed_size_list(typ):
        inner = typ.value_type
        flat = np.asarray(values).reshape(len(values), -1)
        if pa.types.is_fixed_size_list(inner):
            mid = pa.FixedSizeListArray.from_arrays(pa.array(flat.ravel(), type=inner.value_type), inner.list_size)
            return pa.FixedSizeListArray.from_arrays(mid, typ.list_size)
        return pa.FixedSizeListArray.from_arrays(pa.array(flat.ravel(), type=inner), typ.list_size)
    if pa.types.is_timestamp(typ):
        return pa.array(list(values), type=typ)
    return pa.array(values, type=typ)


def columns_to_table(cols: dict[str, np.ndarray]) -> pa.Table:
    schema = arrow_schema(with_images=False)
    arrays = [_to_arrow(name, cols[name], PLAN_COLUMNS[name][0]) for name in PLAN_COLUMNS]
    return pa.Table.from_arrays(arrays, schema=schema)


def plan_frames(cfg: DatasetConfig, progress: bool = False) -> pa.Table:
    """The whole frame table for a config, sequences ordered by tumble then sun case."""
    tables = []
    for tumble in cfg.tumbles:
        for si in range(len(cfg.sun_cases)):
            t0 = time.perf_counter()
            tables.append(columns_to_table(plan_sequence(cfg, tumble, si)))
            if progress:
                print(f"planned {tumble.name}-{cfg.sun_cases[si].name}: {tables[-1].num_rows} frames "
                      f"in {time.perf_counter() - t0:.2f} s", flush=True)
    return pa.concat_tables(tables)


def table_to_frame(table: pa.Table):
    """pandas view with list columns as numpy arrays (what tests and notebooks want)."""
    df = table.to_pandas()
    for name, (typ, _, _) in PLAN_COLUMNS.items():
        if name in df and pa.types.is_fixed_size_list(typ):
            df[name] = [np.stack(v) if v.dtype == object else np.asarray(v) for v in df[name]]
    return df


def summarize(table: pa.Table) -> str:
    df = table.select(["tumble", "split", "sun_case", "in_eclipse", "target_distance_m"]).to_pandas()
    lines = [f"{len(df)} frames"]
    counts = df.groupby(["tumble", "split"]).size().unstack(fill_value=0)
    lines.append("frames per config and split:")
    lines += ["  " + line for line in counts.to_string().splitlines()]
    lines.append("frames per sun case: " + ", ".join(f"{k}={v}" for k, v in df.groupby("sun_case").size().items()))
    lines.append(f"eclipse fraction: {df['in_eclipse'].mean():.3f}")
    lines.append(f"target distance: {df['target_distance_m'].min():.1f} - {df['target_distance_m'].max():.1f} m")
    return "\n".join(lines)
