"""galif-bof and sketch-cnn side by side in one vector: the sum of their cosine similarities.

Each part's vector is unit length; the index vector is [sqrt(w) * galif, sqrt(1 - w) * cnn], so an
inner product is w * cos(galif-bof) + (1 - w) * cos(sketch-cnn). The two err differently: galif-bof
matches the exact drawing (the right model and its view: instance top-1), the network what a
category looks like across views (class-level ranking). On the 300 PSB meshes' synthetic sketches,
w = 0.5 raised mAP from 0.56 to 0.69 and kept top-1 (0.83); with the network trained on doodle
abstractions too, Quick, Draw! doodles went from NN 0.43 / mAP 0.33 (galif-bof alone) to 0.47 / 0.41
(before class pooling). BENCHMARKS.md has the figures.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from .descriptor import LocalFeatureDescriptor
from .galif import GalifBof
from .sketch_cnn import SketchCnn


class GalifCnn(LocalFeatureDescriptor):
    name = "galif-cnn"
    uses_labels = True  # for the network part

    def __init__(
        self,
        galif_weight: float = 0.5,
        galif: dict | None = None,
        cnn: dict | None = None,
        vocab_size: int | None = None,
    ):
        """galif, cnn: keyword arguments of the parts (what params() saved); vocab_size: galif's,
        as `cloudsketch index build --vocab-size` passes it."""
        if not 0 < galif_weight < 1:
            raise ValueError(f"galif-cnn: galif_weight must be in (0, 1), got {galif_weight}")
        self.galif_weight = float(galif_weight)
        galif = dict(galif or {})
        if vocab_size is not None:
            galif["vocab_size"] = vocab_size
        self.galif = GalifBof(**galif)
        self.cnn = SketchCnn(**(cnn or {}))

    @property
    def dim(self) -> int:
        return self.galif.dim + self.cnn.dim

    @property
    def fitted(self) -> bool:
        return self.galif.fitted and self.cnn.fitted

    def params(self) -> dict:
        return {"galif_weight": self.galif_weight, "galif": self.galif.params(), "cnn": self.cnn.params()}

    # --- the build's two stages, part by part ----------------------------------------------------
    def local_features(self, image: np.ndarray) -> tuple:
        return self.galif.local_features(image), self.cnn.local_features(image)

    def compact(self, features: tuple) -> tuple:
        return self.galif.compact(features[0]), features[1]

    def fit(
        self,
        images: Iterable[np.ndarray],
        categories: Sequence[str] | None = None,
        model_ids: Sequence[str] | None = None,
    ) -> None:
        self.fit_from_features([self.local_features(img) for img in images], categories, model_ids)

    def fit_from_features(
        self,
        feature_arrays: Sequence[tuple],
        categories: Sequence[str] | None = None,
        model_ids: Sequence[str] | None = None,
    ) -> None:
        self.galif.fit_from_features([f[0] for f in feature_arrays])
        self.cnn.fit_from_features([f[1] for f in feature_arrays], categories, model_ids)

    def fit_encode(
        self,
        feature_arrays: Sequence[tuple],
        categories: Sequence[str] | None = None,
        model_ids: Sequence[str] | None = None,
    ) -> np.ndarray:
        g = self.galif.fit_encode([f[0] for f in feature_arrays])
        c = self.cnn.fit_encode([f[1] for f in feature_arrays], categories, model_ids)
        return self._join(g, c)

    def encode_many(self, feature_arrays: Sequence[tuple]) -> np.ndarray:
        g = self.galif.encode_many([f[0] for f in feature_arrays])
        c = self.cnn.encode_many([f[1] for f in feature_arrays])
        return self._join(g, c)

    def _join(self, galif: np.ndarray, cnn: np.ndarray) -> np.ndarray:
        w = self.galif_weight
        return np.hstack([np.sqrt(w) * galif, np.sqrt(1 - w) * cnn]).astype(np.float32)

    def compute(self, image: np.ndarray) -> np.ndarray:
        return self.compute_many([image])[0]

    def compute_many(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """One network pass for all (view refinement describes 24 drawings a search)."""
        if not len(images):
            return np.zeros((0, self.dim), np.float32)
        return self.encode_many([(self.galif.local_features(img), self.cnn.query_features(img)) for img in images])

    # --- persistence: each part writes its own files into the index directory --------------------
    def save(self, directory: Path) -> list[str]:
        return self.galif.save(directory) + self.cnn.save(directory)

    def load(self, directory: Path) -> None:
        self.galif.load(directory)
        self.cnn.load(directory)
