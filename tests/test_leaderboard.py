"""Tests of h2a_dataset.leaderboard: add/render, ordering, escaping, and a headless-browser check."""
from __future__ import annotations

import json
import os
import shutil
import struct
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest

from h2a_dataset import leaderboard as L
from h2a_dataset.scoring import RESULT_FORMAT

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
EVIL = "<script>alert(1)</script>"


def fake_result(axis, spec=None, size=None, configs=("flatspin_a", "conic"), labels_sha="abc"):
    block = lambda a, n: {  # noqa: E731
        "n_frames": n, "n_sequences": 1, "spec_score": spec, "axis_error_deg_mean": a,
        "theta_in_rmse_deg": a * 1.5, "theta_out_rmse_deg": a * 0.5, "motion_error_mean": 0.01 * a,
    }
    return {
        "format": RESULT_FORMAT,
        "meta": {"config": "all", "form": "pose", "model_size_bytes": size, "labels_sha256": labels_sha},
        "overall": block(axis, 10 * len(configs)),
        "per_config": {c: block(axis + i, 10) for i, c in enumerate(configs)},
        "per_sequence": {},
    }


def write_result(tmp_path, name, **kw) -> Path:
    p = tmp_path / f"{name}.json"
    p.write_text(json.dumps(fake_result(**kw)))
    return p


@pytest.fixture()
def board(tmp_path):
    """A board with four entries added through the CLI, including a hostile name and link."""
    b = tmp_path / "board.jsonl"
    specs = [
        ("mid", dict(axis=2.0, spec=0.05), ["--link", "https://example.org/mid?a=1&b=2"]),
        (EVIL, dict(axis=0.5, spec=0.30, size=2048), ["--link", "https://example.org/it's_(1)"]),
        ("worst", dict(axis=9.0), []),
        ("tie-b", dict(axis=2.0, spec=0.01), ["--model-size-bytes", "123456789"]),
    ]
    for name, kw, extra in specs:
        res = write_result(tmp_path, f"r{len(name)}{kw['axis']}", **kw)
        assert L.leaderboard_main(["add", str(res), "--name", name, "--board", str(b), *extra]) == 0
    return b


EXPECTED_ORDER = [EVIL, "tie-b", "mid", "worst"]  # axis 0.5; 2.0 tie broken by SPEC 0.01 < 0.05; 9.0


def test_add_appends_json_lines(board):
    lines = [json.loads(x) for x in board.read_text().splitlines()]
    assert [e["name"] for e in lines] == ["mid", EVIL, "worst", "tie-b"]
    assert all(e["format"] == L.BOARD_FORMAT for e in lines)
    assert lines[1]["model_size_bytes"] == 2048  # from the result's meta
    assert lines[3]["model_size_bytes"] == 123456789  # from --model-size-bytes
    assert "per_sequence" not in lines[0]


def test_sort_order(board):
    assert [e["name"] for e in L.sort_entries(L.load_board(board))] == EXPECTED_ORDER


def test_sort_missing_primary_last():
    a = L.make_entry(fake_result(axis=1.0), "a")
    b = L.make_entry(fake_result(axis=1.0), "b")
    b["overall"]["axis_error_deg_mean"] = None
    c = L.make_entry(fake_result(axis=3.0, spec=0.2), "c")
    assert [e["name"] for e in L.sort_entries([b, c, a])] == ["a", "c", "b"]


class _Rows(HTMLParser):
    """Collects the text of each <tr class="entry"> cell and any <script>/<link>/<img> tags."""

    def __init__(self):
        super().__init__()
        self.rows, self.cell, self.in_entry, self.bad_tags, self.hrefs = [], None, False, [], []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag in ("script", "link", "img", "iframe", "object", "embed"):
            self.bad_tags.append(tag)
        if tag == "tr":
            self.in_entry = "entry" in (a.get("class") or "").split()
            if self.in_entry:
                self.rows.append([])
        if tag == "a":
            self.hrefs.append(a.get("href"))
        if tag == "td" and self.in_entry:
            self.cell = ""
        for k in a:
            if k.startswith("on"):
                self.bad_tags.append(f"@{k}")

    def handle_endtag(self, tag):
        if tag == "td" and self.in_entry and self.cell is not None:
            self.rows[-1].append(self.cell)
            self.cell = None
        if tag == "tr":
            self.in_entry = False

    def handle_data(self, data):
        if self.cell is not None:
            self.cell += data


def _parse(html_text):
    p = _Rows()
    p.feed(html_text)
    return p


def test_render_html_and_markdown(board, tmp_path):
    out_html, out_md = tmp_path / "site" / "index.html", tmp_path / "site" / "board.md"
    assert L.leaderboard_main(["render", "--board", str(board), "--html", str(out_html), "--md", str(out_md)]) == 0
    text = out_html.read_text()
    assert EVIL not in text and "&lt;script&gt;alert(1)&lt;/script&gt;" in text
    p = _parse(text)
    assert not p.bad_tags
    assert [r[1] for r in p.rows] == EXPECTED_ORDER
    assert [r[0] for r in p.rows] == ["1", "2", "3", "4"]
    assert p.rows[0][2] == "0.500" and p.rows[3][3] == "—"  # worst has no SPEC score
    assert "123,456,789" in p.rows[1]
    # links are escaped in href
    assert 'href="https://example.org/mid?a=1&amp;b=2"' in text
    assert 'href="https://example.org/it&#x27;s_(1)"' in text
    assert "http://" not in text.replace("https://example.org", "") and "<link" not in text and "src=" not in text
    md = out_md.read_text()
    assert EVIL not in md and "&lt;script&gt;alert\\(1\\)&lt;/script&gt;" in md
    body = [ln for ln in md.splitlines() if ln.startswith("| ") and ln[2].isdigit()]
    assert [ln.split(" | ")[0] for ln in body[:4]] == ["| 1", "| 2", "| 3", "| 4"]
    assert "[tie-b]" not in body[1] and "tie-b" in body[1] and "[mid](https://example.org/mid?a=1&b=2)" in body[2]
    assert "(https://example.org/it's_%281%29)" in body[0]
    assert "Per config" in md and "flatspin\\_a" in md


def test_add_rejects_bad_input(tmp_path, capsys):
    b = tmp_path / "b.jsonl"
    res = write_result(tmp_path, "r", axis=1.0)
    for link in ("javascript:alert(1)", "ftp://example.org/x", "data:text/html,hi", "https://", "//example.org",
                 "https://exa mple.org", 'https://example.org/x"onmouseover="alert(1)', "https://example.org/<b>"):
        assert L.leaderboard_main(["add", str(res), "--name", "n", "--link", link, "--board", str(b)]) == 2
    assert L.leaderboard_main(["add", str(res), "--name", "  ", "--board", str(b)]) == 2
    assert L.leaderboard_main(["add", str(res), "--name", "a\nb", "--board", str(b)]) == 2
    assert L.leaderboard_main(["add", str(res), "--name", "n", "--model-size-bytes", "-3", "--board", str(b)]) == 2
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "something-else"}))
    assert L.leaderboard_main(["add", str(bad), "--name", "n", "--board", str(b)]) == 2
    bad.write_text("{not json")
    assert L.leaderboard_main(["add", str(bad), "--name", "n", "--board", str(b)]) == 2
    assert L.leaderboard_main(["add", str(tmp_path / "absent.json"), "--name", "n", "--board", str(b)]) == 1
    assert not b.exists()
    b.write_text("{}\n")
    assert L.leaderboard_main(["render", "--board", str(b)]) == 1
    assert "b.jsonl:1" in capsys.readouterr().err


def test_safe_link_rendering_guards_a_hand_edited_board(tmp_path):
    e = L.make_entry(fake_result(axis=1.0), "x")
    e["link"] = "javascript:alert(1)"  # bypasses add's check
    page = L.render_html([e])
    assert "javascript:" not in page and "<a " not in page
    assert "javascript" not in L.render_markdown([e])


def test_render_empty_and_stdout(tmp_path, capsys):
    assert L.leaderboard_main(["render", "--board", str(tmp_path / "none.jsonl")]) == 0
    assert capsys.readouterr().out.startswith("| Rank | Name |")
    assert "0 entries" in L.render_html([])


def test_labels_mismatch_warns(tmp_path, capsys):
    b = tmp_path / "b.jsonl"
    L.leaderboard_main(["add", str(write_result(tmp_path, "a", axis=1.0)), "--name", "a", "--board", str(b)])
    L.leaderboard_main(["add", str(write_result(tmp_path, "b", axis=1.0, labels_sha="zzz")), "--name", "b",
                        "--board", str(b)])
    assert "other labels" in capsys.readouterr().err
    assert "not comparable" in L.render_html(L.load_board(b))


# --------------------------------------------------------------------------------------------
# Headless browser
# --------------------------------------------------------------------------------------------


def _chromium() -> str:
    """Path of chromium, installing it with scripts/ensure_chromium.sh when that is possible."""
    if os.path.exists(CHROMIUM):
        return CHROMIUM
    if os.geteuid() != 0:
        pytest.skip(f"{CHROMIUM} is missing and installing it needs root (run scripts/ensure_chromium.sh as root)")
    if shutil.which("apt-get") is None:
        pytest.skip(f"{CHROMIUM} is missing and there is no apt-get to install Debian's chromium")
    proc = subprocess.run(["bash", str(REPO / "scripts" / "ensure_chromium.sh")], capture_output=True, text=True,
                          timeout=900)
    if not os.path.exists(CHROMIUM):
        pytest.fail(f"scripts/ensure_chromium.sh (rc {proc.returncode}) did not install {CHROMIUM}:\n"
                    f"{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return CHROMIUM


def _browser(tmp_path, *args, timeout=120):
    profile = tmp_path / "chromium-profile"
    profile.mkdir(exist_ok=True)
    cmd = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", "--no-first-run", f"--user-data-dir={profile}", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "HOME": str(tmp_path)})


def test_browser_renders_rows_in_order(board, tmp_path):
    page = tmp_path / "index.html"
    assert L.leaderboard_main(["render", "--board", str(board), "--html", str(page)]) == 0
    proc = _browser(tmp_path, "--dump-dom", page.as_uri())
    assert proc.returncode == 0, proc.stderr[-2000:]
    dom = proc.stdout
    p = _parse(dom)
    assert [r[1] for r in p.rows] == EXPECTED_ORDER
    assert [r[0] for r in p.rows] == ["1", "2", "3", "4"]
    assert not p.bad_tags  # the escaped name did not become an element
    assert "alert(1)" not in dom.replace("&lt;script&gt;alert(1)&lt;/script&gt;", "")

    shot = tmp_path / "shot.png"
    proc = _browser(tmp_path, f"--screenshot={shot}", "--window-size=1200,800", page.as_uri())
    assert proc.returncode == 0 and shot.exists(), proc.stderr[-2000:]
    data = shot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    width, height = struct.unpack(">II", data[16:24])
    assert (width, height) == (1200, 800)
    assert len(data) > 10_000  # a page with tables, not a blank canvas
