"""SPEED+ and BOP exports convert back to the same pose and projections."""
import json

import numpy as np
import pytest

from h2a_dataset.export import export_bop, export_speedplus, iter_rows
from h2a_dataset.rotations import quat_to_matrix

pytest.importorskip("bpy", reason="the render extra (bpy==5.0.1) is not installed")


def slab_quat2dcm(q):
    """SPNv2's passive DCM (as in tpark94/spnv2 postprocess.quat2dcm), written out here."""
    q0, q1, q2, q3 = q
    return np.array([
        [2 * q0**2 - 1 + 2 * q1**2, 2 * q1 * q2 + 2 * q0 * q3, 2 * q1 * q3 - 2 * q0 * q2],
        [2 * q1 * q2 - 2 * q0 * q3, 2 * q0**2 - 1 + 2 * q2**2, 2 * q2 * q3 + 2 * q0 * q1],
        [2 * q1 * q3 + 2 * q0 * q2, 2 * q2 * q3 - 2 * q0 * q1, 2 * q0**2 - 1 + 2 * q3**2]])


def test_speedplus_export_reprojects_keypoints(tiny_dataset, tmp_path):
    out = export_speedplus(tiny_dataset, tmp_path / "speedplus", config="conic")
    cam = json.loads((out / "camera.json").read_text())
    kp = np.asarray(json.loads((tiny_dataset / "model" / "keypoints.json").read_text())["points_m"])
    rows = {r["frame_id"] + ".png": r for _, r in iter_rows(tiny_dataset, "conic")}
    test = json.loads((out / "test.json").read_text())
    assert len(test) == sum(1 for r in rows.values() if r["split"] == "test")
    k = np.asarray(cam["cameraMatrix"])
    for item in test:
        p_cam = kp @ slab_quat2dcm(item["q_vbs2tango_true"]) + np.asarray(item["r_Vo2To_vbs_true"])  # (DCMᵀ p)ᵀ
        uv = (p_cam @ k.T)[:, :2] / p_cam[:, 2:3]
        np.testing.assert_allclose(uv, np.asarray(rows[item["filename"]]["keypoints_2d_px"]), atol=1e-6)
        assert (out / "images" / item["filename"]).exists()


def test_bop_export_gives_the_same_pose(tiny_dataset, tmp_path):
    out = export_bop(tiny_dataset, tmp_path / "bop", config="flatspin_a")
    gt = json.loads((out / "train" / "000000" / "scene_gt.json").read_text())
    cams = json.loads((out / "train" / "000000" / "scene_camera.json").read_text())
    rows = [r for s, r in iter_rows(tiny_dataset, "flatspin_a") if s == "train" and r["sun_case"] == "A"]
    for r in rows:
        g = gt[str(r["frame_index"])][0]
        np.testing.assert_allclose(np.reshape(g["cam_R_m2c"], (3, 3)), quat_to_matrix(np.asarray(r["q_cam_from_body"])),
                                   atol=1e-12)
        np.testing.assert_allclose(np.asarray(g["cam_t_m2c"]) / 1000, r["t_cam_body_m"], atol=1e-12)
        assert cams[str(r["frame_index"])]["cam_K"][0] == r["fx_px"]
    info = json.loads((out / "models" / "models_info.json").read_text())
    assert 10500 < info["1"]["diameter"] < 12500  # ≈11 m stage, in mm
    assert (out / "train" / "000000" / "rgb" / f"{rows[0]['frame_index']:06d}.png").exists()
