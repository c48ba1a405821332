"""Each class of bad configuration fails before any work, naming the field."""
import copy
import tomllib

import pytest

from generator.config import PRESET_DIR, ConfigError, load_config, preset_names


def preset_dict(name="mini"):
    with open(PRESET_DIR / f"{name}.toml", "rb") as fh:
        return tomllib.load(fh)


def test_presets_load_and_paper_has_16845_frames():
    assert {"mini", "paper"} <= set(preset_names())
    assert load_config("paper").num_frames == 16845
    assert 300 <= load_config("mini").num_frames <= 2000


def bad(mutate, field):
    d = copy.deepcopy(preset_dict())
    mutate(d)
    with pytest.raises(ConfigError) as exc:
        load_config(d)
    assert field in str(exc.value), str(exc.value)
    return str(exc.value)


def test_negative_dt():
    msg = bad(lambda d: d["simulation"].update(dt_s=-0.1), "simulation.dt_s")
    assert "-0.1" in msg and "> 0" in msg


def test_unknown_tumble():
    bad(lambda d: d["tumbles"][0].update(name="wobble"), "tumbles[0].name")


def test_unknown_kind():
    bad(lambda d: d["tumbles"][1].update(kind="spiral"), "tumbles[1].kind")


def test_non_physical_inertia():
    msg = bad(lambda d: d["simulation"].update(inertia=[1.0, 1.0, 5.0]), "simulation.inertia")
    assert "triangle" in msg
    bad(lambda d: d["simulation"].update(inertia=[4.1, -4.1, 1.0]), "simulation.inertia[1]")


def test_bad_tle_checksum():
    def mutate(d):
        line = d["simulation"]["tle"][1]
        d["simulation"]["tle"][1] = line[:-1] + str((int(line[-1]) + 1) % 10)
    msg = bad(mutate, "simulation.tle_line2")
    assert "checksum" in msg


def test_sun_case_missing():
    bad(lambda d: d["splits"].update(eval_sun_cases=["D"]), "splits.eval_sun_cases[0]")
    bad(lambda d: d.update(sun_cases=[]), "sun_cases")


def test_resolution_zero():
    bad(lambda d: d["camera"].update(width=0), "camera.width")


def test_unknown_field_and_bad_types():
    bad(lambda d: d["camera"].update(fov=20), "camera.fov")
    bad(lambda d: d["render"].update(samples="many"), "render.samples")
    bad(lambda d: d["sun_cases"][0].update(epoch_utc="yesterday"), "sun_cases[0].epoch_utc")


def test_sequence_longer_than_three_orbits():
    bad(lambda d: d["tumbles"][2].update(num_frames=100000), "tumbles[2].num_frames")


def test_frame_step_not_multiple_of_dt():
    bad(lambda d: d["tumbles"][0].update(frame_step_s=0.25), "tumbles[0].frame_step_s")


def test_flatspin_axes_not_perpendicular():
    bad(lambda d: d["tumbles"][0].update(symmetry_axis_hill=[0.0, 1.0, 0.0]), "tumbles[0].symmetry_axis_hill")


def test_missing_preset_lists_the_presets():
    with pytest.raises(ConfigError, match="mini"):
        load_config("no_such_preset")
