"""The frame table's columns: names, Arrow types and Hugging Face features, in one place.

The column names are the public interface (docs/schema.md); the planner, the writer, the
validator, the exporters and the scorer all take them from here.
"""
from __future__ import annotations

import json

import pyarrow as pa

__all__ = [
    "CONFIGS",
    "SPLITS",
    "SUN_CASES_TRAIN",
    "PLAN_COLUMNS",
    "IMAGE_COLUMNS",
    "arrow_schema",
    "hf_features_dict",
    "NUM_KEYPOINTS",
]

#: Dataset configs (the tumble cases); "all" is the union, listed first as the default.
CONFIGS = ("flatspin_a", "flatspin_b", "conic")
SPLITS = ("train", "validation", "test")
#: The paper trains on sun cases A and B and validates/tests on C.
SUN_CASES_TRAIN = ("A", "B")

#: Number of published 3D keypoints (generator/model keypoints.json has this many).
NUM_KEYPOINTS = 16

_F64 = pa.float64()
_F32 = pa.float32()


def _vec(n: int, t=_F64) -> pa.DataType:
    return pa.list_(t, n)


#: name -> (arrow type, HF feature dict, unit/frame doc)
PLAN_COLUMNS: dict[str, tuple[pa.DataType, dict, str]] = {}


def _col(name: str, typ: pa.DataType, doc: str) -> None:
    PLAN_COLUMNS[name] = (typ, _hf_of(typ), doc)


def _hf_of(typ: pa.DataType) -> dict:
    if pa.types.is_fixed_size_list(typ):
        return {"_type": "List", "feature": _hf_of(typ.value_type), "length": typ.list_size}
    if pa.types.is_string(typ):
        return {"_type": "Value", "dtype": "string"}
    if pa.types.is_timestamp(typ):
        return {"_type": "Value", "dtype": f"timestamp[{typ.unit}, tz={typ.tz}]"}
    if pa.types.is_boolean(typ):
        return {"_type": "Value", "dtype": "bool"}
    name = {"double": "float64", "float": "float32"}.get(str(typ), str(typ))
    return {"_type": "Value", "dtype": name}


_col("frame_id", pa.string(), "unique id '<config>-<sun_case>-<frame_index:06d>'")
_col("sequence_id", pa.string(), "'<config>-<sun_case>': one simulated tumble sequence")
_col("tumble", pa.string(), "tumble case = config name")
_col("sun_case", pa.string(), "sun case name (A, B, C)")
_col("split", pa.string(), "train / validation / test")
_col("frame_index", pa.int32(), "index of the frame within its sequence")
_col("time_s", _F64, "s since the sequence start")
_col("epoch_utc", pa.timestamp("us", tz="UTC"), "UTC epoch of the frame")
_col("q_cam_from_body", _vec(4), "[w,x,y,z], maps body vectors to the OpenCV camera frame")
_col("t_cam_body_m", _vec(3), "m, body origin (centre of mass) in the camera frame")
_col("q_hill_from_body", _vec(4), "[w,x,y,z], maps body vectors to the Hill (RSW) frame")
_col("omega_body_rad_s", _vec(3), "rad/s, body angular velocity relative to the Hill frame, in body axes")
_col("target_distance_m", _F64, "m, |t_cam_body_m|")
_col("theta_in_deg", _F64, "deg, Eq. 3: in-plane angle of the symmetry axis from image-down")
_col("theta_out_deg", _F64, "deg, Eq. 4: out-of-plane tilt of the symmetry axis")
_col("pitch_deg", _F64, "deg, Θ of R_body_from_paper = Rz(Ω)Ry(Θ)Rx(Ψ)")
_col("roll_deg", _F64, "deg, Ψ of R_body_from_paper")
_col("yaw_deg", _F64, "deg, Ω of R_body_from_paper (spin about the symmetry axis)")
_col("quadrant", _vec(3, pa.int8()), "±1 signs of the symmetry axis in the camera frame")
_col("sun_dir_cam", _vec(3), "unit vector towards the sun, camera frame")
_col("sun_dir_body", _vec(3), "unit vector towards the sun, body frame")
_col("sun_dir_eci", _vec(3), "unit vector towards the sun, TEME")
_col("in_eclipse", pa.bool_(), "target in Earth's cylindrical shadow")
_col("r_eci_m", _vec(3), "m, target position, TEME")
_col("v_eci_m_s", _vec(3), "m/s, target velocity, TEME")
_col("chaser_pos_hill_m", _vec(3), "m, camera position relative to the target, Hill (RSW) frame")
_col("fx_px", _F64, "px, focal length x")
_col("fy_px", _F64, "px, focal length y")
_col("cx_px", _F64, "px, principal point x (pixel (0,0) covers [0,1)x[0,1))")
_col("cy_px", _F64, "px, principal point y")
_col("width", pa.int32(), "px")
_col("height", pa.int32(), "px")
_col("keypoints_2d_px", pa.list_(_vec(2), NUM_KEYPOINTS), "px, projections of model/keypoints.json")
_col("bbox_xyxy_px", _vec(4), "px, [xmin, ymin, xmax, ymax] of the projected model (plan) or mask (render)")
_col("visible_fraction", _F64, "fraction of the projected model inside the image (plan); mask-based after render")
_col("render_samples", pa.int32(), "Cycles samples")
_col("render_seed", pa.int64(), "Cycles seed of this frame")

_IMAGE_TYPE = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
IMAGE_COLUMNS: dict[str, tuple[pa.DataType, dict, str]] = {
    "image": (_IMAGE_TYPE, {"_type": "Image"}, "PNG, RGB 8-bit"),
    "mask": (_IMAGE_TYPE, {"_type": "Image"}, "PNG, L 8-bit: 255 where the target is visible"),
}


def hf_features_dict(with_images: bool = True, with_mask: bool = True) -> dict:
    cols = dict(PLAN_COLUMNS)
    feats = {}
    if with_images:
        feats["image"] = IMAGE_COLUMNS["image"][1]
        if with_mask:
            feats["mask"] = IMAGE_COLUMNS["mask"][1]
    feats.update({k: v[1] for k, v in cols.items()})
    return feats


def arrow_schema(with_images: bool = True, with_mask: bool = True) -> pa.Schema:
    """Arrow schema with the HF features in the 'huggingface' metadata key."""
    fields = []
    if with_images:
        fields.append(pa.field("image", _IMAGE_TYPE))
        if with_mask:
            fields.append(pa.field("mask", _IMAGE_TYPE))
    fields += [pa.field(k, v[0]) for k, v in PLAN_COLUMNS.items()]
    meta = {"huggingface": json.dumps({"info": {"features": hf_features_dict(with_images, with_mask)}})}
    return pa.schema(fields).with_metadata(meta)
