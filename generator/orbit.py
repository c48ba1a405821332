"""Target orbit from the TLE with SGP4, and the Hill (RSW) frame.

Positions and velocities are in TEME, the frame SGP4 outputs, converted to metres.
"""
from __future__ import annotations

from datetime import datetime, timezone

import numpy as np

from h2a_dataset.rotations import matrix_to_quat

__all__ = ["propagate_teme", "hill_from_eci_matrix", "julian_date", "orbit_elements"]

#: NORAD 33500 (H-2A R/B, 2009-002J), epoch 2021-09-01, reconstructed 69-column form
#: (see shared reference facts §2: both checksums valid).
TLE_33500 = (
    "1 33500U 09002J   21244.37733068  .00000335  00000-0  42552-4 0  9995",
    "2 33500  98.0969 171.2530 0049984 145.9783 214.4654 14.87601870683122",
)


def julian_date(epoch: datetime) -> tuple[float, float]:
    """(jd, fraction) of a UTC datetime, the split SGP4 takes for precision."""
    from sgp4.api import jday

    e = epoch.astimezone(timezone.utc)
    return jday(e.year, e.month, e.day, e.hour, e.minute, e.second + e.microsecond * 1e-6)


def _satrec(line1: str, line2: str):
    try:
        from sgp4.api import WGS72, Satrec
    except ImportError as exc:  # pragma: no cover - exercised only without the extra
        raise ImportError("the orbit needs the 'sgp4' package: pip install 'h2a-dataset[render]'") from exc
    return Satrec.twoline2rv(line1, line2, WGS72)


def propagate_teme(line1: str, line2: str, start: datetime, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TEME position [m] and velocity [m/s] at start + t_s (seconds)."""
    sat = _satrec(line1, line2)
    jd, fr = julian_date(start)
    t_s = np.asarray(t_s, dtype=np.float64)
    err, r_km, v_km_s = sat.sgp4_array(np.full(t_s.shape, jd), fr + t_s / 86400.0)
    if np.any(err != 0):
        bad = int(np.flatnonzero(err)[0])
        raise RuntimeError(f"SGP4 error code {int(err[bad])} at t = {t_s[bad]:.1f} s after {start.isoformat()}: "
                           "the TLE cannot be propagated to this epoch (decayed or too far from the TLE epoch)")
    return r_km * 1e3, v_km_s * 1e3


def hill_from_eci_matrix(r_eci: np.ndarray, v_eci: np.ndarray) -> np.ndarray:
    """R_hill_from_eci with rows R = r/|r|, S = W×R, W = (r×v)/|r×v| (Vallado's RSW)."""
    r = np.asarray(r_eci, dtype=np.float64)
    v = np.asarray(v_eci, dtype=np.float64)
    rhat = r / np.linalg.norm(r, axis=-1, keepdims=True)
    h = np.cross(r, v)
    what = h / np.linalg.norm(h, axis=-1, keepdims=True)
    shat = np.cross(what, rhat)
    return np.stack([rhat, shat, what], axis=-2)


def q_hill_from_eci(r_eci, v_eci) -> np.ndarray:
    return matrix_to_quat(hill_from_eci_matrix(r_eci, v_eci))


def orbit_elements(r_eci: np.ndarray, v_eci: np.ndarray, mu: float = 398600.4418e9) -> dict[str, np.ndarray]:
    """Osculating inclination [deg], period [s] and altitude [m] (for checks and summaries)."""
    r = np.asarray(r_eci)
    v = np.asarray(v_eci)
    rn = np.linalg.norm(r, axis=-1)
    h = np.cross(r, v)
    inc = np.degrees(np.arccos(h[..., 2] / np.linalg.norm(h, axis=-1)))
    energy = 0.5 * np.sum(v * v, axis=-1) - mu / rn
    a = -mu / (2 * energy)
    period = 2 * np.pi * np.sqrt(a**3 / mu)
    return {"inclination_deg": inc, "period_s": period, "altitude_m": rn - 6378137.0, "sma_m": a}
