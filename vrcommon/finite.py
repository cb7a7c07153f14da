"""Finiteness of the small arrays a step exchanges, checked at every step."""
import math

import numpy as np


def all_finite(values):
    """Whether the float array ``values`` (a few dozen at most) is finite: a
    NaN or inf makes the sum of its list non-finite, and a finite sum that
    overflows is sorted out by the element test (at this size the list's
    sum is a few times cheaper than a numpy reduction)."""
    return math.isfinite(sum(values.tolist())) or bool(np.isfinite(values).all())
