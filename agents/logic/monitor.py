"""LTL3 monitor over a DFA of good prefixes: verdicts, distances to good/bad, future aspect."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from tlswarm.agents.logic.dfa import DFA, AutomatonError

__all__ = ["BAD", "GOOD", "INCONCLUSIVE", "Monitor", "Step", "Verdict"]

Verdict = Literal["good", "bad", "inconclusive"]
GOOD: Verdict = "good"
BAD: Verdict = "bad"
INCONCLUSIVE: Verdict = "inconclusive"

Letter = int | Iterable[str]


@dataclass(frozen=True)
class Step:
    """The monitor after a prefix of ``step`` letters (``step`` = 0 is the empty prefix)."""

    step: int
    state: int
    verdict: Verdict
    to_good: int | None
    to_bad: int | None

    def as_json(self) -> dict[str, object]:
        """The public JSON record of ``tlswarm monitor --json`` (no DFA state number)."""
        return {
            "step": self.step,
            "verdict": self.verdict,
            "to_good": self.to_good,
            "to_bad": self.to_bad,
        }


def _predecessors(delta: npt.NDArray[np.integer[Any]]) -> list[list[int]]:
    """Predecessors of every state over the distinct edges of ``delta``."""
    n = delta.shape[0]
    # One int64 code per edge (src * n + dst): a 1-D unique is much faster than rows.
    # `return_counts=True` keeps numpy 2.4's plain `unique` from importing numpy.ma (~12 ms
    # in every robot process and replay); the sorted unique values are the same.
    codes = np.unique(
        np.arange(n, dtype=np.int64)[:, None] * n + delta.astype(np.int64), return_counts=True
    )[0]
    preds: list[list[int]] = [[] for _ in range(n)]
    for q, r in zip((codes // n).tolist(), (codes % n).tolist(), strict=True):
        preds[r].append(q)
    return preds


def _distances(preds: list[list[int]], targets: Iterable[int]) -> list[int | None]:
    """Fewest letters from each state to ``targets`` (backward breadth-first search)."""
    dist: list[int | None] = [None] * len(preds)
    frontier = []
    for t in targets:
        dist[t] = 0
        frontier.append(t)
    d = 0
    while frontier:
        d += 1
        nxt = []
        for r in frontier:
            for q in preds[r]:
                if dist[q] is None:
                    dist[q] = d
                    nxt.append(q)
        frontier = nxt
    return dist


@dataclass(frozen=True, eq=False)
class Monitor:
    """The three-valued (LTL3, Def. 2.12) monitor of a DFA of good prefixes.

    For each state ``q`` (indexed like ``dfa``'s states):

    * ``verdict[q]``: ``"good"`` when every extension of a prefix ending in ``q`` is accepted
      (for the DFA of an scLTL formula: the accepting sink), ``"bad"`` when none is (no
      accepting state reachable), ``"inconclusive"`` otherwise;
    * ``to_good[q]`` / ``to_bad[q]``: the fewest letters to append to reach a good / bad prefix
      (Def. 2.13), 0 when already there, ``None`` when unreachable;
    * :meth:`future_aspect`: ``to_bad - to_good``, with ``None`` read as infinity.

    Build with :meth:`of` (or ``Monitor(dfa=...)``); every table is computed once.
    """

    dfa: DFA
    verdict: tuple[Verdict, ...]
    to_good: tuple[int | None, ...]
    to_bad: tuple[int | None, ...]

    def __init__(self, *, dfa: DFA) -> None:
        if not isinstance(dfa, DFA):
            raise AutomatonError(f"a monitor needs a DFA, got {type(dfa).__name__}")
        n = dfa.num_states
        preds = _predecessors(dfa.delta)
        accepting = dfa.accepting
        # Good: no non-accepting state reachable (for a DFA of good prefixes, exactly the
        # accepting states, which are absorbing); bad: no accepting state reachable.
        to_rejecting = _distances(preds, (q for q in range(n) if q not in accepting))
        good = [q for q in range(n) if to_rejecting[q] is None]
        to_accepting = _distances(preds, accepting)
        bad = [q for q in range(n) if to_accepting[q] is None]
        good_set, bad_set = set(good), set(bad)
        verdict = tuple(
            GOOD if q in good_set else BAD if q in bad_set else INCONCLUSIVE for q in range(n)
        )
        object.__setattr__(self, "dfa", dfa)
        object.__setattr__(self, "verdict", verdict)
        object.__setattr__(self, "to_good", tuple(_distances(preds, good)))
        object.__setattr__(self, "to_bad", tuple(_distances(preds, bad)))

    @classmethod
    def of(cls, dfa: DFA) -> Monitor:
        """The monitor of ``dfa``."""
        return cls(dfa=dfa)

    def __repr__(self) -> str:
        return f"Monitor({self.dfa!r})"

    @property
    def initial(self) -> int:
        return self.dfa.initial

    def future_aspect(self, state: int) -> float:
        """``to_bad[state] - to_good[state]`` (Def. 2.13); larger is more promising.

        Unreachable distances are ``math.inf``: a good state gives ``inf`` (``inf - 0``), a bad
        state ``-inf`` (``0 - inf``). ``inf - inf`` (neither good nor bad reachable) is taken
        as ``0.0`` -- never ``nan``, so rankings stay total; it cannot occur for the DFA of an
        scLTL formula, where a state that cannot reach a good prefix is itself bad.
        """
        g, b = self.to_good[state], self.to_bad[state]
        if g is None and b is None:
            return 0.0
        return (math.inf if b is None else float(b)) - (math.inf if g is None else float(g))

    def letter(self, letter: Letter) -> int:
        """A letter as a bitmask: an int is checked, a set of names is encoded (others ignored)."""
        if isinstance(letter, int | np.integer):
            if not 0 <= int(letter) < self.dfa.num_letters:
                raise AutomatonError(
                    f"letter {int(letter)} is outside 0..{self.dfa.num_letters - 1}"
                )
            return int(letter)
        if isinstance(letter, str):
            raise AutomatonError(
                f"a letter is a set of proposition names, not the string {letter!r}"
            )
        return self.dfa.letter(letter)

    def step(self, state: int, letter: Letter) -> int:
        return self.dfa.step(state, self.letter(letter))

    def record(self, k: int, state: int) -> Step:
        return Step(
            step=k,
            state=state,
            verdict=self.verdict[state],
            to_good=self.to_good[state],
            to_bad=self.to_bad[state],
        )

    def trace(self, word: Iterable[Letter], start: int | None = None) -> tuple[Step, ...]:
        """One :class:`Step` per prefix length 0..n of ``word``, from ``start`` or the initial."""
        q = self.dfa.initial if start is None else start
        steps = [self.record(0, q)]
        for k, letter in enumerate(word, start=1):
            q = self.step(q, letter)
            steps.append(self.record(k, q))
        return tuple(steps)

    def state_after(self, word: Iterable[Letter], start: int | None = None) -> int:
        q = self.dfa.initial if start is None else start
        for letter in word:
            q = self.step(q, letter)
        return q

    def verdict_of(self, word: Iterable[Letter]) -> Verdict:
        """The LTL3 verdict of a finite word (a prefix of the robot's behaviour)."""
        return self.verdict[self.state_after(word)]
