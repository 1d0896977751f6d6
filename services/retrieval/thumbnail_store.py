"""Each database view's hit thumbnail (services.core.thumbnails), by view row, as the index build and
AddModels made them from their renders.

Two files in the index directory: thumbnails.bin (the PNGs one after another) and thumbnails.npy
(rows + 1 byte offsets; row r's PNG is bin[offsets[r]:offsets[r + 1]], empty for a row without
one). A loaded store reads the PNGs from a memory map, so a large database's thumbnails (about
4 KB a view, 175 MB for 300 models on 142 views) cost no memory until asked for. Rows without one
(models another replica added to a shared backend) have their hits rendered. PNGs added since the
map (a build's, AddModels') wait in a temporary file, not in memory: a build of 10,000 models holds
none of its 5 GB of thumbnails. A save writes both files anew, as the index writes its vectors anew
(services.retrieval.persistence.save_whole).
"""

from __future__ import annotations

import mmap
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

DATA = "thumbnails.bin"
OFFSETS = "thumbnails.npy"


class ThumbnailStore:
    def __init__(self):
        self._offsets = np.zeros(1, dtype=np.int64)  # rows + 1
        self._map: mmap.mmap | bytes = b""
        self._new = None  # a temporary file of the PNGs added since the map was made, in row order

    def __len__(self) -> int:
        """Rows known (with or without a thumbnail)."""
        return len(self._offsets) - 1

    @property
    def stored(self) -> int:
        """Rows with a thumbnail."""
        return int(np.count_nonzero(np.diff(self._offsets)))

    def extend(self, rows: int, pngs: Sequence[bytes] = ()) -> None:
        """The next `rows` view rows: with one PNG each, or with none (pngs empty)."""
        if pngs and len(pngs) != rows:
            raise ValueError(f"thumbnails: {len(pngs)} for {rows} views")
        sizes = [len(p) for p in pngs] if pngs else [0] * rows
        self._offsets = np.concatenate([self._offsets, self._offsets[-1] + np.cumsum(sizes, dtype=np.int64)])
        if any(sizes):
            if self._new is None:
                self._new = tempfile.TemporaryFile()
            self._new.seek(0, 2)
            for png in pngs:
                self._new.write(png)

    def get(self, row: int) -> bytes | None:
        if not 0 <= row < len(self):
            return None
        start, end = int(self._offsets[row]), int(self._offsets[row + 1])
        if start == end:
            return None
        base = len(self._map)
        if end <= base:
            return bytes(self._map[start:end])
        self._new.seek(start - base)  # added since the map (not saved yet)
        return self._new.read(end - start)

    def save(self, directory: Path) -> None:
        """Write the store's two files into `directory` (nothing when no row has a thumbnail)."""
        if not self.stored:
            return
        data = Path(directory) / DATA
        with open(data, "wb") as f:
            f.write(self._map)
            if self._new is not None:
                self._new.seek(0)
                shutil.copyfileobj(self._new, f)
        np.save(Path(directory) / OFFSETS, self._offsets, allow_pickle=False)
        self._open(data)

    @classmethod
    def load(cls, directory: Path, rows: int) -> ThumbnailStore:
        """The store saved in `directory` for an index of `rows` view rows (empty if it has none)."""
        store = cls()
        data, offsets = Path(directory) / DATA, Path(directory) / OFFSETS
        if not offsets.is_file():
            store.extend(rows)
            return store
        store._offsets = np.load(offsets, allow_pickle=False).astype(np.int64)
        if (
            store._offsets.ndim != 1
            or len(store) > rows
            or store._offsets[0] != 0
            or (np.diff(store._offsets) < 0).any()
            or not data.is_file()
            or data.stat().st_size != store._offsets[-1]
        ):
            raise ValueError(f"{offsets}: offsets do not fit {rows} views and {data}")
        store._open(data)
        store.extend(rows - len(store))  # rows the index gained after these were saved
        return store

    def _open(self, data: Path) -> None:
        with open(data, "rb") as f:
            self._map = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) if data.stat().st_size else b""
        if self._new is not None:
            self._new.close()
        self._new = None
