"""The descriptor plugin interfaces (entry-point group plugins.DESCRIPTORS).

Descriptor is what every search relies on; LocalFeatureDescriptor adds the two stages the index
build runs a learning descriptor in (services.retrieval.build). The plugin loader checks both
(services.core.plugins.validate_class, Descriptor.contract_violations).
"""

from __future__ import annotations

import inspect
import json
from abc import ABC, abstractmethod
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from services.core import plugins

LABELS = ("categories", "model_ids")  # what a descriptor with uses_labels is fitted with, one per drawing


class Descriptor(ABC):
    """Turns a line drawing or sketch (2-D uint8, dark strokes on light) into one vector.

    Vectors are float32 and L2-normalised, so an inner product is a cosine similarity.
    A descriptor that learns (a vocabulary, a network) is fitted on database drawings, saved
    into the index directory and loaded from it. One that learns from the database's labels sets
    `uses_labels = True`: the index build then passes `categories=` and `model_ids=` (one per
    drawing) to fit (and fit_from_features); one that does not is fitted with the drawings alone.
    Models added later (AddModels) are only encoded.
    """

    name: str = "abstract"
    uses_labels: bool = False

    @property
    @abstractmethod
    def dim(self) -> int:
        """Length of the vectors compute() returns."""

    @abstractmethod
    def fit(self, images, categories: Sequence[str] | None = None, model_ids: Sequence[str] | None = None) -> None:
        """Learn from an iterable of database drawings (no-op for a fixed descriptor); categories and
        model_ids are given only when uses_labels."""

    @abstractmethod
    def compute(self, image: np.ndarray) -> np.ndarray:
        """(dim,) float32, L2-normalised."""

    def compute_many(self, images: Sequence[np.ndarray]) -> np.ndarray:
        """(n, dim): compute() of each image; a descriptor that can batch its work overrides it."""
        return np.stack([self.compute(img) for img in images]) if len(images) else np.zeros((0, self.dim), np.float32)

    @abstractmethod
    def save(self, directory: Path) -> list[str]:
        """Write learnt state into `directory`; return the file names written."""

    @abstractmethod
    def load(self, directory: Path) -> None:
        """Read what save() wrote."""

    def params(self) -> dict:
        """Parameters that must match between the index build and the search (manifest)."""
        return {}

    @classmethod
    def contract_violations(cls) -> list[str]:
        """What the ABCs cannot check: the two-stage methods without LocalFeatureDescriptor (the build
        would never call them), and fitting methods of a uses_labels descriptor that take no labels."""
        out = []
        own = LocalFeatureDescriptor.__abstractmethods__ - Descriptor.__abstractmethods__
        stages = sorted(m for m in own if hasattr(cls, m))
        if stages and not issubclass(cls, LocalFeatureDescriptor):
            out.append(f"has {', '.join(stages)} but is not a LocalFeatureDescriptor")
        if cls.uses_labels:
            fitting = ("fit", "fit_from_features") if issubclass(cls, LocalFeatureDescriptor) else ("fit",)
            for method in fitting:
                params = inspect.signature(getattr(cls, method)).parameters
                takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
                if not takes_any and not set(LABELS) <= set(params):
                    out.append(f"uses_labels, but {method}() takes no {' and '.join(LABELS)}")
        return out


class LocalFeatureDescriptor(Descriptor):
    """A descriptor the index build runs in two stages: each drawing's local features (in parallel
    workers, kept compact until the fit), then one fit over all of them and a batched encoding."""

    @abstractmethod
    def local_features(self, image: np.ndarray):
        """What the fit and the encoding need of one drawing."""

    def compact(self, features):
        """A smaller copy of local_features() to hold until the fit (the features themselves here)."""
        return features

    @abstractmethod
    def fit_from_features(
        self, feature_arrays: Sequence, categories: Sequence[str] | None = None, model_ids: Sequence[str] | None = None
    ) -> None:
        """fit() from each drawing's (compact) local features; labels as for fit()."""

    @abstractmethod
    def encode_many(self, feature_arrays: Sequence) -> np.ndarray:
        """(n, dim) vectors of n drawings' local features."""

    def fit_encode(
        self, feature_arrays: Sequence, categories: Sequence[str] | None = None, model_ids: Sequence[str] | None = None
    ) -> np.ndarray:
        """fit_from_features, then encode_many of the same drawings (what the index build does with
        the fit's sample); a descriptor that can share work between the two overrides it. Labels are
        passed on only when given (the build gives them to a descriptor that uses_labels)."""
        given = {"categories": categories, "model_ids": model_ids}
        self.fit_from_features(feature_arrays, **{k: v for k, v in given.items() if v is not None})
        return self.encode_many(feature_arrays)


def make_descriptor(name: str, **params) -> Descriptor:
    """The descriptor plugin `name`, configured with params, validated."""
    return plugins.create(plugins.DESCRIPTORS, name, Descriptor, **params)


def descriptor_class(name: str) -> type[Descriptor]:
    return plugins.load_class(plugins.DESCRIPTORS, name, Descriptor)


def check_saved_params(descriptor: Descriptor, directory: Path, params_file: str) -> dict:
    """Read a descriptor's saved state (JSON with "params") and refuse it when its params() differ
    from the requested descriptor's, naming every difference. Returns the saved state."""
    state = json.loads((Path(directory) / params_file).read_text())
    saved, want = state.get("params", {}), json.loads(json.dumps(descriptor.params()))
    diff = sorted(k for k in set(saved) | set(want) if saved.get(k) != want.get(k))
    if diff:
        detail = ", ".join(f"{k}: saved {saved.get(k)!r} != requested {want.get(k)!r}" for k in diff)
        raise ValueError(f"{descriptor.name} state in {directory} was built with other parameters ({detail})")
    return state
