"""The thin Blender layer: build the H2A scene once, then apply plan rows and render.

The Blender world frame is the OpenCV camera frame of the current frame: the camera stays put
and the target is placed at (R_cam_from_body, t_cam_body_m); the sun lamp points along
−sun_dir_cam. So a frame changes exactly two transforms, both read back and checked.
Only this module imports bpy.
"""
from __future__ import annotations

import math
import os
import tempfile
import time
from dataclasses import dataclass

import numpy as np

from h2a_dataset.rotations import quat_to_matrix

from . import geometry
from .config import RenderConfig

__all__ = ["import_bpy", "H2AScene", "opencv_to_blender_camera", "MATERIALS"]

# Linear base colours. Foam: orange insulation aged to dark brown (JAXA UV tests, ADRAS-J).
MATERIALS = {
    "foam": {"base_color": (0.10, 0.045, 0.02), "metallic": 0.0, "roughness": 0.85},
    "tape": {"base_color": (0.55, 0.52, 0.45), "metallic": 0.0, "roughness": 0.6},
    "metal_engine": {"base_color": (0.55, 0.53, 0.50), "metallic": 1.0, "roughness": 0.35},
    "metal_nozzle": {"base_color": (0.30, 0.27, 0.24), "metallic": 1.0, "roughness": 0.4},
    "metal_paf": {"base_color": (0.75, 0.75, 0.76), "metallic": 1.0, "roughness": 0.3},
}

#: Diag(1, −1, −1): OpenCV camera axes (x right, y down, z forward) to Blender's (x right, y up, −z forward).
_CV_TO_BLENDER = np.diag([1.0, -1.0, -1.0])


def import_bpy():
    try:
        import bpy
    except ModuleNotFoundError as exc:
        raise ModuleNotFoundError(
            "rendering needs Blender's Python module: pip install 'h2a-dataset[render]' (bpy==5.0.1, Python 3.11)",
            name="bpy") from exc
    return bpy


def opencv_to_blender_camera(r_world_from_cv_cam: np.ndarray) -> np.ndarray:
    """The one place the camera convention changes: Blender camera rotation from an OpenCV one."""
    return np.asarray(r_world_from_cv_cam) @ _CV_TO_BLENDER


def _matrix4(rot: np.ndarray, t) -> list[list[float]]:
    m = np.eye(4)
    m[:3, :3] = rot
    m[:3, 3] = t
    return m.tolist()


def _frame_with_z(z) -> np.ndarray:
    z = np.asarray(z, dtype=np.float64)
    z = z / np.linalg.norm(z)
    trial = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(trial, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


@dataclass
class RenderedFrame:
    rgb: np.ndarray      # H×W×3 uint8, composited over black space
    mask: np.ndarray     # H×W uint8, 255 where the target covers the pixel (alpha ≥ 0.5)
    seconds: float


class H2AScene:
    """A Cycles scene holding the stage, one camera and one sun; built once per process."""

    def __init__(self, render: RenderConfig, width: int, height: int, scratch_dir: str | None = None):
        self.bpy = bpy = import_bpy()
        self.render_cfg = render
        self.width, self.height = width, height
        bpy.ops.wm.read_factory_settings(use_empty=True)
        self.scene = scene = bpy.context.scene
        self._setup_render(scene, render, width, height)
        self.target = self._build_target()
        self.camera = self._build_camera()
        self.sun = self._build_sun(render.sun_irradiance_w_m2)
        base = scratch_dir or ("/dev/shm" if os.path.isdir("/dev/shm") else None)
        self._tmp = tempfile.TemporaryDirectory(prefix="h2a-render-", dir=base)
        self._intrinsics = None

    # ------------------------------------------------------------------ building
    def _setup_render(self, scene, r: RenderConfig, width: int, height: int) -> None:
        scene.render.engine = "CYCLES"
        cy = scene.cycles
        cy.samples = r.samples
        cy.use_adaptive_sampling = r.adaptive_threshold > 0
        if cy.use_adaptive_sampling:
            cy.adaptive_threshold = r.adaptive_threshold
            cy.adaptive_min_samples = min(r.adaptive_min_samples, r.samples)
        cy.use_denoising = bool(r.denoise)
        cy.max_bounces = r.max_bounces
        cy.diffuse_bounces = min(2, r.max_bounces)
        cy.glossy_bounces = min(2, r.max_bounces)
        cy.transmission_bounces = 0
        cy.transparent_max_bounces = 2
        cy.caustics_reflective = False
        cy.caustics_refractive = False
        cy.use_animated_seed = False
        cy.seed = 0
        self.device = self._choose_device(cy, r.device)
        scene.render.use_persistent_data = True
        if r.threads:
            scene.render.threads_mode = "FIXED"
            scene.render.threads = r.threads
        scene.render.resolution_x = width
        scene.render.resolution_y = height
        scene.render.resolution_percentage = 100
        scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0
        scene.render.film_transparent = True
        scene.render.dither_intensity = 0.0  # no noise added on 8-bit quantisation: black stays 0
        scene.render.image_settings.file_format = "PNG"
        scene.render.image_settings.color_mode = "RGBA"
        scene.render.image_settings.color_depth = "8"
        scene.render.image_settings.compression = 15
        scene.view_settings.view_transform = r.view_transform
        scene.view_settings.look = "None"
        scene.view_settings.exposure = r.exposure
        scene.view_settings.gamma = 1.0
        world = self.bpy.data.worlds.new("space")
        scene.world = world
        world.color = (0.0, 0.0, 0.0)
        bg = self._nodes(world).get("Background")
        if bg is not None:
            bg.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
            bg.inputs["Strength"].default_value = 0.0

    def _choose_device(self, cy, wanted: str) -> str:
        if wanted == "CPU":
            cy.device = "CPU"
            return "CPU"
        prefs = self.bpy.context.preferences.addons["cycles"].preferences
        order = ["OPTIX", "CUDA", "HIP", "ONEAPI", "METAL"] if wanted == "GPU" else [wanted]
        for kind in order:
            try:
                prefs.compute_device_type = kind
                prefs.get_devices()
            except TypeError:
                continue
            gpus = [d for d in prefs.devices if d.type == kind]
            if gpus:
                for d in prefs.devices:
                    d.use = d.type == kind
                cy.device = "GPU"
                print(f"h2a: rendering on {kind}: {', '.join(d.name for d in gpus)}", flush=True)
                return kind
        print(f"h2a: no {wanted} device found; falling back to CPU rendering", flush=True)
        cy.device = "CPU"
        return "CPU"

    @staticmethod
    def _nodes(idblock):
        if getattr(idblock, "node_tree", None) is None:
            idblock.use_nodes = True  # Blender < 5 only; 5.x always has a tree
        return idblock.node_tree.nodes

    def _material(self, name: str):
        bpy = self.bpy
        mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
        bsdf = self._nodes(mat).get("Principled BSDF")
        spec = MATERIALS[name]
        bsdf.inputs["Base Color"].default_value = (*spec["base_color"], 1.0)
        bsdf.inputs["Metallic"].default_value = spec["metallic"]
        bsdf.inputs["Roughness"].default_value = spec["roughness"]
        return mat

    def _build_target(self):
        bpy = self.bpy
        root = bpy.data.objects.new("H2A_body", None)  # the body frame
        # Quaternion storage: Euler angles lose 1e-4 rad near gimbal lock in float32.
        root.rotation_mode = "QUATERNION"
        self.scene.collection.objects.link(root)
        for name, material, verts, faces in geometry.model_meshes():
            mesh = bpy.data.meshes.new(name)
            mesh.from_pydata(verts.tolist(), [], faces.tolist())
            mesh.validate()
            for poly in mesh.polygons:
                poly.use_smooth = True
            mesh.materials.append(self._material(material))
            obj = bpy.data.objects.new(name, mesh)
            obj.parent = root
            obj.pass_index = 1
            self.scene.collection.objects.link(obj)
        return root

    def _build_camera(self):
        bpy = self.bpy
        cam_data = bpy.data.cameras.new("chaser_camera")
        cam_data.sensor_fit = "HORIZONTAL"
        cam_data.sensor_width = 36.0
        cam_data.clip_start = 0.5
        cam_data.clip_end = 10000.0
        cam = bpy.data.objects.new("chaser_camera", cam_data)
        cam.rotation_mode = "QUATERNION"
        self.scene.collection.objects.link(cam)
        self.scene.camera = cam
        cam.matrix_world = _matrix4_from(opencv_to_blender_camera(np.eye(3)), np.zeros(3))
        return cam

    def _build_sun(self, irradiance: float):
        bpy = self.bpy
        light = bpy.data.lights.new("sun", type="SUN")
        light.energy = irradiance  # Blender's sun strength is irradiance in W/m²
        light.angle = math.radians(0.533)  # the sun's apparent diameter
        sun = bpy.data.objects.new("sun", light)
        sun.rotation_mode = "QUATERNION"
        self.scene.collection.objects.link(sun)
        return sun

    # ------------------------------------------------------------------ frames
    def set_intrinsics(self, fx: float, fy: float, cx: float, cy: float) -> None:
        if not math.isclose(fx, fy, rel_tol=1e-9):
            raise ValueError(f"fx_px = {fx} and fy_px = {fy} differ: Blender cameras need square pixels")
        key = (fx, cx, cy)
        if key == self._intrinsics:
            return
        cam = self.camera.data
        cam.lens = fx * cam.sensor_width / self.width
        scale = max(self.width, self.height)
        cam.shift_x = (self.width / 2.0 - cx) / scale
        cam.shift_y = (cy - self.height / 2.0) / scale
        self._intrinsics = key

    def apply(self, row: dict) -> None:
        """Place target, camera and sun for one plan row, then verify what Blender holds."""
        self.set_intrinsics(row["fx_px"], row["fy_px"], row["cx_px"], row["cy_px"])
        r_cam_from_body = quat_to_matrix(np.asarray(row["q_cam_from_body"]))
        t = np.asarray(row["t_cam_body_m"], dtype=np.float64)
        self.target.matrix_world = _matrix4_from(r_cam_from_body, t)
        sun_dir = np.asarray(row["sun_dir_cam"], dtype=np.float64)
        # A Blender sun emits along its local −z, so +z points back at the sun.
        self.sun.matrix_world = _matrix4_from(_frame_with_z(sun_dir), np.zeros(3))
        energy = 0.0 if row["in_eclipse"] else self.render_cfg.sun_irradiance_w_m2
        if self.sun.data.energy != energy:  # touching light data forces Cycles to resync the scene
            self.sun.data.energy = energy
        self.scene.cycles.seed = int(row["render_seed"])
        self.check(row)

    def read_back(self) -> dict[str, np.ndarray]:
        """What Blender will render: the target pose in OpenCV camera coordinates, sun direction."""
        self.bpy.context.view_layer.update()  # matrix_world is stale until the depsgraph updates
        m_cam = np.array(self.camera.matrix_world)
        r_world_from_cv = m_cam[:3, :3] @ _CV_TO_BLENDER
        m_t = np.array(self.target.matrix_world)
        r_cam_from_body = r_world_from_cv.T @ m_t[:3, :3]
        t_cam = r_world_from_cv.T @ (m_t[:3, 3] - m_cam[:3, 3])
        sun_z = r_world_from_cv.T @ np.array(self.sun.matrix_world)[:3, 2]
        return {"R_cam_from_body": r_cam_from_body, "t_cam_body_m": t_cam, "sun_dir_cam": sun_z,
                "lens_mm": self.camera.data.lens, "shift": (self.camera.data.shift_x, self.camera.data.shift_y)}

    def check(self, row: dict, tol: float = 1e-5) -> None:
        """Blender keeps float32 transforms (stored as quaternions: worst 6e-7 over the 3,890
        frames of the cpu preset); 1e-5 rad is 0.001 px on a 512 px frame at 50 m."""
        got = self.read_back()
        want_r = quat_to_matrix(np.asarray(row["q_cam_from_body"]))
        problems = []
        if np.max(np.abs(got["R_cam_from_body"] - want_r)) > tol:
            problems.append(f"rotation differs by {np.max(np.abs(got['R_cam_from_body'] - want_r)):.2e}")
        if np.max(np.abs(got["t_cam_body_m"] - np.asarray(row["t_cam_body_m"]))) > 1e-3:
            problems.append(f"translation differs: {got['t_cam_body_m']} vs {row['t_cam_body_m']}")
        if np.max(np.abs(got["sun_dir_cam"] - np.asarray(row["sun_dir_cam"]))) > tol:
            problems.append(f"sun direction differs: {got['sun_dir_cam']} vs {row['sun_dir_cam']}")
        want_lens = row["fx_px"] * self.camera.data.sensor_width / self.width
        if abs(got["lens_mm"] - want_lens) > 1e-4:
            problems.append(f"focal length {got['lens_mm']} mm, plan says {want_lens} mm")
        if problems:
            raise RuntimeError(f"frame {row.get('frame_id')}: Blender does not hold the plan: " + "; ".join(problems))

    def render(self) -> RenderedFrame:
        from PIL import Image

        path = os.path.join(self._tmp.name, "frame.png")
        self.scene.render.filepath = path
        t0 = time.perf_counter()
        with _quiet_stdout():
            self.bpy.ops.render.render(write_still=True)
        seconds = time.perf_counter() - t0
        with Image.open(path) as im:
            rgba = np.asarray(im.convert("RGBA"))
        alpha = rgba[..., 3:4].astype(np.uint16)
        # PNG stores straight alpha: composite over black space.
        rgb = ((rgba[..., :3].astype(np.uint16) * alpha + 127) // 255).astype(np.uint8)
        mask = np.where(rgba[..., 3] >= 128, 255, 0).astype(np.uint8)
        return RenderedFrame(rgb=rgb, mask=mask, seconds=seconds)

    def close(self) -> None:
        self._tmp.cleanup()


class _quiet_stdout:
    """Blender prints a 'Saved: ...' line per render from C; keep the progress bar readable."""

    def __enter__(self):
        import sys

        sys.stdout.flush()
        self._saved = os.dup(1)
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.close(devnull)

    def __exit__(self, *exc):
        os.dup2(self._saved, 1)
        os.close(self._saved)
        return False


def _matrix4_from(rot, t):
    from mathutils import Matrix

    return Matrix(_matrix4(rot, t))
