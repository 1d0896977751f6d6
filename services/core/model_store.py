"""The model store: a directory of <Category>/<model>.<ext> mesh files (object storage later).

Model ids are "<Category>/<file stem>", e.g. "Chair/101". Names hold letters, digits, _ - and .
(not leading), so an id can never leave the root.
"""

from __future__ import annotations

import logging
import os
import re
import tempfile
import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import trimesh

from services.core import formats
from services.core.errors import AlreadyExists, NotFound
from services.core.geometry import Normalization, normalize_mesh
from services.core.limits import InvalidInput, Limits

log = logging.getLogger(__name__)

_NAME = re.compile(r"[A-Za-z0-9_\-][A-Za-z0-9_.\-]{0,127}")


class ModelNotFound(NotFound, KeyError):
    """An unknown (well-formed) model id; a KeyError too, as a lookup that found nothing."""

    def __init__(self, model_id: str):
        self.model_id = model_id
        super().__init__(f"no model {model_id!r} in the model store")

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class ModelExists(AlreadyExists):
    """add() of an id that is already taken; the message starts with the field, as InvalidInput's do."""


@dataclass(frozen=True)
class ModelEntry:
    id: str
    category: str
    path: Path
    format: str

    @property
    def name(self) -> str:
        return self.id.split("/", 1)[1]


def validate_name(value: str, field: str) -> str:
    if not isinstance(value, str) or not _NAME.fullmatch(value):
        raise InvalidInput(
            field, f"{value!r} is not a valid name (1-128 letters, digits, '_', '-' or '.', not starting with '.')"
        )
    return value


def parse_model_id(model_id: str) -> tuple[str, str]:
    """(category, name) of a well-formed id; anything else (traversal, empty parts) is InvalidInput."""
    parts = model_id.split("/") if isinstance(model_id, str) else []
    if len(parts) != 2:
        raise InvalidInput("model_id", f"{model_id!r} is not of the form <Category>/<name>")
    return validate_name(parts[0], "model_id category"), validate_name(parts[1], "model_id name")


def _natural_key(text: str) -> list:
    """ "Chair/9" before "Chair/10": the PSB files are numbered."""
    return [(0, int(tok), "") if tok.isdigit() else (1, 0, tok) for tok in re.split(r"(\d+)", text)]


class ModelStore:
    """Lists, loads (normalised, LRU-cached) and adds mesh models under one root directory."""

    def __init__(self, root: Path | str, limits: Limits | None = None, cache_size: int = 64):
        self.root = Path(root)
        self.limits = limits or Limits()
        self._cache_size = cache_size
        self._cache: OrderedDict[str, tuple[tuple, trimesh.Trimesh, Normalization]] = OrderedDict()
        self._lock = threading.Lock()
        self._warned: set[Path] = set()

    # --- catalogue -----------------------------------------------------------------------
    def list_models(self) -> list[ModelEntry]:
        """Every model, sorted by category then name (numbers in numeric order)."""
        if not self.root.is_dir():
            return []
        entries = [e for cat in self.root.iterdir() if self._is_category(cat) for e in self._scan_category(cat)]
        return sorted(entries, key=lambda e: (_natural_key(e.category), _natural_key(e.name)))

    def categories(self) -> list[str]:
        return sorted({e.category for e in self.list_models()}, key=_natural_key)

    def get(self, model_id: str) -> ModelEntry:
        category, name = parse_model_id(model_id)
        for fmt in formats.formats(formats.MESH):  # registration order decides between duplicates
            path = self.root / category / f"{name}.{fmt}"
            if path.is_file():
                return ModelEntry(f"{category}/{name}", category, path, fmt)
        # Slow path for extensions in another case, e.g. "101.OFF".
        directory = self.root / category
        found = [e for e in self._scan_category(directory) if e.name == name] if directory.is_dir() else []
        if not found:
            raise ModelNotFound(model_id)
        return found[0]

    def __contains__(self, model_id: str) -> bool:
        try:
            self.get(model_id)
        except (ModelNotFound, InvalidInput):
            return False
        return True

    def __len__(self) -> int:
        return len(self.list_models())

    def _is_category(self, path: Path) -> bool:
        if path.name.startswith(".") or not path.is_dir():
            return False
        if not _NAME.fullmatch(path.name):
            self._warn_once(path, "its name has characters other than letters, digits, _ - .")
            return False
        return True

    def _warn_once(self, path: Path, why: str) -> None:
        if path not in self._warned:
            self._warned.add(path)
            log.warning("model store skips %s: %s", path, why)

    def _scan_category(self, directory: Path) -> list[ModelEntry]:
        found: dict[str, ModelEntry] = {}
        order = formats.formats(formats.MESH)
        for path in directory.iterdir():
            fmt = formats.format_of(formats.MESH, path.name)
            if fmt is None or path.name.startswith(".") or not path.is_file():
                continue  # temp files of add() start with '.', other files are not models
            if not _NAME.fullmatch(path.stem):
                self._warn_once(path, "its name has characters other than letters, digits, _ - .")
                continue
            entry = ModelEntry(f"{directory.name}/{path.stem}", directory.name, path, fmt)
            other = found.get(path.stem)
            if other is not None:  # e.g. 101.off and 101.obj: the earlier-registered format wins
                entry, loser = sorted((other, entry), key=lambda e: order.index(e.format))
                self._warn_once(loser.path, f"{entry.path.name} is the same model id")
            found[path.stem] = entry
        return list(found.values())

    # --- loading -------------------------------------------------------------------------
    def load(self, model_id: str, copy: bool = True) -> tuple[trimesh.Trimesh, Normalization]:
        """The model in the unit sphere and the Normalization back to its file's units.

        The mesh is a copy the caller may change; the cache entry is refreshed when the file's
        size or modification time changes. copy=False: the cached mesh itself, shared by every
        caller, to be read only; the same object each time, so a renderer keeps its GL buffers.
        """
        entry = self.get(model_id)
        try:
            stamp = self._stamp(entry.path)
        except FileNotFoundError:
            raise ModelNotFound(model_id) from None  # removed since get()
        with self._lock:
            hit = self._cache.get(entry.id)
            if hit is not None and hit[0] == stamp:
                self._cache.move_to_end(entry.id)
                return (hit[1].copy() if copy else hit[1]), hit[2]
        # Parse outside the lock so one slow file does not block other loads.
        mesh, norm = normalize_mesh(formats.load_mesh(entry.path, entry.format, str(entry.path), self.limits))
        with self._lock:
            self._cache[entry.id] = (stamp, mesh, norm)
            self._cache.move_to_end(entry.id)
            while len(self._cache) > self._cache_size:
                self._cache.popitem(last=False)
        return (mesh.copy() if copy else mesh), norm

    def load_raw(self, model_id: str) -> trimesh.Trimesh:
        """The model in its file's own units (uncached)."""
        entry = self.get(model_id)
        return formats.load_mesh(entry.path, entry.format, str(entry.path), self.limits)

    @staticmethod
    def _stamp(path: Path) -> tuple:
        st = path.stat()
        return st.st_mtime_ns, st.st_size, st.st_ino

    # --- adding --------------------------------------------------------------------------
    def add(self, category: str, name: str, data: bytes, fmt: str, overwrite: bool = False) -> ModelEntry:
        """Validate the mesh, then write <root>/<category>/<name>.<fmt> atomically."""
        validate_name(category, "category")
        validate_name(name, "name")
        model_id = f"{category}/{name}"
        canonical = formats.canonical_format(formats.MESH, fmt)
        if canonical is None:
            known = ", ".join(formats.formats(formats.MESH))
            raise InvalidInput("format", f"unknown mesh format {fmt!r} (known: {known})")
        fmt = canonical
        formats.load_mesh(data, fmt, model_id, self.limits)  # never store a file that does not load
        existing = self._existing(model_id)
        if existing is not None and not overwrite:
            raise ModelExists(f"model_id: {model_id!r} already exists ({existing.path.name})")
        target = self.root / category / f"{name}.{fmt}"
        target.parent.mkdir(parents=True, exist_ok=True)
        self._write_atomic(target, data, overwrite)
        if existing is not None and existing.path != target:
            existing.path.unlink(missing_ok=True)  # a new format replaces the old file
        with self._lock:
            self._cache.pop(model_id, None)
        return ModelEntry(model_id, category, target, fmt)

    def _existing(self, model_id: str) -> ModelEntry | None:
        try:
            return self.get(model_id)
        except ModelNotFound:
            return None

    @staticmethod
    def _write_atomic(target: Path, data: bytes, overwrite: bool) -> None:
        """Temp file in the same directory, fsync, then rename: readers never see half a file."""
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                os.fchmod(fh.fileno(), 0o644)  # mkstemp's 0600 would hide it from other services' users
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            if overwrite:
                os.replace(tmp, target)
            else:
                _link_new(tmp, target)
        finally:
            Path(tmp).unlink(missing_ok=True)


def _link_new(tmp: str, target: Path) -> None:
    """Publish tmp as target unless target exists: link() fails where rename would clobber it."""
    try:
        os.link(tmp, target)
    except FileExistsError:
        raise ModelExists(f"model_id: '{target.parent.name}/{target.stem}' already exists") from None
    except OSError:  # a file system without hard links: a tiny race is the price
        if target.exists():
            raise ModelExists(f"model_id: '{target.parent.name}/{target.stem}' already exists") from None
        os.replace(tmp, target)
