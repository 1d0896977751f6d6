"""One model's share of the index build: its database views drawn, then described.

The same code runs in the build's local worker processes (services.retrieval.build) and in the
render service's DescribeModels (services.render.server), so that a build spread over render
services writes the index a local one does. A view's descriptor input (an array, or a tuple of
arrays for a descriptor with parts) crosses the wire, and a shard file, as a ViewInput message.
"""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from cloudsketch.v1 import render_pb2
from services.core import thumbnails
from services.core.camera import Camera
from services.core.limits import InvalidInput

from .descriptor import Descriptor, LocalFeatureDescriptor, make_descriptor

# The database drawings' camera image size; also the renders each view's thumbnail is framed from
DRAWING_SIZE = {"width": thumbnails.RENDER_SIDE, "height": thumbnails.RENDER_SIDE}
# What an Array message may hold: the descriptors' inputs, nothing that needs pickling.
WIRE_DTYPES = frozenset({"uint8", "int32", "int64", "float32", "float64"})


@dataclass(frozen=True)
class DescriptorSpec:
    """An unfitted descriptor by plugin name and constructor arguments (what the workers and the
    render services build their own copy from; name "" means the line drawings themselves)."""

    name: str
    params: dict

    @classmethod
    def from_json(cls, name: str, params_json: str) -> DescriptorSpec:
        try:
            params = json.loads(params_json) if params_json.strip() else {}
        except json.JSONDecodeError as exc:
            raise InvalidInput("descriptor_params_json", f"not JSON: {exc}") from None
        if not isinstance(params, dict):
            raise InvalidInput("descriptor_params_json", f"must be a JSON object, got {type(params).__name__}")
        return cls(name, params)

    @property
    def params_json(self) -> str:
        return json.dumps(self.params, sort_keys=True)

    def make(self) -> Descriptor | None:
        return make_descriptor(self.name, **self.params) if self.name else None


@dataclass
class ModelViews:
    """One model's descriptor inputs and thumbnails (PNG bytes, thumbnails.SIDE), one of each per
    view, and the seconds each stage took (drawing includes the thumbnails)."""

    inputs: list
    draw_s: float = 0.0
    describe_s: float = 0.0
    thumbnails: list[bytes] = field(default_factory=list)


def descriptor_input(descriptor: Descriptor | None, drawing: np.ndarray):
    """What the fit needs of one database drawing: its compact local features, or the drawing."""
    if isinstance(descriptor, LocalFeatureDescriptor):
        return descriptor.compact(descriptor.local_features(drawing))
    return drawing


def render_views(renderer, mesh, directions: np.ndarray) -> list:
    """The renders (GL) of a normalised mesh from every database view direction."""
    return [renderer.render(mesh, Camera.from_direction(d, **DRAWING_SIZE)) for d in directions]


def describe_renders(renders: Sequence, line_mode: str, descriptor: Descriptor | None, draw_s: float) -> ModelViews:
    """Line drawings of the renders and the views' thumbnails (the rest of drawing, on the CPU), then
    their descriptor inputs."""
    from services.render.line_drawing import line_drawing

    start = time.perf_counter()
    drawings = [line_drawing(r, line_mode) for r in renders]
    thumbs = [thumbnails.png(r.color, d) for r, d in zip(renders, drawings, strict=True)]
    drawn = time.perf_counter()
    inputs = [descriptor_input(descriptor, d) for d in drawings]
    return ModelViews(inputs, draw_s + drawn - start, time.perf_counter() - drawn, thumbs)


# --- the wire form -------------------------------------------------------------------------------
def array_to_proto(array: np.ndarray) -> render_pb2.Array:
    array = np.ascontiguousarray(array)
    if array.dtype.name not in WIRE_DTYPES:
        raise TypeError(f"descriptor input of dtype {array.dtype} cannot be sent (one of {sorted(WIRE_DTYPES)})")
    return render_pb2.Array(
        dtype=array.dtype.name, shape=array.shape, data=array.astype(array.dtype.newbyteorder("<")).tobytes()
    )


def array_from_proto(msg: render_pb2.Array, field: str = "array") -> np.ndarray:
    if msg.dtype not in WIRE_DTYPES:
        raise InvalidInput(field, f"dtype {msg.dtype!r} is not one of {sorted(WIRE_DTYPES)}")
    dtype = np.dtype(msg.dtype).newbyteorder("<")
    shape = tuple(msg.shape)
    if int(np.prod(shape, dtype=np.int64)) * dtype.itemsize != len(msg.data):
        raise InvalidInput(field, f"{len(msg.data)} bytes do not hold a {msg.dtype} array of shape {shape}")
    return np.frombuffer(msg.data, dtype=dtype).reshape(shape).astype(dtype.newbyteorder("="))


def input_to_proto(value) -> render_pb2.ViewInput:
    if isinstance(value, tuple):
        return render_pb2.ViewInput(parts=[array_to_proto(np.asarray(v)) for v in value], is_tuple=True)
    return render_pb2.ViewInput(parts=[array_to_proto(np.asarray(value))])


def input_from_proto(msg: render_pb2.ViewInput, field: str = "view"):
    parts = [array_from_proto(a, f"{field}.parts[{i}]") for i, a in enumerate(msg.parts)]
    if msg.is_tuple:
        return tuple(parts)
    if len(parts) != 1:
        raise InvalidInput(field, f"a single input holds 1 array, got {len(parts)}")
    return parts[0]


def model_to_proto(name: str, views: ModelViews) -> render_pb2.DescribedModel:
    return render_pb2.DescribedModel(
        name=name,
        views=[input_to_proto(v) for v in views.inputs],
        draw_seconds=views.draw_s,
        describe_seconds=views.describe_s,
        thumbnails=views.thumbnails,
    )


def model_from_proto(msg: render_pb2.DescribedModel, views: int) -> ModelViews:
    """The model's inputs; `views`: how many it must have (one per direction of the view set)."""
    if len(msg.views) != views:
        raise InvalidInput(msg.name or "model", f"{len(msg.views)} views, expected {views}")
    inputs = [input_from_proto(v, f"{msg.name}.views[{i}]") for i, v in enumerate(msg.views)]
    if len(msg.thumbnails) not in (0, views):  # none: a render service of a version without them
        raise InvalidInput(msg.name or "model", f"{len(msg.thumbnails)} thumbnails, expected {views}")
    return ModelViews(inputs, msg.draw_seconds, msg.describe_seconds, list(msg.thumbnails))
