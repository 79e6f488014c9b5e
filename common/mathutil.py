"""Small scalar helpers used in per-step loops (numpy's ufuncs cost microseconds on scalars)."""


def clamp(x: float, lo: float, hi: float) -> float:
    """x limited to [lo, hi] (lo <= hi)."""
    return lo if x < lo else hi if x > hi else x
