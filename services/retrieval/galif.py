"""GALIF bag-of-features descriptor (Eitz et al. 2012, "Sketch-Based Shape Retrieval").

A sketch is normalised (sketch_norm), filtered by a bank of Gabor filters defined in the
frequency domain, and described at a regular grid of keypoints by local features: per patch,
per tile of a tiles x tiles split, per orientation the mean filter response. Local features are
quantised against a k-means vocabulary; an image's vector is the tf-idf weighted histogram
of its visual words (tf = 1 + ln f, idf = ln(1 + N / f_t)), L2-normalised.

The build computes local features once per database drawing:
    feats = [d.local_features(img) for img in drawings]   # or compact_features(...) to save RAM
    vectors = d.fit_encode(feats)   # = d.fit_from_features(feats); d.encode_many(feats), quantising once
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path

import cv2
import faiss
import numpy as np
import scipy.fft as sfft

from .descriptor import LocalFeatureDescriptor, check_saved_params
from .sketch_norm import normalize_sketch

VOCAB_FILE = "galif_vocabulary.npy"
IDF_FILE = "galif_idf.npy"
PARAMS_FILE = "galif_params.json"

# Local features are quantised in chunks of this many rows (bounds the distance matrix).
_CHUNK = 65536


class GalifBof(LocalFeatureDescriptor):
    name = "galif-bof"

    def __init__(
        self,
        vocab_size: int = 1000,
        size: int = 256,
        margin: float = 0.05,
        thin: bool = True,
        stroke_width: int = 3,
        orientations: int = 4,
        peak_frequency: float = 0.1,
        line_width: float = 0.02,
        bandwidth: float = 0.3,
        patch_area: float = 0.125,
        tiles: int = 4,
        grid: int = 32,
        train_samples: int = 100_000,
        kmeans_iters: int = 20,
        seed: int = 0,
    ):
        self.vocab_size = int(vocab_size)
        self.size = int(size)
        self.margin = float(margin)
        self.thin = bool(thin)
        self.stroke_width = int(stroke_width)
        self.orientations = int(orientations)
        self.peak_frequency = float(peak_frequency)
        self.line_width = float(line_width)
        self.bandwidth = float(bandwidth)
        self.patch_area = float(patch_area)
        self.tiles = int(tiles)
        self.grid = int(grid)
        # Training-only settings: they change the learnt vocabulary, which is saved, so a search
        # server need not repeat them (not part of params()). k-means time grows with the sample;
        # 100 features a word matched 250 in retrieval quality at 2.5x less fit time.
        self.train_samples = int(train_samples)
        self.kmeans_iters = int(kmeans_iters)
        self.seed = int(seed)
        self.validate()
        self._filters, self._pad = self._filter_bank()
        self._corners = self._tile_corners()
        self._vocab: np.ndarray | None = None
        self._idf: np.ndarray | None = None
        self._quantizer: faiss.IndexFlatL2 | None = None

    # --- configuration ------------------------------------------------------------------
    def validate(self) -> None:
        checks = [
            (self.vocab_size >= 2, f"vocab_size must be >= 2, got {self.vocab_size}"),
            (self.size >= 32, f"size must be >= 32, got {self.size}"),
            (self.orientations >= 1, f"orientations must be >= 1, got {self.orientations}"),
            (0 < self.peak_frequency < 0.5, f"peak_frequency must be in (0, 0.5), got {self.peak_frequency}"),
            (self.line_width > 0, f"line_width must be > 0, got {self.line_width}"),
            (self.bandwidth > 0, f"bandwidth must be > 0, got {self.bandwidth}"),
            (0 < self.patch_area <= 1, f"patch_area must be in (0, 1], got {self.patch_area}"),
            (self.tiles >= 1, f"tiles must be >= 1, got {self.tiles}"),
            (self.grid >= 1, f"grid must be >= 1, got {self.grid}"),
            (
                self.train_samples >= self.vocab_size,
                f"train_samples ({self.train_samples}) must be >= vocab_size ({self.vocab_size})",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"galif-bof: {message}")

    @property
    def dim(self) -> int:
        return self.vocab_size

    @property
    def feature_dim(self) -> int:
        return self.tiles * self.tiles * self.orientations

    @property
    def fitted(self) -> bool:
        return self._quantizer is not None

    def params(self) -> dict:
        return {
            "vocab_size": self.vocab_size,
            "size": self.size,
            "margin": self.margin,
            "thin": self.thin,
            "stroke_width": self.stroke_width,
            "orientations": self.orientations,
            "peak_frequency": self.peak_frequency,
            "line_width": self.line_width,
            "bandwidth": self.bandwidth,
            "patch_area": self.patch_area,
            "tiles": self.tiles,
            "grid": self.grid,
        }

    def training_params(self) -> dict:
        return {"train_samples": self.train_samples, "kmeans_iters": self.kmeans_iters, "seed": self.seed}

    # --- geometry set up once ------------------------------------------------------------
    @property
    def patch_size(self) -> int:
        """Patch side in pixels: sqrt(patch_area) of the image side, rounded up to whole tiles."""
        side = int(math.sqrt(self.size * self.size * self.patch_area))
        return -(-side // self.tiles) * self.tiles

    def _filter_bank(self) -> tuple[np.ndarray, int]:
        return gabor_bank(self.size, self.orientations, self.peak_frequency, self.line_width, self.bandwidth)

    def _tile_corners(self) -> np.ndarray:
        """(grid, tiles + 1) canvas coordinates of the tile borders of each keypoint row/column."""
        step = self.size / self.grid
        centres = self._pad + (np.arange(self.grid) + 0.5) * step
        first = np.round(centres - self.patch_size / 2).astype(np.int64)
        tile = self.patch_size // self.tiles
        corners = first[:, None] + tile * np.arange(self.tiles + 1)[None, :]
        return np.clip(corners, 0, self._filters.shape[1])

    # --- local features -------------------------------------------------------------------
    def normalize(self, image: np.ndarray) -> np.ndarray:
        return normalize_sketch(
            image, size=self.size, margin=self.margin, thin=self.thin, stroke_width=self.stroke_width
        )

    def local_features(self, image: np.ndarray) -> np.ndarray:
        """(n, feature_dim) float32, each L2-normalised; patches without strokes are skipped."""
        return self.features_of_normalized(self.normalize(image))

    @staticmethod
    def compact(features: np.ndarray) -> np.ndarray:
        """A smaller copy of local features to hold until the fit (see compact_features)."""
        return compact_features(features)

    def features_of_normalized(self, norm: np.ndarray) -> np.ndarray:
        if norm.shape != (self.size, self.size):
            raise ValueError(f"normalised sketch must be {self.size}x{self.size}, got {norm.shape}")
        strokes, response = gabor_responses(norm, self._filters, self._pad)
        sums = self._tile_sums([*response, strokes])  # (C, g, t, g, t)
        ink = sums[-1].sum(axis=(1, 3)) > 1e-3  # (g, g): patches that contain strokes
        feats = sums[:-1].transpose(1, 3, 2, 4, 0)[ink]  # (n, t, t, orientations)
        feats = feats.reshape(len(feats), -1).astype(np.float32)
        norms = np.linalg.norm(feats, axis=1, keepdims=True)
        return feats / np.maximum(norms, 1e-12)

    def _tile_sums(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """Per channel, the sum over every tile of every keypoint: (C, grid, tiles, grid, tiles),
        from integral images read at the tile corners only."""
        at = np.ix_(self._corners.ravel(), self._corners.ravel())
        integral = np.stack([cv2.integral(ch, sdepth=cv2.CV_64F)[at] for ch in images])
        n, g, t = len(images), self.grid, self.tiles + 1
        j = integral.reshape(n, g, t, g, t)
        return j[:, :, 1:, :, 1:] - j[:, :, :-1, :, 1:] - j[:, :, 1:, :, :-1] + j[:, :, :-1, :, :-1]

    # --- vocabulary and tf-idf -----------------------------------------------------------
    def fit(self, images: Iterable[np.ndarray]) -> None:
        """Learn the vocabulary and idf from database drawings (streamed; features kept compact)."""
        self.fit_from_features([compact_features(self.local_features(img)) for img in images])

    def fit_from_features(self, feature_arrays: Sequence[np.ndarray]) -> None:
        """feature_arrays: one (n_i, feature_dim) array per database image (float or compact)."""
        counts = np.array([len(a) for a in feature_arrays], dtype=np.int64)
        self._check_total(counts)
        self._fit_vocabulary(feature_arrays, counts)
        self.fit_idf(feature_arrays)

    def fit_encode(self, feature_arrays: Sequence[np.ndarray], categories=None, model_ids=None) -> np.ndarray:
        """fit_from_features, then encode_many of the same images, each image's local features
        quantised once (for its document frequency and its vector): the same vectors for half the
        quantising, which is most of the fit on a large database."""
        counts = np.array([len(a) for a in feature_arrays], dtype=np.int64)
        self._check_total(counts)
        self._fit_vocabulary(feature_arrays, counts)
        words = list(self._word_counts(feature_arrays))
        self._idf = idf_weights(self._df(words), len(feature_arrays))
        return self._tfidf_rows(words, len(words))

    def _check_total(self, counts: np.ndarray) -> None:
        total = int(counts.sum())
        if total < self.vocab_size:
            raise ValueError(
                f"galif-bof: {total} local features from {len(counts)} images are fewer "
                f"than vocab_size={self.vocab_size}; use more drawings or a smaller vocabulary"
            )

    def _fit_vocabulary(self, feature_arrays: Sequence[np.ndarray], counts: np.ndarray) -> None:
        sample = self._sample(feature_arrays, counts)
        per_centroid = max(256, len(sample) // self.vocab_size)  # faiss must not subsample again
        kmeans = faiss.Kmeans(
            self.feature_dim,
            self.vocab_size,
            niter=self.kmeans_iters,
            seed=self.seed,
            max_points_per_centroid=per_centroid,
        )
        kmeans.train(sample)
        self.set_vocabulary(kmeans.centroids)

    def fit_idf(self, feature_arrays: Sequence[np.ndarray]) -> None:
        """Learn idf over the database images' local features, with the current vocabulary."""
        self._idf = idf_weights(self.document_frequency(feature_arrays), len(feature_arrays))

    def _sample(self, feature_arrays: Sequence[np.ndarray], counts: np.ndarray) -> np.ndarray:
        """A seeded uniform sample of all local features, gathered without concatenating them all."""
        total = int(counts.sum())
        rng = np.random.default_rng(self.seed)
        picks = np.sort(rng.choice(total, size=min(total, self.train_samples), replace=False))
        offsets = np.concatenate([[0], np.cumsum(counts)])
        owner = np.searchsorted(offsets, picks, side="right") - 1
        images, starts = np.unique(owner, return_index=True)  # picks are sorted, so grouped
        parts = [
            as_float_features(feature_arrays[img][local - offsets[img]])
            for img, local in zip(images, np.split(picks, starts[1:]), strict=True)
        ]
        return np.ascontiguousarray(np.concatenate(parts))

    def document_frequency(self, feature_arrays: Sequence[np.ndarray]) -> np.ndarray:
        """(vocab_size,) number of images holding each visual word."""
        return self._df(self._word_counts(feature_arrays))

    def _df(self, word_counts) -> np.ndarray:
        df = np.zeros(self.vocab_size, dtype=np.int64)
        for present, _ in word_counts:
            df[present] += 1
        return df

    def _word_counts(self, feature_arrays: Sequence[np.ndarray]):
        """Yield each image's visual words that occur and how often (np.unique's two arrays)."""
        for words in self._words_per_image(feature_arrays):
            yield np.unique(words, return_counts=True)

    def _words_per_image(self, feature_arrays: Sequence[np.ndarray]):
        """Yield each image's visual words, quantising many images per faiss call."""
        batch: list[np.ndarray] = []
        size = 0
        for arr in list(feature_arrays) + [None]:
            if arr is not None:
                batch.append(arr)
                size += len(arr)
            if batch and (arr is None or size >= _CHUNK):
                words = self._assign(np.concatenate([as_float_features(a) for a in batch]))
                yield from np.split(words, np.cumsum([len(a) for a in batch])[:-1])
                batch, size = [], 0

    def set_vocabulary(self, centroids: np.ndarray) -> None:
        """Use these (vocab_size, feature_dim) visual words; idf is reset to 1 until fit_idf()."""
        centroids = np.ascontiguousarray(centroids, dtype=np.float32)
        if centroids.shape != (self.vocab_size, self.feature_dim):
            raise ValueError(
                f"galif-bof: vocabulary must be ({self.vocab_size}, {self.feature_dim}), got {centroids.shape}"
            )
        quantizer = faiss.IndexFlatL2(self.feature_dim)
        quantizer.add(centroids)
        self._vocab, self._quantizer = centroids, quantizer
        self._idf = np.ones(self.vocab_size, dtype=np.float32)

    def _assign(self, features: np.ndarray) -> np.ndarray:
        if self._quantizer is None:
            raise RuntimeError("galif-bof is not fitted: call fit() or load() first")
        if len(features) == 0:
            return np.zeros(0, dtype=np.int64)
        _, labels = self._quantizer.search(np.ascontiguousarray(features, dtype=np.float32), 1)
        return labels[:, 0]

    def encode(self, features: np.ndarray) -> np.ndarray:
        """Local features of one image -> (dim,) float32 tf-idf vector, L2-normalised."""
        words = self._assign(as_float_features(features))
        return tfidf_vector(np.bincount(words, minlength=self.vocab_size), self._idf)

    def encode_many(self, feature_arrays: Sequence[np.ndarray]) -> np.ndarray:
        """(N, dim) vectors for N images' local features, quantised in large batches."""
        return self._tfidf_rows(self._word_counts(feature_arrays), len(feature_arrays))

    def _tfidf_rows(self, word_counts, n: int) -> np.ndarray:
        """(n, dim) tf-idf vectors of n images' (words, counts)."""
        out = np.zeros((n, self.vocab_size), dtype=np.float32)
        for i, (present, freq) in enumerate(word_counts):
            counts = np.zeros(self.vocab_size, dtype=np.int64)
            counts[present] = freq
            out[i] = tfidf_vector(counts, self._idf)
        return out

    def compute(self, image: np.ndarray) -> np.ndarray:
        if not self.fitted:
            raise RuntimeError("galif-bof is not fitted: call fit() or load() first")
        return self.encode(self.local_features(image))

    # --- persistence ------------------------------------------------------------------------
    def save(self, directory: Path) -> list[str]:
        if not self.fitted:
            raise RuntimeError("galif-bof is not fitted: nothing to save")
        directory = Path(directory)
        np.save(directory / VOCAB_FILE, self._vocab, allow_pickle=False)
        np.save(directory / IDF_FILE, self._idf, allow_pickle=False)
        state = {"name": self.name, "params": self.params(), "training": self.training_params()}
        (directory / PARAMS_FILE).write_text(json.dumps(state, indent=2, sort_keys=True))
        return [VOCAB_FILE, IDF_FILE, PARAMS_FILE]

    def load(self, directory: Path) -> None:
        directory = Path(directory)
        check_saved_params(self, directory, PARAMS_FILE)
        vocab = np.load(directory / VOCAB_FILE, allow_pickle=False).astype(np.float32)
        idf = np.load(directory / IDF_FILE, allow_pickle=False).astype(np.float32)
        if vocab.shape != (self.vocab_size, self.feature_dim) or idf.shape != (self.vocab_size,):
            raise ValueError(
                f"galif-bof state in {directory}: vocabulary {vocab.shape} / idf {idf.shape} "
                f"do not match vocab_size={self.vocab_size}, feature_dim={self.feature_dim}"
            )
        self.set_vocabulary(vocab)
        self._idf = idf


def gabor_bank(
    size: int, orientations: int, peak_frequency: float, line_width: float, bandwidth: float
) -> tuple[np.ndarray, int]:
    """(orientations, P, P) real frequency responses and the image's offset in the P canvas.

    As in OpenSSE: a Gaussian around the peak frequency along each orientation, with
    sigma_x = line_width * size and sigma_y = bandwidth * sigma_x (spatial widths), DC removed.
    """
    sx = line_width * size
    sy = bandwidth * sx
    # A 3-sigma border keeps the FFT's wrap-around off the image; patches reaching past the
    # canvas read zeros (corners are clipped), which is what an infinite blank page gives.
    pad = int(math.ceil(3 * max(sx, sy)))
    side = sfft.next_fast_len(size + 2 * pad)
    f = sfft.fftfreq(side).astype(np.float64)
    u, v = f[None, :], f[:, None]  # u along columns (x), v along rows (y)
    bank = []
    for i in range(orientations):
        theta = i * math.pi / orientations
        ur = u * math.cos(theta) - v * math.sin(theta)
        vr = u * math.sin(theta) + v * math.cos(theta)
        g = np.exp(-2 * math.pi**2 * ((ur - peak_frequency) ** 2 * sx * sx + vr * vr * sy * sy))
        g[0, 0] = 0.0
        bank.append(g.astype(np.float32))
    return np.stack(bank), pad


def gabor_responses(norm: np.ndarray, filters: np.ndarray, pad: int) -> tuple[np.ndarray, np.ndarray]:
    """A normalised sketch's stroke image and its (orientations, P, P) Gabor response magnitudes,
    on the padded P x P canvas of gabor_bank."""
    side = filters.shape[1]
    size = norm.shape[0]
    strokes = np.zeros((side, side), dtype=np.float32)
    strokes[pad : pad + size, pad : pad + size] = (255.0 - norm.astype(np.float32)) / 255.0
    # Strokes (not the white page) are filtered: same magnitudes since DC is removed, and the
    # padding is then zero, so patches past the border read no response.
    spectrum = sfft.fft2(strokes)
    # The product is a temporary, so the inverse may work in it: the same transform, a third less time.
    return strokes, np.abs(sfft.ifft2(spectrum[None] * filters, axes=(-2, -1), overwrite_x=True))


def idf_weights(document_frequency: np.ndarray, n_images: int) -> np.ndarray:
    """idf_t = ln(1 + N / f_t); a word no image holds is weighted as if one did."""
    df = np.maximum(np.asarray(document_frequency, dtype=np.float64), 1.0)
    return np.log1p(n_images / df).astype(np.float32)


def tfidf_vector(word_counts: np.ndarray, idf: np.ndarray) -> np.ndarray:
    """tf = 1 + ln f (0 where f = 0), times idf, L2-normalised."""
    f = np.asarray(word_counts, dtype=np.float64)
    tf = np.where(f > 0, 1.0 + np.log(np.maximum(f, 1.0)), 0.0)
    v = tf * idf
    n = np.linalg.norm(v)
    if n == 0:
        raise ValueError("galif-bof: image has no local features to encode")
    return (v / n).astype(np.float32)


def compact_features(features: np.ndarray) -> np.ndarray:
    """uint8 copy of L2-normalised, non-negative local features (4x smaller; error < 0.002)."""
    return np.round(np.clip(features, 0.0, 1.0) * 255.0).astype(np.uint8)


def as_float_features(features: np.ndarray) -> np.ndarray:
    arr = np.asarray(features)
    if arr.dtype == np.uint8:
        return arr.astype(np.float32) / 255.0
    return arr.astype(np.float32, copy=False)
