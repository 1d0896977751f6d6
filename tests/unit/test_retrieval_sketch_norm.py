"""normalize_sketch: input kinds, cropping and scaling, stroke-width invariance, empty sketches."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from services.retrieval.sketch_norm import normalize_sketch, thinned

from .test_retrieval_shapes import draw


def _similarity(a: np.ndarray, b: np.ndarray) -> float:
    """Cosine of blurred stroke maps: tolerant of a pixel or two of displacement."""
    fa, fb = (cv2.GaussianBlur((255 - x).astype(np.float32), (0, 0), 2.0).ravel() for x in (a, b))
    return float(fa @ fb / (np.linalg.norm(fa) * np.linalg.norm(fb)))


def _stroke_box(img: np.ndarray) -> tuple[int, int, int, int]:
    ys, xs = np.nonzero(img < 128)
    return ys.min(), ys.max(), xs.min(), xs.max()


def test_output_is_square_uint8_dark_on_white():
    out = normalize_sketch(draw("star", canvas=300)[:, :280])
    assert out.shape == (256, 256) and out.dtype == np.uint8
    assert out[0, 0] == 255 and out.min() == 0
    assert (out < 128).mean() < 0.2


@pytest.mark.parametrize("thin", [True, False])
def test_longer_side_fills_the_canvas_less_margin(thin):
    img = np.full((400, 600), 255, np.uint8)
    cv2.rectangle(img, (100, 150), (500, 250), 0, 2)  # 400 x 100 box, off-centre
    out = normalize_sketch(img, margin=0.05, thin=thin)
    y0, y1, x0, x1 = _stroke_box(out)
    content = 256 - 2 * 13
    assert abs((x1 - x0 + 1) - content) <= 4
    assert abs((y1 - y0 + 1) - content / 4) <= 5
    assert abs((x0 + x1) / 2 - 127.5) <= 2 and abs((y0 + y1) / 2 - 127.5) <= 2


def test_invariant_to_translation_scale_and_stroke_width():
    ref = normalize_sketch(draw("star", width=2))
    variants = [
        draw("star", offset=(60, -40), scale=0.15, width=1),
        draw("star", canvas=900, scale=0.4, width=18),
        draw("star", canvas=120, offset=(-10, 5), scale=0.3, width=1),
    ]
    other = normalize_sketch(draw("circle", width=2))
    for v in variants:
        assert _similarity(ref, normalize_sketch(v)) > 0.8
    assert _similarity(ref, other) < 0.6


def test_thinning_makes_stroke_width_uniform():
    thin = normalize_sketch(draw("square", width=1), stroke_width=3)
    thick = normalize_sketch(draw("square", width=15), stroke_width=3)
    assert abs(int((thin < 128).sum()) - int((thick < 128).sum())) < 0.15 * (thin < 128).sum()
    raw_thick = normalize_sketch(draw("square", width=15), thin=False)
    assert (raw_thick < 128).sum() > 2 * (thick < 128).sum()


def test_accepts_rgb_rgba_light_on_dark_and_float():
    gray = draw("triangle", width=3)
    ref = normalize_sketch(gray)
    rgb = np.dstack([gray, gray, gray])
    rgba = np.zeros((*gray.shape, 4), np.uint8)
    rgba[..., 3] = 255 - gray  # black ink, transparent page
    white_on_clear = np.dstack([np.full_like(gray, 255)] * 3 + [255 - gray])
    inputs = [
        rgb,
        rgba,
        white_on_clear,
        255 - gray,
        gray.astype(np.float32) / 255.0,
        gray.astype(np.uint16) * 257,
        gray < 128,
        gray[:, :, None],
    ]
    for img in inputs:
        assert _similarity(ref, normalize_sketch(img)) > 0.95


def test_fixed_threshold_option():
    img = draw("circle", width=3)
    img[img == 255] = 200  # grey paper
    assert _similarity(normalize_sketch(img), normalize_sketch(img, threshold=100)) > 0.95


@pytest.mark.parametrize(
    "img",
    [
        np.full((64, 80), 255, np.uint8),
        np.zeros((50, 50), np.uint8),
        np.full((30, 30, 4), 0, np.uint8),
        np.random.default_rng(0).integers(250, 256, (40, 40)).astype(np.uint8),
    ],
)
def test_empty_sketch_is_refused(img):
    with pytest.raises(ValueError, match="sketch has no strokes"):
        normalize_sketch(img)


@pytest.mark.parametrize("bad", [np.zeros((5, 5, 2)), np.zeros(10), np.zeros((1, 10))])
def test_bad_shapes_are_refused(bad):
    with pytest.raises(ValueError, match="sketch"):
        normalize_sketch(bad)


def test_bad_parameters_are_refused():
    with pytest.raises(ValueError, match="margin"):
        normalize_sketch(draw("circle"), margin=0.5)
    with pytest.raises(ValueError, match="stroke_width"):
        normalize_sketch(draw("circle"), stroke_width=0)


@pytest.mark.parametrize("kind", ["GUOHALL", "ZHANGSUEN"])
def test_thinning_in_the_strokes_box_is_thinning_of_the_whole_image(kind):
    kind = getattr(cv2.ximgproc, f"THINNING_{kind}")
    rng = np.random.default_rng(3)
    for case in range(40):
        img = np.zeros((128, 160), np.uint8)
        for _ in range(rng.integers(1, 6)):  # thick pen strokes, some running off the page's edges
            pts = rng.integers(-20, 180, size=(rng.integers(2, 6), 2)).astype(np.int32)
            cv2.polylines(img, [pts], bool(rng.integers(2)), 255, int(rng.integers(1, 9)))
        if case == 0:
            img[:] = 0  # no strokes at all
        want = cv2.ximgproc.thinning(img, thinningType=kind) > 0
        assert np.array_equal(thinned(img > 0, kind), want), case
