"""SGP4 orbit of NORAD 33500, the Hill frame, the sun ephemeris and Earth's shadow."""
from datetime import datetime, timezone

import numpy as np
from sgp4.api import jday

from generator.orbit import TLE_33500, hill_from_eci_matrix, orbit_elements, propagate_teme
from generator.sun import AU_M, EARTH_RADIUS_M, in_cylindrical_shadow, sun_direction_eci, sun_position_eci

START = datetime(2021, 9, 22, 19, 21, tzinfo=timezone.utc)


def test_orbit_of_the_tle_matches_the_published_figures():
    t = np.arange(0, 3 * 5808, 30.0)
    r, v = propagate_teme(*TLE_33500, START, t)
    el = orbit_elements(r, v)
    assert abs(np.mean(el["inclination_deg"]) - 98.10) < 0.05
    assert abs(np.mean(el["period_s"]) / 60 - 96.8) < 0.2
    alt = np.linalg.norm(r, axis=1) - EARTH_RADIUS_M
    assert 560e3 < alt.min() and alt.max() < 660e3


def test_hill_frame_is_rsw():
    r, v = propagate_teme(*TLE_33500, START, np.array([0.0, 600.0]))
    m = hill_from_eci_matrix(r, v)
    for k in range(2):
        np.testing.assert_allclose(m[k] @ m[k].T, np.eye(3), atol=1e-12)
        assert np.isclose(np.linalg.det(m[k]), 1.0)
        np.testing.assert_allclose(m[k] @ r[k], [np.linalg.norm(r[k]), 0, 0], atol=1e-6)
        vh = m[k] @ v[k]
        assert vh[1] > 7000 and abs(vh[2]) < 1e-6  # along-track, no orbit-normal velocity


def _radec(u):
    return np.degrees(np.arctan2(u[1], u[0])) % 360, np.degrees(np.arcsin(u[2]))


def test_sun_against_published_examples():
    # Vallado, Fundamentals of Astrodynamics, Example 5-1: 2 April 2006 0h UT
    # r_sun = 0.9771945 I + 0.1924424 J + 0.0834308 K AU (mean equator of date).
    jd, fr = jday(2006, 4, 2, 0, 0, 0)
    got = sun_position_eci(np.array(jd + fr)) / AU_M
    ref = np.array([0.9771945, 0.1924424, 0.0834308])
    ang = np.degrees(np.arccos(got @ ref / np.linalg.norm(got) / np.linalg.norm(ref)))
    assert ang < 0.01, ang
    assert abs(np.linalg.norm(got) - np.linalg.norm(ref)) < 1e-4
    # Meeus, Astronomical Algorithms, Example 25.a: 1992 Oct 13.0 TD, apparent
    # RA 13h13m31.4s = 198.38083°, Dec -7.78507°.
    jd, fr = jday(1992, 10, 13, 0, 0, 0)
    ra, dec = _radec(sun_direction_eci(datetime(1992, 10, 13, tzinfo=timezone.utc), np.array([0.0]))[0])
    assert abs((ra - 198.38083) * np.cos(np.radians(dec))) < 0.01 and abs(dec + 7.78507) < 0.01


def test_cylindrical_shadow_on_constructed_cases():
    s = np.array([1.0, 0.0, 0.0])
    r = 7000e3
    cases = {
        (-r, 0, 0): True,               # directly behind Earth
        (r, 0, 0): False,               # sunward side
        (-r, EARTH_RADIUS_M * 0.99, 0): True,
        (-r, EARTH_RADIUS_M * 1.01, 0): False,  # just outside the cylinder
        (0, r, 0): False,               # terminator, beside Earth
    }
    for pos, dark in cases.items():
        assert bool(in_cylindrical_shadow(np.array(pos, dtype=float), s)) is dark, pos


def test_eclipse_fraction_is_plausible_for_this_orbit():
    t = np.arange(0, 5808, 10.0)
    r, _ = propagate_teme(*TLE_33500, START, t)
    frac = in_cylindrical_shadow(r, sun_direction_eci(START, t)).mean()
    # Near noon-midnight sun-synchronous orbit at ~600 km: ~35 % of an orbit in shadow.
    assert 0.30 < frac < 0.40, frac
