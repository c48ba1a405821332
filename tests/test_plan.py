"""The plan: columns, determinism, splits, consistency between columns."""
import numpy as np
import pyarrow as pa
import pytest

from generator.config import load_config
from generator.plan import plan_frames, table_to_frame
from h2a_dataset.paper_vector import encode_paper_vector
from h2a_dataset.rotations import quat_rotate
from h2a_dataset.schema import PLAN_COLUMNS, arrow_schema


@pytest.fixture(scope="module")
def mini():
    return load_config("mini")


@pytest.fixture(scope="module")
def table(mini):
    return plan_frames(mini)


def test_columns_are_exactly_the_schema(table):
    assert table.schema.names == list(PLAN_COLUMNS)
    assert table.schema.equals(arrow_schema(with_images=False), check_metadata=False)


def test_same_config_same_table(mini, table):
    again = plan_frames(mini)
    assert again.equals(table)


def test_seed_changes_the_random_parts_only(mini, table):
    other = plan_frames(load_config("mini", {"seed": 7}))
    assert other.column("time_s").equals(table.column("time_s"))
    assert not other.column("t_cam_body_m").equals(table.column("t_cam_body_m"))


def test_every_config_and_split_present_and_test_follows_validation(table):
    df = table_to_frame(table)
    for config in ("flatspin_a", "flatspin_b", "conic"):
        d = df[df.tumble == config]
        assert set(d.split) == {"train", "validation", "test"}
        assert set(d[d.split == "train"].sun_case) == {"A", "B"}
        c = d[d.sun_case == "C"]
        assert c[c.split == "validation"].time_s.max() < c[c.split == "test"].time_s.min()
    assert df.frame_id.is_unique


def test_columns_agree_with_each_other(table):
    df = table_to_frame(table)
    q = np.stack(df.q_cam_from_body)
    t = np.stack(df.t_cam_body_m)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(t, axis=1), df.target_distance_m, rtol=1e-12)
    v = encode_paper_vector(q)
    np.testing.assert_allclose(v["theta_in_deg"], df.theta_in_deg)
    np.testing.assert_array_equal(v["quadrant"], np.stack(df.quadrant))
    # the sun vector in camera and body frames is the same direction
    sun_cam = np.stack(df.sun_dir_cam)
    np.testing.assert_allclose(quat_rotate(q, np.stack(df.sun_dir_body)), sun_cam, atol=1e-9)
    # the camera looks at the target: it is in front, near the image centre
    assert np.all(t[:, 2] > 0)
    kp = np.stack(df.keypoints_2d_px)
    assert kp.shape[1:] == (16, 2)
    assert np.all(df.visible_fraction > 0.9)
    # chaser distance equals target distance
    np.testing.assert_allclose(np.linalg.norm(np.stack(df.chaser_pos_hill_m), axis=1), df.target_distance_m)


def test_flatspin_angle_advances_at_one_degree_per_second(table):
    df = table_to_frame(table)
    d = df[df.sequence_id == "flatspin_a-A"]
    step = np.diff(d.theta_in_deg.values)
    step = (step + 90) % 180 - 90
    dt = np.diff(d.time_s.values)
    # the sign depends on the side the camera looks from; pointing jitter perturbs single steps
    np.testing.assert_allclose(abs(np.median(step / dt)), 1.0, atol=0.05)


def test_eclipse_skip_drops_dark_frames(mini):
    t = plan_frames(load_config("mini", {"render": {"eclipse": "render"},
                                         "simulation": {"start_at_eclipse_exit": False}}))
    assert pa.compute.any(t.column("in_eclipse")).as_py()
    t2 = plan_frames(load_config("mini", {"simulation": {"start_at_eclipse_exit": False}}))
    assert not pa.compute.any(t2.column("in_eclipse")).as_py()
