"""A static leaderboard from ``h2a score`` results (issue #8; docs/scoring.md).

``h2a leaderboard add RESULT.json --name NAME [--link URL] [--model-size-bytes N] [--board FILE.jsonl]``
appends one JSON line per entry; ``h2a leaderboard render [--board FILE.jsonl] [--html OUT.html]
[--md OUT.md]`` writes a self-contained HTML page (inline CSS, no external resources, a
Content-Security-Policy that forbids scripts) and a Markdown table.

Ranking (lower is better): the primary key is the overall symmetry-aware orientation error
(``overall.axis_error_deg_mean``, degrees). It exists for every valid submission, whether it
gives a full pose or only the paper's angles, and it does not depend on the roll about the
symmetry axis, which an axisymmetric stage barely shows. Ties (and entries without it) are
broken by the SPEC2021 score, then by name, then by the order of addition.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import html
import json
import math
import os
import re
import sys
from pathlib import Path
from typing import Any, Sequence
from urllib.parse import quote, urlsplit

from .schema import CONFIGS
from .scoring import RESULT_FORMAT, _nonneg_int

__all__ = [
    "BOARD_FORMAT",
    "DEFAULT_BOARD",
    "PRIMARY_METRIC",
    "LeaderboardError",
    "make_entry",
    "add_entry",
    "load_board",
    "sort_entries",
    "render_html",
    "render_markdown",
    "safe_link",
    "leaderboard_main",
]

BOARD_FORMAT = "h2a-leaderboard/1"
DEFAULT_BOARD = "leaderboard.jsonl"
#: (section, key) of the result used for ranking; lower is better.
PRIMARY_METRIC = ("overall", "axis_error_deg_mean")
MAX_NAME_LEN = 120
MAX_LINK_LEN = 2000

#: Metrics shown per entry: (result key, column title, decimals).
_COLUMNS = (
    ("axis_error_deg_mean", "Axis error (°, mean)", 3),
    ("spec_score", "SPEC2021 score", 5),
    ("theta_in_rmse_deg", "θ_in RMSE (°)", 3),
    ("theta_out_rmse_deg", "θ_out RMSE (°)", 3),
    ("motion_error_mean", "Motion rel. error", 4),
)
_META_KEEP = ("h2a_version", "config", "form", "has_rotation", "has_translation", "spec_includes_position",
              "quadrant_given", "motion_fit", "submission_sha256", "labels_sha256", "thresholds")
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]")
#: RFC 3986 characters (unreserved, reserved, '%'); anything else must be percent-encoded.
_URL_CHARS = re.compile(r"[A-Za-z0-9\-._~:/?#\[\]@!$&'()*+,;=%]+")


class LeaderboardError(ValueError):
    """A bad result, name, link or board file."""


# --------------------------------------------------------------------------------------------
# Entries
# --------------------------------------------------------------------------------------------


def safe_link(url) -> str | None:
    """``url`` if it is an http(s) URL with a host, made only of RFC 3986 characters, else None."""
    if not isinstance(url, str) or not url or len(url) > MAX_LINK_LEN:
        return None
    if not _URL_CHARS.fullmatch(url):  # also excludes whitespace, control chars, quotes, <, >
        return None
    try:
        parts = urlsplit(url)
    except ValueError:
        return None
    if parts.scheme.lower() not in ("http", "https") or not parts.netloc:
        return None
    return url


def _num(x) -> float | None:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _metrics(block) -> dict:
    if not isinstance(block, dict):
        return {}
    out: dict[str, Any] = {}
    for k, v in block.items():
        if isinstance(k, str) and (k.startswith("n_") and isinstance(v, int) and not isinstance(v, bool)):
            out[k] = v
        elif isinstance(k, str):
            out[k] = _num(v)
    return out


def _check_name(name) -> str:
    if not isinstance(name, str):
        raise LeaderboardError("the name must be text")
    name = name.strip()
    if not name:
        raise LeaderboardError("the name must not be empty")
    if len(name) > MAX_NAME_LEN:
        raise LeaderboardError(f"the name is longer than {MAX_NAME_LEN} characters")
    if _CONTROL.search(name):
        raise LeaderboardError("the name must not contain control characters or line breaks")
    return name


def _check_size(n) -> int | None:
    if n is None:
        return None
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise LeaderboardError(f"model size must be a non-negative integer number of bytes, got {n!r}")
    return n


def make_entry(result: dict, name: str, link: str | None = None, model_size_bytes: int | None = None,
               added_utc: str | None = None) -> dict:
    """One board line from a score result. ``model_size_bytes`` overrides the result's meta."""
    if not isinstance(result, dict) or result.get("format") != RESULT_FORMAT:
        raise LeaderboardError(f"not an h2a score result (expected format {RESULT_FORMAT!r})")
    overall = result.get("overall")
    if not isinstance(overall, dict) or "axis_error_deg_mean" not in overall:
        raise LeaderboardError("the result has no overall.axis_error_deg_mean")
    name = _check_name(name)
    if link is not None and link != "":
        if safe_link(link) is None:
            raise LeaderboardError(f"the link must be an http:// or https:// URL, got {link!r}")
    else:
        link = None
    meta = result.get("meta") if isinstance(result.get("meta"), dict) else {}
    size = _check_size(model_size_bytes if model_size_bytes is not None else meta.get("model_size_bytes"))
    per_config = result.get("per_config") if isinstance(result.get("per_config"), dict) else {}
    return {
        "format": BOARD_FORMAT,
        "name": name,
        "link": link,
        "model_size_bytes": size,
        "added_utc": added_utc or _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "overall": _metrics(overall),
        "per_config": {str(k): _metrics(v) for k, v in per_config.items()},
        "meta": {k: meta[k] for k in _META_KEEP if k in meta},
    }


def add_entry(board, result: dict, name: str, link: str | None = None,
              model_size_bytes: int | None = None) -> dict:
    """Append an entry to the JSON-lines board file (created if absent); returns the entry."""
    entry = make_entry(result, name, link, model_size_bytes)
    line = json.dumps(entry, ensure_ascii=False, allow_nan=False, sort_keys=True) + "\n"
    path = Path(board)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a", encoding="utf-8") as fh:
        try:
            import fcntl

            fcntl.flock(fh, fcntl.LOCK_EX)
        except (ImportError, OSError):
            pass
        if fh.tell() > 0:  # make sure a previous writer's last line was terminated
            with open(path, "rb") as rb:
                rb.seek(-1, os.SEEK_END)
                if rb.read(1) != b"\n":
                    fh.write("\n")
        fh.write(line)
        fh.flush()
    return entry


def load_board(board) -> list[dict]:
    """The entries of a board file, in file order (blank lines skipped); [] if it is absent."""
    path = Path(board)
    if not path.exists():
        return []
    entries = []
    for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        try:
            e = json.loads(line)
        except json.JSONDecodeError as err:
            raise LeaderboardError(f"{path}:{lineno}: not JSON ({err})") from None
        if not isinstance(e, dict) or e.get("format") != BOARD_FORMAT or not isinstance(e.get("name"), str):
            raise LeaderboardError(f"{path}:{lineno}: not a {BOARD_FORMAT} entry")
        e["_order"] = len(entries)
        entries.append(e)
    return entries


def _get(entry: dict, section: str, key: str) -> float | None:
    block = entry.get(section)
    return _num(block.get(key)) if isinstance(block, dict) else None


def sort_entries(entries: Sequence[dict]) -> list[dict]:
    """Best first: primary metric, then SPEC score, then name, then order of addition."""
    inf = float("inf")

    def key(item):
        i, e = item
        p = _get(e, *PRIMARY_METRIC)
        s = _get(e, "overall", "spec_score")
        return (p is None, p if p is not None else inf, s is None, s if s is not None else inf,
                str(e.get("name", "")).casefold(), e.get("_order", i))

    return [e for _, e in sorted(enumerate(entries), key=key)]


# --------------------------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------------------------

_DASH = "—"


def _fmt(x, nd: int) -> str:
    x = _num(x)
    return _DASH if x is None else f"{x:.{nd}f}"


def _fmt_size(n) -> str:
    return f"{n:,}" if isinstance(n, int) and not isinstance(n, bool) and n >= 0 else _DASH


def _configs_of(entries) -> list[str]:
    seen = []
    for e in entries:
        pc = e.get("per_config")
        if isinstance(pc, dict):
            for c in pc:
                if c not in seen:
                    seen.append(c)
    return [c for c in CONFIGS if c in seen] + sorted(c for c in seen if c not in CONFIGS)


_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,Helvetica,Arial,sans-serif;margin:2rem;color:#1b1f24;background:#fff}
h1{font-size:1.5rem;margin:0 0 .5rem}h2{font-size:1.15rem;margin:2rem 0 .5rem}
p.note{color:#4a5560;max-width:60rem;font-size:.9rem}
table{border-collapse:collapse;font-size:.9rem}
th,td{padding:.35rem .7rem;border-bottom:1px solid #d8dee4;text-align:right;white-space:nowrap}
th{background:#f3f5f7;border-bottom:2px solid #aab4be;white-space:normal;vertical-align:bottom}
td.name,th.name,td.cfg,th.cfg{text-align:left;white-space:normal;overflow-wrap:anywhere}
td.name,th.name{min-width:12rem;max-width:24rem}td.cfg,th.cfg{min-width:5rem}
tr.entry:nth-child(even){background:#fafbfc}tr.rank-1 td{font-weight:600}
a{color:#0b5cad}
""".strip()


def _html_name(e: dict) -> str:
    name = html.escape(str(e.get("name", "")), quote=True)
    link = safe_link(e.get("link"))
    if link is None:
        return name
    return f'<a href="{html.escape(link, quote=True)}" rel="nofollow noopener noreferrer">{name}</a>'


def render_html(entries: Sequence[dict], title: str = "h2a leaderboard") -> str:
    """A complete, self-contained HTML page (no scripts, no external resources)."""
    ranked = sort_entries(entries)
    esc = lambda s: html.escape(str(s), quote=True)  # noqa: E731
    out = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; style-src 'unsafe-inline'\">",
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{esc(title)}</title>",
        f"<style>{_CSS}</style>",
        "</head>",
        "<body>",
        f"<h1>{esc(title)}</h1>",
        '<p class="note">Ranked by the overall symmetry-aware orientation error (mean angle between the true '
        "and predicted symmetry axis, degrees; lower is better), then by the SPEC2021 score. "
        f"{len(ranked)} entr{'y' if len(ranked) == 1 else 'ies'}.</p>",
    ]
    labels = {e.get("meta", {}).get("labels_sha256") for e in ranked if isinstance(e.get("meta"), dict)}
    labels.discard(None)
    if len(labels) > 1:
        out.append(f'<p class="note">Warning: these entries were scored against {len(labels)} different '
                   "label files; their scores are not comparable.</p>")
    head = ['<th scope="col">Rank</th>', '<th scope="col" class="name">Name</th>']
    head += [f'<th scope="col">{esc(t)}</th>' for _, t, _ in _COLUMNS]
    head += ['<th scope="col">Frames</th>', '<th scope="col" class="cfg">Config</th>',
             '<th scope="col">Model size (bytes)</th>']
    out += ['<table id="leaderboard">', "<thead><tr>" + "".join(head) + "</tr></thead>", "<tbody>"]
    for rank, e in enumerate(ranked, start=1):
        meta = e.get("meta") if isinstance(e.get("meta"), dict) else {}
        cells = [f'<td class="rank">{rank}</td>', f'<td class="name">{_html_name(e)}</td>']
        cells += [f'<td class="{esc(k)}">{_fmt(_get(e, "overall", k), nd)}</td>' for k, _, nd in _COLUMNS]
        n = (e.get("overall") or {}).get("n_frames")
        cells += [f'<td class="frames">{n if isinstance(n, int) else _DASH}</td>',
                  f'<td class="cfg">{esc(meta.get("config", _DASH))}</td>',
                  f'<td class="size">{_fmt_size(e.get("model_size_bytes"))}</td>']
        out.append(f'<tr class="entry rank-{rank}" data-rank="{rank}">' + "".join(cells) + "</tr>")
    out += ["</tbody>", "</table>"]

    configs = _configs_of(ranked)
    if configs:
        out.append("<h2>Per config</h2>")
        head = ['<th scope="col">Rank</th>', '<th scope="col" class="name">Name</th>',
                '<th scope="col" class="cfg">Config</th>', '<th scope="col">Frames</th>']
        head += [f'<th scope="col">{esc(t)}</th>' for _, t, _ in _COLUMNS]
        out += ['<table id="per-config">', "<thead><tr>" + "".join(head) + "</tr></thead>", "<tbody>"]
        for rank, e in enumerate(ranked, start=1):
            pc = e.get("per_config") if isinstance(e.get("per_config"), dict) else {}
            for cfg in configs:
                if cfg not in pc:
                    continue
                m = pc[cfg] if isinstance(pc[cfg], dict) else {}
                n = m.get("n_frames")
                cells = [f"<td>{rank}</td>", f'<td class="name">{_html_name(e)}</td>', f'<td class="cfg">{esc(cfg)}</td>',
                         f"<td>{n if isinstance(n, int) else _DASH}</td>"]
                cells += [f'<td class="{esc(k)}">{_fmt(_num(m.get(k)), nd)}</td>' for k, _, nd in _COLUMNS]
                out.append(f'<tr class="config-row" data-rank="{rank}">' + "".join(cells) + "</tr>")
        out += ["</tbody>", "</table>"]
    out += ["</body>", "</html>", ""]
    return "\n".join(out)


_MD_SPECIAL = re.compile(r"([\\`*_{}\[\]()!|~])")


def _md_text(s: str) -> str:
    """Text safe inside a Markdown table cell: punctuation backslash-escaped, HTML escaped."""
    s = " ".join(str(s).split())
    s = _MD_SPECIAL.sub(r"\\\1", s)
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _md_url(url: str) -> str:
    return quote(url, safe="/:?#@!$&'*+,;=%~-._[]")  # encodes spaces, parentheses, <, >, |, "


def _md_name(e: dict) -> str:
    name = _md_text(e.get("name", ""))
    link = safe_link(e.get("link"))
    return f"[{name}]({_md_url(link)})" if link else name


def render_markdown(entries: Sequence[dict]) -> str:
    """The overall table and the per-config table in GitHub-flavoured Markdown."""
    ranked = sort_entries(entries)
    head = ["Rank", "Name"] + [t for _, t, _ in _COLUMNS] + ["Frames", "Config", "Model size (bytes)"]
    lines = [
        "| " + " | ".join(head) + " |",
        "|" + "|".join(["---:", ":---"] + ["---:"] * len(_COLUMNS) + ["---:", ":---", "---:"]) + "|",
    ]
    for rank, e in enumerate(ranked, start=1):
        meta = e.get("meta") if isinstance(e.get("meta"), dict) else {}
        n = (e.get("overall") or {}).get("n_frames")
        row = [str(rank), _md_name(e)] + [_fmt(_get(e, "overall", k), nd) for k, _, nd in _COLUMNS]
        row += [str(n) if isinstance(n, int) else _DASH, _md_text(meta.get("config", _DASH)),
                _fmt_size(e.get("model_size_bytes"))]
        lines.append("| " + " | ".join(row) + " |")
    configs = _configs_of(ranked)
    if configs:
        lines += ["", "Per config:", ""]
        head = ["Rank", "Name", "Config", "Frames"] + [t for _, t, _ in _COLUMNS]
        lines.append("| " + " | ".join(head) + " |")
        lines.append("|" + "|".join(["---:", ":---", ":---", "---:"] + ["---:"] * len(_COLUMNS)) + "|")
        for rank, e in enumerate(ranked, start=1):
            pc = e.get("per_config") if isinstance(e.get("per_config"), dict) else {}
            for cfg in configs:
                if cfg in pc and isinstance(pc[cfg], dict):
                    m = pc[cfg]
                    n = m.get("n_frames")
                    row = [str(rank), _md_name(e), _md_text(cfg), str(n) if isinstance(n, int) else _DASH]
                    row += [_fmt(_num(m.get(k)), nd) for k, _, nd in _COLUMNS]
                    lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="h2a leaderboard", description="Static leaderboard of h2a score results.")
    sub = p.add_subparsers(dest="command", required=True)
    a = sub.add_parser("add", help="append a score result to the board")
    a.add_argument("result", help="RESULT.json written by `h2a score --out`")
    a.add_argument("--name", required=True, help="entry name (method / team)")
    a.add_argument("--link", help="http(s) URL for the entry (paper, code)")
    a.add_argument("--model-size-bytes", type=_nonneg_int, default=None,
                   help="model size in bytes (overrides the result's meta.model_size_bytes)")
    a.add_argument("--board", default=DEFAULT_BOARD, help=f"JSON-lines board file (default {DEFAULT_BOARD})")
    r = sub.add_parser("render", help="write the board as HTML and/or Markdown")
    r.add_argument("--board", default=DEFAULT_BOARD, help=f"JSON-lines board file (default {DEFAULT_BOARD})")
    r.add_argument("--html", help="write a self-contained HTML page here")
    r.add_argument("--md", help="write a Markdown table here")
    r.add_argument("--title", default="h2a leaderboard", help="page title")
    return p


def leaderboard_main(argv: Sequence[str] | None = None) -> int:
    """``h2a leaderboard add|render ...``; ``argv`` are the arguments after ``leaderboard``.

    Exit status: 0 done, 2 bad arguments / result / name / link, 1 unreadable or unwritable files.
    Without --html and --md, ``render`` prints the Markdown to stdout.
    """
    try:
        args = _parser().parse_args(argv)
    except SystemExit as e:
        return int(e.code) if isinstance(e.code, int) else 2
    if args.command == "add":
        try:
            result = json.loads(Path(args.result).read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError) as e:
            print(f"error: cannot read {args.result!r}: {e}", file=sys.stderr)
            return 1
        except json.JSONDecodeError as e:
            print(f"error: {args.result!r} is not JSON: {e}", file=sys.stderr)
            return 2
        try:
            existing = load_board(args.board)
            entry = add_entry(args.board, result, args.name, args.link, args.model_size_bytes)
        except LeaderboardError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        except OSError as e:
            print(f"error: cannot write {args.board!r}: {e}", file=sys.stderr)
            return 1
        old = {x.get("meta", {}).get("labels_sha256") for x in existing if isinstance(x.get("meta"), dict)}
        new = entry["meta"].get("labels_sha256")
        old.discard(None)
        if new is not None and old and new not in old:
            print("warning: this result was scored against other labels than the board's other entries",
                  file=sys.stderr)
        print(f"added {entry['name']!r} to {args.board} "
              f"(axis error {_fmt(entry['overall'].get('axis_error_deg_mean'), 3)}°)")
        return 0
    try:
        entries = load_board(args.board)
    except LeaderboardError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except OSError as e:
        print(f"error: cannot read {args.board!r}: {e}", file=sys.stderr)
        return 1
    try:
        if args.html:
            Path(args.html).parent.mkdir(parents=True, exist_ok=True)
            Path(args.html).write_text(render_html(entries, args.title), encoding="utf-8")
            print(f"wrote {args.html} ({len(entries)} entries)")
        if args.md:
            Path(args.md).parent.mkdir(parents=True, exist_ok=True)
            Path(args.md).write_text(render_markdown(entries), encoding="utf-8")
            print(f"wrote {args.md} ({len(entries)} entries)")
    except OSError as e:
        print(f"error: cannot write: {e}", file=sys.stderr)
        return 1
    if not args.html and not args.md:
        sys.stdout.write(render_markdown(entries))
    return 0


if __name__ == "__main__":  # python -m h2a_dataset.leaderboard add|render ...
    raise SystemExit(leaderboard_main(sys.argv[1:]))
