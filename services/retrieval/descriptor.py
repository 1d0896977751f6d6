"""The descriptor plugin interface (entry-point group cloudsketch.descriptors)."""
from __future__ import annotations

import json
from abc import ABC, abstractmethod
from collections.abc import Sequence
from pathlib import Path

import numpy as np


class Descriptor(ABC):
    """Turns a line drawing or sketch (2-D uint8, dark strokes on light) into one vector.

    Vectors are float32 and L2-normalised, so an inner product is a cosine similarity.
    A descriptor that learns (a vocabulary, a network) is fitted on database drawings, saved
    into the index directory and loaded from it. One that learns from the database's labels sets
    `uses_labels = True`: the index build then passes `categories=` and `model_ids=` (one per
    drawing) to fit / fit_from_features. Models added later (AddModels) are only encoded.
    """

    name: str = "abstract"

    @property
    @abstractmethod
    def dim(self) -> int:
        """Length of the vectors compute() returns."""

    @abstractmethod
    def fit(self, images) -> None:
        """Learn from an iterable of database drawings (no-op for a fixed descriptor)."""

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
