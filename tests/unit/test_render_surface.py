"""services.render.surface: the products it splits for OpenBLAS give the whole product."""

from __future__ import annotations

import numpy as np
import pytest

from services.render.surface import matmul_one_core


@pytest.mark.parametrize("shape_a,shape_b", [((70_000, 7), (7, 6)), ((3, 3), (3, 100_000)), ((5, 4), (4, 3))])
def test_a_split_product_is_the_product(shape_a, shape_b):
    rng = np.random.default_rng(0)
    a = rng.standard_normal(shape_a).astype(np.float32)
    b = rng.standard_normal(shape_b).astype(np.float32)
    out = matmul_one_core(a, b)
    assert out.shape == (shape_a[0], shape_b[1]) and out.dtype == np.float32
    assert np.allclose(out, a @ b, rtol=1e-5, atol=1e-5)
