"""The paper's augmentation (h2a_dataset/augment.py): each step's defining property, seeding,
type/dtype/layout round trips, the support-rectangle optimisation, HF datasets and DataLoader."""
from __future__ import annotations

import cv2
import numpy as np
import pytest
import torch
from PIL import Image

from h2a_dataset import augment as A
from h2a_dataset.augment import (
    ColumnBloom,
    Compose,
    Contrast,
    GaussianBlur,
    PaperAugment,
    RandomArtefacts,
    SaturatedBloom,
    SensorSaturation,
    SpeckleNoise,
)


def render_like(n: int = 96, seed: int = 0) -> np.ndarray:
    """Dark background, bright elongated body, a saturated highlight, mild render noise."""
    img = np.zeros((n, n, 3), np.uint8)
    cv2.ellipse(img, (n // 2, n // 2), (int(n * 0.3), int(n * 0.1)), 30, 0, 360, (170, 165, 160), -1)
    cv2.rectangle(img, (n // 2 - n // 12, n // 2 - n // 24), (n // 2 + n // 12, n // 2 + n // 24),
                  (255, 255, 255), -1)
    noise = np.random.default_rng(seed).normal(0, 6, img.shape) * (img > 0)
    return np.clip(img + noise, 0, 255).astype(np.uint8)


def f32(a: np.ndarray) -> np.ndarray:
    return (a * np.float32(1 / 255)).astype(np.float32)


# ------------------------------------------------------------------------------- 1 contrast

def test_contrast_zeroes_exactly_the_values_below_threshold():
    x = np.random.default_rng(1).random((40, 50, 3), dtype=np.float32)
    x[0, 0] = np.float32(0.1)                     # equal to the threshold: kept
    x[0, 1] = np.nextafter(np.float32(0.1), np.float32(0))
    out = Contrast()(x)
    np.testing.assert_array_equal(out, np.where(x < np.float32(0.1), 0, x))
    assert out[0, 0, 0] == np.float32(0.1) and out[0, 1, 0] == 0


def test_contrast_uint8_fast_path_matches_the_float_path():
    u = np.random.default_rng(2).integers(0, 256, (30, 31, 3), dtype=np.uint8)
    via_float = np.rint(Contrast()(f32(u)) * 255).astype(np.uint8)
    np.testing.assert_array_equal(Contrast()(u), via_float)
    assert (Contrast()(u)[u <= 25] == 0).all() and (Contrast()(u)[u >= 26] == u[u >= 26]).all()


# ------------------------------------------------------------------------------- 2 blur

def test_blur_strength_grows_with_distance_and_follows_the_documented_scale():
    x = np.zeros((129, 129), np.float32)
    x[64, 64] = 1.0
    peaks = [GaussianBlur()(x, distance_m=d)[64, 64] for d in (70, 100, 200, 400, 800)]
    assert all(a > b for a, b in zip(peaks, peaks[1:])), peaks
    # below MIN_SIGMA_PX (0.26 px) the blur is a documented no-op
    np.testing.assert_array_equal(GaussianBlur()(x, distance_m=10.0), x)
    g = GaussianBlur()
    assert g.sigma_px(50.0, 512) == pytest.approx(1.0)
    assert g.sigma_px(100.0, 128) == pytest.approx(0.5)
    assert GaussianBlur(reference_width_px=None).sigma_px(50.0, 128) == pytest.approx(1.0)
    assert A.gaussian_kernel_size(1.0) == 5 and A.gaussian_kernel_size(2.2) == 11  # MATLAB rule


def test_blur_on_the_support_equals_opencv_on_the_whole_image():
    u = render_like(80)
    x = Contrast()(f32(u))
    sigma = GaussianBlur().sigma_px(300.0, 80)
    k = A.gaussian_kernel_size(sigma)
    ref = cv2.GaussianBlur(x, (k, k), sigma, sigmaY=sigma, borderType=cv2.BORDER_REPLICATE)
    out = Compose([Contrast(), GaussianBlur()])(x, distance_m=300.0)
    np.testing.assert_allclose(out, ref, atol=1e-6)


# ------------------------------------------------------------------------------- 3 column bloom

def test_column_bloom_changes_nothing_without_values_above_threshold():
    x = np.random.default_rng(3).random((32, 32, 3), dtype=np.float32) * np.float32(0.78)
    x[5, 5] = np.float32(0.78)                     # equal, not above
    np.testing.assert_array_equal(ColumnBloom()(x, distance_m=200.0), x)


def test_column_bloom_spreads_only_along_columns_and_conserves_charge():
    x = np.full((64, 40, 3), 0.2, np.float32)
    x[30, 17] = 1.0
    bloom = ColumnBloom(reference_width_px=None)                  # sigma 6 px at 100 m
    out = bloom(x, distance_m=100.0)
    changed = np.argwhere((out != x).any(axis=2))
    assert len(changed) > 3 and set(changed[:, 1]) == {17}        # one column, several rows
    assert out[29, 17, 0] > 0.2 and out[31, 17, 0] > 0.2 and out[30, 17, 0] < 1.0
    np.testing.assert_allclose(out[:, 17].sum(axis=0), x[:, 17].sum(axis=0), rtol=1e-5)
    # farther target, longer streak
    near = bloom(x, distance_m=50.0)
    assert (near != x).any(axis=2).sum() < len(changed)


def test_column_bloom_is_per_channel():
    x = np.zeros((40, 10, 3), np.float32)
    x[20, 5] = (1.0, 0.5, 0.0)                     # only R is above 0.78
    out = ColumnBloom(reference_width_px=None)(x, distance_m=100.0)
    np.testing.assert_array_equal(out[..., 1:], x[..., 1:])
    assert out[18, 5, 0] > 0


# ------------------------------------------------------------------------------- 4 artefacts

def test_artefacts_at_most_five_polygons_each_with_probability_half():
    ra = RandomArtefacts()
    rng = np.random.default_rng(4)
    counts = np.array([len(ra.sample(rng, 64, 64)) for _ in range(4000)])
    assert counts.max() <= 5 and counts.min() >= 0
    assert abs(counts.mean() - 2.5) < 0.08                      # Binomial(5, 0.5): sd of mean 0.018
    assert abs((counts == 0).mean() - 1 / 32) < 0.012
    assert abs((counts == 5).mean() - 1 / 32) < 0.012
    assert len(RandomArtefacts(p=0.0).sample(rng, 64, 64)) == 0
    assert len(RandomArtefacts(p=1.0).sample(rng, 64, 64)) == 5


def test_artefacts_paint_only_inside_the_sampled_polygons():
    x = np.random.default_rng(5).random((64, 80, 3), dtype=np.float32)
    for seed in range(10):
        ra = RandomArtefacts()
        polys = ra.sample(np.random.default_rng(seed), 64, 80)
        out = ra(x, seed=seed)
        mask = np.zeros((64, 80), np.uint8)
        for p in polys:
            cv2.fillPoly(mask, [np.round(p.points * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
            assert 3 <= len(p.points) <= 8 and 0 <= p.fill[0] <= 1
        np.testing.assert_array_equal(out[mask == 0], x[mask == 0])
        if polys:
            # the last polygon painted is on top: its interior holds its fill value
            last = np.zeros((64, 80), np.uint8)
            cv2.fillPoly(last, [np.round(polys[-1].points * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
            if last.any():
                np.testing.assert_allclose(out[last == 1], polys[-1].fill[0], atol=1e-6)


# ------------------------------------------------------------------------------- 5 corona

def test_saturated_bloom_corona_falls_off_and_never_darkens():
    x = np.full((80, 80, 3), 0.3, np.float32)
    x[38:42, 38:42] = 1.0
    out = SaturatedBloom()(x, seed=0)
    assert (out >= x - 1e-7).all() and out.max() <= 1.0
    reach = 2 * int(np.ceil(SaturatedBloom(reference_width_px=None).radius(80) / 2))  # 12 px
    out = SaturatedBloom(reference_width_px=None)(x, seed=0)
    assert (out >= x - 1e-7).all() and out.max() <= 1.0
    profile = out[40, 42:80, 0]
    assert profile[0] > 0.33 and (np.diff(profile) <= 1e-7).all() and profile[5] > 0.3
    assert np.allclose(out[40, 42 + reach:, 0], 0.3)                 # beyond the reach: untouched
    assert not np.allclose(out[40, 42 + reach - 3, 0], 0.3)
    # a larger saturated area throws more glare at the same distance
    big = x.copy()
    big[30:50, 30:42] = 1.0
    assert SaturatedBloom(reference_width_px=None)(big, seed=0)[40, 48, 0] > out[40, 48, 0]
    dim = np.full((20, 20, 3), 0.9, np.float32)
    np.testing.assert_array_equal(SaturatedBloom()(dim, seed=0), dim)


# ------------------------------------------------------------------------------- 6 speckle

def test_speckle_is_unbiased_with_the_matlab_variance():
    x = np.full((256, 256, 3), 0.5, np.float32)
    out = SpeckleNoise()(x, seed=6).astype(np.float64)
    n = out / 0.5 - 1.0                                          # J = I + n I
    assert abs(n.mean()) < 3 * np.sqrt(0.05 / n.size)
    assert n.var() == pytest.approx(0.05, rel=0.02)
    assert n.min() >= -np.sqrt(12 * 0.05) / 2 - 1e-6 and n.max() <= np.sqrt(12 * 0.05) / 2 + 1e-6
    assert SpeckleNoise(variance=0.01)(x, seed=6).var() == pytest.approx(0.25 * 0.01, rel=0.03)
    zeros = np.zeros((8, 8, 3), np.float32)
    np.testing.assert_array_equal(SpeckleNoise()(zeros, seed=0), zeros)       # multiplicative
    bright = np.ones((64, 64, 3), np.float32)
    assert SpeckleNoise()(bright, seed=0).max() <= 1.0                        # clipped


# ------------------------------------------------------------------------------- 7 saturation

def test_sensor_saturation_shifts_by_at_most_point_three_and_clips():
    x = np.random.default_rng(7).random((16, 16, 3), dtype=np.float32) * np.float32(0.6)
    shifts = []
    for seed in range(300):
        out = SensorSaturation()(x, seed=seed)
        d = out - x
        assert np.ptp(d) < 1e-6                                  # global: one offset
        shifts.append(float(d.mean()))
    shifts = np.array(shifts)
    assert shifts.min() >= 0 and shifts.max() <= 0.3 + 1e-6
    assert shifts.min() < 0.02 and shifts.max() > 0.28          # spans the range
    hi = np.full((4, 4, 3), 0.95, np.float32)
    assert SensorSaturation()(hi, seed=1).max() <= 1.0
    u = np.full((4, 4, 3), 250, np.uint8)
    assert SensorSaturation(max_increase=1.0)(u, seed=1).max() == 255


# ------------------------------------------------------------------------------- pipeline

def test_paper_order_and_overrides():
    names = [type(t).__name__ for t in PaperAugment().transforms]
    assert names == ["Contrast", "GaussianBlur", "ColumnBloom", "RandomArtefacts",
                     "SaturatedBloom", "SpeckleNoise", "SensorSaturation"]
    aug = PaperAugment(speckle=None, blur=GaussianBlur(sigma_per_m=0.1))
    assert len(aug.transforms) == 6 and aug.steps["blur"].sigma_per_m == 0.1
    with pytest.raises(ValueError, match="speckle"):
        PaperAugment(speckle="yes")


def test_same_seed_same_output_different_seed_different():
    u = render_like()
    aug = PaperAugment()
    a, b, c = aug(u, seed=11), aug(u, seed=11), aug(u, seed=12)
    np.testing.assert_array_equal(a, b)
    assert (a != c).any()
    np.testing.assert_array_equal(a, aug(u, rng=np.random.default_rng(11)))
    rng = np.random.default_rng(3)
    assert (aug(u, rng=rng) != aug(u, rng=rng)).any()           # a shared stream advances


def test_support_tracking_gives_the_same_result_as_processing_every_pixel():
    u = render_like(100)
    for seed in range(12):
        fast = PaperAugment(speckle=None)
        slow = PaperAugment(speckle=None, track_support=False)
        for d in (20.0, 50.0, 150.0):
            np.testing.assert_array_equal(fast(u, seed=seed, distance_m=d),
                                          slow(u, seed=seed, distance_m=d))
            np.testing.assert_allclose(fast.to_float(f32(u), seed=seed, distance_m=d),
                                       slow.to_float(f32(u), seed=seed, distance_m=d), atol=1e-6)


def test_islands_give_the_same_result_as_processing_every_pixel():
    """At >= ISLAND_MIN_PIXELS, artefacts far from the target are kept as separate rectangles;
    many, large and bright polygons exercise their merging and glare around them."""
    u = render_like(256)
    art = RandomArtefacts(passes=12, p=0.8, radius_frac=(0.02, 0.2), fill=(0.85, 1.0))
    for seed in range(25):
        fast = PaperAugment(artefacts=art, speckle=None)
        slow = PaperAugment(artefacts=art, speckle=None, track_support=False)
        np.testing.assert_array_equal(fast(u, seed=seed), slow(u, seed=seed))
        np.testing.assert_allclose(fast.to_float(u, seed=seed), slow.to_float(u, seed=seed),
                                   atol=1e-6)
    dark = np.zeros((256, 256, 3), np.uint8)          # no target at all: artefacts only
    for seed in range(5):
        np.testing.assert_array_equal(PaperAugment(artefacts=art, speckle=None)(dark, seed=seed),
                                      PaperAugment(artefacts=art, speckle=None,
                                                   track_support=False)(dark, seed=seed))


def test_no_stale_memory_leaks_between_calls():
    aug = PaperAugment(artefacts=None, saturation=None, speckle=None)
    for s in range(3):
        aug(np.full((64, 64, 3), 255, np.uint8), seed=s)
    dark = np.zeros((64, 64, 3), np.uint8)
    dark[30:34, 30:34] = 120
    out = aug(dark, seed=0)
    ys, xs = np.nonzero(out.max(axis=2))
    assert ys.min() >= 25 and ys.max() <= 38 and xs.min() >= 28 and xs.max() <= 36
    np.testing.assert_array_equal(aug(np.zeros((8, 8, 3), np.uint8), seed=0), 0)


@pytest.mark.parametrize("make", [
    lambda u: u,                                   # uint8 HWC
    lambda u: u[..., 0],                           # uint8 HW
    lambda u: u[..., :1],                          # uint8 HW1
    lambda u: f32(u),                              # float32 HWC
    lambda u: f32(u[..., 1]).astype(np.float64),   # float64 HW
    lambda u: f32(u).astype(np.float16),           # float16 HWC
])
def test_numpy_type_dtype_layout_and_range_are_preserved(make):
    x = make(render_like())
    out = PaperAugment()(x, seed=0)
    assert type(out) is np.ndarray and out.dtype == x.dtype and out.shape == x.shape
    if x.dtype != np.uint8:
        assert out.min() >= 0 and out.max() <= 1


@pytest.mark.parametrize("dtype", [torch.uint8, torch.float32, torch.float64])
def test_torch_chw_matches_the_numpy_hwc_path(dtype):
    u = render_like()
    arr = u if dtype == torch.uint8 else f32(u).astype(np.float64 if dtype == torch.float64 else np.float32)
    ten = torch.from_numpy(np.ascontiguousarray(arr.transpose(2, 0, 1)))
    out_t = PaperAugment()(ten, seed=5)
    out_n = PaperAugment()(arr, seed=5)
    assert isinstance(out_t, torch.Tensor) and out_t.dtype == dtype and out_t.shape == ten.shape
    np.testing.assert_array_equal(out_t.permute(1, 2, 0).numpy(), out_n)
    hw = torch.from_numpy(u[..., 0].copy())
    np.testing.assert_array_equal(PaperAugment()(hw, seed=5).numpy(), PaperAugment()(u[..., 0], seed=5))


def test_pil_and_sample_dict_inputs():
    u = render_like()
    out = PaperAugment()(Image.fromarray(u), seed=2)
    assert isinstance(out, Image.Image) and out.mode == "RGB"
    np.testing.assert_array_equal(np.asarray(out), PaperAugment()(u, seed=2))
    grey = PaperAugment()(Image.fromarray(u[..., 0]), seed=2)
    assert grey.mode == "L" and grey.size == (u.shape[1], u.shape[0])
    sample = {"image": u, "target_distance_m": 120.0, "frame_id": "x"}
    got = PaperAugment()(sample, seed=2)
    assert got["frame_id"] == "x" and got is not sample and sample["image"] is u
    np.testing.assert_array_equal(got["image"], PaperAugment()(u, distance_m=120.0, seed=2))
    assert (got["image"] != PaperAugment()(u, distance_m=50.0, seed=2)).any()


# ------------------------------------------------------------------------------- bad input

@pytest.mark.parametrize("image, match", [
    (np.zeros((2, 3, 4, 5), np.uint8), "shape"),
    (np.zeros((3, 16, 16), np.uint8), "channels first"),
    (np.zeros((4, 4, 2), np.uint8), "shape"),
    (np.full((4, 4, 3), np.nan, np.float32), "NaN"),
    (np.full((4, 4, 3), 1.5, np.float32), r"\[0, 1\]"),
    (np.full((4, 4, 3), -0.1, np.float64), r"\[0, 1\]"),
    (np.zeros((4, 4, 3), np.int32), "dtype"),
    (np.zeros((0, 4, 3), np.uint8), "height and width"),
    (torch.zeros(4, 4, 4), "tensor shape"),
    (torch.zeros(3, 4, 4, dtype=torch.int64), "tensor dtype"),
    ([[0, 1]], "type list"),
])
def test_bad_images_raise_value_error(image, match):
    with pytest.raises(ValueError, match=match):
        PaperAugment()(image, seed=0)


@pytest.mark.parametrize("distance", [-1.0, float("nan"), float("inf"), "50", True])
def test_bad_distances_raise_value_error_naming_the_argument(distance):
    with pytest.raises(ValueError, match="distance_m="):
        PaperAugment()(np.zeros((8, 8, 3), np.uint8), distance_m=distance, seed=0)


def test_rng_is_required_and_explicit():
    u = np.zeros((8, 8, 3), np.uint8)
    with pytest.raises(ValueError, match="rng=None, seed=None"):
        PaperAugment()(u)
    with pytest.raises(ValueError, match="exactly one"):
        PaperAugment()(u, seed=1, rng=np.random.default_rng(1))
    with pytest.raises(ValueError, match="seed="):
        PaperAugment()(u, seed=-3)
    with pytest.raises(ValueError, match="rng="):
        PaperAugment()(u, rng=np.random.RandomState(0))
    Contrast()(u)                                     # deterministic steps need no generator


@pytest.mark.parametrize("make, name", [
    (lambda: Contrast(threshold=1.5), "threshold"),
    (lambda: SpeckleNoise(variance=-0.1), "variance"),
    (lambda: RandomArtefacts(p=2), "p="),
    (lambda: RandomArtefacts(passes=-1), "passes"),
    (lambda: SensorSaturation(max_increase=float("nan")), "max_increase"),
    (lambda: SaturatedBloom(strength=(0.6, 0.2)), "strength"),
    (lambda: GaussianBlur(sigma_per_m=-1), "sigma_per_m"),
])
def test_bad_parameters_raise_value_error(make, name):
    with pytest.raises(ValueError, match=name):
        make()


# ------------------------------------------------------------------------------- datasets / torch

def _tiny_dataset(n=6, same=False):
    datasets = pytest.importorskip("datasets")
    imgs = [Image.fromarray(render_like(48, seed=0 if same else i)) for i in range(n)]
    ds = datasets.Dataset.from_dict({"image": imgs,
                                     "target_distance_m": [30.0 + 10 * i for i in range(n)],
                                     "frame_id": [f"f{i}" for i in range(n)]})
    return ds.cast_column("image", datasets.Image()), imgs


def test_set_transform_on_a_real_datasets_dataset():
    ds, imgs = _tiny_dataset()
    aug = PaperAugment()
    ds.set_transform(aug.for_batch(seed=3))
    row = ds[1]
    assert isinstance(row["image"], Image.Image) and row["image"].size == (48, 48)
    assert row["frame_id"] == "f1" and row["target_distance_m"] == 40.0
    batch = ds[0:3]
    assert len(batch["image"]) == 3
    # the same stream reproduces the same images; the row's distance is used
    ref = A.hf_transform(aug, 3)
    rng = ref.rng()
    want1 = aug(np.asarray(imgs[1].convert("RGB")), distance_m=40.0, rng=rng)
    np.testing.assert_array_equal(np.asarray(row["image"]), want1)
    ds.set_transform(A.hf_transform(aug, 3, output="torch", dtype="float32"))
    t = ds[2]["image"]
    assert isinstance(t, torch.Tensor) and t.shape == (3, 48, 48) and t.dtype == torch.float32
    assert 0 <= float(t.min()) and float(t.max()) <= 1


def _run_loader(ds):
    loader = torch.utils.data.DataLoader(ds, batch_size=2, num_workers=2, shuffle=False,
                                         worker_init_fn=A.worker_init_fn)
    return [b["image"].clone() for b in loader]


def test_dataloader_with_two_workers_is_reproducible_and_workers_differ():
    ds, _ = _tiny_dataset(n=8, same=True)
    # same image and distance everywhere, so any difference comes from the streams
    ds = ds.map(lambda r: {"target_distance_m": 50.0})
    tf = PaperAugment().for_batch(seed=9, output="torch")
    ds.set_transform(tf)
    first, second = _run_loader(ds), _run_loader(ds)
    assert len(first) == 4
    for a, b in zip(first, second):
        assert torch.equal(a, b)
    # batches 0 and 1 are the first batches of workers 0 and 1: different streams
    assert not torch.equal(first[0], first[1])
    tf.set_epoch(1)                                   # new epoch, new draws, still reproducible
    third, fourth = _run_loader(ds), _run_loader(ds)
    assert not torch.equal(first[0], third[0])
    assert all(torch.equal(a, b) for a, b in zip(third, fourth))


def test_worker_rng_is_per_process_and_seeded():
    g1 = A.worker_rng(5)
    assert A.worker_rng(5) is g1
    assert A.worker_rng(5, epoch=1) is not g1
    a = np.random.default_rng(np.random.SeedSequence(5, spawn_key=(0, 0))).random()
    assert A._stream(5, 0, -1).random() == a
