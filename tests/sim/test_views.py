"""The kernels' borrowed row views are the rows numba's own indexing gives."""

import numba
import numpy as np
import pytest

from nidm_ros.sim.views import borrowed_row


@numba.njit(cache=False)
def _row_copy(array, index):
    return borrowed_row(array, index).copy()  # a copy owns its memory: safe to hand back to Python


@numba.njit(cache=False)
def _row_shape_and_strides(array, index):
    row = borrowed_row(array, index)
    return row.shape, row.strides


@numba.njit(cache=False)
def _write_through(array, index, value):
    row = borrowed_row(array, index)
    for j in range(row.shape[0]):
        row[j] = value


ARRAYS = {
    'C, 2-D': np.arange(24.0).reshape(4, 6),
    'C, 3-D': np.arange(60, dtype=np.int64).reshape(3, 4, 5),
    'Fortran': np.asfortranarray(np.arange(24.0).reshape(4, 6)),
    'strided': np.arange(30.0).reshape(3, 5, 2)[:, 1:4],
    'bool': np.arange(12).reshape(3, 4) % 3 == 0,
}


@pytest.mark.parametrize('name', ARRAYS)
def test_a_borrowed_row_is_the_row(name):
    array = ARRAYS[name]
    for index in range(array.shape[0]):
        np.testing.assert_array_equal(_row_copy(array, index), array[index])
        assert _row_shape_and_strides(array, index) == (array[index].shape, array[index].strides)


def test_a_borrowed_row_of_a_read_only_array_reads():
    array = np.arange(12.0).reshape(3, 4)
    array.flags.writeable = False
    np.testing.assert_array_equal(_row_copy(array, 2), array[2])


def test_writes_to_a_borrowed_row_land_in_the_array_and_nowhere_else():
    array = np.zeros((3, 4))
    _write_through(array, 1, 7.0)
    np.testing.assert_array_equal(array, [[0.0] * 4, [7.0] * 4, [0.0] * 4])
