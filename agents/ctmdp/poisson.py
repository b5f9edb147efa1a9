"""Poisson weights by the product recurrence, in plain floats (shared by both CSL paths)."""

from __future__ import annotations

import math

#: Below this rate the recurrence from e^-lam is exact enough and cheapest; above it the
#: callers use the log-ratio form (e^-lam underflows past ~745).
POISSON_DIRECT = 400.0


def poisson_direct(lam: float, delta: float) -> tuple[list[float], float]:
    """Poisson(lam) probabilities of 0..R and the tail P(N > R) <= delta, for
    0 < lam < :data:`POISSON_DIRECT`: w_n = w_{n-1} lam / n from e^-lam until the terms are
    below 1e-40 past the mode, the tail summed from the far terms (no cancellation)."""
    terms = [math.exp(-lam)]
    n = 0
    while n <= lam or terms[-1] >= 1e-40:
        n += 1
        terms.append(terms[-1] * lam / n)
    tails = [0.0] * (len(terms) + 1)  # tails[k] = P(N >= k)
    acc = 0.0
    for k in range(len(terms) - 1, -1, -1):
        acc += terms[k]
        tails[k] = acc
    r = 1
    while r + 2 < len(terms) and tails[r + 1] > delta:
        r += 1
    return terms[: r + 1], tails[r + 1]
