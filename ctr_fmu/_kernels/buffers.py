"""Zeroed work buffers whose data start on a cache-line boundary, for the compiled kernels.

NumPy's allocator promises 16-byte alignment only, so a buffer's first element falls at 0, 16, 32
or 48 bytes into a 64-byte cache line, by chance. The kernels' vector loops run over the rows of
their buffers, and on a machine whose vector registers hold 64 bytes (AVX-512) every vector load
or store of a misaligned row touches two cache lines. The analytic Jacobian, whose loops are
vector loops over a step's padded local columns, ran 6 % slower with every buffer at 16 bytes
past a line than with every buffer on one, and a workspace's mix of alignments moved its speed
from one process to the next (docs/benchmarks.md, session 18). :func:`aligned_zeros` places a
buffer's first element on a line; rows whose length is a multiple of 8 doubles then all start on
one.
"""

import numpy as np

__all__ = ["CACHE_LINE", "aligned_zeros"]

CACHE_LINE = 64  # bytes


def aligned_zeros(shape, dtype=float) -> np.ndarray:
    """A C-contiguous array of zeros of ``shape`` and ``dtype`` whose first element is at an address
    that is a multiple of :data:`CACHE_LINE`: a view into a slightly larger buffer, which it keeps
    alive."""
    dtype = np.dtype(dtype)
    count = int(np.prod(shape, dtype=np.int64))
    spare = CACHE_LINE // dtype.itemsize
    raw = np.zeros(count + spare, dtype=dtype)
    skip = (-raw.ctypes.data % CACHE_LINE) // dtype.itemsize
    return raw[skip:skip + count].reshape(shape)
