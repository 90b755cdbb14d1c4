"""The kernels' work buffers start on a cache line (ctr_fmu/_kernels/buffers.py)."""

import numpy as np
import pytest

from ctr_fmu._kernels.buffers import CACHE_LINE, aligned_zeros
from ctr_fmu._kernels.residual import StaticModel
from ctr_fmu.model.description import load_robot
from ctr_fmu.model.shipped import shipped_models


@pytest.mark.parametrize("dtype", [np.float64, np.complex128, np.int64])
@pytest.mark.parametrize("shape", [1, 7, (3, 5), (2, 3, 11), (40, 40)])
def test_aligned_zeros_is_a_zeroed_c_array_on_a_cache_line(shape, dtype):
    keep = [np.zeros(k) for k in (1, 3, 5)]  # other allocations move the heap between calls
    for _ in range(8):
        a = aligned_zeros(shape, dtype)
        assert a.shape == np.zeros(shape).shape
        assert a.dtype == np.dtype(dtype)
        assert a.flags.c_contiguous and a.flags.writeable
        assert a.ctypes.data % CACHE_LINE == 0
        assert not a.any()
        keep.append(a)


def test_views_keep_their_buffer_alive():
    a = aligned_zeros((4, 4))
    a[:] = 3.0
    b = a[1:3]
    del a
    assert np.all(b == 3.0)


def test_every_buffer_of_a_static_model_is_on_a_cache_line():
    robot = load_robot(shipped_models() / "table1.toml").with_discretisation(basis_order=3)
    model = StaticModel(robot, "spatial", "energy", None)
    buffers = [model._R, model._J, model._frames, model._traj, model._ws, model._jac, *model._jac_ws]
    assert [b.ctypes.data % CACHE_LINE for b in buffers] == [0] * len(buffers)
