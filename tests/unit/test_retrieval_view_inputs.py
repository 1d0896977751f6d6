"""The wire form of the index build's per-model work (Render.DescribeModels, shard files): what goes
in comes out, and what a peer could send wrong is refused naming the field."""

from __future__ import annotations

import numpy as np
import pytest

from cloudsketch.v1 import render_pb2
from services.core.limits import InvalidInput
from services.retrieval.shards import parse_shard
from services.retrieval.view_inputs import (
    DescriptorSpec,
    ModelViews,
    array_from_proto,
    array_to_proto,
    input_from_proto,
    input_to_proto,
    model_from_proto,
    model_to_proto,
)


@pytest.mark.parametrize("dtype", ["uint8", "int32", "int64", "float32", "float64"])
def test_arrays_come_back_as_they_went(dtype):
    a = (np.arange(24).reshape(2, 3, 4) * 7 - 30).astype(dtype)
    back = array_from_proto(render_pb2.Array.FromString(array_to_proto(a).SerializeToString()))
    assert back.dtype == a.dtype and np.array_equal(back, a)


def test_a_descriptor_s_tuple_of_parts_and_a_single_array_keep_their_form():
    parts = (np.ones((5, 64), np.uint8), np.zeros((2, 4096), np.uint8))
    back = input_from_proto(input_to_proto(parts))
    assert isinstance(back, tuple) and all(np.array_equal(x, y) for x, y in zip(back, parts, strict=True))
    single = np.full((256, 256), 255, np.uint8)
    assert np.array_equal(input_from_proto(input_to_proto(single)), single)
    views = ModelViews([parts, parts], draw_s=1.5, describe_s=0.5)
    model = model_from_proto(
        render_pb2.DescribedModel.FromString(model_to_proto("Chair/1", views).SerializeToString()), 2
    )
    assert len(model.inputs) == 2 and model.draw_s == 1.5 and model.describe_s == 0.5


def test_what_a_peer_sends_wrong_is_refused_naming_it():
    with pytest.raises(InvalidInput, match="m.views.0..parts.0.: dtype 'object'"):
        model_from_proto(
            render_pb2.DescribedModel(name="m", views=[render_pb2.ViewInput(parts=[render_pb2.Array(dtype="object")])]),
            1,
        )
    with pytest.raises(InvalidInput, match="7 bytes do not hold a float32 array of shape .2, 2."):
        array_from_proto(render_pb2.Array(dtype="float32", shape=[2, 2], data=b"x" * 7))
    with pytest.raises(InvalidInput, match="a single input holds 1 array, got 2"):
        input_from_proto(render_pb2.ViewInput(parts=[array_to_proto(np.zeros(1))] * 2))
    with pytest.raises(InvalidInput, match="Chair/1: 1 views, expected 142"):
        model_from_proto(model_to_proto("Chair/1", ModelViews([np.zeros(1)])), 142)
    with pytest.raises(TypeError, match="dtype complex64 cannot be sent"):
        array_to_proto(np.zeros(2, np.complex64))


def test_descriptor_params_must_be_a_json_object():
    assert DescriptorSpec.from_json("galif-bof", "").params == {}
    assert DescriptorSpec.from_json("galif-bof", '{"vocab_size": 8}').params_json == '{"vocab_size": 8}'
    with pytest.raises(InvalidInput, match="descriptor_params_json: not JSON"):
        DescriptorSpec.from_json("galif-bof", "{vocab")
    with pytest.raises(InvalidInput, match="must be a JSON object, got list"):
        DescriptorSpec.from_json("galif-bof", "[1]")


@pytest.mark.parametrize("text", ["3", "1/0", "2/2", "-1/4", "a/b", "1/2/3"])
def test_a_shard_is_i_of_n_with_i_below_n(text):
    with pytest.raises(ValueError, match=f"shard '{text}'"):
        parse_shard(text)
    assert parse_shard("0/1") == (0, 1) and parse_shard("7/8") == (7, 8)
