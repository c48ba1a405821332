"""Tests of h2a_dataset.scoring: labels I/O, validation, the metrics and the CLI (issue #8)."""
from __future__ import annotations

import io
import json
import math
import os

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from h2a_dataset import scoring as S
from h2a_dataset.paper_vector import encode_paper_vector
from h2a_dataset.rotations import axis_angle_to_quat, matrix_to_quat, quat_multiply, rot_x, rot_z
from h2a_dataset.schema import arrow_schema

# H2A_FUZZ_EXAMPLES=5000 for a longer fuzzing run.
FUZZ = settings(max_examples=int(os.environ.get("H2A_FUZZ_EXAMPLES", "150")), deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

N_PER_SEQ = 120
DT = 1.0
FLAT_RATE = 6.0  # deg/s
CONE_OMEGA = 2 * np.pi / 20.0  # rad/s
CONE_HALF_DEG = 20.0


# --------------------------------------------------------------------------------------------
# Synthetic ground truth
# --------------------------------------------------------------------------------------------


def _flatspin(t, rate_deg_s, tilt_deg=0.0):
    """Symmetry axis spinning in the (possibly tilted) image plane: θ_in grows linearly."""
    r0 = rot_x(-np.pi / 2)  # body +z -> camera +y (image down)
    r = rot_x(np.radians(tilt_deg)) @ rot_z(np.radians(rate_deg_s * t)) @ r0
    return matrix_to_quat(r)


def _conic(t, omega):
    """Axis precessing on a 20° cone about image-down, with spin about the axis."""
    r0 = rot_x(-np.pi / 2)
    tilt = rot_x(np.radians(CONE_HALF_DEG))
    prec = np.stack([axis_angle_to_quat(np.array([0.0, 1.0, 0.0]), omega * tt) for tt in np.atleast_1d(t)])
    from h2a_dataset.rotations import quat_to_matrix

    r = quat_to_matrix(prec) @ (tilt @ r0) @ rot_z(0.3 * np.atleast_1d(t))
    return matrix_to_quat(r)


SEQS = {
    "flatspin_a": lambda t, s=1.0: _flatspin(t, FLAT_RATE * s),
    "flatspin_b": lambda t, s=1.0: _flatspin(t, -4.0 * s, tilt_deg=25.0),
    "conic": lambda t, s=1.0: _conic(t, CONE_OMEGA * s),
}


def make_frames(n=N_PER_SEQ, configs=("flatspin_a", "flatspin_b", "conic")) -> pd.DataFrame:
    rows = []
    for cfg in configs:
        t = np.arange(n) * DT
        q = SEQS[cfg](t)
        enc = encode_paper_vector(q)
        tr = np.stack([0.3 * np.sin(t / 7), 0.2 * np.cos(t / 5), 30.0 + 20.0 * t / t[-1]], axis=1)
        for i in range(n):
            rows.append({
                "frame_id": f"{cfg}-C-{i:06d}", "sequence_id": f"{cfg}-C", "tumble": cfg, "sun_case": "C",
                "split": "test", "frame_index": i, "time_s": t[i], "q_cam_from_body": q[i],
                "t_cam_body_m": tr[i], "theta_in_deg": enc["theta_in_deg"][i],
                "theta_out_deg": enc["theta_out_deg"][i], "pitch_deg": enc["pitch_deg"][i],
                "roll_deg": enc["roll_deg"][i], "yaw_deg": enc["yaw_deg"][i], "quadrant": enc["quadrant"][i],
                "in_eclipse": bool(i % 50 < 5), "omega_body_rad_s": np.array([0.0, 0.1, 0.0]),
                "target_distance_m": float(np.linalg.norm(tr[i])), "q_hill_from_body": q[i],
            })
    return pd.DataFrame(rows)


@pytest.fixture(scope="module")
def labels(tmp_path_factory):
    path = tmp_path_factory.mktemp("labels") / "labels.parquet"
    S.write_labels(make_frames(), path)
    return S.load_labels(path)


@pytest.fixture(scope="module")
def small_labels(tmp_path_factory):
    path = tmp_path_factory.mktemp("labels") / "small.parquet"
    S.write_labels(make_frames(n=6), path)
    return S.load_labels(path)


def pose_sub(labels, q=None, t=None, list_form=False) -> pd.DataFrame:
    q = np.stack(labels["q_cam_from_body"]) if q is None else q
    t = np.stack(labels["t_cam_body_m"]) if t is None else t
    if list_form:
        return pd.DataFrame({"frame_id": labels["frame_id"], "q_cam_from_body": list(q), "t_cam_body_m": list(t)})
    return pd.DataFrame({"frame_id": labels["frame_id"], "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3],
                         "tx": t[:, 0], "ty": t[:, 1], "tz": t[:, 2]})


def angles_sub(labels, quadrant=True) -> pd.DataFrame:
    d = {"frame_id": labels["frame_id"]}
    for c in ("theta_in_deg", "theta_out_deg", "pitch_deg", "roll_deg", "yaw_deg"):
        d[c] = labels[c].to_numpy()
    if quadrant:
        quad = np.stack(labels["quadrant"])
        d.update(quadrant_x=quad[:, 0], quadrant_y=quad[:, 1], quadrant_z=quad[:, 2])
    return pd.DataFrame(d)


def body_rot(labels, axis, deg):
    """q ⊗ dq: the predicted pose rotated by ``deg`` about a body axis."""
    q = np.stack(labels["q_cam_from_body"])
    dq = axis_angle_to_quat(np.asarray(axis, dtype=float), np.radians(deg))
    return quat_multiply(q, np.broadcast_to(dq, q.shape))


def problems_of(excinfo):
    return excinfo.value.problems


# --------------------------------------------------------------------------------------------
# Labels
# --------------------------------------------------------------------------------------------


def test_write_labels_columns_and_types(tmp_path):
    path = S.write_labels(make_frames(n=4), tmp_path / "l.parquet")
    schema = pq.read_schema(path)
    assert schema.names == list(S.LABEL_COLUMNS)
    assert schema.field("q_cam_from_body").type == pa.list_(pa.float64(), 4)
    assert schema.field("quadrant").type == pa.list_(pa.int8(), 3)
    assert "target_distance_m" not in schema.names


def test_write_labels_missing_column(tmp_path):
    with pytest.raises(ValueError, match="omega_body_rad_s"):
        S.write_labels(make_frames(n=3).drop(columns=["omega_body_rad_s"]), tmp_path / "x.parquet")


def test_strip_labels_dataframe_and_arrow():
    frames = make_frames(n=3)
    public = S.strip_labels(frames)
    assert not set(S.HIDDEN_COLUMNS) & set(public.columns)
    for keep in ("frame_id", "sequence_id", "tumble", "time_s", "in_eclipse"):
        assert keep in public.columns
    schema = arrow_schema(with_images=False)
    table = pa.Table.from_pylist([{k: None for k in schema.names}], schema=schema)
    out = S.strip_labels(table)
    assert isinstance(out, pa.Table)
    assert not set(S.HIDDEN_COLUMNS) & set(out.column_names)
    feats = json.loads(out.schema.metadata[b"huggingface"])["info"]["features"]
    assert set(feats) == set(out.column_names)


# --------------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("form", ["cols", "list", "angles"])
def test_ground_truth_scores_zero(labels, form):
    sub = {"cols": lambda: pose_sub(labels), "list": lambda: pose_sub(labels, list_form=True),
           "angles": lambda: angles_sub(labels)}[form]()
    r = S.score(sub, labels)
    for block in [r["overall"], *r["per_config"].values()]:
        assert block["axis_error_deg_mean"] == pytest.approx(0.0, abs=1e-6)
        assert block["theta_in_rmse_deg"] == pytest.approx(0.0, abs=1e-6)
        assert block["theta_out_rmse_deg"] == pytest.approx(0.0, abs=1e-6)
        assert block["spec_score"] == 0.0
        assert block["motion_error_mean"] == pytest.approx(0.0, abs=1e-9)
    assert r["overall"]["n_frames"] == 3 * N_PER_SEQ
    assert {k: v["n_frames"] for k, v in r["per_config"].items()} == {c: N_PER_SEQ for c in SEQS}
    assert r["meta"]["spec_includes_position"] is (form != "angles")
    json.dumps(r, allow_nan=False)


def test_one_degree_rotation(labels):
    r = S.score(pose_sub(labels, q=body_rot(labels, [1.0, 0.0, 0.0], 1.0)), labels)
    o = r["overall"]
    assert o["orientation_error_deg_mean"] == pytest.approx(1.0, abs=1e-9)
    assert o["spec_orientation_score"] == pytest.approx(math.radians(1.0), abs=1e-12)
    assert o["spec_score"] == pytest.approx(math.radians(1.0), abs=1e-12)  # translation exact
    assert o["axis_error_deg_mean"] == pytest.approx(1.0, abs=1e-9)  # a tilt moves the axis


def test_axis_error_ignores_roll_about_the_axis(labels):
    r = S.score(pose_sub(labels, q=body_rot(labels, [0.0, 0.0, 1.0], 37.0)), labels)
    assert r["overall"]["orientation_error_deg_mean"] == pytest.approx(37.0, abs=1e-9)
    assert r["overall"]["axis_error_deg_mean"] == pytest.approx(0.0, abs=1e-9)
    assert r["overall"]["theta_in_rmse_deg"] == pytest.approx(0.0, abs=1e-9)


def test_axis_error_counts_a_tilt(labels):
    r = S.score(pose_sub(labels, q=body_rot(labels, [0.6, 0.8, 0.0], 5.0)), labels)
    assert r["overall"]["axis_error_deg_mean"] == pytest.approx(5.0, abs=1e-9)


def test_flipped_axis_is_180(labels):
    r = S.score(pose_sub(labels, q=body_rot(labels, [1.0, 0.0, 0.0], 180.0)), labels)
    assert r["overall"]["axis_error_deg_mean"] == pytest.approx(180.0, abs=1e-9)
    # θ_in/θ_out are arctan values: a flipped axis has the same angles
    assert r["overall"]["theta_in_rmse_deg"] == pytest.approx(0.0, abs=1e-6)
    sub = angles_sub(labels)
    for c in ("quadrant_x", "quadrant_y", "quadrant_z"):
        sub[c] = -sub[c]
    assert S.score(sub, labels)["overall"]["axis_error_deg_mean"] == pytest.approx(180.0, abs=1e-9)


def test_one_percent_translation_error(labels):
    t = np.stack(labels["t_cam_body_m"]) * 1.01
    o = S.score(pose_sub(labels, t=t), labels)["overall"]
    assert o["position_error_mean"] == pytest.approx(0.01, abs=1e-12)
    assert o["spec_position_score"] == pytest.approx(0.01, abs=1e-12)
    assert o["spec_score"] == pytest.approx(0.01, abs=1e-12)


@pytest.mark.parametrize("deg,expected", [(0.168, 0.0), (0.170, math.radians(0.170))])
def test_orientation_floor(labels, deg, expected):
    o = S.score(pose_sub(labels, q=body_rot(labels, [0.0, 1.0, 0.0], deg)), labels)["overall"]
    assert o["spec_orientation_score"] == pytest.approx(expected, abs=1e-12)
    assert o["orientation_error_deg_mean"] == pytest.approx(deg, abs=1e-9)  # raw error is not floored


@pytest.mark.parametrize("rel,expected", [(0.002, 0.0), (0.0022, 0.0022)])
def test_position_floor(labels, rel, expected):
    t = np.stack(labels["t_cam_body_m"]) * (1.0 + rel)
    o = S.score(pose_sub(labels, t=t), labels)["overall"]
    assert o["spec_position_score"] == pytest.approx(expected, abs=1e-12)
    assert o["position_error_mean"] == pytest.approx(rel, abs=1e-12)


def test_spec_without_translation_is_orientation_only(labels):
    sub = pose_sub(labels, q=body_rot(labels, [1.0, 0.0, 0.0], 2.0)).drop(columns=["tx", "ty", "tz"])
    r = S.score(sub, labels)
    assert r["meta"]["spec_includes_position"] is False
    assert r["overall"]["spec_position_score"] is None
    assert r["overall"]["spec_score"] == pytest.approx(math.radians(2.0), abs=1e-12)


def test_wrap_deg_180():
    np.testing.assert_allclose(S.wrap_deg_180([179.0, -179.0, 90.0, -90.0, 181.0, 0.0, 360.5]),
                               [-1.0, 1.0, -90.0, -90.0, 1.0, 0.0, 0.5], atol=1e-12)


def test_theta_rmse_handles_the_arctan_wrap(labels):
    sub = angles_sub(labels)
    # predictions 1° and 2° ahead, kept in the arctan range: near +90° they come out near −90°
    sub["theta_in_deg"] = ((sub["theta_in_deg"] + 1.0 + 90.0) % 180.0) - 90.0
    sub["theta_out_deg"] = ((sub["theta_out_deg"] + 2.0 + 90.0) % 180.0) - 90.0
    crossed = np.abs(sub["theta_in_deg"] - labels["theta_in_deg"]) > 90
    assert crossed.sum() >= 3  # the flatspins cross the ±90° wrap several times
    o = S.score(sub, labels)["overall"]
    assert o["theta_in_rmse_deg"] == pytest.approx(1.0, abs=1e-9)
    assert o["theta_out_rmse_deg"] == pytest.approx(2.0, abs=1e-9)


def test_axis_error_helper():
    a = np.array([[0.0, 0.0, 1.0]] * 3)
    b = np.array([[0.0, 0.0, 1.0], [0.0, math.sin(math.radians(1e-4)), math.cos(math.radians(1e-4))], [0.0, 0.0, -1.0]])
    np.testing.assert_allclose(S.axis_error_deg(a, b), [0.0, 1e-4, 180.0], rtol=1e-9, atol=1e-12)


def test_angles_form_without_quadrant_warns(labels):
    r = S.score(angles_sub(labels, quadrant=False), labels)
    assert r["meta"]["quadrant_given"] is False
    assert any("quadrant" in w for w in r["warnings"])


def test_depth_bins_partition_frames(labels):
    r = S.score(pose_sub(labels), labels)
    assert len(r["by_depth"]) == 3
    assert sum(b["n_frames"] for b in r["by_depth"]) == r["overall"]["n_frames"]
    assert r["by_depth"][0]["min_m"] < r["by_depth"][-1]["max_m"]


def test_model_size_in_meta(labels):
    assert S.score(pose_sub(labels), labels, model_size_bytes=1234)["meta"]["model_size_bytes"] == 1234
    with pytest.raises(ValueError):
        S.score(pose_sub(labels), labels, model_size_bytes=-1)


def test_config_restricts_frames(labels):
    sub = pose_sub(labels)
    conic = sub[labels["tumble"].to_numpy() == "conic"]
    r = S.score(conic, labels, config="conic")
    assert list(r["per_config"]) == ["conic"] and r["overall"]["n_frames"] == N_PER_SEQ


# --------------------------------------------------------------------------------------------
# Motion
# --------------------------------------------------------------------------------------------


def _time_scaled_sub(labels, scale):
    """A pose submission whose every sequence moves ``scale`` times as fast as the truth."""
    q = np.empty((len(labels), 4))
    for cfg, fn in SEQS.items():
        idx = np.flatnonzero(labels["tumble"].to_numpy() == cfg)
        q[idx] = fn(labels["time_s"].to_numpy()[idx], scale)
    return pose_sub(labels, q=q)


def test_motion_rate_and_frequency_errors(labels):
    r = S.score(_time_scaled_sub(labels, 1.1), labels)
    seqs = r["per_sequence"]
    fa = seqs["flatspin_a-C"]
    assert fa["kind"] == "rate" and fa["dominant_angle"] == "theta_in_deg"
    rec = fa["angles"]["theta_in_deg"]
    assert rec["true_rate_deg_s"] == pytest.approx(FLAT_RATE, rel=1e-6)
    assert rec["pred_rate_deg_s"] == pytest.approx(1.1 * FLAT_RATE, rel=1e-6)
    assert fa["motion_error"] == pytest.approx(0.1, rel=1e-4)
    # tilted spin plane: θ_in is periodic but not linear, so over 2.7 half-turns only ≈ 0.1
    assert seqs["flatspin_b-C"]["motion_error"] == pytest.approx(0.1, abs=0.01)
    co = seqs["conic-C"]
    assert co["kind"] == "sinusoid"
    true = co["angles"][co["dominant_angle"]]["true"]
    assert true["b_rad_s"] == pytest.approx(CONE_OMEGA, rel=2e-3)
    assert co["motion_error"] == pytest.approx(0.1, abs=5e-3)
    assert r["per_config"]["conic"]["motion_error_mean"] == pytest.approx(co["motion_error"])
    assert r["overall"]["motion_error_mean"] == pytest.approx(
        np.mean([s["motion_error"] for s in seqs.values()]))
    assert r["meta"]["motion_fit"] == "h2a_dataset.motion"


def test_motion_reversed_rate_is_error_two(labels):
    sub = _time_scaled_sub(labels, -1.0)
    assert S.score(sub, labels)["per_sequence"]["flatspin_a-C"]["motion_error"] == pytest.approx(2.0, rel=1e-6)


def test_motion_constant_prediction_scores_one(labels):
    sub = angles_sub(labels)
    sub["theta_in_deg"], sub["theta_out_deg"] = 10.0, -5.0
    r = S.score(sub, labels)
    for seq in r["per_sequence"].values():
        assert seq["motion_error"] == pytest.approx(1.0, abs=1e-9)
    assert "frequency 0" in r["per_sequence"]["conic-C"]["angles"][r["per_sequence"]["conic-C"]["dominant_angle"]]["note"]


def test_sine_params_canonical():
    class F:
        a, b, c, d = -3.0, -0.5, 0.2, 1.0

    p = S._sine_params(F)
    t = np.linspace(0, 10, 7)
    np.testing.assert_allclose(p["a_deg"] * np.sin(p["b_rad_s"] * t + p["c_rad"]) + p["d_deg"],
                               F.a * np.sin(F.b * t + F.c) + F.d, atol=1e-12)
    assert p["a_deg"] > 0 and p["b_rad_s"] > 0


def test_motion_backend_reported(labels):
    name = S._motion_backend()[2]
    assert S.score(pose_sub(labels), labels)["meta"]["motion_fit"] == name


# --------------------------------------------------------------------------------------------
# Validation: every problem with its row
# --------------------------------------------------------------------------------------------


def _refuse(sub, labels, **kw):
    with pytest.raises(S.SubmissionError) as ei:
        S.score(sub, labels, **kw)
    return problems_of(ei)


def _has(problems, row=None, column=None, text=""):
    return any((p.row == row) and (column is None or p.column == column) and text in p.message for p in problems)


def test_missing_frame(small_labels):
    sub = pose_sub(small_labels).drop(index=2)
    probs = _refuse(sub, small_labels)
    fid = small_labels["frame_id"][2]
    assert _has(probs, None, "frame_id", f"missing prediction for frame_id {fid!r}")
    assert len(probs) == 1


def test_duplicate_frame(small_labels):
    sub = pose_sub(small_labels)
    sub = pd.concat([sub, sub.iloc[[2]]], ignore_index=True)
    probs = _refuse(sub, small_labels)
    assert _has(probs, len(sub), "frame_id", "duplicate frame_id") and _has(probs, len(sub), None, "first at row 3")


def test_unknown_frame(small_labels):
    sub = pose_sub(small_labels)
    sub.loc[4, "frame_id"] = "nope-000001"
    probs = _refuse(sub, small_labels)
    assert _has(probs, 5, "frame_id", "unknown frame_id 'nope-000001'")
    assert _has(probs, None, "frame_id", "missing prediction")


@pytest.mark.parametrize("value,text", [(np.nan, "missing value"), (np.inf, "non-finite"), (-np.inf, "non-finite")])
def test_nan_inf(small_labels, value, text):
    sub = pose_sub(small_labels)
    sub.loc[6, "qx"] = value
    sub.loc[8, "tz"] = value
    probs = _refuse(sub, small_labels)
    assert _has(probs, 7, "qx", text) and _has(probs, 9, "tz", text)


def test_quaternion_norm(small_labels):
    sub = pose_sub(small_labels)
    q = sub[["qw", "qx", "qy", "qz"]].to_numpy().copy()
    sub.loc[3, ["qw", "qx", "qy", "qz"]] = q[3] * 1.01
    sub.loc[5, ["qw", "qx", "qy", "qz"]] = q[5] * 0.0
    probs = _refuse(sub, small_labels)
    assert _has(probs, 4, None, "quaternion norm 1.01") and _has(probs, 6, None, "quaternion norm 0")
    ok = pose_sub(small_labels)
    ok[["qw", "qx", "qy", "qz"]] = q * 1.0009  # within tolerance: normalised
    assert S.score(ok, small_labels)["overall"]["orientation_error_deg_mean"] == pytest.approx(0.0, abs=1e-6)


def test_missing_and_unknown_columns(small_labels):
    probs = _refuse(pose_sub(small_labels).drop(columns=["qz"]).rename(columns={"tx": "t_x"}), small_labels)
    assert _has(probs, None, None, "qz missing")
    assert _has(probs, None, "t_x", "unknown column")
    assert _has(probs, None, None, "translation")
    probs = _refuse(pose_sub(small_labels).drop(columns=["frame_id"]), small_labels)
    assert _has(probs, None, "frame_id", "missing column")
    probs = _refuse(pd.DataFrame({"frame_id": small_labels["frame_id"]}), small_labels)
    assert _has(probs, None, None, "no prediction columns")
    sub = angles_sub(small_labels).rename(columns={"theta_in_deg": "theta_in"})
    probs = _refuse(sub, small_labels)
    assert _has(probs, None, "theta_in", "did you mean 'theta_in_deg'")
    assert _has(probs, None, "theta_in_deg", "missing column")


def test_both_forms_refused(small_labels):
    sub = pose_sub(small_labels)
    sub["theta_in_deg"] = 0.0
    assert _has(_refuse(sub, small_labels), None, None, "not both")


def test_wrong_config(small_labels):
    sub = pose_sub(small_labels)
    probs = _refuse(sub, small_labels, config="conic")
    tumble = small_labels["tumble"].to_numpy()
    flat_rows = np.flatnonzero(tumble != "conic") + 1
    assert all(_has(probs, int(r), "frame_id", "not 'conic'") for r in flat_rows)
    assert len(probs) == len(flat_rows)
    assert _has(_refuse(sub, small_labels, config="spiral"), None, None, "unknown config 'spiral'")
    sub = pose_sub(small_labels)
    sub["tumble"] = small_labels["tumble"].to_numpy()
    sub.loc[1, "tumble"] = "conic"
    assert _has(_refuse(sub, small_labels), 2, "tumble", "wrong config")


def test_angle_values(small_labels):
    sub = angles_sub(small_labels)
    sub["pitch_deg"] = sub["pitch_deg"].astype(object)
    sub.loc[0, "theta_in_deg"] = 95.0
    sub.loc[2, "quadrant_y"] = 0
    sub.loc[3, "pitch_deg"] = "x"
    probs = _refuse(sub, small_labels)
    assert _has(probs, 1, "theta_in_deg", "outside the arctan range")
    assert _has(probs, 3, "quadrant_y", "+1 or -1")
    assert _has(probs, 4, "pitch_deg", "not a number")


def test_all_problems_reported_at_once(small_labels):
    sub = pose_sub(small_labels)
    sub.loc[0, "qw"] = np.nan
    sub.loc[1, "frame_id"] = "bogus"
    sub["ty"] = sub["ty"].astype(object)
    sub.loc[2, "ty"] = "abc"
    sub["extra"] = 1
    probs = _refuse(sub, small_labels)
    assert _has(probs, 1, "qw") and _has(probs, 2, "frame_id") and _has(probs, 3, "ty", "not a number")
    assert _has(probs, None, "extra", "unknown column")
    # rows come after the whole-file problems, in row order
    rows = [p.row for p in probs if p.row is not None]
    assert rows == sorted(rows)


def _csv(df) -> bytes:
    return df.to_csv(index=False).encode()


def test_csv_and_parquet_files(small_labels, tmp_path):
    sub = pose_sub(small_labels)
    (tmp_path / "s.csv").write_bytes(_csv(sub))
    sub.to_parquet(tmp_path / "s.parquet")
    for f in ("s.csv", "s.parquet"):
        r = S.score(tmp_path / f, small_labels)
        assert r["overall"]["spec_score"] == 0.0 and len(r["meta"]["submission_sha256"]) == 64
    lst = pose_sub(small_labels, list_form=True)
    lst.to_parquet(tmp_path / "l.parquet")
    assert S.score(tmp_path / "l.parquet", small_labels)["overall"]["spec_score"] == 0.0
    # a list column written as text in CSV
    text = lst.assign(q_cam_from_body=[json.dumps(list(map(float, q))) for q in lst["q_cam_from_body"]],
                      t_cam_body_m=[json.dumps(list(map(float, t))) for t in lst["t_cam_body_m"]])
    assert S.score(_csv(text), small_labels)["overall"]["spec_score"] == 0.0


def test_csv_row_numbers(small_labels):
    lines = _csv(pose_sub(small_labels)).decode().splitlines()
    parts = lines[4].split(",")  # line 5 of the file = data row 4
    parts[1] = "oops"
    lines[4] = ",".join(parts)
    probs = _refuse("\n".join(lines).encode(), small_labels)
    assert _has(probs, 4, "qw", "not a number: 'oops'")
    assert _has(_refuse(pose_sub(small_labels).to_csv().encode(), small_labels), None, None, "index=False")


def test_unreadable_inputs(small_labels, tmp_path):
    for bad in (b"", b"PAR1garbage", b"\xff\xfe\x00bad", b"a,b\n1,2,3,4\n"):
        with pytest.raises(S.SubmissionError):
            S.score(bad, small_labels)
    with pytest.raises(S.SubmissionError, match="cannot read"):
        S.score(tmp_path / "absent.csv", small_labels)


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------


def test_score_main_writes_json(labels, tmp_path, capsys):
    lab = tmp_path / "labels.parquet"
    S.write_labels(labels, lab)
    (tmp_path / "sub.csv").write_bytes(_csv(pose_sub(labels, q=body_rot(labels, [1, 0, 0], 1.0))))
    out = tmp_path / "res" / "result.json"
    rc = S.score_main([str(tmp_path / "sub.csv"), "--labels", str(lab), "--out", str(out), "--model-size-bytes", "77"])
    assert rc == 0
    res = json.loads(out.read_text())
    assert res["format"] == S.RESULT_FORMAT and res["meta"]["model_size_bytes"] == 77
    assert res["overall"]["axis_error_deg_mean"] == pytest.approx(1.0, abs=1e-9)
    text = capsys.readouterr().out
    assert "overall" in text and "flatspin_a" in text and "conic" in text


def test_score_main_refuses_with_rows(small_labels, tmp_path, capsys):
    lab = tmp_path / "labels.parquet"
    S.write_labels(small_labels, lab)
    big = pd.concat([pose_sub(small_labels)] * 5, ignore_index=True)  # 72 duplicate rows
    big.loc[0, "qx"] = np.nan
    (tmp_path / "sub.csv").write_bytes(_csv(big))
    rc = S.score_main([str(tmp_path / "sub.csv"), "--labels", str(lab), "--out", str(tmp_path / "r.json")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "row 1, column 'qx'" in err and "row 19, column 'frame_id': duplicate" in err
    n_listed = sum(1 for line in err.splitlines() if line.startswith("  row"))
    assert n_listed == S.MAX_PRINTED_PROBLEMS
    assert f"and {72 + 1 - S.MAX_PRINTED_PROBLEMS} more" in err
    assert not (tmp_path / "r.json").exists()
    assert S.score_main([str(tmp_path / "sub.csv"), "--labels", str(lab), "--config", "bogus"]) == 2
    assert S.score_main(["--labels"]) == 2
    assert S.score_main([str(tmp_path / "sub.csv"), "--labels", str(tmp_path / "none.parquet")]) == 1


# --------------------------------------------------------------------------------------------
# Fuzzing: nothing but SubmissionError may escape
# --------------------------------------------------------------------------------------------

_COLS = ["frame_id", "qw", "qx", "qy", "qz", "tx", "ty", "tz", "q_cam_from_body", "t_cam_body_m", "theta_in_deg",
         "theta_out_deg", "pitch_deg", "roll_deg", "yaw_deg", "quadrant_x", "quadrant_y", "quadrant_z", "quadrant",
         "tumble", "sequence_id", "time_s", "bogus", "", "Unnamed: 0"]


def _fuzz_score(source, labels):
    try:
        r = S.score(source, labels)
    except S.SubmissionError as e:
        assert e.problems and all(isinstance(p, S.Problem) for p in e.problems)
        return
    json.dumps(r, allow_nan=False)


@FUZZ
@given(data=st.binary(max_size=400))
def test_fuzz_bytes(small_labels, data):
    _fuzz_score(data, small_labels)
    _fuzz_score(b"PAR1" + data, small_labels)


def _cell(ids):
    return st.one_of(
        st.sampled_from(ids), st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.integers(-3, 3).map(str), st.sampled_from(["", "nan", "inf", "[1,0,0,0]", "[0, 0, 40]", "(1 0 0)", "1e400",
                                                       '"a,b"', "-1", "1", "90", "-90.0"]),
        st.text(max_size=8),
    )


@FUZZ
@given(data=st.data())
def test_fuzz_csv_text(small_labels, data):
    ids = list(small_labels["frame_id"])
    header = data.draw(st.lists(st.sampled_from(_COLS), min_size=0, max_size=6))
    nrows = data.draw(st.integers(0, 8))
    rows = [[data.draw(_cell(ids)) for _ in header] for _ in range(nrows)]
    sep = data.draw(st.sampled_from([",", ", ", ";"]))
    text = "\n".join([sep.join(header)] + [sep.join(r) for r in rows])
    _fuzz_score(text.encode("utf-8", "surrogatepass") if data.draw(st.booleans()) else text.encode("utf-8", "replace"),
                small_labels)


def _value(ids):
    return st.one_of(
        st.none(), st.booleans(), st.integers(-10**30, 10**30), st.floats(), st.text(max_size=6), st.sampled_from(ids),
        st.lists(st.floats(-2, 2), max_size=5), st.tuples(st.floats(), st.floats(), st.floats()),
        st.builds(lambda v: np.asarray(v), st.lists(st.floats(-2, 2), min_size=3, max_size=4)),
        st.complex_numbers(max_magnitude=2), st.dictionaries(st.text(max_size=2), st.integers(), max_size=2),
        st.binary(max_size=4),
    )


@FUZZ
@given(data=st.data())
def test_fuzz_dataframes(small_labels, data):
    ids = list(small_labels["frame_id"])
    cols = data.draw(st.lists(st.one_of(st.sampled_from(_COLS), st.integers(0, 3)), max_size=6))
    n = data.draw(st.integers(0, 6))
    columns = {}
    for c in cols:
        columns[c] = [data.draw(_value(ids)) for _ in range(n)]
    try:
        df = pd.DataFrame({k: pd.Series(v, dtype=object) for k, v in columns.items()})
    except Exception:  # noqa: BLE001 - not every drawn dict is a frame; that is not the scorer's problem
        return
    if data.draw(st.booleans()) and len(df.columns):
        df = df.infer_objects()
    _fuzz_score(df, small_labels)


@FUZZ
@given(data=st.data())
def test_fuzz_near_valid(small_labels, data):
    """Valid submissions with a few cells replaced: scored or refused, nothing else."""
    form = data.draw(st.sampled_from(["pose", "angles"]))
    sub = (pose_sub(small_labels) if form == "pose" else angles_sub(small_labels)).astype(object)
    for _ in range(data.draw(st.integers(0, 4))):
        r = data.draw(st.integers(0, len(sub) - 1))
        c = data.draw(st.sampled_from(list(sub.columns)))
        sub.iat[r, sub.columns.get_loc(c)] = data.draw(_value(list(small_labels["frame_id"])))
    if data.draw(st.booleans()):
        sub = sub.drop(index=data.draw(st.integers(0, len(sub) - 1)))
    _fuzz_score(sub, small_labels)
    if data.draw(st.booleans()):
        _fuzz_score(sub.to_csv(index=False).encode(), small_labels)
    else:
        buf = io.BytesIO()
        try:
            sub.to_parquet(buf)
        except Exception:  # noqa: BLE001 - pyarrow cannot store every mixed object column
            return
        _fuzz_score(buf.getvalue(), small_labels)


def test_docs_examples_are_valid_submissions():
    """The CSV examples of docs/scoring.md parse, validate and match the synthetic truth."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "scoring.md").read_text()
    blocks = re.findall(r"```csv\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 2
    frames = make_frames(n=2)
    for block in blocks:
        sub = S.read_submission(block.encode())
        lab = frames[frames["frame_id"].isin(sub["frame_id"])].reset_index(drop=True)
        assert len(lab) == len(sub) == 2
        r = S.score(block.encode(), lab)
        assert r["overall"]["axis_error_deg_mean"] < 1e-4
        assert r["overall"]["spec_score"] < 1e-3


def test_with_a_planned_frame_table(tiny_cfg, tmp_path):
    """write_labels / strip_labels / score on the generator's own (planned) test split."""
    import pyarrow.compute as pc

    from generator.plan import plan_frames

    table = plan_frames(tiny_cfg)
    test = table.filter(pc.equal(table.column("split"), "test"))
    path = S.write_labels(test, tmp_path / "labels" / "test.parquet")
    assert pq.read_schema(path).names == list(S.LABEL_COLUMNS)
    public = S.strip_labels(test)
    assert public.num_rows == test.num_rows and not set(S.HIDDEN_COLUMNS) & set(public.column_names)
    lab = S.load_labels(path)
    r = S.score(pose_sub(lab), path)
    assert r["overall"]["spec_score"] == 0.0 and r["overall"]["n_frames"] == test.num_rows
    assert set(r["per_config"]) == set(test.column("tumble").to_pylist())
    # a 4-parameter sinusoid on this split's 7 frames amplifies the 1e-14 differences between
    # angles recomputed from the quaternions and the stored ones to ~1e-6
    assert all(s["motion_error"] == pytest.approx(0.0, abs=1e-5) for s in r["per_sequence"].values())
    r = S.score(pose_sub(lab, q=body_rot(lab, [0.0, 1.0, 0.0], 1.0)), path)
    assert r["overall"]["axis_error_deg_mean"] == pytest.approx(1.0, abs=1e-9)
    assert len(r["meta"]["labels_sha256"]) == 64
