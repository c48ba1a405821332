"""RGB histograms, the paper's Eq. (1) Bhattacharyya distance and `h2a compare-histograms`."""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from PIL import Image

from h2a_dataset.histograms import (
    ROI,
    bhattacharyya,
    bhattacharyya_rgb,
    compare_histograms_main,
    compare_rois,
    format_table,
    parse_roi,
    rgb_histograms,
)


def eq1_literal(h1, h2):
    """Eq. (1) exactly as printed: sqrt(1 - 1/sqrt(mean1 mean2 N^2) sum sqrt(H1 H2))."""
    h1, h2 = np.asarray(h1, float), np.asarray(h2, float)
    n = h1.size
    return math.sqrt(max(1 - np.sqrt(h1 * h2).sum() / math.sqrt(h1.mean() * h2.mean() * n * n), 0))


def cv2_bhatt(h1, h2):
    return cv2.compareHist(np.asarray(h1, np.float32), np.asarray(h2, np.float32),
                           cv2.HISTCMP_BHATTACHARYYA)


@pytest.mark.parametrize("bins", [2, 16, 256])
def test_bhattacharyya_matches_opencv_and_the_printed_equation(bins):
    rng = np.random.default_rng(bins)
    for _ in range(50):
        h1 = rng.random(bins) * rng.integers(1, 1000)
        h2 = rng.random(bins) * (rng.random(bins) < 0.7) * 50
        h2[rng.integers(bins)] += 1                               # Eq. (1) needs sum(H2) > 0
        d = bhattacharyya(h1, h2)
        assert d == pytest.approx(cv2_bhatt(h1, h2), abs=1e-5)
        assert d == pytest.approx(eq1_literal(h1, h2), abs=1e-12)
        assert 0 <= d <= 1


def test_bhattacharyya_limits():
    h = np.random.default_rng(0).random(256) * 100
    assert bhattacharyya(h, h) == pytest.approx(0, abs=1e-6)
    assert bhattacharyya(h, 7 * h) == pytest.approx(0, abs=1e-6)      # count-independent
    a = np.r_[np.ones(128), np.zeros(128)]
    b = a[::-1]
    assert bhattacharyya(a, b) == 1.0 == pytest.approx(cv2_bhatt(a, b))
    z = np.zeros(8)
    assert bhattacharyya(z, z) == cv2_bhatt(z, z) == 1.0             # OpenCV's empty rule


def test_bhattacharyya_rejects_bad_histograms():
    with pytest.raises(ValueError, match="bins"):
        bhattacharyya(np.ones(4), np.ones(5))
    with pytest.raises(ValueError, match="non-negative"):
        bhattacharyya(np.array([1.0, -1.0]), np.ones(2))
    with pytest.raises(ValueError, match="non-negative"):
        bhattacharyya(np.array([1.0, np.nan]), np.ones(2))


def test_rgb_histograms_count_pixels_per_channel_in_rgb_order_and_roi():
    img = np.zeros((20, 30, 3), np.uint8)
    img[..., 0], img[..., 1], img[..., 2] = 10, 20, 30
    img[5:10, 4:12] = (200, 100, 50)
    h = rgb_histograms(img)
    assert h.shape == (3, 256) and (h.sum(axis=1) == 600).all()
    assert h[0, 10] == 560 and h[1, 20] == 560 and h[2, 30] == 560 and h[0, 200] == 40
    hr = rgb_histograms(img, roi=(4, 5, 8, 5))                       # x, y, w, h
    assert hr[0, 200] == 40 and hr.sum() == 120
    assert rgb_histograms(img, bins=16).shape == (3, 16)
    np.testing.assert_array_equal(rgb_histograms(img / 255.0), h)   # floats binned as 8-bit
    np.testing.assert_array_equal(rgb_histograms(img[..., 0])[1], rgb_histograms(img[..., 0])[0])
    with pytest.raises(ValueError, match="outside"):
        rgb_histograms(img, roi=(25, 0, 10, 5))
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        rgb_histograms(np.full((4, 4, 3), 2.0))


def test_bhattacharyya_rgb_and_compare_rois():
    rng = np.random.default_rng(3)
    a = rng.integers(0, 256, (40, 50, 3), dtype=np.uint8)
    d = bhattacharyya_rgb(a, a)
    assert max(d) == pytest.approx(0, abs=1e-6) and d.mean == pytest.approx(0, abs=1e-6)
    b = np.clip(a.astype(int) + 40, 0, 255).astype(np.uint8)
    d = bhattacharyya_rgb(a, b)
    for c in range(3):
        want = cv2_bhatt(cv2.calcHist([a], [c], None, [256], [0, 256]),
                         cv2.calcHist([b], [c], None, [256], [0, 256]))
        assert d[c] == pytest.approx(want, abs=1e-5)
    assert d.mean == pytest.approx(sum(d) / 3)
    res = compare_rois(a, b, [ROI("Panel", 5, 5, 10, 10)])
    assert list(res) == ["Overall", "Panel"] and res["Overall"][0] == d
    table = format_table(res, res)
    lines = table.splitlines()
    assert lines[0] == "| Histogram | Overall | Panel |"
    assert [ln.split("|")[1].strip() for ln in lines[2:]] == ["Pre RGB", "Pre mean", "Post RGB",
                                                              "Post mean"]


def test_parse_roi():
    assert parse_roi("Solar Panel=1,2,3,4") == ROI("Solar Panel", 1, 2, 3, 4)
    for bad in ("MLI", "MLI=1,2,3", "MLI=1,2,0,4", "MLI=-1,2,3,4", "=1,2,3,4", "MLI=a,b,c,d"):
        with pytest.raises(ValueError, match="--roi"):
            parse_roi(bad)


# ------------------------------------------------------------------------------- CLI

@pytest.fixture()
def pair(tmp_path):
    def body(shift, seed):
        img = np.zeros((96, 128, 3), np.uint8)
        cv2.ellipse(img, (64, 48), (40, 14), 20, 0, 360, (160 + shift, 150 + shift, 140), -1)
        cv2.rectangle(img, (56, 42), (72, 54), (255, 255, 255), -1)
        n = np.random.default_rng(seed).normal(0, 8, img.shape) * (img > 0)
        return np.clip(img + n, 0, 255).astype(np.uint8)
    real, render = tmp_path / "real.png", tmp_path / "render.png"
    Image.fromarray(body(40, 0)).save(real)
    Image.fromarray(body(0, 1)).save(render)
    return str(real), str(render)


def test_cli_prints_table_one_and_writes_figure_seven(pair, tmp_path, capsys):
    out = tmp_path / "fig.png"
    rc = compare_histograms_main([*pair, "--roi", "MLI=30,30,40,30", "--roi", "Solar Panel=56,42,16,12",
                                  "--augment", "--seed", "4", "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "| Histogram | Overall | MLI | Solar Panel |" in text
    for row in ("Pre RGB", "Pre mean", "Post RGB", "Post mean"):
        assert f"| {row} |" in text
    assert "both REAL and RENDER" in text
    with Image.open(out) as im:
        assert im.format == "PNG" and im.size[0] > im.size[1]       # 3 columns x 2 rows
    # deterministic for a seed
    compare_histograms_main([*pair, "--roi", "MLI=30,30,40,30", "--augment", "--seed", "4"])
    again = capsys.readouterr().out
    compare_histograms_main([*pair, "--roi", "MLI=30,30,40,30", "--augment", "--seed", "4"])
    assert capsys.readouterr().out == again


def test_cli_without_augment_has_only_pre_rows(pair, capsys):
    assert compare_histograms_main(list(pair)) == 0
    text = capsys.readouterr().out
    assert "Pre mean" in text and "Post" not in text and "Overall" in text


@pytest.mark.parametrize("extra, match", [
    (["--roi", "MLI=1,2,3"], "NAME=x,y,w,h"),
    (["--roi", "MLI=100,0,64,10"], "outside"),
    (["--roi", "Overall=0,0,4,4"], "duplicate"),
    (["--distance-m", "-5", "--augment"], "distance"),
    (["--augment-render-only"], "needs --augment"),
    (["--seed", "x"], "invalid int"),
    (["--out", "/nonexistent-dir/x.png"], "does not exist"),
])
def test_cli_errors_are_one_line_and_return_2(pair, capsys, extra, match):
    assert compare_histograms_main([*pair, *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("h2a compare-histograms: error:") and match in err
    assert "Traceback" not in err


def test_cli_missing_and_unreadable_files(pair, tmp_path, capsys):
    assert compare_histograms_main([pair[0], str(tmp_path / "nope.png")]) == 2
    assert "RENDER: no such file" in capsys.readouterr().err
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image")
    assert compare_histograms_main([str(junk), pair[1]]) == 2
    err = capsys.readouterr().err
    assert "REAL: cannot read" in err and err.count("\n") == 1
    assert compare_histograms_main([]) == 2
    assert compare_histograms_main(["--help"]) == 0
