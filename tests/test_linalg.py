"""pdsc.util.linalg.lstsq: bit for bit np.linalg.lstsq on each matrix of a stack."""

import numpy as np
import pytest

from pdsc.util.linalg import lstsq


@pytest.mark.parametrize("shape", [(3, 3), (2, 3), (3, 2), (6, 7), (1, 4)])
def test_each_solution_is_numpys(shape):
    rng = np.random.default_rng(7)
    A = rng.normal(size=(200, *shape))
    A[::7, :, -1] = A[::7, :, 0]  # rank-deficient ones too
    A[::11] *= 1e-9  # and badly scaled ones
    B = rng.normal(size=(200, shape[0]))
    x = lstsq(A, B)
    expected = np.array([np.linalg.lstsq(a, b, rcond=None)[0] for a, b in zip(A, B)])
    assert x.shape == expected.shape
    assert np.array_equal(x, expected)


def test_a_failed_solve_raises_as_numpys():
    A = np.full((2, 3, 3), np.nan)
    with pytest.raises(np.linalg.LinAlgError):
        np.linalg.lstsq(A[0], np.ones(3), rcond=None)
    with pytest.raises(np.linalg.LinAlgError):
        lstsq(A, np.ones((2, 3)))


def test_shapes_are_checked():
    with pytest.raises(ValueError, match="stack"):
        lstsq(np.ones((3, 3)), np.ones(3))
