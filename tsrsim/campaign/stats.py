"""Statistics of a campaign's table."""
from __future__ import annotations

import math

import numpy as np

Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a proportion ``k / n`` (95 % by default); (0, 1) for n = 0.

    ``(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)``, p = k/n (Wilson 1927)."""
    if n <= 0:
        return 0.0, 1.0
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


PERCENTILES = (5, 25, 50, 75, 95)


def describe(values) -> dict:
    """n, mean, std, min, the :data:`PERCENTILES` and max of the finite values."""
    x = np.asarray([v for v in values if v is not None], dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"n": 0}
    out = {"n": int(x.size), "mean": float(x.mean()), "std": float(x.std(ddof=1)) if x.size > 1 else 0.0,
           "min": float(x.min())}
    out.update({f"p{q}": float(v) for q, v in zip(PERCENTILES, np.percentile(x, PERCENTILES))})
    out["max"] = float(x.max())
    return out


def newcombe(k1: int, n1: int, k2: int, n2: int, z: float = Z95) -> tuple[float, float]:
    """An interval of the difference ``p1 - p2`` of two independent proportions from their
    Wilson intervals (Newcombe 1998, method 10, the hybrid score interval):
    ``d - sqrt((p1 - l1)^2 + (u2 - p2)^2)`` to ``d + sqrt((u1 - p1)^2 + (p2 - l2)^2)``."""
    if n1 <= 0 or n2 <= 0:
        return -1.0, 1.0
    p1, p2 = k1 / n1, k2 / n2
    l1, u1 = wilson(k1, n1, z)
    l2, u2 = wilson(k2, n2, z)
    d = p1 - p2
    return d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2), d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2)


def prob_greater(k1: int, n1: int, k2: int, n2: int) -> float:
    """P(p1 > p2) for independent success probabilities with uniform priors, after k1 of n1
    and k2 of n2 successes: p_i ~ Beta(k_i + 1, n_i - k_i + 1). Exact, for integer parameters
    (a sum of beta functions: P(X > Y) = sum_{i<a1} B(a2 + i, b1 + b2) / ((b1 + i) B(1 + i, b1)
    B(a2, b2)) for X ~ Beta(a1, b1), Y ~ Beta(a2, b2))."""
    from scipy.special import betaln

    a1, b1, a2, b2 = k1 + 1, n1 - k1 + 1, k2 + 1, n2 - k2 + 1
    # P(Y > X) by the sum with the roles swapped, then P(X > Y) = 1 - P(Y > X) (continuous).
    total = 0.0
    for i in range(a2):
        total += math.exp(betaln(a1 + i, b1 + b2) - math.log(b2 + i) - betaln(1 + i, b2) - betaln(a1, b1))
    return min(1.0, max(0.0, 1.0 - total))
