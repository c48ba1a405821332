"""The H-IIA second stage as numbers: part profiles, tapes and keypoints in the body frame.

Pure numpy, so the planner can project keypoints and silhouettes without Blender, and the
Blender layer builds its meshes from exactly these profiles (one source of geometry).

Body frame B: origin at the estimated centre of mass, +z along the symmetry axis towards the
payload attach fitting (forward end), +x through the centre line of the first
surface-protection tape, y = z × x. Metres.

Dimensions from public sources (shared reference facts §1): ≈11 m long with the PAF, 4 m
diameter, LE-5B engine ≈2.7 m long with a bell exit of ≈1.7 m (computed from area ratio 110).
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from h2a_dataset.schema import NUM_KEYPOINTS

__all__ = ["PARTS", "Part", "TAPES", "KEYPOINTS", "KEYPOINT_NAMES", "surface_points", "keypoints_json",
           "LENGTH_M", "Z_COM_FROM_AFT_M", "BODY_RADIUS_M"]

BODY_RADIUS_M = 2.0
LENGTH_M = 11.0
# Rough mass model: 2.4 t tank shell centred at 6.35 m from the nozzle exit, 0.3 t engine at
# 1.5 m, 0.3 t PAF/avionics at 10.1 m  ->  centre of mass 6.24 m forward of the nozzle exit.
Z_COM_FROM_AFT_M = (2400 * 6.35 + 300 * 1.5 + 300 * 10.1) / 3000


@dataclass(frozen=True)
class Part:
    """A surface of revolution: (z from the nozzle exit [m], radius [m]) pairs, aft to forward."""

    name: str
    material: str
    profile: tuple[tuple[float, float], ...]
    closed_ends: bool = False

    def profile_body(self) -> np.ndarray:
        p = np.asarray(self.profile, dtype=np.float64)
        return np.stack([p[:, 0] - Z_COM_FROM_AFT_M, p[:, 1]], axis=1)


def _bell(n: int = 12) -> tuple[tuple[float, float], ...]:
    # Parabolic-ish bell from the exit (r = 0.85 m) to the throat (r = 0.09 m) over 2.0 m.
    s = np.linspace(0.0, 1.0, n)
    z = 2.0 * s
    r = 0.09 + 0.76 * (1 - s) ** 1.8
    return tuple((float(a), float(b)) for a, b in zip(z, r))


def _dome(z0: float, height: float, r0: float, n: int = 8, aft: bool = True) -> tuple[tuple[float, float], ...]:
    # Elliptical tank dome; aft domes bulge towards -z.
    a = np.linspace(0.0, np.pi / 2, n)
    z = z0 - height * np.cos(a) if aft else z0 + height * np.sin(a)
    r = r0 * np.sin(a) if aft else r0 * np.cos(a)
    pts = list(zip(z, r))
    return tuple((float(a), float(b)) for a, b in pts)


PARTS: tuple[Part, ...] = (
    Part("nozzle", "metal_nozzle", _bell()),
    Part("engine", "metal_engine", ((2.0, 0.30), (2.2, 0.42), (2.55, 0.42), (2.7, 0.25))),
    Part("thrust_cone", "metal_engine", ((2.6, 0.55), (3.4, 1.45))),
    Part("lox_dome", "foam", _dome(3.5, 1.0, BODY_RADIUS_M, aft=True)),
    Part("tank_body", "foam", ((3.5, BODY_RADIUS_M), (9.2, BODY_RADIUS_M))),
    Part("forward_dome", "foam", ((9.2, BODY_RADIUS_M), (9.45, 1.75), (9.55, 1.45))),
    Part("paf", "metal_paf", ((9.55, 1.45), (10.9, 0.62), (11.0, 0.62))),
)

#: Surface-protection tapes: strips along the tank on both sides (±x), slightly proud of the foam.
TAPES: tuple[dict, ...] = (
    {"name": "tape_px", "azimuth_rad": 0.0, "z_range": (3.6, 9.1), "width_m": 0.12, "radius_m": BODY_RADIUS_M + 0.01},
    {"name": "tape_mx", "azimuth_rad": np.pi, "z_range": (3.6, 9.1), "width_m": 0.12, "radius_m": BODY_RADIUS_M + 0.01},
)


def _ring(z_aft: float, r: float, azimuths_deg) -> list[np.ndarray]:
    return [np.array([r * np.cos(np.radians(a)), r * np.sin(np.radians(a)), z_aft - Z_COM_FROM_AFT_M])
            for a in azimuths_deg]


_kp: list[tuple[str, np.ndarray]] = []
for name, pts in (
    ("nozzle_rim", _ring(0.0, 0.85, (0, 90, 180, 270))),
    ("paf_rim", _ring(11.0, 0.62, (0, 90, 180, 270))),
    ("aft_body_edge", _ring(3.5, BODY_RADIUS_M, (90, 270))),
    ("fwd_body_edge", _ring(9.2, BODY_RADIUS_M, (90, 270))),
):
    for az, p in zip(("px", "py", "mx", "my") if len(pts) == 4 else ("py", "my"), pts):
        _kp.append((f"{name}_{az}", p))
for tape in TAPES:
    for end, z in (("aft", tape["z_range"][0]), ("fwd", tape["z_range"][1])):
        _kp.append((f"{tape['name']}_{end}", _ring(z, tape["radius_m"], (np.degrees(tape["azimuth_rad"]),))[0]))

KEYPOINT_NAMES: tuple[str, ...] = tuple(n for n, _ in _kp)
KEYPOINTS: np.ndarray = np.stack([p for _, p in _kp])
assert KEYPOINTS.shape == (NUM_KEYPOINTS, 3), KEYPOINTS.shape


def surface_points(n_azimuth: int = 48, max_step_m: float = 0.25) -> np.ndarray:
    """Points on every part's surface (body frame), dense enough for silhouette bounding boxes."""
    pts = []
    az = np.linspace(0, 2 * np.pi, n_azimuth, endpoint=False)
    for part in PARTS:
        prof = part.profile_body()
        # densify each profile segment so long straight runs are sampled too
        zs, rs = [], []
        for (z0, r0), (z1, r1) in zip(prof[:-1], prof[1:]):
            k = max(2, int(np.ceil(abs(z1 - z0) / max_step_m)) + 1)
            zs.append(np.linspace(z0, z1, k))
            rs.append(np.linspace(r0, r1, k))
        z = np.concatenate(zs)
        r = np.concatenate(rs)
        pts.append(np.stack([np.outer(r, np.cos(az)).ravel(), np.outer(r, np.sin(az)).ravel(),
                             np.repeat(z, n_azimuth)], axis=1))
    return np.concatenate(pts)


def keypoints_json() -> str:
    return json.dumps({
        "frame": "body: origin at centre of mass, +z to the PAF (forward), +x through tape_px; metres",
        "names": list(KEYPOINT_NAMES),
        "points_m": KEYPOINTS.round(6).tolist(),
    }, indent=2)


def lathe_mesh(profile_body: np.ndarray, n_azimuth: int = 48) -> tuple[np.ndarray, np.ndarray]:
    """Vertices [R*A, 3] and quad faces [(R-1)*A, 4] of a surface of revolution about +z."""
    az = np.linspace(0, 2 * np.pi, n_azimuth, endpoint=False)
    z, r = profile_body[:, 0], profile_body[:, 1]
    verts = np.stack([np.outer(r, np.cos(az)).ravel(), np.outer(r, np.sin(az)).ravel(),
                      np.repeat(z, n_azimuth)], axis=1)
    ring = np.arange(n_azimuth)
    faces = [np.stack([i * n_azimuth + ring, i * n_azimuth + (ring + 1) % n_azimuth,
                       (i + 1) * n_azimuth + (ring + 1) % n_azimuth, (i + 1) * n_azimuth + ring], axis=1)
             for i in range(len(z) - 1)]
    return verts, np.concatenate(faces)


def tape_mesh(tape: dict, n_along: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """A thin curved strip on the tank at the tape's azimuth (body frame)."""
    half = tape["width_m"] / (2 * tape["radius_m"])
    z = np.linspace(*tape["z_range"], n_along) - Z_COM_FROM_AFT_M
    verts = []
    for a in (tape["azimuth_rad"] - half, tape["azimuth_rad"] + half):
        verts.append(np.stack([np.full(n_along, tape["radius_m"] * np.cos(a)),
                               np.full(n_along, tape["radius_m"] * np.sin(a)), z], axis=1))
    verts = np.concatenate(verts)
    i = np.arange(n_along - 1)
    faces = np.stack([i, i + 1, n_along + i + 1, n_along + i], axis=1)
    return verts, faces


def model_meshes(n_azimuth: int = 48) -> list[tuple[str, str, np.ndarray, np.ndarray]]:
    """(name, material, vertices, faces) of every part, tapes included, in the body frame."""
    out = [(p.name, p.material, *lathe_mesh(p.profile_body(), n_azimuth)) for p in PARTS]
    out += [(t["name"], "tape", *tape_mesh(t)) for t in TAPES]
    return out


def write_ply(path, n_azimuth: int = 48) -> None:
    """The whole model as one ASCII PLY (metres, body frame), triangulated."""
    verts, faces, offset = [], [], 0
    for _, _, v, f in model_meshes(n_azimuth):
        verts.append(v)
        faces.append(np.concatenate([f[:, [0, 1, 2]], f[:, [0, 2, 3]]]) + offset)
        offset += len(v)
    v = np.concatenate(verts)
    f = np.concatenate(faces)
    with open(path, "w") as fh:
        fh.write("ply\nformat ascii 1.0\ncomment h2a H-IIA second stage, body frame, metres\n")
        fh.write(f"element vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n")
        fh.write(f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
        np.savetxt(fh, v, fmt="%.6f")
        np.savetxt(fh, np.concatenate([np.full((len(f), 1), 3), f], axis=1), fmt="%d")
