"""Described models on disk, read back one at a time: what keeps a build's memory to the fit's sample.

A record is one length-prefixed DescribedModel message (services.retrieval.view_inputs) in a file:
a shard's .pb file (services.retrieval.shards), or the single build's spill (ModelSpill), to which
each model goes as its worker finishes it. ModelRecords reads them by listing position, one
message at a time, for fit_and_index: it holds the fit's sample and the model being encoded, never
the whole database (about 9 MB a model with galif-cnn on polar-142).
"""

from __future__ import annotations

import contextlib
import struct
import threading
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import BinaryIO

from cloudsketch.v1 import render_pb2

from .view_inputs import ModelViews, model_from_proto, model_to_proto

_LENGTH = struct.Struct("<Q")


def framed(name: str, views: ModelViews) -> bytes:
    """The model's record: its DescribedModel message, length-prefixed."""
    data = model_to_proto(name, views).SerializeToString()
    return _LENGTH.pack(len(data)) + data


def record_spans(path: Path) -> list[tuple[int, int]]:
    """(offset, size) of each record's message in a file, found by their prefixes alone."""
    spans, end, at = [], path.stat().st_size, 0
    with open(path, "rb") as f:
        while at < end:
            prefix = f.read(_LENGTH.size)
            at += _LENGTH.size
            if len(prefix) < _LENGTH.size or at + _LENGTH.unpack(prefix)[0] > end:
                raise ValueError(f"{path}: truncated")
            (size,) = _LENGTH.unpack(prefix)
            spans.append((at, size))
            at += size
            f.seek(at)
    return spans


class ModelRecords:
    """ModelViews by listing position, read from their records one message at a time; keeps each
    model's draw and describe seconds as it is read (stage_seconds)."""

    def __init__(self, rows: Sequence[tuple[str, Path, tuple[int, int]]], views: int):
        self.rows, self.views = rows, views  # per position: the model's id, its file, its message's span
        self.seconds: dict[int, ModelViews] = {}

    def __call__(self, positions: Iterable[int]) -> Iterator[ModelViews]:
        with contextlib.ExitStack() as stack:
            files: dict[Path, BinaryIO] = {}  # one open file per shard
            for p in positions:
                path = self.rows[p][1]
                if path not in files:
                    files[path] = stack.enter_context(open(path, "rb"))
                yield self._read(files[path], p)  # nothing of it kept here while the next is read

    def _read(self, f: BinaryIO, position: int) -> ModelViews:
        name, path, (offset, size) = self.rows[position]
        f.seek(offset)
        msg = render_pb2.DescribedModel.FromString(f.read(size))
        if msg.name != name:
            raise ValueError(f"{path}: message {msg.name!r} where {name!r} was expected")
        views = model_from_proto(msg, self.views)
        self.seconds[position] = ModelViews([], views.draw_s, views.describe_s)
        return views

    def described(self) -> list[ModelViews]:
        """Each model's seconds (no inputs), by position: all of them once each was read."""
        return [self.seconds[p] for p in range(len(self.rows))]


class ModelSpill:
    """A file the single build's described models are written to as they come (in any order), so
    that they need not all wait in memory for the fit; records() reads them back by position."""

    def __init__(self, path: Path, names: Sequence[str], views: int):
        self.path, self.names, self.views = Path(path), list(names), views
        self._spans: dict[int, tuple[int, int]] = {}
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed by records() or close()
        self._at = 0
        self._lock = threading.Lock()  # a render pool's answers may come on several threads

    def add(self, position: int, views: ModelViews) -> None:
        """A BuildPlan.describe sink."""
        record = framed(self.names[position], views)
        with self._lock:
            self._file.write(record)
            self._spans[position] = (self._at + _LENGTH.size, len(record) - _LENGTH.size)
            self._at += len(record)

    def records(self) -> ModelRecords:
        self.close()
        if sorted(self._spans) != list(range(len(self.names))):
            raise ValueError(f"{self.path}: {len(self._spans)} of {len(self.names)} models described")
        return ModelRecords([(self.names[p], self.path, self._spans[p]) for p in range(len(self.names))], self.views)

    def close(self) -> None:
        self._file.close()
