"""Real Cycles renders at tens of pixels: labels match pixels, Blender holds the plan."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy", reason="the render extra (bpy==5.0.1) is not installed")

from generator.blender_scene import H2AScene  # noqa: E402
from generator.config import RenderConfig  # noqa: E402
from generator.geometry import surface_points  # noqa: E402
from h2a_dataset.camera import intrinsics_from_fov, project_body_points  # noqa: E402
from h2a_dataset.rotations import axis_angle_to_quat, quat_multiply  # noqa: E402

W = H = 48
K = intrinsics_from_fov(W, H, 20.0)
SURF = surface_points(96, max_step_m=0.05)


@pytest.fixture(scope="module")
def scene():
    s = H2AScene(RenderConfig(samples=4, max_bounces=2), W, H)
    yield s
    s.close()


def _row(q, t, sun=(0.0, -0.3, -1.0), eclipse=False):
    sun = np.asarray(sun, float)
    return {"frame_id": "t", "q_cam_from_body": np.asarray(q, float), "t_cam_body_m": np.asarray(t, float),
            "sun_dir_cam": sun / np.linalg.norm(sun), "in_eclipse": eclipse, "render_seed": 1, **K}


def _silhouette(q, t):
    px, z = project_body_points(SURF, np.asarray(q)[None], np.asarray(t)[None], **K)
    return px[0]


POSES = {
    "centred": (axis_angle_to_quat([1, 0, 0], np.radians(90)), [0.0, 0.0, 50.0]),
    "tilted": (quat_multiply(axis_angle_to_quat([0, 0, 1], 0.6), axis_angle_to_quat([1, 0, 0], 1.2)), [1.0, -2.0, 45.0]),
    "near_border": (axis_angle_to_quat([0, 1, 0], np.radians(90)), [6.5, 3.0, 50.0]),
    "far": (axis_angle_to_quat([1, 1, 0], 0.9), [0.0, 1.0, 300.0]),
}


@pytest.mark.parametrize("name", list(POSES))
def test_lit_pixels_inside_projected_silhouette_and_bbox_matches(scene, name):
    q, t = POSES[name]
    scene.apply(_row(q, t))
    fr = scene.render()
    px = _silhouette(q, t)
    # rasterise the projected silhouette conservatively: every pixel touched by a surface point
    sil = np.zeros((H, W), bool)
    ij = np.floor(px).astype(int)
    ok = (ij[:, 0] >= 0) & (ij[:, 0] < W) & (ij[:, 1] >= 0) & (ij[:, 1] < H)
    sil[ij[ok, 1], ij[ok, 0]] = True
    from scipy.ndimage import binary_dilation, binary_fill_holes

    sil = binary_dilation(binary_fill_holes(sil), iterations=1)
    lit = fr.rgb.max(axis=2) > 8
    assert lit.sum() > 0, "nothing lit"
    assert np.all(sil[lit]), f"{(~sil[lit]).sum()} lit pixels outside the projected silhouette"
    ys, xs = np.nonzero(fr.mask)
    lo = np.clip(px.min(axis=0), 0, [W, H])
    hi = np.clip(px.max(axis=0), 0, [W, H])
    got = np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)
    np.testing.assert_allclose(got, np.concatenate([lo, hi]), atol=1.0 if name != "far" else 1.5)


def test_a_conjugated_pose_is_caught(scene):
    # the test above can fail: the inverse rotation puts lit pixels outside the silhouette
    q, t = POSES["tilted"]
    scene.apply(_row(q, t))
    fr = scene.render()
    q_wrong = q * np.array([1, -1, -1, -1])
    px = _silhouette(q_wrong, t)
    lo, hi = px.min(axis=0), px.max(axis=0)
    ys, xs = np.nonzero(fr.mask)
    got = np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], float)
    assert np.max(np.abs(got - np.concatenate([lo, hi]))) > 2


def test_read_back_equals_plan_and_mismatch_is_an_error(scene):
    q, t = POSES["tilted"]
    row = _row(q, t)
    scene.apply(row)
    got = scene.read_back()
    from h2a_dataset.rotations import quat_to_matrix

    np.testing.assert_allclose(got["R_cam_from_body"], quat_to_matrix(q), atol=1e-5)
    np.testing.assert_allclose(got["t_cam_body_m"], t, atol=1e-4)
    np.testing.assert_allclose(got["sun_dir_cam"], row["sun_dir_cam"], atol=1e-5)
    scene.target.location.x += 0.5  # someone moves the target behind the plan's back
    with pytest.raises(RuntimeError, match="does not hold the plan"):
        scene.check(row)


def test_eclipse_frame_is_dark_and_sun_side_is_lit(scene):
    q, t = POSES["centred"]
    scene.apply(_row(q, t, eclipse=True))
    assert scene.render().rgb.max() == 0
    scene.apply(_row(q, t, sun=(0, 0, -1)))  # sun behind the camera
    front = scene.render().rgb.mean()
    scene.apply(_row(q, t, sun=(0, 0, 1)))   # sun behind the target
    back = scene.render().rgb.mean()
    assert front > 3 * back


def test_gpu_request_without_a_gpu_falls_back_to_cpu_with_a_log_line(capfd):
    s = H2AScene(RenderConfig(samples=2, device="GPU"), 16, 16)
    try:
        out = capfd.readouterr().out
        if s.device == "CPU":
            assert "falling back to CPU rendering" in out
        else:  # a machine with a GPU: the chosen device is announced
            assert f"rendering on {s.device}" in out
        q, t = POSES["centred"]
        s.apply(_row(q, t))
        assert s.render().mask.shape == (16, 16)
    finally:
        s.close()
