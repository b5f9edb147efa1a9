"""The CTMDP layer's documented bounds, checked before the work (docs/ctmdp.md "Limits")."""

from __future__ import annotations

import math
from pathlib import Path

from tlswarm.core.errors import TlswarmError

# States of a model: a model allocates a few arrays of this length (and a label mask each).
MAX_STATES = 10_000_000
# Rate entries R(s, a, s'): MODEL.json holds each as a parsed JSON object (~0.5 kB of Python
# objects), so 2 million are ~1 GB while reading.
MAX_TRANSITIONS = 2_000_000
# Bytes of a model file per allowed transition: the file is read whole before it is counted
# (MODEL.json spends ~55 bytes per entry written compactly, ~120 indented).
BYTES_PER_TRANSITION = 128
# Uniformisation steps of U<=t: q * t, q the largest exit rate of a state still undecided.
# Each step costs ~5 us (a CTMC of 16 states) to ~0.5 ms (a CTMDP of 1,607 states, 2,923
# choices) on the 2-core box; the literature models need at most 4e4 (embedded-2).
MAX_UNIF_STEPS = 1_000_000
# Rates: far enough from overflow that exit rates (sums) and their ratios stay finite, far
# enough from the subnormals that R / E keeps its digits. Not a keyword: rescale the time unit.
MIN_RATE = 1e-100
MAX_RATE = 1e100
# Below this the rounding of double precision sums (~1e-16 per product, thousands of
# products) is larger than the error to be proven.
MIN_EPSILON = 1e-12


class LimitError(TlswarmError):
    """A documented bound of the CTMDP layer is exceeded (exit 2: the input asks too much).

    ``what`` names the quantity and its value, ``where`` the file or formula, ``expected``
    the bound and the keyword (and command-line flag) that raises it."""


def _raise_hint(keyword: str, flag: str) -> str:
    return f"raise it with {keyword}= (tlswarm csl {flag})"


def check_file(path: Path, max_transitions: int) -> None:
    """A model file's size against the transition limit, before it is read."""
    try:
        size = path.stat().st_size
    except OSError:
        return  # the reader reports the unreadable file with its own message
    cap = max_transitions * BYTES_PER_TRANSITION
    if size > cap:
        raise LimitError(
            f"the model file has {size:,} bytes, more than {BYTES_PER_TRANSITION} bytes for each "
            f"of the {max_transitions:,} transitions allowed",
            where=str(path),
            expected=f"at most {cap:,} bytes; "
            + _raise_hint("max_transitions", "--max-transitions"),
        )


def check_size(
    n_states: int, n_transitions: int, *, where: str, max_states: int, max_transitions: int
) -> None:
    """States and transitions against their limits, before anything of that size exists."""
    if n_states > max_states:
        raise LimitError(
            f"'states' = {n_states:,} is more than the limit of {max_states:,} states",
            where=where,
            expected=f"at most {max_states:,}; {_raise_hint('max_states', '--max-states')}",
        )
    if n_transitions > max_transitions:
        raise LimitError(
            f"{n_transitions:,} transitions are more than the limit of {max_transitions:,}",
            where=where,
            expected=f"at most {max_transitions:,}; "
            + _raise_hint("max_transitions", "--max-transitions"),
        )


def rate_problem(rate: float) -> str | None:
    """Why a rate (already a positive finite number) is out of range, or None."""
    if MIN_RATE <= rate <= MAX_RATE:
        return None
    return (
        f"is outside [{MIN_RATE:g}, {MAX_RATE:g}], where exit rates and their ratios stay "
        "finite and exact enough (rescale the model's time unit)"
    )


def check_steps(q: float, t: float, *, where: str, detail: str, max_steps: float) -> None:
    """U<=t's uniformisation steps q * t against the limit, before any step is taken."""
    steps = q * t
    if not (steps <= max_steps):  # also catches inf
        raise LimitError(
            f"U<={t:g} needs E*t = {steps:.3g} uniformisation steps ({detail}), more than "
            f"the limit of {max_steps:g}",
            where=where,
            expected="a smaller time bound or rates (a coarser time unit), or "
            + _raise_hint("max_steps", "--max-steps"),
        )


def check_epsilon(epsilon: object) -> float:
    """Epsilon in [MIN_EPSILON, 1): a value double precision can prove."""
    if isinstance(epsilon, bool) or not isinstance(epsilon, int | float):
        raise LimitError(
            f"epsilon must be a number, got {epsilon!r}", expected="a number in (0, 1)"
        )
    e = float(epsilon)
    if not (math.isfinite(e) and 0 < e < 1):
        raise LimitError(f"epsilon must be a number in (0, 1), got {epsilon!r}")
    if e < MIN_EPSILON:
        raise LimitError(
            f"epsilon {e:g} is below {MIN_EPSILON:g}: the rounding of double precision sums "
            "is larger than that, so no bound that small can be proven",
            expected=f"epsilon >= {MIN_EPSILON:g}",
        )
    return e
