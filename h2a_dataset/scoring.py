"""Labels, submission validation and the benchmark score (issue #8; docs/scoring.md).

Three things live here:

* the labels file: :func:`write_labels` writes the ground-truth columns of a frame table to
  Parquet, :func:`strip_labels` removes everything pose-derived from a table for a public test
  split, :func:`load_labels` reads a labels file (or a full frame table) back;
* the submission: :func:`read_submission` reads CSV/Parquet bytes or files,
  :func:`validate_submission` checks it against the labels and raises :class:`SubmissionError`
  carrying every :class:`Problem` (with its 1-based data row) -- a submission is scored whole
  or refused, never partially;
* the score: :func:`score` returns a JSON-ready dict with, per config and overall, the SPEC2021
  score, the symmetry-aware (axis) orientation error, the θ_in / θ_out RMSE and a motion score;
  :func:`score_main` is the ``h2a score`` command line.

Formulas (re-derived; the reference is docs/scoring.md):

* SPEC2021 orientation term: e_q = 2·arccos|<q, q̂>| rad, computed in the equivalent and
  numerically exact form 2·atan2(‖vec(q̂* ⊗ q)‖, |w(q̂* ⊗ q)|); set to 0 below 0.169°.
* SPEC2021 position term: e_t = ‖t − t̂‖ / ‖t‖; set to 0 below 2.173e-3. The frame score is the
  sum of the two thresholded terms (orientation only when no translation is submitted); the
  SPEC score is the mean over frames.
* Axis error: the angle between the true and the predicted body symmetry axis (body +z) in the
  camera frame, atan2(‖a × â‖, a·â) in degrees. Roll about the axis does not change it, any tilt
  does, and a flipped axis gives 180°.
* θ errors: (θ̂ − θ) taken modulo 180° into [−90°, 90°) (θ_in, θ_out are arctan values, so 89°
  and −89° are 2° apart), then RMSE.
* Motion: per test sequence, fits of the submitted angles vs the same fits of the true angles
  (flatspin: least-squares rate of the 180°-unwrapped angle vs time; conic: a·sin(bt + c) + d),
  scored as the relative error of the rate (flatspin) or of the angular frequency b (conic) of
  the angle that moves most in the ground truth.
"""
from __future__ import annotations

import argparse
import dataclasses
import difflib
import hashlib
import io
import json
import math
import os
import sys
import warnings
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
import pandas as pd

from . import __version__
from .paper_vector import axis_from_image_angles, decode_rotation, encode_paper_vector
from .rotations import quat_conjugate, quat_multiply, quat_to_matrix
from .schema import CONFIGS, PLAN_COLUMNS

__all__ = [
    "LABEL_COLUMNS",
    "HIDDEN_COLUMNS",
    "SPEC_ORI_THRESHOLD_DEG",
    "SPEC_POS_THRESHOLD",
    "QUAT_NORM_TOL",
    "RESULT_FORMAT",
    "Problem",
    "SubmissionError",
    "ValidatedSubmission",
    "write_labels",
    "strip_labels",
    "load_labels",
    "read_submission",
    "validate_submission",
    "score",
    "score_main",
    "format_table",
    "spec_orientation_error_rad",
    "spec_position_error",
    "axis_error_deg",
    "wrap_deg_180",
    "symmetry_axis_cam",
]

#: Ground-truth columns of a labels file, in file order.
LABEL_COLUMNS = (
    "frame_id", "sequence_id", "tumble", "time_s",
    "q_cam_from_body", "t_cam_body_m",
    "theta_in_deg", "theta_out_deg", "pitch_deg", "roll_deg", "yaw_deg", "quadrant",
    "in_eclipse", "omega_body_rad_s",
)

#: Columns that reveal (or are computed from) the target's pose; removed by :func:`strip_labels`.
HIDDEN_COLUMNS = (
    "q_cam_from_body", "t_cam_body_m", "q_hill_from_body", "omega_body_rad_s",
    "target_distance_m", "theta_in_deg", "theta_out_deg", "pitch_deg", "roll_deg", "yaw_deg",
    "quadrant", "sun_dir_body", "chaser_pos_hill_m", "keypoints_2d_px", "bbox_xyxy_px",
    "visible_fraction", "mask",
)

#: SPEC2021 precision floors (Kelvins pose-estimation-2021 scoring).
SPEC_ORI_THRESHOLD_DEG = 0.169
SPEC_POS_THRESHOLD = 2.173e-3
#: |‖q‖ − 1| above this refuses the submission; below it q is normalised.
QUAT_NORM_TOL = 1e-3
#: Tolerance on the [−90°, 90°] range of submitted θ_in / θ_out.
THETA_RANGE_TOL_DEG = 1e-6
RESULT_FORMAT = "h2a-score/1"
#: A fitted submitted sinusoid with an amplitude below this fraction of the true one counts as
#: no oscillation (frequency 0) in the conic motion score.
FLAT_AMPLITUDE_FRACTION = 0.01
#: Shown by the CLI before "... and N more".
MAX_PRINTED_PROBLEMS = 50

_Q_COLS = ("qw", "qx", "qy", "qz")
_T_COLS = ("tx", "ty", "tz")
_QUAD_COLS = ("quadrant_x", "quadrant_y", "quadrant_z")
_EULER_COLS = ("pitch_deg", "roll_deg", "yaw_deg")
_THETA_COLS = ("theta_in_deg", "theta_out_deg")
#: Columns a submission may carry along (copied from the public test split); sequence_id and
#: tumble are checked against the labels, the others are ignored.
_PASSTHROUGH_COLS = ("sequence_id", "tumble", "time_s", "frame_index", "sun_case", "split")
_ANGLE_FORM_COLS = _THETA_COLS + _EULER_COLS + _QUAD_COLS + ("quadrant",)
_KNOWN_COLS = (
    ("frame_id",) + _Q_COLS + ("q_cam_from_body",) + _T_COLS + ("t_cam_body_m",)
    + _ANGLE_FORM_COLS + _PASSTHROUGH_COLS
)


# --------------------------------------------------------------------------------------------
# Problems
# --------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Problem:
    """One reason to refuse a submission.

    ``row`` is the 1-based data row of the submission (the header is not counted, so in a CSV
    file row N is line N + 1); None for problems of the whole file (columns, missing frames).
    """

    message: str
    row: int | None = None
    column: str | None = None

    def __str__(self) -> str:
        where = []
        if self.row is not None:
            where.append(f"row {self.row}")
        if self.column is not None:
            where.append(f"column {self.column!r}")
        return (", ".join(where) + ": " if where else "") + self.message

    def to_dict(self) -> dict:
        return {"row": self.row, "column": self.column, "message": self.message}


class SubmissionError(ValueError):
    """The submission was refused; ``problems`` lists every reason found."""

    def __init__(self, problems: Sequence[Problem] | Problem | str):
        if isinstance(problems, (Problem, str)):
            problems = [problems]
        self.problems: list[Problem] = [p if isinstance(p, Problem) else Problem(str(p)) for p in problems]
        head = "; ".join(str(p) for p in self.problems[:5])
        more = f" (and {len(self.problems) - 5} more)" if len(self.problems) > 5 else ""
        super().__init__(f"submission refused, {len(self.problems)} problem(s): {head}{more}")


def _short(value: Any, n: int = 40) -> str:
    try:
        s = repr(value)
    except Exception:  # noqa: BLE001 - a value whose repr fails is still only reported
        s = f"<{type(value).__name__}>"
    return s if len(s) <= n else s[: n - 3] + "..."


# --------------------------------------------------------------------------------------------
# Labels
# --------------------------------------------------------------------------------------------


def _stack(values, width: int, name: str) -> np.ndarray:
    out = np.empty((len(values), width), dtype=np.float64)
    for i, v in enumerate(values):
        a = np.asarray(v, dtype=np.float64).reshape(-1)
        if a.shape != (width,):
            raise ValueError(f"{name}: row {i} has {a.size} elements, expected {width}")
        out[i] = a
    return out


def write_labels(frame_table, path) -> Path:
    """Write the ground-truth columns (:data:`LABEL_COLUMNS`) of a frame table to Parquet.

    ``frame_table`` is a pandas DataFrame (list columns holding sequences/arrays) or a pyarrow
    Table with the frame-table schema (h2a_dataset.schema). Types follow the schema
    (fixed-size lists for vectors). Returns the path written.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    if isinstance(frame_table, pa.Table):
        frame_table = frame_table.select([c for c in LABEL_COLUMNS if c in frame_table.column_names]).to_pandas()
    missing = [c for c in LABEL_COLUMNS if c not in frame_table.columns]
    if missing:
        raise ValueError(f"write_labels: frame table lacks column(s) {missing}")
    arrays, fields = [], []
    for name in LABEL_COLUMNS:
        typ = PLAN_COLUMNS[name][0]
        col = frame_table[name]
        if pa.types.is_fixed_size_list(typ):
            width = typ.list_size
            flat = _stack(list(col), width, name).reshape(-1)
            values = pa.array(flat, type=pa.float64()).cast(typ.value_type)
            arr = pa.FixedSizeListArray.from_arrays(values, width)
        else:
            arr = pa.array(col.to_numpy(), type=typ) if not pa.types.is_string(typ) else pa.array(
                [str(v) for v in col], type=typ)
        arrays.append(arr)
        fields.append(pa.field(name, typ))
    meta = {"h2a": json.dumps({"kind": "labels", "version": 1, "columns": list(LABEL_COLUMNS)})}
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields).with_metadata(meta))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path)
    return path


def strip_labels(table):
    """The table without :data:`HIDDEN_COLUMNS` (pose and anything derived from it).

    Accepts a pandas DataFrame or a pyarrow Table and returns the same kind. For an Arrow table
    the Hugging Face features in the 'huggingface' schema metadata are trimmed to match.
    """
    import pyarrow as pa

    if isinstance(table, pa.Table):
        keep = [c for c in table.column_names if c not in HIDDEN_COLUMNS]
        out = table.select(keep)
        meta = dict(table.schema.metadata or {})
        raw = meta.get(b"huggingface")
        if raw is not None:
            try:
                hf = json.loads(raw)
                feats = hf.get("info", {}).get("features")
                if isinstance(feats, dict):
                    hf["info"]["features"] = {k: v for k, v in feats.items() if k not in HIDDEN_COLUMNS}
                    meta[b"huggingface"] = json.dumps(hf).encode()
            except (ValueError, AttributeError, TypeError):
                pass
        return out.replace_schema_metadata(meta or None)
    if isinstance(table, pd.DataFrame):
        return table.drop(columns=[c for c in table.columns if c in HIDDEN_COLUMNS])
    raise TypeError(f"strip_labels: expected a pandas DataFrame or a pyarrow Table, got {type(table).__name__}")


_LABELS_REQUIRED = ("frame_id", "sequence_id", "tumble", "time_s", "q_cam_from_body")


def load_labels(source) -> pd.DataFrame:
    """Labels as a DataFrame from a Parquet path, a DataFrame or a pyarrow Table.

    A full frame table also works: only the label columns are read.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    if isinstance(source, pd.DataFrame):
        return source
    if isinstance(source, pa.Table):
        return source.select([c for c in LABEL_COLUMNS if c in source.column_names]).to_pandas()
    path = Path(source)
    names = pq.read_schema(path).names
    return pq.read_table(path, columns=[c for c in LABEL_COLUMNS if c in names]).to_pandas()


@dataclasses.dataclass
class _Labels:
    frame_id: np.ndarray  # object array of str
    sequence_id: np.ndarray
    tumble: np.ndarray
    time_s: np.ndarray
    q: np.ndarray  # [N, 4], unit
    t: np.ndarray | None  # [N, 3]
    theta_in: np.ndarray
    theta_out: np.ndarray
    axis: np.ndarray  # [N, 3], unit
    index: dict  # frame_id -> position

    def subset(self, idx: np.ndarray) -> "_Labels":
        fid = self.frame_id[idx]
        return _Labels(
            fid, self.sequence_id[idx], self.tumble[idx], self.time_s[idx], self.q[idx],
            None if self.t is None else self.t[idx], self.theta_in[idx], self.theta_out[idx],
            self.axis[idx], {f: i for i, f in enumerate(fid)},
        )


def _prepare_labels(labels_df: pd.DataFrame) -> _Labels:
    missing = [c for c in _LABELS_REQUIRED if c not in labels_df.columns]
    if missing:
        raise ValueError(f"labels lack column(s) {missing}")
    n = len(labels_df)
    if n == 0:
        raise ValueError("labels have no frames")
    fid = np.array([str(v) for v in labels_df["frame_id"]], dtype=object)
    if len(set(fid)) != n:
        dup = pd.Series(fid)[pd.Series(fid).duplicated()].iloc[0]
        raise ValueError(f"labels: duplicate frame_id {dup!r}")
    q = _stack(list(labels_df["q_cam_from_body"]), 4, "labels q_cam_from_body")
    qn = np.linalg.norm(q, axis=1)
    if not np.all(np.isfinite(q)) or np.any(np.abs(qn - 1) > QUAT_NORM_TOL):
        raise ValueError("labels: q_cam_from_body must be finite unit quaternions")
    q = q / qn[:, None]
    t = None
    if "t_cam_body_m" in labels_df.columns:
        t = _stack(list(labels_df["t_cam_body_m"]), 3, "labels t_cam_body_m")
        if not np.all(np.isfinite(t)) or np.any(np.linalg.norm(t, axis=1) <= 0):
            raise ValueError("labels: t_cam_body_m must be finite and non-zero")
    time_s = np.asarray(labels_df["time_s"], dtype=np.float64)
    if not np.all(np.isfinite(time_s)):
        raise ValueError("labels: time_s must be finite")
    enc = None
    if "theta_in_deg" in labels_df.columns and "theta_out_deg" in labels_df.columns:
        ti = np.asarray(labels_df["theta_in_deg"], dtype=np.float64)
        to = np.asarray(labels_df["theta_out_deg"], dtype=np.float64)
    else:
        enc = encode_paper_vector(q)
        ti, to = enc["theta_in_deg"], enc["theta_out_deg"]
    return _Labels(
        frame_id=fid,
        sequence_id=np.array([str(v) for v in labels_df["sequence_id"]], dtype=object),
        tumble=np.array([str(v) for v in labels_df["tumble"]], dtype=object),
        time_s=time_s,
        q=q,
        t=t,
        theta_in=ti,
        theta_out=to,
        axis=symmetry_axis_cam(q),
        index={f: i for i, f in enumerate(fid)},
    )


# --------------------------------------------------------------------------------------------
# Reading and validating a submission
# --------------------------------------------------------------------------------------------


def read_submission(source) -> pd.DataFrame:
    """A submission as a DataFrame, from a DataFrame, a CSV/Parquet path, or raw bytes.

    Parquet is recognised by its magic bytes (``PAR1``), anything else is read as CSV text
    (UTF-8, comma-separated, one header line; every CSV cell is read as text and converted by
    :func:`validate_submission`, so a bad cell is reported with its row).
    Raises :class:`SubmissionError` if the input cannot be read at all.
    """
    if isinstance(source, pd.DataFrame):
        return source
    if isinstance(source, (bytes, bytearray, memoryview)):
        data, name = bytes(source), "<bytes>"
    elif isinstance(source, (str, os.PathLike)):
        name = os.fspath(source)
        try:
            data = Path(name).read_bytes()
        except OSError as e:
            raise SubmissionError(f"cannot read submission file {name!r}: {e}") from None
    else:
        raise SubmissionError(f"unsupported submission object of type {type(source).__name__}")
    if data[:4] == b"PAR1":
        import pyarrow.parquet as pq

        try:
            return pq.read_table(io.BytesIO(data)).to_pandas()
        except Exception as e:  # noqa: BLE001 - any Arrow failure means "not a readable Parquet file"
            raise SubmissionError(f"cannot read {name} as Parquet: {type(e).__name__}: {e}") from None
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise SubmissionError(f"cannot read {name}: not UTF-8 text and not Parquet ({e})") from None
    if not text.strip():
        raise SubmissionError(f"{name} is empty")
    if "\x00" in text:
        raise SubmissionError(f"cannot read {name}: NUL byte in CSV text")
    try:
        return pd.read_csv(io.StringIO(text), dtype=str, keep_default_na=False, skipinitialspace=True)
    except Exception as e:  # noqa: BLE001 - pandas raises many types for malformed CSV
        raise SubmissionError(f"cannot parse {name} as CSV: {type(e).__name__}: {e}") from None


@dataclasses.dataclass
class ValidatedSubmission:
    """A submission that passed validation, aligned to the (config-restricted) labels order."""

    form: str  # "pose" or "angles"
    q: np.ndarray | None  # [N, 4] unit quaternions (pose form, or angles form with pitch/roll/yaw)
    t: np.ndarray | None  # [N, 3]
    theta_in: np.ndarray  # [N] deg
    theta_out: np.ndarray  # [N] deg
    axis: np.ndarray  # [N, 3] unit symmetry axis, camera frame
    quadrant_given: bool
    warnings: list[str]


def _is_missing(v) -> bool:
    if v is None or v is pd.NA or v is pd.NaT:
        return True
    if isinstance(v, float) and math.isnan(v):
        return True
    if isinstance(v, str) and v.strip() == "":
        return True
    return False


def _to_float(v) -> tuple[float | None, str | None]:
    """(value, None) or (None, reason). NaN/inf are returned as values (checked by the caller)."""
    if _is_missing(v):
        return None, "missing value"
    if isinstance(v, (bool, np.bool_)):
        return None, f"expected a number, got a boolean {_short(v)}"
    if isinstance(v, (int, float, np.integer, np.floating)):
        try:
            return float(v), None
        except (OverflowError, ValueError, TypeError):
            return None, f"number out of range {_short(v)}"
    if isinstance(v, str):
        try:
            return float(v.strip()), None
        except (ValueError, OverflowError):
            return None, f"not a number: {_short(v)}"
    return None, f"expected a number, got {type(v).__name__} {_short(v)}"


def _numeric_column(series: pd.Series, column: str, problems: list[Problem]) -> np.ndarray:
    """Floats of a column; every bad cell (missing, not a number, NaN, inf) becomes a Problem."""
    n = len(series)
    out = np.full(n, np.nan)
    ok = np.zeros(n, dtype=bool)
    dt = series.dtype
    if (pd.api.types.is_float_dtype(dt) or pd.api.types.is_integer_dtype(dt)) and not pd.api.types.is_bool_dtype(dt):
        with np.errstate(all="ignore"):
            vals = series.to_numpy(dtype=np.float64, na_value=np.nan)
        out[:] = vals
        ok[:] = True
        for i in np.flatnonzero(~np.isfinite(vals)):
            v = vals[i]
            problems.append(Problem("missing value (NaN)" if np.isnan(v) else f"non-finite value {v}", int(i) + 1, column))
            ok[i] = False
        return out
    for i, v in enumerate(series.tolist()):
        f, why = _to_float(v)
        if why is not None:
            problems.append(Problem(why, i + 1, column))
        elif not math.isfinite(f):
            problems.append(Problem(f"non-finite value {f}", i + 1, column))
        else:
            out[i] = f
            ok[i] = True
    return out


def _list_column(series: pd.Series, column: str, width: int, problems: list[Problem]) -> np.ndarray:
    """[N, width] floats from a list column (lists/arrays, or text like '[1, 0, 0, 0]')."""
    n = len(series)
    out = np.full((n, width), np.nan)
    for i, v in enumerate(series.tolist()):
        row = i + 1
        items = None
        if isinstance(v, str):
            s = v.strip()
            if s[:1] in "[(" and s[-1:] in "])":
                s = s[1:-1]
            parts = [p for p in s.replace(",", " ").replace(";", " ").split() if p]
            items = parts
        elif isinstance(v, (list, tuple, np.ndarray)):
            try:
                items = list(np.asarray(v, dtype=object).reshape(-1))
            except Exception:  # noqa: BLE001 - ragged/odd sequences are reported as malformed
                items = None
        if items is None:
            if _is_missing(v):
                problems.append(Problem("missing value", row, column))
            else:
                problems.append(Problem(f"expected a list of {width} numbers, got {type(v).__name__} {_short(v)}", row, column))
            continue
        if len(items) != width:
            problems.append(Problem(f"expected {width} numbers, got {len(items)}: {_short(v)}", row, column))
            continue
        vals = []
        for it in items:
            f, why = _to_float(it)
            if why is not None:
                problems.append(Problem(f"element {why}", row, column))
                break
            if not math.isfinite(f):
                problems.append(Problem(f"non-finite element {f}", row, column))
                break
            vals.append(f)
        else:
            out[i] = vals
    return out


def _column_names(df: pd.DataFrame, problems: list[Problem]) -> list[str] | None:
    names = []
    for c in df.columns:
        if isinstance(c, tuple):
            c = ".".join(str(x) for x in c)
        names.append(str(c).strip())
    seen, dups = set(), []
    for c in names:
        if c in seen and c not in dups:
            dups.append(c)
        seen.add(c)
    for c in dups:
        problems.append(Problem(f"duplicate column {c!r}"))
    return None if dups else names


def _check_sets(present: set, group: Sequence[str], what: str, problems: list[Problem]) -> bool:
    """All or none of ``group``; True if all."""
    have = [c for c in group if c in present]
    if have and len(have) != len(group):
        missing = [c for c in group if c not in present]
        problems.append(Problem(f"{what}: column(s) {', '.join(have)} given but {', '.join(missing)} missing"))
        return False
    return len(have) == len(group)


def validate_submission(submission, labels, config: str | None = None) -> ValidatedSubmission:
    """Check a submission against the labels; return it aligned to the labels' frame order.

    ``submission``: DataFrame, path or bytes (see :func:`read_submission`). ``labels``: a
    labels DataFrame / path / Table. ``config``: None or 'all' for every frame of the labels,
    else one of :data:`h2a_dataset.schema.CONFIGS` (only that config's frames are expected).
    Raises :class:`SubmissionError` with every problem found.
    """
    lab = labels if isinstance(labels, _Labels) else _prepare_labels(load_labels(labels))
    lab, problems = _restrict(lab, config)
    if problems:
        raise SubmissionError(problems)
    return _validate(read_submission(submission), lab, config)[0]


def _restrict(lab: _Labels, config: str | None) -> tuple[_Labels, list[Problem]]:
    if config is None or config == "all":
        return lab, []
    if not isinstance(config, str) or config not in CONFIGS:
        return lab, [Problem(f"unknown config {config!r}; expected 'all' or one of {', '.join(CONFIGS)}")]
    idx = np.flatnonzero(lab.tumble == config)
    if idx.size == 0:
        present = sorted(set(lab.tumble))
        return lab, [Problem(f"the labels have no frames of config {config!r} (they have {', '.join(present)})")]
    return lab.subset(idx), []


def _validate(sub: pd.DataFrame, lab: _Labels, config: str | None,
              all_labels: _Labels | None = None) -> tuple[ValidatedSubmission, list[Problem]]:
    problems: list[Problem] = []
    warnings: list[str] = []
    if not isinstance(sub, pd.DataFrame):
        raise SubmissionError(f"expected a table, got {type(sub).__name__}")
    names = _column_names(sub, problems)
    if names is None:
        raise SubmissionError(problems)
    sub = sub.copy(deep=False)
    sub.columns = names
    present = set(names)
    n = len(sub)

    # ---- columns -------------------------------------------------------------------------
    for c in names:
        if c not in _KNOWN_COLS:
            hint = difflib.get_close_matches(c, _KNOWN_COLS, n=1)
            extra = f" (did you mean {hint[0]!r}?)" if hint else ""
            if c == "" or c.startswith("Unnamed:"):
                extra = " (an unnamed column: was the CSV written with its index? use index=False)"
            problems.append(Problem(f"unknown column{extra}", None, c))
    if "frame_id" not in present:
        problems.append(Problem("missing column", None, "frame_id"))
    has_q_cols = any(c in present for c in _Q_COLS)
    has_q_list = "q_cam_from_body" in present
    has_angles = any(c in present for c in _ANGLE_FORM_COLS)
    form = None
    if (has_q_cols or has_q_list) and has_angles:
        problems.append(Problem("give either a pose (qw,qx,qy,qz or q_cam_from_body) or the paper's angles "
                                "(theta_in_deg, theta_out_deg, ...), not both"))
    elif has_q_cols and has_q_list:
        problems.append(Problem("give the quaternion once: qw,qx,qy,qz or q_cam_from_body, not both"))
    elif has_q_cols:
        if _check_sets(present, _Q_COLS, "quaternion", problems):
            form = "pose"
    elif has_q_list:
        form = "pose"
    elif has_angles:
        ok = True
        for c in _THETA_COLS:
            if c not in present:
                problems.append(Problem("missing column (the angles form needs theta_in_deg and theta_out_deg)", None, c))
                ok = False
        ok &= _check_sets(present, _EULER_COLS, "object angles (all three or none)", problems) or not any(
            c in present for c in _EULER_COLS)
        if "quadrant" in present and any(c in present for c in _QUAD_COLS):
            problems.append(Problem("give the quadrant once: quadrant_x/y/z or a quadrant list column, not both"))
            ok = False
        else:
            ok &= _check_sets(present, _QUAD_COLS, "quadrant bits (all three or none)", problems) or not any(
                c in present for c in _QUAD_COLS)
        form = "angles" if ok else None
    else:
        problems.append(Problem("no prediction columns: give qw,qx,qy,qz (or q_cam_from_body) for a pose, "
                                "or theta_in_deg,theta_out_deg for the paper's angles"))
    has_t = False
    if "t_cam_body_m" in present and any(c in present for c in _T_COLS):
        problems.append(Problem("give the translation once: tx,ty,tz or t_cam_body_m, not both"))
    elif "t_cam_body_m" in present:
        has_t = True
    elif any(c in present for c in _T_COLS):
        has_t = _check_sets(present, _T_COLS, "translation", problems)
    if n == 0:
        problems.append(Problem("the submission has no rows"))

    # ---- frame ids -----------------------------------------------------------------------
    pos = np.full(n, -1, dtype=np.int64)  # label position of each row (-1: unusable)
    if "frame_id" in present:
        first_row: dict[str, int] = {}
        everything = all_labels if all_labels is not None else lab
        for i, v in enumerate(sub["frame_id"].tolist()):
            row = i + 1
            if _is_missing(v):
                problems.append(Problem("missing frame_id", row, "frame_id"))
                continue
            if isinstance(v, (str, int, np.integer)) and not isinstance(v, (bool, np.bool_)):
                fid = str(v)
            else:
                problems.append(Problem(f"frame_id must be text, got {type(v).__name__} {_short(v)}", row, "frame_id"))
                continue
            if fid in first_row:
                problems.append(Problem(f"duplicate frame_id {_short(fid)} (first at row {first_row[fid]})", row, "frame_id"))
                continue
            first_row[fid] = row
            j = lab.index.get(fid)
            if j is None:
                k = everything.index.get(fid)
                if k is not None:
                    problems.append(Problem(f"frame_id {_short(fid)} belongs to config {everything.tumble[k]!r}, "
                                            f"not {config!r}", row, "frame_id"))
                else:
                    problems.append(Problem(f"unknown frame_id {_short(fid)}", row, "frame_id"))
                continue
            pos[i] = j
        seen = set(first_row)
        for f in lab.frame_id:
            if f not in seen:
                problems.append(Problem(f"missing prediction for frame_id {_short(f)}", None, "frame_id"))

    # ---- passthrough consistency ------------------------------------------------------------
    for c, truth in (("sequence_id", lab.sequence_id), ("tumble", lab.tumble)):
        if c in present:
            for i, v in enumerate(sub[c].tolist()):
                if pos[i] >= 0 and not _is_missing(v) and str(v) != truth[pos[i]]:
                    what = "config" if c == "tumble" else "sequence"
                    problems.append(Problem(f"wrong {what}: {_short(v)} but frame {_short(lab.frame_id[pos[i]])} "
                                            f"is in {truth[pos[i]]!r}", i + 1, c))

    # ---- values --------------------------------------------------------------------------
    q = t = ti = to = quad = euler = None
    if form == "pose":
        if has_q_list:
            q = _list_column(sub["q_cam_from_body"], "q_cam_from_body", 4, problems)
        else:
            q = np.stack([_numeric_column(sub[c], c, problems) for c in _Q_COLS], axis=1)
        norm = np.linalg.norm(q, axis=1)
        qcol = "q_cam_from_body" if has_q_list else "qw,qx,qy,qz"
        for i in np.flatnonzero(np.isfinite(norm) & (np.abs(norm - 1.0) > QUAT_NORM_TOL)):
            problems.append(Problem(f"quaternion norm {norm[i]:.6g} is not 1 (|‖q‖ − 1| > {QUAT_NORM_TOL:g})",
                                    int(i) + 1, qcol))
    elif form == "angles":
        ti = _numeric_column(sub["theta_in_deg"], "theta_in_deg", problems)
        to = _numeric_column(sub["theta_out_deg"], "theta_out_deg", problems)
        for c, arr in (("theta_in_deg", ti), ("theta_out_deg", to)):
            for i in np.flatnonzero(np.isfinite(arr) & (np.abs(arr) > 90.0 + THETA_RANGE_TOL_DEG)):
                problems.append(Problem(f"{arr[i]:.6g}° is outside the arctan range [−90°, 90°]", int(i) + 1, c))
        if all(c in present for c in _EULER_COLS):
            euler = np.stack([_numeric_column(sub[c], c, problems) for c in _EULER_COLS], axis=1)
        if "quadrant" in present:
            quad = _list_column(sub["quadrant"], "quadrant", 3, problems)
            qcols = ["quadrant"] * 3
        elif all(c in present for c in _QUAD_COLS):
            quad = np.stack([_numeric_column(sub[c], c, problems) for c in _QUAD_COLS], axis=1)
            qcols = list(_QUAD_COLS)
        if quad is not None:
            bad = np.isfinite(quad) & (quad != 1.0) & (quad != -1.0)
            for i, k in zip(*np.nonzero(bad)):
                problems.append(Problem(f"quadrant bit must be +1 or -1, got {quad[i, k]:g}", int(i) + 1, qcols[k]))
    if has_t:
        if "t_cam_body_m" in present:
            t = _list_column(sub["t_cam_body_m"], "t_cam_body_m", 3, problems)
        else:
            t = np.stack([_numeric_column(sub[c], c, problems) for c in _T_COLS], axis=1)

    if problems:
        problems.sort(key=lambda p: (p.row is not None, p.row if p.row is not None else 0))
        raise SubmissionError(problems)
    if form is None:  # unreachable: a missing form always adds a problem
        raise SubmissionError("no usable prediction columns")

    # ---- align to label order ------------------------------------------------------------
    order = np.empty(len(lab.frame_id), dtype=np.int64)
    order[pos] = np.arange(n)
    quadrant_given = True
    if form == "pose":
        q = q[order] / np.linalg.norm(q[order], axis=1, keepdims=True)
        enc = encode_paper_vector(q)
        ti, to = enc["theta_in_deg"], enc["theta_out_deg"]
        axis = symmetry_axis_cam(q)
    else:
        ti, to = np.clip(ti[order], -90.0, 90.0), np.clip(to[order], -90.0, 90.0)
        if quad is None:
            quadrant_given = False
            quad = np.ones((len(order), 3))
            warnings.append("no quadrant bits given: the symmetry axis is taken in the image-down half space "
                            "(quadrant_y = +1) for every frame")
        else:
            quad = quad[order]
        axis = axis_from_image_angles(np.radians(ti), np.radians(to), quad)
        q = decode_rotation(*euler[order].T) if euler is not None else None
    if t is not None:
        t = t[order]
    return ValidatedSubmission(form, q, t, ti, to, axis, quadrant_given, warnings), []


# --------------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------------


def symmetry_axis_cam(q_cam_from_body) -> np.ndarray:
    """The body symmetry axis (+z_B) in the camera frame: third column of R(q_cam_from_body)."""
    return quat_to_matrix(q_cam_from_body)[..., :, 2]


def spec_orientation_error_rad(q_true, q_pred) -> np.ndarray:
    """SPEC orientation error 2·arccos|<q, q̂>| in radians, in its numerically exact atan2 form."""
    r = quat_multiply(quat_conjugate(np.asarray(q_pred, dtype=np.float64)), np.asarray(q_true, dtype=np.float64))
    return 2.0 * np.arctan2(np.linalg.norm(r[..., 1:], axis=-1), np.abs(r[..., 0]))


def spec_position_error(t_true, t_pred) -> np.ndarray:
    """SPEC position error ‖t − t̂‖ / ‖t‖ (dimensionless)."""
    t_true, t_pred = np.asarray(t_true, dtype=np.float64), np.asarray(t_pred, dtype=np.float64)
    return np.linalg.norm(t_true - t_pred, axis=-1) / np.linalg.norm(t_true, axis=-1)


def axis_error_deg(axis_true, axis_pred) -> np.ndarray:
    """Angle between two axis directions in degrees, [0, 180] (flipped = 180)."""
    a, b = np.asarray(axis_true, dtype=np.float64), np.asarray(axis_pred, dtype=np.float64)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))


def wrap_deg_180(err_deg) -> np.ndarray:
    """An angle difference modulo 180°, into [−90°, 90°)."""
    return np.mod(np.asarray(err_deg, dtype=np.float64) + 90.0, 180.0) - 90.0


@dataclasses.dataclass
class _FrameErrors:
    spec_ori: np.ndarray | None  # thresholded, rad
    spec_pos: np.ndarray | None  # thresholded
    ori_rad: np.ndarray | None  # raw
    pos_rel: np.ndarray | None  # raw
    axis_deg: np.ndarray
    d_theta_in: np.ndarray
    d_theta_out: np.ndarray


def _frame_errors(lab: _Labels, v: ValidatedSubmission) -> _FrameErrors:
    ori = spec_ori = pos = spec_pos = None
    if v.q is not None:
        ori = spec_orientation_error_rad(lab.q, v.q)
        spec_ori = np.where(ori < np.radians(SPEC_ORI_THRESHOLD_DEG), 0.0, ori)
    if v.t is not None and lab.t is not None:
        pos = spec_position_error(lab.t, v.t)
        spec_pos = np.where(pos < SPEC_POS_THRESHOLD, 0.0, pos)
    return _FrameErrors(
        spec_ori, spec_pos, ori, pos,
        axis_error_deg(lab.axis, v.axis),
        wrap_deg_180(v.theta_in - lab.theta_in),
        wrap_deg_180(v.theta_out - lab.theta_out),
    )


def _f(x) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _aggregate(e: _FrameErrors, idx: np.ndarray) -> dict:
    def mean(a):
        return None if a is None or idx.size == 0 else _f(np.mean(a[idx]))

    def median(a):
        return None if a is None or idx.size == 0 else _f(np.median(a[idx]))

    spec = None
    if e.spec_ori is not None and idx.size:
        frame = e.spec_ori[idx] + (e.spec_pos[idx] if e.spec_pos is not None else 0.0)
        spec = _f(np.mean(frame))
    rmse = (lambda a: None if idx.size == 0 else _f(np.sqrt(np.mean(a[idx] ** 2))))
    return {
        "n_frames": int(idx.size),
        "spec_score": spec,
        "spec_orientation_score": mean(e.spec_ori),
        "spec_position_score": mean(e.spec_pos),
        "orientation_error_deg_mean": None if e.ori_rad is None else mean(np.degrees(e.ori_rad)),
        "orientation_error_deg_median": None if e.ori_rad is None else median(np.degrees(e.ori_rad)),
        "position_error_mean": mean(e.pos_rel),
        "axis_error_deg_mean": mean(e.axis_deg),
        "axis_error_deg_median": median(e.axis_deg),
        "theta_in_rmse_deg": rmse(e.d_theta_in),
        "theta_out_rmse_deg": rmse(e.d_theta_out),
    }


# --------------------------------------------------------------------------------------------
# Motion
# --------------------------------------------------------------------------------------------


def _motion_backend():
    """(fit_rate, fit_sinusoid, name): the project's motion fits, one implementation for the
    scorer and for the motion study."""
    from . import motion

    return motion.fit_rate, motion.fit_sinusoid, f"{__package__}.motion"


def _wrap_pi(x: float) -> float:
    return float((x + np.pi) % (2 * np.pi) - np.pi)


def _sine_params(fit) -> dict:
    """Canonical (a >= 0, b >= 0, c in [−π, π)) parameters of a sinusoid fit."""
    def attr(*names):
        for n in names:
            if hasattr(fit, n):
                return float(getattr(fit, n))
        raise ValueError(f"sinusoid fit result has none of {names}")

    # h2a_dataset.motion.SinusoidFit names them a_deg, b_rad_s, c_rad, d_deg, rmse_deg
    a, b, c, d = attr("a_deg", "a"), attr("b_rad_s", "b"), attr("c_rad", "c"), attr("d_deg", "d")
    if b < 0:  # a sin(−|b|t + c) = −a sin(|b|t − c)
        a, b, c = -a, -b, -c
    if a < 0:
        a, c = -a, c + np.pi
    out = {"a_deg": a, "b_rad_s": b, "period_s": (2 * np.pi / b) if b > 0 else None, "c_rad": _wrap_pi(c), "d_deg": d}
    for key, names in (("r2", ("r2",)), ("rmse_deg", ("rmse_deg", "rmse"))):
        for n in names:
            if hasattr(fit, n):
                out[key] = getattr(fit, n)
                break
    return {k: _f(v) for k, v in out.items()}


_FIT_ERRORS = (ValueError, RuntimeError, ArithmeticError, np.linalg.LinAlgError)


def _motion_kind(config: str) -> str | None:
    if config.startswith("flatspin"):
        return "rate"
    if config.startswith("conic"):
        return "sinusoid"
    return None


def _quiet(fn):
    """``fn`` with warnings silenced (curve_fit's OptimizeWarning on degenerate predictions)."""
    def call(*args, **kw):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return fn(*args, **kw)
    return call


def _motion(lab: _Labels, v: ValidatedSubmission, backend) -> dict:
    """Per-sequence motion fits and errors (keyed by sequence_id)."""
    fit_rate, fit_sinusoid = _quiet(backend[0]), _quiet(backend[1])
    out: dict[str, dict] = {}
    for seq in sorted(set(lab.sequence_id)):
        idx = np.flatnonzero(lab.sequence_id == seq)
        idx = idx[np.argsort(lab.time_s[idx], kind="stable")]
        cfg = str(lab.tumble[idx[0]])
        kind = _motion_kind(cfg)
        entry: dict[str, Any] = {"config": cfg, "n_frames": int(idx.size), "kind": kind,
                                 "angles": {}, "dominant_angle": None, "motion_error": None}
        out[seq] = entry
        if kind is None:
            entry["note"] = "no motion model for this config"
            continue
        t = lab.time_s[idx]
        best = -1.0
        for name, truth, pred in (("theta_in_deg", lab.theta_in, v.theta_in), ("theta_out_deg", lab.theta_out, v.theta_out)):
            yt, yp = truth[idx], pred[idx]
            rec: dict[str, Any] = {}
            if kind == "rate":
                try:
                    ft = fit_rate(t, yt, period_deg=180.0)
                except _FIT_ERRORS as e:
                    rec["note"] = f"ground-truth fit failed: {e}"
                    entry["angles"][name] = rec
                    continue
                try:
                    rp = float(fit_rate(t, yp, period_deg=180.0).rate_deg_s)
                    if not math.isfinite(rp):
                        raise ValueError("non-finite rate")
                except _FIT_ERRORS:
                    rp, rec["note"] = 0.0, "fit of the submitted angles failed; counted as rate 0"
                rt = float(ft.rate_deg_s)
                rec.update(true_rate_deg_s=_f(rt), pred_rate_deg_s=_f(rp), rate_error_deg_s=_f(abs(rp - rt)),
                           rate_rel_error=_f(abs(rp - rt) / abs(rt)) if abs(rt) > 1e-12 else None)
                size = abs(rt) * float(np.ptp(t))
                primary = rec["rate_rel_error"]
            else:
                ut, up = np.unwrap(yt, period=180.0), np.unwrap(yp, period=180.0)
                try:
                    st = _sine_params(fit_sinusoid(t, ut))
                except _FIT_ERRORS as e:
                    rec["note"] = f"ground-truth fit failed: {e}"
                    entry["angles"][name] = rec
                    continue
                try:
                    sp = _sine_params(fit_sinusoid(t, up))
                    if sp["b_rad_s"] is None:
                        raise ValueError("non-finite fit")
                except _FIT_ERRORS:
                    sp = {"a_deg": 0.0, "b_rad_s": 0.0, "period_s": None, "c_rad": 0.0, "d_deg": float(np.mean(up))}
                    rec["note"] = "fit of the submitted angles failed; counted as frequency 0"
                if sp["a_deg"] < FLAT_AMPLITUDE_FRACTION * st["a_deg"] and "note" not in rec:
                    # a (nearly) constant prediction: its fitted frequency is noise
                    sp["b_rad_s"], sp["period_s"] = 0.0, None
                    rec["note"] = (f"submitted amplitude below {FLAT_AMPLITUDE_FRACTION:g} of the true one; "
                                   "counted as frequency 0")
                bt, bp = st["b_rad_s"], sp["b_rad_s"]
                rec.update(true=st, pred=sp,
                           frequency_rel_error=_f(abs(bp - bt) / bt) if bt and bt > 1e-12 else None,
                           amplitude_error_deg=_f(abs(sp["a_deg"] - st["a_deg"])),
                           offset_error_deg=_f(abs(wrap_deg_180(sp["d_deg"] - st["d_deg"]))),
                           phase_error_rad=_f(abs(_wrap_pi(sp["c_rad"] - st["c_rad"]))))
                size = st["a_deg"] or 0.0
                primary = rec["frequency_rel_error"]
            entry["angles"][name] = rec
            if primary is not None and size > best:
                best = size
                entry["dominant_angle"], entry["motion_error"] = name, primary
    return out


# --------------------------------------------------------------------------------------------
# Score
# --------------------------------------------------------------------------------------------


def _mean_or_none(xs: Iterable) -> float | None:
    xs = [x for x in xs if x is not None]
    return _f(np.mean(xs)) if xs else None


def _sha256(source) -> str | None:
    try:
        if isinstance(source, (bytes, bytearray, memoryview)):
            return hashlib.sha256(bytes(source)).hexdigest()
        if isinstance(source, (str, os.PathLike)) and Path(source).is_file():
            h = hashlib.sha256()
            with open(source, "rb") as fh:
                for chunk in iter(lambda: fh.read(1 << 20), b""):
                    h.update(chunk)
            return h.hexdigest()
    except OSError:
        return None
    return None


def score(submission_df, labels_df, config: str | None = None, *,
          model_size_bytes: int | None = None, depth_bins: int = 3) -> dict:
    """Score a submission; returns the JSON-ready result dict (format :data:`RESULT_FORMAT`).

    ``submission_df``: DataFrame, CSV/Parquet path or bytes. ``labels_df``: labels DataFrame,
    Parquet path or Arrow table. ``config``: None/'all' or one config name. Raises
    :class:`SubmissionError` (nothing is scored) if the submission is invalid, ValueError if the
    labels are. Metrics that a submission cannot have (e.g. SPEC without a rotation) are None.
    """
    if model_size_bytes is not None:
        if isinstance(model_size_bytes, bool) or not isinstance(model_size_bytes, (int, np.integer)) or model_size_bytes < 0:
            raise ValueError(f"model_size_bytes must be a non-negative integer, got {model_size_bytes!r}")
        model_size_bytes = int(model_size_bytes)
    all_lab = labels_df if isinstance(labels_df, _Labels) else _prepare_labels(load_labels(labels_df))
    lab, problems = _restrict(all_lab, config)
    if problems:
        raise SubmissionError(problems)
    sub = read_submission(submission_df)
    v, _ = _validate(sub, lab, config, all_labels=all_lab)
    e = _frame_errors(lab, v)
    backend = _motion_backend()
    seqs = _motion(lab, v, backend)

    everything = np.arange(len(lab.frame_id))
    overall = _aggregate(e, everything)
    overall["n_sequences"] = len(seqs)
    overall["motion_error_mean"] = _mean_or_none(s["motion_error"] for s in seqs.values())
    per_config = {}
    for cfg in [c for c in CONFIGS if c in set(lab.tumble)] + sorted(set(lab.tumble) - set(CONFIGS)):
        idx = np.flatnonzero(lab.tumble == cfg)
        m = _aggregate(e, idx)
        cseq = [s for s in seqs.values() if s["config"] == cfg]
        m["n_sequences"] = len(cseq)
        m["motion_error_mean"] = _mean_or_none(s["motion_error"] for s in cseq)
        per_config[cfg] = m

    by_depth = []
    if lab.t is not None and depth_bins > 0:
        dist = np.linalg.norm(lab.t, axis=1)
        lo, hi = float(dist.min()), float(dist.max())
        edges = np.linspace(lo, hi, depth_bins + 1)
        which = np.clip(np.searchsorted(edges, dist, side="right") - 1, 0, depth_bins - 1)
        for k in range(depth_bins):
            m = _aggregate(e, np.flatnonzero(which == k))
            by_depth.append({"min_m": _f(edges[k]), "max_m": _f(edges[k + 1]), **m})

    warnings = list(v.warnings)
    if v.t is not None and lab.t is None:
        warnings.append("the labels have no translation; the submitted translation was not scored")
    meta = {
        "h2a_version": __version__,
        "config": config or "all",
        "form": v.form,
        "has_rotation": v.q is not None,
        "has_translation": e.spec_pos is not None,
        "spec_includes_position": e.spec_pos is not None,
        "quadrant_given": v.quadrant_given,
        "model_size_bytes": model_size_bytes,
        "motion_fit": backend[2],
        "thresholds": {"orientation_deg": SPEC_ORI_THRESHOLD_DEG, "position_rel": SPEC_POS_THRESHOLD,
                       "quaternion_norm_tol": QUAT_NORM_TOL},
        "submission_sha256": _sha256(submission_df),
        "labels_sha256": _sha256(labels_df),
        "primary_metric": "overall.axis_error_deg_mean",
    }
    for key, src in (("submission", submission_df), ("labels", labels_df)):
        if isinstance(src, (str, os.PathLike)):
            meta[key] = os.fspath(src)
    return {
        "format": RESULT_FORMAT,
        "meta": meta,
        "overall": overall,
        "per_config": per_config,
        "per_sequence": seqs,
        "by_depth": by_depth,
        "warnings": warnings,
    }


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------


def _fmt(x, nd: int) -> str:
    return "-" if x is None else f"{x:.{nd}f}"


def format_table(result: dict) -> str:
    """The plain-text table ``h2a score`` prints."""
    head = ("config", "frames", "SPEC", "axis err °", "θ_in RMSE °", "θ_out RMSE °", "motion rel err")
    rows = [head]
    for name, m in list(result["per_config"].items()) + [("overall", result["overall"])]:
        rows.append((name, str(m["n_frames"]), _fmt(m["spec_score"], 5), _fmt(m["axis_error_deg_mean"], 3),
                     _fmt(m["theta_in_rmse_deg"], 3), _fmt(m["theta_out_rmse_deg"], 3), _fmt(m["motion_error_mean"], 4)))
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = ["  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(r, widths))) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _nonneg_int(s: str) -> int:
    try:
        v = int(s)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {s!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0: {s!r}")
    return v


def _score_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="h2a score", description="Score a pose submission against labels (docs/scoring.md).")
    p.add_argument("submission", help="CSV or Parquet submission")
    p.add_argument("--labels", required=True, help="labels Parquet file (or a frame table with the label columns)")
    p.add_argument("--config", default="all", help=f"'all' (default) or one of {', '.join(CONFIGS)}")
    p.add_argument("--out", help="write the result JSON here")
    p.add_argument("--model-size-bytes", type=_nonneg_int, default=None, help="model size recorded in the result")
    return p


def score_main(argv: Sequence[str] | None = None) -> int:
    """``h2a score SUBMISSION --labels LABELS [--config C] [--out RESULT.json] [--model-size-bytes N]``.

    ``argv`` are the arguments after ``score``. Exit status: 0 scored, 2 submission refused (or
    bad arguments), 1 labels unreadable or output not writable.
    """
    try:
        args = _score_parser().parse_args(argv)
    except SystemExit as e:
        return int(e.code) if isinstance(e.code, int) else 2
    try:
        result = score(args.submission, args.labels, args.config, model_size_bytes=args.model_size_bytes)
    except SubmissionError as e:
        n = len(e.problems)
        print(f"submission refused: {n} problem(s)", file=sys.stderr)
        for p in e.problems[:MAX_PRINTED_PROBLEMS]:
            print(f"  {p}", file=sys.stderr)
        if n > MAX_PRINTED_PROBLEMS:
            print(f"  ... and {n - MAX_PRINTED_PROBLEMS} more problem(s)", file=sys.stderr)
        return 2
    except (OSError, ValueError, KeyError) as e:
        print(f"error: cannot use the labels {args.labels!r}: {e}", file=sys.stderr)
        return 1
    print(format_table(result))
    for w in result["warnings"]:
        print(f"warning: {w}")
    if args.out:
        try:
            out = Path(args.out)
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text(json.dumps(result, indent=2, allow_nan=False) + "\n")
        except OSError as e:
            print(f"error: cannot write {args.out!r}: {e}", file=sys.stderr)
            return 1
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":  # python -m h2a_dataset.scoring SUBMISSION --labels LABELS
    raise SystemExit(score_main(sys.argv[1:]))
