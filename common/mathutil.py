"""Small helpers used in per-step loops: numpy's values without its per-call overhead (its ufuncs and
functions cost microseconds on scalars and 3- or 4-vectors)."""

import math

import numpy as np


def clamp(x: float, lo: float, hi: float) -> float:
    """x limited to [lo, hi] (lo <= hi)."""
    return lo if x < lo else hi if x > hi else x


def norm(v) -> float:
    """Euclidean norm of a 1-D float array: ``np.linalg.norm``'s value (the same sqrt(v . v)),
    without its dispatch."""
    return math.sqrt(v.dot(v))


def cross3(a, b) -> np.ndarray:
    """a x b of two 3-vectors (3,): ``np.cross``'s value (the same products and differences)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def clip(v: np.ndarray, lo, hi) -> np.ndarray:
    """``np.clip(v, lo, hi)`` (the same minimum of the maximum) without its argument handling."""
    return np.minimum(np.maximum(v, lo), hi)
