"""Sun direction (low-precision almanac) and Earth's shadow.

The almanac algorithm (Astronomical Almanac p. C24; Vallado Alg. 29) gives the sun in the mean
equator and equinox of date to about 0.01° over 1950-2050. SGP4's TEME differs from that by
the equation of the equinoxes (< 0.005°), far below what a rendered image can show, so the
result is used as TEME directly.
"""
from __future__ import annotations

from datetime import datetime

import numpy as np

from .orbit import julian_date

AU_M = 149_597_870_700.0
EARTH_RADIUS_M = 6_378_137.0

__all__ = ["sun_position_eci", "sun_direction_eci", "in_cylindrical_shadow", "AU_M", "EARTH_RADIUS_M"]


def sun_position_eci(jd_ut1: np.ndarray) -> np.ndarray:
    """Geocentric sun position [m], mean equator and equinox of date, for Julian dates (UT1≈UTC)."""
    t = (np.asarray(jd_ut1, dtype=np.float64) - 2451545.0) / 36525.0
    lam_m = np.radians(280.4606184 + 36000.77005361 * t)
    m = np.radians(357.5277233 + 35999.05034 * t)
    lam = lam_m + np.radians(1.914666471) * np.sin(m) + np.radians(0.019994643) * np.sin(2 * m)
    r_au = 1.000140612 - 0.016708617 * np.cos(m) - 0.000139589 * np.cos(2 * m)
    eps = np.radians(23.439291 - 0.0130042 * t)
    vec = np.stack([np.cos(lam), np.cos(eps) * np.sin(lam), np.sin(eps) * np.sin(lam)], axis=-1)
    return vec * (r_au * AU_M)[..., None]


def sun_direction_eci(start: datetime, t_s: np.ndarray) -> np.ndarray:
    """Unit vectors from Earth's centre towards the sun at start + t_s."""
    jd, fr = julian_date(start)
    p = sun_position_eci(jd + fr + np.asarray(t_s, dtype=np.float64) / 86400.0)
    return p / np.linalg.norm(p, axis=-1, keepdims=True)


def in_cylindrical_shadow(r_eci_m: np.ndarray, sun_dir_eci: np.ndarray, radius_m: float = EARTH_RADIUS_M) -> np.ndarray:
    """Montenbruck & Gill's cylindrical shadow: behind Earth (r·ŝ < 0) and within R_E of the axis.

    At 600 km the conical umbra/penumbra boundaries differ from the cylinder by ~10 s of orbit,
    less than the frame steps used here; the flag marks frames the renderer leaves unlit.
    """
    r = np.asarray(r_eci_m, dtype=np.float64)
    s = np.asarray(sun_dir_eci, dtype=np.float64)
    along = np.sum(r * s, axis=-1)
    perp = np.linalg.norm(r - along[..., None] * s, axis=-1)
    return (along < 0) & (perp < radius_m)
