"""How the kernels are compiled (ctr_fmu/_kernels/_jit.py): without numba's reference counting,
except the few that allocate and say so."""

import numpy as np
import pytest
from numba.core.errors import TypingError

from ctr_fmu._kernels import _jit, elastic_tangent, kinematics, residual, se3, tangent, warm

pytestmark = pytest.mark.skipif(not _jit.JIT or not _jit.REFCOUNT_OPTION,
                                reason="the plain-Python path, or a numba without the switch")


def test_the_solver_kernels_compile_without_reference_counting():
    for kernel in (tangent.residual_jacobian, residual.evaluate, elastic_tangent.elastic_jacobian,
                   kinematics.forward_kinematics, tangent._section_wrench_tangents):
        assert kernel.targetoptions.get("_nrt") is False, kernel.py_func.__name__
    for kernel in (warm.broyden_square, warm.track_readings, se3.Ad, residual.jacobian_columns):
        assert kernel.targetoptions.get("_nrt", True) is True, kernel.py_func.__name__


def test_a_kernel_that_allocates_without_saying_so_does_not_compile():
    def scaled_copy(x):
        out = np.zeros(x.shape[0])
        for i in range(x.shape[0]):
            out[i] = 2.0 * x[i]
        return out

    with pytest.raises(TypingError):
        _jit.njit(scaled_copy, cache=False)(np.ones(3))
    assert np.array_equal(_jit.njit(scaled_copy, allocates=True, cache=False)(np.ones(3)), [2.0, 2.0, 2.0])


def test_a_kernel_without_reference_counting_still_writes_through_its_views():
    def fill_rows(a):
        for r in range(a.shape[0]):
            row = a[r]
            for j in range(row.shape[0]):
                row[j] = r + 0.5 * j

    a = np.zeros((3, 4))
    _jit.njit(fill_rows, cache=False)(a)
    assert np.array_equal(a, np.arange(3)[:, None] + 0.5 * np.arange(4)[None, :])



def test_no_kernel_without_reference_counting_calls_one_that_allocates():
    """Such a call compiles once the allocating kernel has been compiled on its own, and the array
    it returns would never be freed: the kernels must not contain one."""
    calls = []
    for module, kernel in _jit.kernel_dispatchers():
        if kernel.targetoptions.get("_nrt") is False:
            for name in kernel.py_func.__code__.co_names:
                callee = vars(module).get(name)
                if hasattr(callee, "targetoptions") and callee.targetoptions.get("_nrt", True) is True:
                    calls.append(f"{module.__name__}.{kernel.py_func.__name__} -> {name}")
    assert calls == []
    assert sum(1 for _, k in _jit.kernel_dispatchers() if k.targetoptions.get("_nrt", True) is True) == 12
