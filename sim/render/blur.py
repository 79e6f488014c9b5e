"""Motion blur: a centred line (box) kernel along a streak vector (dx, dy) in px.

The box of length L is built by doubling: m = ceil(log2 L) steps, each averaging the image with
a copy shifted by the next power-of-two fraction of L, give 2^m impulses at spacing L / 2^m
<= 1 px (a sampled line). The first step carries the offset that centres the comb, so the
kernel is symmetric about the pixel and the geometry does not move. Cost: m + 1
``cv2.warpAffine`` + m ``cv2.addWeighted`` (~0.25 ms per step at 640x480), whatever the
direction.
"""

from __future__ import annotations

import math

import cv2
import numpy as np


def _shifted(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    """img sampled at (x - dx, y - dy): content moves by (+dx, +dy); border replicated."""
    h, w = img.shape[:2]
    M = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]], dtype=np.float64)
    if float(dx).is_integer() and float(dy).is_integer():
        return cv2.warpAffine(img, M, (w, h), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    return cv2.warpAffine(img, M, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def line_blur(img: np.ndarray, dx: float, dy: float, max_spacing_px: float = 1.0) -> np.ndarray:
    """Average of img over the segment from -(dx, dy)/2 to +(dx, dy)/2 (px). uint8 or float
    images of 1..4 channels; returns a new image (img itself when the streak is below 1e-6)."""
    length = math.hypot(dx, dy)
    if not math.isfinite(length) or length < 1e-6:
        return img
    steps = max(1, int(math.ceil(math.log2(max(length / max_spacing_px, 1.0)))))
    ux, uy = dx / length, dy / length
    # comb positions k L / 2^m, k = 0 .. 2^m - 1, moved back by their mean to be centred
    centre = length / 2.0 - length / 2.0 ** (steps + 1)
    half = length / 2.0
    a = _shifted(img, -centre * ux, -centre * uy)
    b = _shifted(img, (half - centre) * ux, (half - centre) * uy)
    cur = cv2.addWeighted(a, 0.5, b, 0.5, 0.0)
    shift = half
    for _ in range(steps - 1):
        shift /= 2.0
        cur = cv2.addWeighted(cur, 0.5, _shifted(cur, shift * ux, shift * uy), 0.5, 0.0)
    return cur
