"""Typed, frozen, validated configuration loaded from TOML presets.

Every check runs before any work starts, and every failure names the field, the value and
what is allowed, so a typo in a preset costs seconds, not an overnight render.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from h2a_dataset.schema import CONFIGS

PRESET_DIR = Path(__file__).with_name("presets")

__all__ = [
    "ConfigError",
    "SunCase",
    "TumbleConfig",
    "CameraConfig",
    "RenderConfig",
    "SimulationConfig",
    "SplitConfig",
    "DatasetConfig",
    "load_config",
    "load_preset",
    "preset_names",
    "config_to_dict",
]


class ConfigError(ValueError):
    """A configuration value is wrong; the message says which field, its value and the fix."""

    def __init__(self, field_name: str, value: Any, allowed: str):
        self.field = field_name
        self.value = value
        super().__init__(f"config field '{field_name}' = {value!r}: {allowed}")


def _check(cond: bool, name: str, value: Any, allowed: str) -> None:
    if not cond:
        raise ConfigError(name, value, allowed)


def _unit3(name: str, v) -> tuple[float, float, float]:
    try:
        t = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        raise ConfigError(name, v, "must be a list of 3 numbers") from None
    _check(len(t) == 3 and all(math.isfinite(x) for x in t), name, v, "must be a list of 3 finite numbers")
    n = math.sqrt(sum(x * x for x in t))
    _check(n > 1e-9, name, v, "must be a non-zero direction")
    return tuple(x / n for x in t)


def parse_epoch(name: str, text: str) -> datetime:
    """ISO-8601 UTC epoch, e.g. '2021-09-22T12:00:00Z'."""
    try:
        dt = datetime.fromisoformat(str(text).replace("Z", "+00:00"))
    except ValueError:
        raise ConfigError(name, text, "must be an ISO-8601 UTC time such as '2021-09-22T12:00:00Z'") from None
    if dt.tzinfo is None:
        dt = dt.replace(tzinfo=timezone.utc)
    _check(1957 <= dt.year <= 2056, name, text, "must lie in 1957-2056 (SGP4 and the sun ephemeris)")
    return dt.astimezone(timezone.utc)


@dataclass(frozen=True)
class SunCase:
    """A season: the sequence starts at this epoch, which fixes the sun vector in the Hill frame."""

    name: str
    epoch_utc: str


@dataclass(frozen=True)
class TumbleConfig:
    """One tumble case = one dataset config, simulated once per sun case.

    kind 'flatspin': steady spin at spin_rate_deg_s about a transverse body axis aligned with
    spin_axis_hill, the symmetry axis starting along symmetry_axis_hill.
    kind 'conic': torque-free coning, angular momentum along momentum_axis_hill, symmetry axis
    at nutation_deg from it, precessing once every precession_period_s.
    """

    name: str
    kind: str
    num_frames: int
    frame_step_s: float
    spin_rate_deg_s: float = 1.0
    spin_axis_hill: tuple[float, float, float] = (0.0, 1.0, 0.0)
    symmetry_axis_hill: tuple[float, float, float] = (-1.0, 0.0, 0.0)
    nutation_deg: float = 30.0
    precession_period_s: float = 4150.0
    momentum_axis_hill: tuple[float, float, float] = (-1.0, 0.0, 0.0)


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole camera on the chaser, held on an approach axis of the Hill frame."""

    width: int = 64
    height: int = 64
    fov_deg: float = 20.0
    approach_axis_hill: tuple[float, float, float] = (0.0, 1.0, 0.0)
    hold_distance_m: float = 50.0
    range_amplitude_m: float = 8.0
    range_period_s: float = 2900.0
    pointing_jitter_deg: float = 2.0


@dataclass(frozen=True)
class RenderConfig:
    samples: int = 16
    #: Cycles adaptive sampling noise threshold (0 = off: every pixel gets `samples`).
    adaptive_threshold: float = 0.0
    adaptive_min_samples: int = 8
    device: str = "CPU"
    sun_irradiance_w_m2: float = 1000.0
    exposure: float = -9.0
    view_transform: str = "Standard"
    eclipse: str = "render"
    mask: bool = True
    frames_per_shard: int = 64
    #: Local pool workers are replaced after this many shards (Blender's memory grows over long loops).
    restart_every_shards: int = 20
    max_bounces: int = 4
    denoise: bool = False
    threads: int = 0


@dataclass(frozen=True)
class SimulationConfig:
    dt_s: float = 0.1
    inertia: tuple[float, float, float] = (4.1, 4.1, 1.0)
    tumble_frame: str = "hill"
    #: Shift each sequence's start from its sun-case epoch to the next exit from Earth's shadow,
    #: so short sequences are not spent in the dark.
    start_at_eclipse_exit: bool = False
    tle_line1: str = ""
    tle_line2: str = ""


@dataclass(frozen=True)
class SplitConfig:
    train_sun_cases: tuple[str, ...] = ("A", "B")
    eval_sun_cases: tuple[str, ...] = ("C",)
    validation_fraction: float = 0.3


@dataclass(frozen=True)
class DatasetConfig:
    name: str
    seed: int
    simulation: SimulationConfig
    sun_cases: tuple[SunCase, ...]
    tumbles: tuple[TumbleConfig, ...]
    camera: CameraConfig = field(default_factory=CameraConfig)
    render: RenderConfig = field(default_factory=RenderConfig)
    splits: SplitConfig = field(default_factory=SplitConfig)

    def tumble(self, name: str) -> TumbleConfig:
        for t in self.tumbles:
            if t.name == name:
                return t
        raise KeyError(name)

    @property
    def num_frames(self) -> int:
        return sum(t.num_frames for t in self.tumbles) * len(self.sun_cases)


# ----------------------------------------------------------------------------- parsing


def _build(cls, data: dict, prefix: str):
    if not isinstance(data, dict):
        raise ConfigError(prefix, data, f"must be a table of {cls.__name__} fields")
    names = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(f"{prefix}.{unknown[0]}", data[unknown[0]],
                          f"unknown field; allowed: {', '.join(sorted(names))}")
    kwargs = {}
    for k, v in data.items():
        if isinstance(v, list):
            v = tuple(v)
        kwargs[k] = v
    missing = [n for n, f in names.items()
               if n not in kwargs and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ConfigError(f"{prefix}.{missing[0]}", None, "is required")
    return cls(**kwargs)


def _num(name, v, lo=None, hi=None, integer=False, lo_open=False):
    ok_type = isinstance(v, int) if integer else isinstance(v, (int, float))
    _check(ok_type and not isinstance(v, bool), name, v, "must be an integer" if integer else "must be a number")
    _check(math.isfinite(v), name, v, "must be finite")
    if lo is not None:
        _check(v > lo if lo_open else v >= lo, name, v, f"must be {'>' if lo_open else '>='} {lo}")
    if hi is not None:
        _check(v <= hi, name, v, f"must be <= {hi}")


def tle_checksum(line: str) -> int:
    """Modulo-10 sum of digits, with '-' counting as 1, over the first 68 columns."""
    return sum(int(c) if c.isdigit() else (1 if c == "-" else 0) for c in line[:68]) % 10


def validate_tle(line1: str, line2: str, prefix: str = "simulation") -> None:
    for i, line in ((1, line1), (2, line2)):
        name = f"{prefix}.tle_line{i}"
        _check(isinstance(line, str), name, line, "must be a string")
        _check(len(line) == 69, name, line, f"must be 69 characters long (got {len(line)})")
        _check(line[0] == str(i), name, line, f"must start with '{i}'")
        _check(line[68].isdigit() and int(line[68]) == tle_checksum(line), name, line,
               f"checksum digit is {line[68]!r} but the line sums to {tle_checksum(line)}")
    _check(line1[2:7] == line2[2:7], f"{prefix}.tle_line2", line2, "satellite number differs from line 1")


def validate(cfg: DatasetConfig) -> DatasetConfig:
    _check(isinstance(cfg.name, str) and cfg.name.isidentifier(), "name", cfg.name, "must be an identifier")
    _num("seed", cfg.seed, lo=0, integer=True)
    s = cfg.simulation
    _num("simulation.dt_s", s.dt_s, lo=0, lo_open=True)
    _check(s.dt_s <= 1.0, "simulation.dt_s", s.dt_s, "must be <= 1 s for RK4 accuracy at these rates")
    _check(len(s.inertia) == 3, "simulation.inertia", s.inertia, "must be 3 principal moments [I1, I2, I3]")
    for i, v in enumerate(s.inertia):
        _num(f"simulation.inertia[{i}]", v, lo=0, lo_open=True)
    i1, i2, i3 = s.inertia
    _check(i1 + i2 >= i3 and i2 + i3 >= i1 and i1 + i3 >= i2, "simulation.inertia", s.inertia,
           "principal moments must satisfy the triangle inequality (Ia + Ib >= Ic) to be physical")
    _check(s.tumble_frame in ("hill", "inertial"), "simulation.tumble_frame", s.tumble_frame,
           "must be 'hill' (paper: Euler's equations in the Hill frame) or 'inertial' (torque-free in TEME)")
    validate_tle(s.tle_line1, s.tle_line2)

    period_s = 86400.0 / float(s.tle_line2[52:63])
    _check(len(cfg.sun_cases) > 0, "sun_cases", cfg.sun_cases, "at least one sun case is required")
    names = [c.name for c in cfg.sun_cases]
    _check(len(set(names)) == len(names), "sun_cases", names, "sun case names must be unique")
    for i, c in enumerate(cfg.sun_cases):
        _check(isinstance(c.name, str) and c.name.isalnum(), f"sun_cases[{i}].name", c.name, "must be alphanumeric")
        parse_epoch(f"sun_cases[{i}].epoch_utc", c.epoch_utc)
    sp = cfg.splits
    for group in ("train_sun_cases", "eval_sun_cases"):
        for j, n in enumerate(getattr(sp, group)):
            _check(n in names, f"splits.{group}[{j}]", n, f"sun case missing: defined sun cases are {names}")
    _check(not set(sp.train_sun_cases) & set(sp.eval_sun_cases), "splits.eval_sun_cases", sp.eval_sun_cases,
           "must not overlap splits.train_sun_cases (the paper tests on an unseen sun vector)")
    _num("splits.validation_fraction", sp.validation_fraction, lo=0, hi=0.9)

    _check(len(cfg.tumbles) > 0, "tumbles", cfg.tumbles, "at least one tumble is required")
    tnames = [t.name for t in cfg.tumbles]
    _check(len(set(tnames)) == len(tnames), "tumbles", tnames, "tumble names must be unique")
    for i, t in enumerate(cfg.tumbles):
        p = f"tumbles[{i}]"
        _check(t.name in CONFIGS, f"{p}.name", t.name, f"unknown tumble; allowed: {', '.join(CONFIGS)}")
        _check(t.kind in ("flatspin", "conic"), f"{p}.kind", t.kind, "must be 'flatspin' or 'conic'")
        _num(f"{p}.num_frames", t.num_frames, lo=2, integer=True)
        _num(f"{p}.frame_step_s", t.frame_step_s, lo=0, lo_open=True)
        steps = t.frame_step_s / s.dt_s
        _check(abs(steps - round(steps)) < 1e-6, f"{p}.frame_step_s", t.frame_step_s,
               f"must be a whole multiple of simulation.dt_s = {s.dt_s}")
        _check(t.frame_step_s * (t.num_frames - 1) <= 3.0 * period_s + 1e-6, f"{p}.num_frames", t.num_frames,
               f"the sequence would exceed three orbits ({3 * period_s:.0f} s, the paper's maximum); "
               "lower num_frames or frame_step_s")
        _num(f"{p}.spin_rate_deg_s", t.spin_rate_deg_s, lo=0, lo_open=True)
        _check(t.spin_rate_deg_s <= 30, f"{p}.spin_rate_deg_s", t.spin_rate_deg_s, "must be <= 30 deg/s")
        _num(f"{p}.nutation_deg", t.nutation_deg, lo=0, lo_open=True)
        _check(t.nutation_deg < 90, f"{p}.nutation_deg", t.nutation_deg, "must be < 90 deg (90 is a flat spin)")
        _num(f"{p}.precession_period_s", t.precession_period_s, lo=0, lo_open=True)
        a = _unit3(f"{p}.spin_axis_hill", t.spin_axis_hill)
        b = _unit3(f"{p}.symmetry_axis_hill", t.symmetry_axis_hill)
        _unit3(f"{p}.momentum_axis_hill", t.momentum_axis_hill)
        if t.kind == "flatspin":
            _check(abs(sum(x * y for x, y in zip(a, b))) < 1e-6, f"{p}.symmetry_axis_hill", t.symmetry_axis_hill,
                   "must be perpendicular to spin_axis_hill for a flat (end-over-end) spin")
    c = cfg.camera
    for n in ("width", "height"):
        _num(f"camera.{n}", getattr(c, n), lo=8, hi=8192, integer=True)
    _num("camera.fov_deg", c.fov_deg, lo=0.5, hi=120)
    ax = _unit3("camera.approach_axis_hill", c.approach_axis_hill)
    _check(abs(ax[0]) < 0.99, "camera.approach_axis_hill", c.approach_axis_hill,
           "must not be along the radial axis: image-down is aligned with nadir, which needs a non-radial line of sight")
    _num("camera.hold_distance_m", c.hold_distance_m, lo=15.0)
    _num("camera.range_amplitude_m", c.range_amplitude_m, lo=0)
    _check(c.range_amplitude_m < c.hold_distance_m - 10, "camera.range_amplitude_m", c.range_amplitude_m,
           "must keep the chaser more than 10 m from the target (< hold_distance_m - 10)")
    _num("camera.range_period_s", c.range_period_s, lo=0, lo_open=True)
    _num("camera.pointing_jitter_deg", c.pointing_jitter_deg, lo=0, hi=c.fov_deg / 2)
    r = cfg.render
    _num("render.samples", r.samples, lo=1, hi=65536, integer=True)
    _num("render.adaptive_threshold", r.adaptive_threshold, lo=0, hi=1)
    _num("render.adaptive_min_samples", r.adaptive_min_samples, lo=1, integer=True)
    _check(r.device in ("CPU", "GPU", "CUDA", "OPTIX"), "render.device", r.device, "must be CPU, GPU, CUDA or OPTIX")
    _num("render.sun_irradiance_w_m2", r.sun_irradiance_w_m2, lo=0, lo_open=True)
    _num("render.exposure", r.exposure, lo=-32, hi=32)
    _check(r.view_transform in ("Standard", "AgX", "Filmic", "Raw"), "render.view_transform", r.view_transform,
           "must be Standard, AgX, Filmic or Raw")
    _check(r.eclipse in ("render", "skip"), "render.eclipse", r.eclipse,
           "must be 'render' (rendered unlit and flagged) or 'skip' (eclipse frames left out)")
    _num("render.frames_per_shard", r.frames_per_shard, lo=1, hi=100000, integer=True)
    _num("render.restart_every_shards", r.restart_every_shards, lo=1, integer=True)
    _num("render.max_bounces", r.max_bounces, lo=0, hi=64, integer=True)
    _num("render.threads", r.threads, lo=0, hi=1024, integer=True)
    return cfg


def _from_dict(data: dict) -> DatasetConfig:
    known = {"name", "seed", "simulation", "sun_cases", "tumbles", "camera", "render", "splits"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(unknown[0], data[unknown[0]], f"unknown top-level key; allowed: {', '.join(sorted(known))}")
    for k in ("name", "simulation", "sun_cases", "tumbles"):
        if k not in data:
            raise ConfigError(k, None, "is required")
    sim = dict(data["simulation"])
    tle = sim.pop("tle", None)
    if tle is not None:
        if not (isinstance(tle, list) and len(tle) == 2):
            raise ConfigError("simulation.tle", tle, "must be a list of the two TLE lines")
        sim["tle_line1"], sim["tle_line2"] = tle
    cfg = DatasetConfig(
        name=data["name"],
        seed=data.get("seed", 0),
        simulation=_build(SimulationConfig, sim, "simulation"),
        sun_cases=tuple(_build(SunCase, c, f"sun_cases[{i}]") for i, c in enumerate(data["sun_cases"])),
        tumbles=tuple(_build(TumbleConfig, t, f"tumbles[{i}]") for i, t in enumerate(data["tumbles"])),
        camera=_build(CameraConfig, data.get("camera", {}), "camera"),
        render=_build(RenderConfig, data.get("render", {}), "render"),
        splits=_build(SplitConfig, data.get("splits", {}), "splits"),
    )
    return validate(cfg)


def load_config(source: str | Path | dict, overrides: dict | None = None) -> DatasetConfig:
    """Config from a TOML file, a preset name or a dict; ``overrides`` are merged per section."""
    if isinstance(source, dict):
        data = source
    else:
        path = Path(source)
        if not path.exists() and (PRESET_DIR / f"{source}.toml").exists():
            path = PRESET_DIR / f"{source}.toml"
        if not path.exists():
            raise ConfigError("preset", str(source), f"no such file or preset; presets: {', '.join(preset_names())}")
        with open(path, "rb") as fh:
            try:
                data = tomllib.load(fh)
            except tomllib.TOMLDecodeError as exc:
                raise ConfigError("preset", str(path), f"is not valid TOML: {exc}") from None
    data = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    for section, values in (overrides or {}).items():
        if isinstance(values, dict):
            data.setdefault(section, {})
            data[section] = {**data[section], **values}
        else:
            data[section] = values
    return _from_dict(data)


def load_preset(name: str, overrides: dict | None = None) -> DatasetConfig:
    return load_config(name, overrides)


def preset_names() -> list[str]:
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def config_to_dict(cfg: DatasetConfig) -> dict:
    """Plain-JSON form for the manifest (round-trips through load_config)."""
    d = dataclasses.asdict(cfg)
    sim = d["simulation"]
    sim["tle"] = [sim.pop("tle_line1"), sim.pop("tle_line2")]

    def lists(x):
        if isinstance(x, dict):
            return {k: lists(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [lists(v) for v in x]
        return x

    return lists(d)
