"""Arrays mapped and faulted in at once (flowseq._memory.prefaulted)."""

from __future__ import annotations

import mmap

import numpy as np
import pytest

from flowseq._memory import PREFAULT_MIN_BYTES, prefaulted


def _mapping(a: np.ndarray):
    base = a
    while isinstance(base, np.ndarray) and base.base is not None:
        base = base.base
    return base.obj if isinstance(base, memoryview) else base


@pytest.mark.skipif(not hasattr(mmap, "MAP_POPULATE"), reason="MAP_POPULATE is Linux's")
def test_a_large_array_is_its_own_writable_mapping(rng):
    shape = (3, 3, PREFAULT_MIN_BYTES // 72 + 1)  # just over the threshold
    a = prefaulted(shape)
    assert a.shape == shape and a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable
    assert isinstance(_mapping(a), mmap.mmap)
    values = rng.standard_normal(shape)
    a[...] = values
    np.testing.assert_array_equal(a, values)
    view = a[0:3, 2].T  # views keep the mapping alive after the array is gone
    del a
    np.testing.assert_array_equal(view, values[0:3, 2].T)


def test_small_arrays_and_other_dtypes():
    small = prefaulted((3, 4), np.int8)
    assert small.shape == (3, 4) and small.dtype == np.int8 and small.flags.writeable
    assert not isinstance(_mapping(small), mmap.mmap)  # from the allocator's pools
    big = prefaulted((PREFAULT_MIN_BYTES // 4 + 1,), np.float32)
    big[:] = 1.5
    assert big.dtype == np.float32 and bool(np.all(big == 1.5))


def test_a_plain_int_shape_as_for_np_empty():
    assert prefaulted(5).shape == (5,)
    assert prefaulted((2, 3), np.int32).shape == (2, 3)
    assert prefaulted(0).shape == (0,)
