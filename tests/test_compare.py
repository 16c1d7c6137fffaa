"""Image comparison, scoring and report images (pure numpy; no GL needed)."""

from __future__ import annotations

import dataclasses
import io
import json
import math

import numpy as np
import pytest
from PIL import Image

from grader.core.errors import InputError
from grader.imaging.compare import (
    DEFAULT_THRESHOLD,
    Metrics,
    compare,
    coverage_mismatch,
    score_scene,
    tolerant_coverage_mismatch,
    tolerant_error,
)
from grader.imaging.images import (
    error_heatmap,
    error_heatmap_png,
    flip_heatmap,
    flip_heatmap_png,
    load_png,
    png_bytes,
    save_png,
    to_uint8,
)

SIZE = 64


def disk(centre_x: float = 32.0, centre_y: float = 32.0, radius: float = 20.0,
         colour=(0.8, 0.5, 0.2)) -> tuple[np.ndarray, np.ndarray]:
    """Sharp-edged flat-coloured disk on black, with its coverage."""
    yy, xx = np.mgrid[:SIZE, :SIZE]
    coverage = (yy - centre_y) ** 2 + (xx - centre_x) ** 2 < radius ** 2
    rgb = np.zeros((SIZE, SIZE, 3), dtype=np.float32)
    rgb[coverage] = colour
    return rgb, coverage


def shaded_disk() -> tuple[np.ndarray, np.ndarray]:
    """Smoothly shaded disk (gradient well under the threshold per pixel)."""
    rgb, coverage = disk()
    yy, xx = np.mgrid[:SIZE, :SIZE]
    shade = (0.3 + 0.4 * xx / SIZE + 0.2 * yy / SIZE).astype(np.float32)
    return rgb * shade[..., None], coverage


def brute_force_tolerant(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    height, width, _ = a.shape
    out = np.zeros((height, width), dtype=np.float64)
    for y in range(height):
        for x in range(width):
            ys = range(max(0, y - 1), min(height, y + 2))
            xs = range(max(0, x - 1), min(width, x + 2))
            a_to_b = min(np.abs(a[y, x] - b[v, u]).max() for v in ys for u in xs)
            b_to_a = min(np.abs(b[y, x] - a[v, u]).max() for v in ys for u in xs)
            out[y, x] = max(a_to_b, b_to_a)
    return out


def assert_all_finite(metrics: Metrics) -> None:
    for name, value in metrics.to_dict().items():
        if isinstance(value, float):
            assert math.isfinite(value), name


# --- basic behaviour --------------------------------------------------------------------------

def test_identical_images_score_100_with_zero_error():
    rgb, coverage = shaded_disk()
    result = compare(rgb, coverage, rgb.copy(), coverage.copy())
    m = result.metrics
    assert m.mean_abs_error == m.max_abs_error == 0.0
    assert m.tolerant_mean_error == m.tolerant_max_error == 0.0
    assert m.fraction_over_threshold == 0.0
    assert m.pixels_compared == int(coverage.sum())
    assert m.coverage_mismatch_pixels == m.tolerant_coverage_mismatch_pixels == 0
    assert m.nan_pixels == m.inf_pixels == m.out_of_range_pixels == 0
    assert m.flip_mean == 0.0
    assert m.threshold == pytest.approx(4 / 255)
    assert score_scene(m) == 100.0


@pytest.mark.parametrize("covered", [True, False])
def test_all_black_pair_is_finite_and_scores_100(covered):
    black = np.zeros((SIZE, SIZE, 3), dtype=np.float32)
    coverage = np.full((SIZE, SIZE), covered)
    result = compare(black, coverage, black, coverage)
    assert_all_finite(result.metrics)
    assert result.metrics.pixels_compared == (SIZE * SIZE if covered else 0)
    assert result.metrics.fraction_over_threshold == 0.0
    assert result.metrics.coverage_mismatch_fraction == 0.0
    assert result.metrics.flip_mean == 0.0
    assert score_scene(result.metrics) == 100.0


def test_empty_coverage_with_different_colours_compares_nothing():
    reference = np.zeros((8, 8, 3), dtype=np.float32)
    student = np.ones((8, 8, 3), dtype=np.float32)    # never drawn: it is background
    none = np.zeros((8, 8), dtype=bool)
    m = compare(reference, none, student, none).metrics
    assert m.pixels_compared == 0 and m.fraction_over_threshold == 0.0
    assert m.max_abs_error == 0.0
    assert_all_finite(m)


def test_one_pixel_shift_of_sharp_disk_is_tolerated_but_visible_without_tolerance():
    reference, reference_coverage = disk()
    student, student_coverage = disk(centre_x=33.0)
    result = compare(reference, reference_coverage, student, student_coverage)
    m = result.metrics
    plain_failing = int(np.count_nonzero(result.error_map > DEFAULT_THRESHOLD))
    assert plain_failing > 20                      # the edge columns differ fully
    assert m.max_abs_error == pytest.approx(0.8)
    assert m.tolerant_max_error == 0.0
    assert m.fraction_over_threshold == 0.0
    assert score_scene(m) == 100.0
    assert m.coverage_mismatch_pixels == plain_failing
    assert m.tolerant_coverage_mismatch_pixels == 0


def test_two_pixel_shift_is_not_tolerated():
    reference, reference_coverage = disk()
    student, student_coverage = disk(centre_x=34.0)
    m = compare(reference, reference_coverage, student, student_coverage).metrics
    assert m.fraction_over_threshold > 0.05
    assert m.tolerant_coverage_mismatch_pixels > 0


def test_uniform_error_fails_everywhere():
    reference, coverage = shaded_disk()
    student = reference + np.float32(0.1)
    m = compare(reference, coverage, student, coverage).metrics
    assert m.fraction_over_threshold == 1.0
    assert m.mean_abs_error == pytest.approx(0.1, abs=1e-6)
    assert 0.09 < m.tolerant_mean_error <= m.mean_abs_error    # the shading gradient helps a bit
    assert score_scene(m) == 0.0
    flat, flat_coverage = disk()
    flat_m = compare(flat, flat_coverage, flat + np.float32(0.1), flat_coverage).metrics
    assert flat_m.tolerant_mean_error == pytest.approx(0.1, abs=1e-6)


def test_small_error_within_threshold_passes():
    reference, coverage = shaded_disk()
    student = reference + np.float32(2 / 255)
    m = compare(reference, coverage, student, coverage).metrics
    assert m.fraction_over_threshold == 0.0
    assert m.mean_abs_error == pytest.approx(2 / 255, abs=1e-6)


# --- NaN, Inf and out-of-range student output ---------------------------------------------------

def test_nan_pixels_are_counted_and_maximal_error():
    reference, coverage = shaded_disk()
    student = reference.copy()
    student[30, 30, 1] = np.nan
    student[31, 30, :] = np.nan                    # vertical neighbour: cannot rescue each other
    student[0, 0, :] = np.nan                      # outside coverage: background, not counted
    result = compare(reference, coverage, student, coverage)
    m = result.metrics
    assert m.nan_pixels == 2
    assert result.error_map[30, 30] == 1.0 and result.tolerant_error_map[30, 30] == 1.0
    assert result.tolerant_error_map[31, 30] == 1.0
    assert result.error_map[0, 0] == 0.0
    assert m.pixels_over_threshold >= 2 and m.max_abs_error == 1.0
    assert_all_finite(m)
    assert np.isfinite(result.flip_map).all() and result.flip_map[30, 30] > 0.0


def test_nan_everywhere_scores_zero_and_stays_finite():
    reference, coverage = shaded_disk()
    student = np.full_like(reference, np.nan)
    result = compare(reference, coverage, student, coverage)
    assert result.metrics.nan_pixels == int(coverage.sum())
    assert result.metrics.fraction_over_threshold == 1.0
    assert score_scene(result.metrics) == 0.0
    assert_all_finite(result.metrics)
    assert result.metrics.flip_mean > 0.0


@pytest.mark.parametrize("value", [np.inf, -np.inf])
def test_inf_pixels_are_counted_and_maximal_even_where_clamping_would_match(value):
    reference, coverage = disk(colour=(1.0, 1.0, 1.0) if value > 0 else (0.0, 0.0, 0.0))
    student = reference.copy()
    student[32, 32, 0] = value
    result = compare(reference, coverage, student, coverage)
    assert result.metrics.inf_pixels == 1 and result.metrics.nan_pixels == 0
    assert result.tolerant_error_map[32, 32] == 1.0
    assert result.metrics.pixels_over_threshold == 1
    assert_all_finite(result.metrics)


def test_out_of_range_is_counted_but_not_penalised_by_default():
    reference, coverage = disk(colour=(1.0, 0.0, 0.5))
    student = reference.copy()
    student[coverage] = (1.7, -0.3, 0.5)           # clamps to what the reference shows
    result = compare(reference, coverage, student, coverage)
    m = result.metrics
    assert m.out_of_range_pixels == int(coverage.sum())
    assert m.nan_pixels == m.inf_pixels == 0
    assert m.max_abs_error == 0.0 and m.fraction_over_threshold == 0.0
    assert m.out_of_range_penalised is False
    assert score_scene(m) == 100.0


def test_out_of_range_fails_when_penalised():
    reference, coverage = disk(colour=(1.0, 0.0, 0.5))
    student = reference.copy()
    student[32, 32] = (1.2, 0.0, 0.5)
    m = compare(reference, coverage, student, coverage, penalise_out_of_range=True).metrics
    assert m.out_of_range_pixels == 1 and m.pixels_over_threshold == 1
    assert m.out_of_range_penalised is True
    assert m.max_abs_error == 1.0


def test_inputs_are_not_modified():
    reference, coverage = shaded_disk()
    student = reference.copy()
    student[10:20, 10:20] = np.nan
    before = student.copy()
    compare(reference, coverage, student, coverage, penalise_out_of_range=True)
    np.testing.assert_array_equal(student, before)


# --- coverage -------------------------------------------------------------------------------------

def test_coverage_mismatch_is_reported_separately():
    reference, reference_coverage = disk()
    student, student_coverage = reference.copy(), reference_coverage.copy()
    student_coverage[0:4, 0:5] = True              # extra black geometry: invisible on screen
    m = compare(reference, reference_coverage, student, student_coverage).metrics
    assert m.coverage_mismatch_pixels == 20
    assert m.tolerant_coverage_mismatch_pixels == 20   # no covered reference pixel nearby
    assert m.pixels_compared == int(reference_coverage.sum()) + 20
    assert m.coverage_mismatch_fraction == pytest.approx(20 / m.pixels_compared)
    assert m.fraction_over_threshold == 0.0            # same colours on screen


def test_tolerant_coverage_mismatch_ignores_one_pixel_growth():
    a = np.zeros((9, 9), dtype=bool)
    a[3:6, 3:6] = True
    b = np.zeros((9, 9), dtype=bool)
    b[2:7, 2:7] = True
    assert int(coverage_mismatch(a, b).sum()) == 16
    assert not tolerant_coverage_mismatch(a, b).any()
    b[0, 8] = True
    assert tolerant_coverage_mismatch(a, b).sum() == 1


# --- tolerant error definition ------------------------------------------------------------------

@pytest.mark.parametrize("shape", [(1, 1), (1, 6), (6, 1), (2, 3), (9, 7)])
def test_tolerant_error_matches_brute_force_definition(shape):
    rng = np.random.default_rng(sum(shape))
    a = rng.random((*shape, 3), dtype=np.float32)
    b = rng.random((*shape, 3), dtype=np.float32)
    np.testing.assert_allclose(tolerant_error(a, b), brute_force_tolerant(a, b), atol=0, rtol=0)


def numpy_reference_tolerant(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Straightforward 9-shift numpy version of the definition, both directions."""
    height, width, _ = a.shape

    def one_way(x, y):
        y_pad = np.pad(y, ((1, 1), (1, 1), (0, 0)), mode="edge")
        return np.min([np.abs(x - y_pad[1 + dy:1 + dy + height, 1 + dx:1 + dx + width]).max(-1)
                       for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=0)

    return np.maximum(one_way(a, b), one_way(b, a))


@pytest.mark.parametrize("shape", [(137, 211), (1, 300), (300, 1), (65, 64), (64, 65), (129, 3)])
def test_compare_maps_match_numpy_reference_across_strip_boundaries(shape):
    rng = np.random.default_rng(shape[0] * 1000 + shape[1])
    a = rng.random((*shape, 3), dtype=np.float32)
    b = rng.random((*shape, 3), dtype=np.float32)
    np.testing.assert_array_equal(tolerant_error(a, b), numpy_reference_tolerant(a, b))
    ca, cb = rng.random(shape) < 0.8, rng.random(shape) < 0.8
    shown_a, shown_b = a * ca[..., None], b * cb[..., None]
    result = compare(a, ca, b, cb, with_flip=False)
    np.testing.assert_array_equal(result.tolerant_error_map,
                                  numpy_reference_tolerant(shown_a, shown_b))
    np.testing.assert_array_equal(result.error_map, np.abs(shown_a - shown_b).max(-1))


def test_tolerant_error_rejects_values_compare_must_sanitise():
    a = np.zeros((4, 4, 3), dtype=np.float32)
    with pytest.raises(ValueError):
        tolerant_error(a, np.full_like(a, np.nan))
    with pytest.raises(ValueError):
        tolerant_error(a, a[:3])


def test_tolerant_error_is_symmetric():
    rng = np.random.default_rng(7)
    a = rng.random((40, 50, 3), dtype=np.float32)
    b = rng.random((40, 50, 3), dtype=np.float32)
    np.testing.assert_array_equal(tolerant_error(a, b), tolerant_error(b, a))
    ca, cb = rng.random((40, 50)) < 0.7, rng.random((40, 50)) < 0.7
    ab, ba = compare(a, ca, b, cb, with_flip=False), compare(b, cb, a, ca, with_flip=False)
    np.testing.assert_array_equal(ab.tolerant_error_map, ba.tolerant_error_map)
    np.testing.assert_array_equal(ab.error_map, ba.error_map)
    assert ab.metrics == ba.metrics


# --- FLIP -----------------------------------------------------------------------------------------

def test_flip_zero_for_identical_and_positive_for_different():
    reference, coverage = shaded_disk()
    same = compare(reference, coverage, reference.copy(), coverage)
    assert same.metrics.flip_mean == 0.0 and same.metrics.flip_mean_covered == 0.0
    assert same.flip_map.shape == (SIZE, SIZE) and same.flip_map.dtype == np.float32
    different = compare(reference, coverage, np.clip(reference + 0.2, 0, 1), coverage)
    assert different.metrics.flip_mean > 0.0
    assert different.metrics.flip_mean_covered > different.metrics.flip_mean


def test_flip_map_keeps_orientation_of_non_square_images():
    reference = np.zeros((40, 70, 3), dtype=np.float32)
    coverage = np.ones((40, 70), dtype=bool)
    student = reference.copy()
    student[5:8, 60:63] = 1.0
    flip_map = compare(reference, coverage, student, coverage).flip_map
    assert flip_map.shape == (40, 70)
    assert np.unravel_index(int(flip_map.argmax()), flip_map.shape) == (6, 61)


def test_without_flip_the_flip_fields_are_none():
    reference, coverage = shaded_disk()
    result = compare(reference, coverage, reference, coverage, with_flip=False)
    assert result.flip_map is None
    assert result.metrics.flip_mean is None and result.metrics.flip_mean_covered is None


def test_float64_and_non_contiguous_inputs_are_accepted():
    reference, coverage = shaded_disk()
    flipped = reference[:, ::-1].astype(np.float64)
    result = compare(flipped, coverage[:, ::-1], flipped, coverage[:, ::-1])
    assert result.metrics.flip_mean == 0.0


# --- metrics, validation and scoring -----------------------------------------------------------

def test_metrics_to_dict_is_json_ready_plain_values():
    reference, coverage = shaded_disk()
    student = reference.copy()
    student[20, 20] = np.nan
    data = compare(reference, coverage, student, coverage).metrics.to_dict()
    assert all(type(v) in (int, float, bool, type(None)) for v in data.values())
    json.dumps(data, allow_nan=False)
    for key in ("mean_abs_error", "max_abs_error", "tolerant_mean_error", "tolerant_max_error",
                "fraction_over_threshold", "pixels_compared", "coverage_mismatch_pixels",
                "coverage_mismatch_fraction", "tolerant_coverage_mismatch_pixels", "nan_pixels",
                "inf_pixels", "out_of_range_pixels", "flip_mean", "threshold"):
        assert key in data


def test_metrics_are_frozen():
    m = compare(*shaded_disk(), *shaded_disk(), with_flip=False).metrics
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.threshold = 0.5


@pytest.mark.parametrize("student_shape", [(SIZE, SIZE - 1, 3), (SIZE, SIZE, 4), (SIZE, SIZE)])
def test_mismatched_or_malformed_images_raise_input_error(student_shape):
    reference, coverage = shaded_disk()
    student = np.zeros(student_shape, dtype=np.float32)
    with pytest.raises(InputError):
        compare(reference, coverage, student, np.ones(student_shape[:2], dtype=bool))


def test_coverage_shape_must_match_image():
    reference, coverage = shaded_disk()
    with pytest.raises(InputError) as info:
        compare(reference, coverage, reference, coverage[:-1])
    assert info.value.field == "student_coverage"


@pytest.mark.parametrize("threshold", [-0.1, 1.5, float("nan")])
def test_bad_threshold_is_rejected(threshold):
    reference, coverage = shaded_disk()
    with pytest.raises(ValueError):
        compare(reference, coverage, reference, coverage, threshold=threshold, with_flip=False)


def _metrics_with_fraction(fraction: float) -> Metrics:
    base = compare(*shaded_disk(), *shaded_disk(), with_flip=False).metrics
    return dataclasses.replace(base, fraction_over_threshold=fraction)


def test_score_partial_credit_is_linear_and_monotone():
    fractions = np.linspace(0.0, 0.4, 81)
    scores = [score_scene(_metrics_with_fraction(float(f))) for f in fractions]
    assert all(0.0 <= s <= 100.0 for s in scores)
    assert all(later <= earlier for earlier, later in zip(scores, scores[1:], strict=False))
    assert score_scene(_metrics_with_fraction(0.002)) == 100.0
    assert score_scene(_metrics_with_fraction(0.30)) == 0.0
    assert score_scene(_metrics_with_fraction(0.151)) == 50.0
    assert score_scene(_metrics_with_fraction(0.1)) == round(100 * 0.2 / 0.298, 2)
    assert score_scene(_metrics_with_fraction(0.1), pass_fraction=0.0, fail_fraction=0.2) == 50.0


def test_score_rejects_inverted_fractions():
    with pytest.raises(ValueError):
        score_scene(_metrics_with_fraction(0.1), pass_fraction=0.3, fail_fraction=0.1)


def test_score_is_deterministic():
    reference, coverage = shaded_disk()
    rng = np.random.default_rng(3)
    student = reference + rng.normal(0, 0.01, reference.shape).astype(np.float32)
    scores = {score_scene(compare(reference, coverage, student.copy(), coverage).metrics)
              for _ in range(3)}
    assert len(scores) == 1
    (score,) = scores
    assert 0.0 < score < 100.0 and score == round(score, 2)


# --- report images --------------------------------------------------------------------------------

def test_error_heatmap_shape_dtype_and_ramp_ends():
    error = np.array([[0.0, 0.125, 0.25, 5.0, np.nan]], dtype=np.float32)
    image = error_heatmap(error, max_error=0.25)
    assert image.shape == (1, 5, 3) and image.dtype == np.uint8
    assert image[0, 0].tolist() == [0, 0, 0]
    assert image[0, 2].tolist() == [255, 255, 255] == image[0, 3].tolist() == image[0, 4].tolist()
    luminance = image[0, :3].astype(int) @ np.array([2, 7, 1])
    assert luminance[0] < luminance[1] < luminance[2]


def test_flip_heatmap_shape_dtype_and_monotone_brightness():
    flip = np.linspace(0.0, 1.0, 32, dtype=np.float32).reshape(4, 8)
    image = flip_heatmap(flip)
    assert image.shape == (4, 8, 3) and image.dtype == np.uint8
    luminance = image.reshape(-1, 3).astype(int) @ np.array([2, 7, 1])
    assert all(b >= a for a, b in zip(luminance, luminance[1:], strict=False))


def test_heatmaps_of_compare_maps():
    reference, coverage = shaded_disk()
    result = compare(reference, coverage, np.clip(reference + 0.05, 0, 1), coverage)
    for image in (error_heatmap(result.error_map), error_heatmap(result.tolerant_error_map),
                  flip_heatmap(result.flip_map)):
        assert image.shape == (SIZE, SIZE, 3) and image.dtype == np.uint8


def test_to_uint8_clips_rounds_and_marks_nan_magenta():
    rgb = np.array([[[0.5, 1.5, -1.0], [np.nan, 0.0, 0.0], [np.inf, -np.inf, 1 / 255 * 0.6]]],
                   dtype=np.float32)
    image = to_uint8(rgb)
    assert image.dtype == np.uint8 and image.shape == (1, 3, 3)
    assert image[0, 0].tolist() == [128, 255, 0]
    assert image[0, 1].tolist() == [255, 0, 255]
    assert image[0, 2].tolist() == [255, 0, 1]


def test_png_round_trip_with_alpha_gives_coverage(tmp_path):
    rgba = np.zeros((5, 6, 4), dtype=np.uint8)
    rgba[..., 0] = 200
    rgba[1:3, 2:4, 3] = 255
    path = tmp_path / "student.png"
    save_png(path, rgba)
    rgb, coverage = load_png(path)
    assert rgb.shape == (5, 6, 3) and rgb.dtype == np.float32
    assert coverage.dtype == bool and int(coverage.sum()) == 4
    np.testing.assert_allclose(rgb[..., 0], 200 / 255)


def test_png_without_alpha_is_fully_covered(tmp_path):
    image = to_uint8(shaded_disk()[0])
    path = tmp_path / "reference.png"
    save_png(path, image)
    rgb, coverage = load_png(path)
    assert coverage.all()
    np.testing.assert_array_equal(to_uint8(rgb), image)
    assert png_bytes(image) == png_bytes(image)


@pytest.mark.parametrize("shape", [(1, 1), (7, 5), (6, 9, 3), (3, 4, 4), (1, 300, 3), (300, 1, 3)])
def test_png_bytes_round_trips_through_pillow(shape):
    rng = np.random.default_rng(sum(shape))
    image = rng.integers(0, 256, size=shape, dtype=np.uint8)
    image[: shape[0] // 2] = np.minimum(image[: shape[0] // 2], 3)  # runs and wrap-around differences
    with Image.open(io.BytesIO(png_bytes(image, text={"FLIP mean": "0.125", "note": "a b"}))) as png:
        assert png.mode == {1: "L", 3: "RGB", 4: "RGBA"}[1 if len(shape) == 2 else shape[2]]
        assert png.text == {"FLIP mean": "0.125", "note": "a b"}
        np.testing.assert_array_equal(np.asarray(png), image)


def test_heatmap_pngs_hold_exactly_the_heatmaps():
    rng = np.random.default_rng(3)
    error = rng.random((40, 30), dtype=np.float32) * 0.4
    error[0, 0], error[1, 1] = np.nan, -1.0
    for png, image in ((error_heatmap_png(error, max_error=0.25), error_heatmap(error, max_error=0.25)),
                       (flip_heatmap_png(error), flip_heatmap(error))):
        with Image.open(io.BytesIO(png)) as decoded:
            assert decoded.mode == "P"
            np.testing.assert_array_equal(np.asarray(decoded.convert("RGB")), image)


def test_png_bytes_rejects_bad_palettes_and_empty_images():
    with pytest.raises(ValueError, match="palette"):
        png_bytes(np.full((2, 2), 5, np.uint8), palette=np.zeros((5, 3), np.uint8))
    with pytest.raises(ValueError, match="non-empty"):
        png_bytes(np.zeros((0, 4, 3), np.uint8))


def test_png_bytes_rejects_float_images():
    with pytest.raises(ValueError):
        png_bytes(np.zeros((2, 2, 3), dtype=np.float32))


@pytest.mark.parametrize("content", [b"not a png at all", None])
def test_unreadable_png_raises_input_error_naming_the_file(tmp_path, content):
    path = tmp_path / "broken.png"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError) as info:
        load_png(path)
    assert info.value.file == str(path)


def test_non_png_image_is_rejected(tmp_path):
    from PIL import Image
    path = tmp_path / "image.png"
    Image.new("RGB", (3, 3)).save(path, format="BMP")
    with pytest.raises(InputError, match="not a PNG"):
        load_png(path)


# --- prepared images: exact shortcuts for comparing one image with many ----------------------------------

def _pairs():
    """(reference, student) pairs: edges, gradients, a shift, NaN/Inf/out-of-range pixels, empty coverage."""
    rng = np.random.default_rng(7)
    ref, cov = shaded_disk()
    shifted, shifted_cov = disk(centre_x=33.0)
    noisy = np.clip(ref + rng.normal(0, 0.01, ref.shape).astype(np.float32), 0, 1)
    broken = ref.copy()
    broken[10:12, 30:34] = np.nan
    broken[40, 20:25] = np.inf
    broken[30, 30:36] = 1.7
    empty = np.zeros_like(ref), np.zeros_like(cov)
    return [(ref, cov, shifted, shifted_cov), (ref, cov, noisy, cov), (ref, cov, broken, cov),
            (ref, cov, *empty), (*empty, *empty)]


@pytest.mark.parametrize("penalise", [False, True])
def test_compare_prepared_and_fit_equal_compare(penalise):
    from grader.imaging.compare import STUDENT, STUDENT_PENALISED, compare_prepared, fit, prepare

    for ref, ref_cov, stu, stu_cov in _pairs():
        want = compare(ref, ref_cov, stu, stu_cov, penalise_out_of_range=penalise)
        r, s = prepare(ref, ref_cov), prepare(stu, stu_cov, STUDENT_PENALISED if penalise else STUDENT)
        got = compare_prepared(r, s)
        assert got.metrics == want.metrics
        for name in ("error_map", "tolerant_error_map", "flip_map", "coverage_mismatch_map"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
        f = fit(r, s)
        assert (f.tolerant_mean_error, f.fraction_over_threshold, f.pixels_over_threshold, f.pixels_compared) == (
            want.metrics.tolerant_mean_error, want.metrics.fraction_over_threshold,
            want.metrics.pixels_over_threshold, want.metrics.pixels_compared)


def test_windowed_error_maps_are_blocks_of_the_full_maps():
    from grader.imaging.compare import STUDENT, error_maps, prepare

    for ref, ref_cov, stu, stu_cov in _pairs():
        r, s = prepare(ref, ref_cov), prepare(stu, stu_cov, STUDENT)
        plain, tolerant = error_maps(r, s)
        for y0, y1, x0, x1 in [(0, SIZE, 0, SIZE), (0, 3, 0, 5), (SIZE - 2, SIZE, SIZE - 7, SIZE), (9, 41, 25, 38),
                               (5, 6, 5, 6)]:
            p, t = error_maps(r, s, (y0, y1, x0, x1))
            np.testing.assert_array_equal(p, plain[y0:y1, x0:x1])
            np.testing.assert_array_equal(t, tolerant[y0:y1, x0:x1])
    with pytest.raises(ValueError):
        error_maps(r, s, (3, 3, 0, 5))


def test_difference_box_bounds_where_a_third_image_can_tell_two_apart():
    from grader.imaging.compare import STUDENT, difference_box, prepare, tolerant_map

    a, cov = shaded_disk()
    b = a.copy()
    b[20:24, 30:33] += 0.1
    pa, pb = prepare(a, cov), prepare(b, cov)
    assert difference_box(pa, prepare(a.copy(), cov)) is None
    y0, y1, x0, x1 = difference_box(pa, pb)
    assert (y0, y1, x0, x1) == (19, 25, 29, 34)  # the changed block grown by the 3x3
    for stu, stu_cov in (disk(centre_x=31.0), shaded_disk()):
        s = prepare(stu, stu_cov, STUDENT)
        ta, tb = tolerant_map(pa, s), tolerant_map(pb, s)
        outside = np.ones(ta.shape, bool)
        outside[y0:y1, x0:x1] = False
        np.testing.assert_array_equal(ta[outside], tb[outside])
    assert difference_box(pa, pb) is difference_box(pa, pb)  # memoised


def test_error_maps_like_another_image_are_its_own_maps_and_are_kept():
    """error_maps_like (the second Gouraud reading's maps from the first's: grader.grading.references) gives the
    pair's own maps bit for bit, and error_maps of that pair then returns them without computing again."""
    from grader.imaging.compare import STUDENT, difference_box, error_maps, error_maps_like, prepare

    ref, cov = shaded_disk()
    moved = ref.copy()
    moved[20:24, 28:35] *= 1.3
    for stu, stu_cov in (disk(centre_x=31.0), shaded_disk()):
        like, s = prepare(ref, cov), prepare(stu, stu_cov, STUDENT)
        a = prepare(moved, cov)
        box = difference_box(a, like)
        assert box is not None
        got = error_maps_like(a, s, like, box)
        for mine, own in zip(got, error_maps(prepare(moved, cov), s), strict=True):  # a fresh copy: computed
            np.testing.assert_array_equal(mine, own)
        assert error_maps(a, s) is got


def test_block_mean_bounds_bracket_the_exact_error_as_the_whole_maps_do():
    """block_mean_bounds (model matching's bounds, from a block's window and the pair's sums) against
    tolerant_mean_bounds of the whole image: within float64 rounding of them, and around the exact mean."""
    from grader.imaging.compare import (
        STUDENT,
        Block,
        BoundSums,
        block_mean_bounds,
        difference_box,
        fit,
        prepare,
        tolerant_mean_bounds,
    )

    rng = np.random.default_rng(3)
    ref, cov = shaded_disk()
    for trial in range(8):
        other, other_cov = ref.copy(), cov.copy()
        y0, x0 = (int(v) for v in rng.integers(0, SIZE - 8, size=2))
        y1, x1 = y0 + int(rng.integers(1, 8)), x0 + int(rng.integers(1, 8))
        other[y0:y1, x0:x1] = rng.random((y1 - y0, x1 - x0, 3)) * 1.2
        other_cov[y0:y1, x0:x1] = rng.random((y1 - y0, x1 - x0)) < 0.5
        for stu, stu_cov in (disk(centre_x=31.0), shaded_disk(), (other, other_cov)):
            graded, image, s = prepare(ref, cov), prepare(other, other_cov), prepare(stu, stu_cov, STUDENT)
            box = difference_box(image, graded)
            if box is None:
                continue
            low, high = block_mean_bounds(Block.of(image, box), s, BoundSums.of(graded, s))
            whole = tolerant_mean_bounds(image, s)
            assert low == pytest.approx(whole[0], abs=1e-12) and high == pytest.approx(whole[1], abs=1e-12), trial
            assert low <= fit(image, s).tolerant_mean_error <= high


def test_tolerant_lower_bound_brackets_the_tolerant_error():
    from grader.imaging.compare import STUDENT, fit, prepare, tolerant_lower_bound, tolerant_map, tolerant_mean_bounds

    for ref, ref_cov, stu, stu_cov in _pairs():
        r, s = prepare(ref, ref_cov), prepare(stu, stu_cov, STUDENT)
        low, plain = tolerant_lower_bound(r, s)
        tolerant = tolerant_map(r, s)
        assert (low <= tolerant).all() and (tolerant <= plain).all()
        lo, hi = tolerant_mean_bounds(r, s)
        assert lo <= fit(r, s).tolerant_mean_error <= hi


def test_flip_is_computed_on_the_lit_block_and_equals_the_full_image_flip():
    import flip_evaluator

    ref, cov = disk(radius=10.0)
    stu, stu_cov = disk(centre_x=34.0, radius=10.0, colour=(0.7, 0.5, 0.3))
    big_ref, big_cov = np.zeros((128, 160, 3), np.float32), np.zeros((128, 160), bool)
    big_stu, big_stu_cov = big_ref.copy(), big_cov.copy()
    big_ref[40:104, 60:124], big_cov[40:104, 60:124] = ref, cov
    big_stu[40:104, 60:124], big_stu_cov[40:104, 60:124] = stu, stu_cov
    full, _, _ = flip_evaluator.evaluate(big_ref, big_stu, "LDR", inputsRGB=True, applyMagma=False,
                                         computeMeanError=True, parameters={})
    got = compare(big_ref, big_cov, big_stu, big_stu_cov).flip_map
    np.testing.assert_array_equal(got, np.asarray(full, np.float32).reshape(128, 160))


@pytest.mark.parametrize("seed", range(6))
def test_variation_is_the_largest_neighbour_difference_whole_and_in_windows(seed: int):
    """variation() (separable 3x3 max and min) equals its definition, max over the 8 neighbours of the max-channel
    |X[p] - X[q]| on the matching-ready image with its edge padding, bit for bit; a window is exactly the whole
    map's block, whichever is asked first."""
    from grader.imaging.compare import prepare, variation

    rng = np.random.default_rng(seed)
    h, w = (int(v) for v in rng.integers(3, 40, size=2))
    rgb = (rng.random((h, w, 3)) * rng.choice([1e-3, 1.0, 3.0])).astype(np.float32)
    rgb[rng.random((h, w)) < 0.05] = np.nan
    coverage = rng.random((h, w)) < 0.8
    if seed % 2:  # covered in a block only, away from the edges or touching one (the whole map's shortcut)
        top, left = int(rng.integers(0, h)), int(rng.integers(0, w))
        coverage[:top] = False
        coverage[:, :left] = False
        coverage[top + int(rng.integers(1, 8)):] = False
    shown = np.nan_to_num(np.clip(rgb, 0, 1)) * coverage[..., None]
    padded = np.pad(shown, ((1, 1), (1, 1), (0, 0)), mode="edge")
    expected = np.zeros((h, w), np.float32)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            neighbour = padded[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
            expected = np.maximum(expected, np.abs(shown - neighbour).max(axis=2))
    y0, x0 = int(rng.integers(0, h)), int(rng.integers(0, w))
    window = (y0, int(rng.integers(y0 + 1, h + 1)), x0, int(rng.integers(x0 + 1, w + 1)))
    first = prepare(rgb, coverage)
    assert np.array_equal(variation(first, window), expected[window[0]:window[1], window[2]:window[3]])
    assert np.array_equal(variation(first), expected)
    assert np.array_equal(variation(first, window), expected[window[0]:window[1], window[2]:window[3]])


@pytest.mark.parametrize("seed", range(4))
def test_a_block_gives_what_the_whole_image_gives_in_its_window(seed: int):
    """Block (the stored part of a mistake variant: grader.grading.diagnosis) against the whole prepared image:
    the floor, the lower bound and the tolerant map in the window, bit for bit; its arrays read back as the same
    block and are refused for another image size."""
    from grader.imaging.compare import (
        STUDENT,
        Block,
        block_floor,
        block_lower_bound,
        block_tolerant_map,
        difference_floor,
        prepare,
        tolerant_lower_bound,
        tolerant_map,
    )

    rng = np.random.default_rng(seed)
    h, w = (int(v) for v in rng.integers(4, 40, size=2))

    def image(mode="reference"):
        rgb = (rng.random((h, w, 3)) * 1.2).astype(np.float32)
        return prepare(rgb, rng.random((h, w)) < 0.8, mode)

    variant, reference, student = image(), image(), image(STUDENT)
    y0, x0 = int(rng.integers(0, h)), int(rng.integers(0, w))
    window = (y0, int(rng.integers(y0 + 1, h + 1)), x0, int(rng.integers(x0 + 1, w + 1)))
    block = Block.of(variant, window)
    again = Block.of_arrays(block.arrays(), (h, w))
    assert again is not None
    assert Block.of_arrays(block.arrays(), (window[1] - 1, w)) is None  # the window does not fit that image
    for b in (block, again):
        assert np.array_equal(block_floor(b, reference), difference_floor(variant, reference, window))
        for mine, whole in zip(block_lower_bound(b, student), tolerant_lower_bound(variant, student, window),
                               strict=True):
            assert np.array_equal(mine, whole)
        assert np.array_equal(block_tolerant_map(b, student), tolerant_map(variant, student, window))
    with pytest.raises(ValueError, match="reference role"):
        Block.of(student, window)


@pytest.mark.parametrize("kind", ["in range", "out of range", "nan and inf"])
def test_an_image_prepared_for_one_role_gives_every_other_role_bit_for_bit(kind):
    """with_mode (what Frame.prepared uses for a second role): the same as preparing the colours again."""
    from grader.imaging.compare import REFERENCE, STUDENT, STUDENT_PENALISED, prepare, with_mode

    rng = np.random.default_rng(7)
    rgb = rng.random((20, 24, 3), dtype=np.float32)
    coverage = rng.random((20, 24)) < 0.7
    if kind != "in range":
        rgb[2, 3] = (1.5, -0.25, 0.5)
        rgb[5, 6, 1] = 2.0
    if kind == "nan and inf":
        rgb[7, 8] = np.nan
        rgb[0, 0, 2] = np.inf
        rgb[19, 23, 0] = -np.inf
        coverage[[7, 0, 19, 2], [8, 0, 23, 3]] = True
    modes = (REFERENCE, STUDENT, STUDENT_PENALISED)
    for first in modes:
        start = prepare(rgb, coverage, first)
        for mode in modes:
            got, want = with_mode(start, mode), prepare(rgb, coverage, mode)
            assert got.mode == mode
            assert got.screen.padded.tobytes() == want.screen.padded.tobytes(), (first, mode)
            for mask in ("coverage", "nan", "inf", "out_of_range"):
                assert np.array_equal(getattr(got.screen, mask), getattr(want.screen, mask))
            assert (got.failing is None) == (want.failing is None)
            if want.failing is not None:
                assert np.array_equal(got.failing, want.failing)
                assert got.failing_colours.tobytes() == want.failing_colours.tobytes()
        assert start.screen.padded.tobytes() == prepare(rgb, coverage, first).screen.padded.tobytes()  # untouched
