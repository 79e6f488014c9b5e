"""The per-step scalar helpers give numpy's values exactly (the closed loop's results must not move)."""

import math

import numpy as np
import pytest

from common.mathutil import clamp, clip, cross3, norm


def _random_vectors(n: int, dim: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    # magnitudes from 1e-8 to 1e8: rounding differences would show
    return rng.normal(size=(n, dim)) * 10.0 ** rng.uniform(-8, 8, size=(n, 1))


@pytest.mark.parametrize("dim", [3, 4])
def test_norm_is_numpys_bit_for_bit(dim):
    for v in _random_vectors(500, dim, dim):
        assert norm(v) == np.linalg.norm(v)
    assert norm(np.zeros(dim)) == 0.0
    assert math.isnan(norm(np.array([1.0, math.nan, 0.0])))


def test_cross3_is_numpys_bit_for_bit():
    vs = _random_vectors(1000, 3, 7)
    for a, b in zip(vs[::2], vs[1::2]):
        assert np.array_equal(cross3(a, b), np.cross(a, b))
    assert np.array_equal(cross3([1.0, 0.0, 0.0], [0.0, 1.0, 0.0]), [0.0, 0.0, 1.0])


def test_clip_is_numpys_including_nan():
    v = np.array([-3.0, -1.0, 0.5, 2.0, math.nan, math.inf, -math.inf])
    assert np.array_equal(clip(v, -1.5, 1.5), np.clip(v, -1.5, 1.5), equal_nan=True)
    lo, hi = np.array([0.0, 1.0, 2.0]), np.array([1.0, 2.0, 3.0])
    assert np.array_equal(clip(np.array([5.0, -5.0, 2.5]), lo, hi), [1.0, 1.0, 2.5])


def test_clamp_keeps_nan_and_limits():
    assert clamp(5.0, 0.0, 1.0) == 1.0 and clamp(-5.0, 0.0, 1.0) == 0.0 and clamp(0.25, 0.0, 1.0) == 0.25
    assert math.isnan(clamp(math.nan, 0.0, 1.0))
    assert clamp(7, 0, 3) == 3 and isinstance(clamp(7, 0, 3), int)
