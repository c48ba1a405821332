"""scripts/histogram_study.py: real-image mode on a tiny synthetic pair, and the doc section."""
import importlib.util
from pathlib import Path

import cv2
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def study():
    spec = importlib.util.spec_from_file_location("histogram_study",
                                                  ROOT / "scripts" / "histogram_study.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _write_pair(tmp_path, same=True):
    img = np.zeros((48, 64, 3), np.uint8)
    cv2.rectangle(img, (20, 12), (44, 36), (200, 180, 150), -1)
    cv2.circle(img, (32, 24), 6, (255, 255, 255), -1)
    other = img.copy() if same else np.roll(img, 5, axis=1) // 2
    a, b = tmp_path / "real.png", tmp_path / "render.png"
    cv2.imwrite(str(a), img[..., ::-1])
    cv2.imwrite(str(b), other[..., ::-1])
    return a, b


def test_identical_pair_has_zero_pre_distance_and_every_roi(study, tmp_path):
    real, render = _write_pair(tmp_path)
    plot = tmp_path / "fig.png"
    pre, post, table = study.real_image_study(
        real, render, ["MLI=20,12,25,25", "Solar Panel=0,0,16,16"], seed=0, distance_m=50.0,
        plot=str(plot))
    assert list(pre) == ["Overall", "MLI", "Solar Panel"] == list(post)
    for name, (d, _, _) in pre.items():
        assert tuple(d) == (0.0, 0.0, 0.0), name
    # post augments both images with independent streams: the distance is no longer 0
    assert post["Overall"][0].mean > 0.0
    header = table.splitlines()[0]
    for name in ("Overall", "MLI", "Solar Panel"):
        assert name in header
    assert [r.split("|")[1].strip() for r in table.splitlines()[2:]] == [
        "Pre RGB", "Pre mean", "Post RGB", "Post mean"]
    assert plot.stat().st_size > 0


def test_different_pair_is_positive(study, tmp_path):
    real, render = _write_pair(tmp_path, same=False)
    pre, _, _ = study.real_image_study(real, render, [], seed=1)
    assert 0.0 < pre["Overall"][0].mean <= 1.0


def test_section_replacement_touches_only_its_markers(study, tmp_path):
    before = "# Repro\n\n<!-- table3:start -->\nT3\n<!-- table3:end -->\n"
    after = "\n<!-- aliasing:start -->\nAL\n<!-- aliasing:end -->\n"
    text = before + "<!-- table1:start -->\nold\nstuff\n<!-- table1:end -->" + after
    new = study.replace_section(text, "NEW BODY")
    assert new == before + "<!-- table1:start -->\nNEW BODY\n<!-- table1:end -->" + after
    assert study.replace_section(new, "NEW BODY") == new          # idempotent
    # absent: appended, everything else untouched
    appended = study.replace_section(before, "X")
    assert appended.startswith(before)
    assert appended.endswith("<!-- table1:start -->\nX\n<!-- table1:end -->\n")
    # through the file
    doc = tmp_path / "R.md"
    doc.write_text(text)
    study.write_section(doc, "FILE BODY")
    assert doc.read_text() == before + "<!-- table1:start -->\nFILE BODY\n<!-- table1:end -->" + after


def test_real_mode_cli_writes_doc_section(study, tmp_path, capsys):
    real, render = _write_pair(tmp_path)
    doc = tmp_path / "R.md"
    doc.write_text("intro\n")
    assert study.main(["--real", str(real), "--render", str(render), "--roi", "A=0,0,8,8",
                       "--doc", str(doc)]) == 0
    out = capsys.readouterr().out
    assert "| Histogram | Overall | A |" in out
    text = doc.read_text()
    assert text.startswith("intro\n") and text.count("<!-- table1:start -->") == 1
    assert "Pre mean | 0.291 | 0.359 | 0.362" in text          # the paper's values next to ours
