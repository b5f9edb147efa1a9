"""Distributed event alphabets: trace-closure, projections, product languages (Def. 2.16-2.19)."""

from __future__ import annotations

import re
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np
import numpy.typing as npt

from tlswarm.agents.logic.dfa import (
    DFA,
    AutomatonError,
    dead_states,
    minimal_table,
    reachable_states,
)
from tlswarm.agents.logic.syntax import Formula
from tlswarm.core.errors import TlswarmError

Word = tuple[str, ...]

_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


class TaskDistributionError(TlswarmError):
    """A team task cannot be distributed over the robots' alphabets (or the alphabets are bad)."""


def format_word(word: Sequence[str]) -> str:
    """A word of events in messages: ``"a b c"``, or ``the empty word``."""
    return f'"{" ".join(word)}"' if word else "the empty word"


def _check_name(name: object, what: str) -> str:
    if not isinstance(name, str) or not _NAME.match(name):
        raise TaskDistributionError(
            f"{what} {name!r} is not a name: expected an identifier (letters, digits, '_', "
            "not starting with a digit)"
        )
    return name


# -- distributed alphabets (Def. 2.16) --------------------------------------------------------
@dataclass(frozen=True, eq=False)
class DistributedAlphabet:
    """A distribution Δ = {Σ_i} of the events Σ = ∪ Σ_i over named agents.

    ``agents`` maps each agent name to its non-empty alphabet Σ_i (a frozenset of event names);
    the mapping keeps the order it was given in and is read-only.
    """

    agents: Mapping[str, frozenset[str]]

    def __init__(self, *, agents: Mapping[str, Iterable[str]]) -> None:
        if not isinstance(agents, Mapping) or not agents:
            raise TaskDistributionError("a distributed alphabet needs at least one agent")
        table: dict[str, frozenset[str]] = {}
        for name, events in agents.items():
            _check_name(name, "agent")
            if isinstance(events, str):
                # A bare string would silently split into one-character events.
                raise TaskDistributionError(
                    f"the alphabet of agent {name!r} must be a collection of event names, "
                    f"got the string {events!r}"
                )
            sigma = frozenset(_check_name(e, f"event of agent {name!r}") for e in events)
            if not sigma:
                raise TaskDistributionError(
                    f"the alphabet of agent {name!r} is empty: every Σ_i must hold an event"
                )
            table[name] = sigma
        object.__setattr__(self, "agents", MappingProxyType(table))

    @property
    def events(self) -> tuple[str, ...]:
        """Σ, sorted."""
        return tuple(sorted(frozenset().union(*self.agents.values())))

    def owners(self, event: str) -> frozenset[str]:
        """I_a: the agents whose alphabet holds ``event``."""
        found = frozenset(name for name, sigma in self.agents.items() if event in sigma)
        if not found:
            raise TaskDistributionError(
                f"event {event!r} is in no agent's alphabet ({self.describe()})"
            )
        return found

    def independent(self, a: str, b: str) -> bool:
        """a I b: no agent's alphabet holds both (an event is never independent of itself)."""
        return a != b and not (self.owners(a) & self.owners(b))

    def independent_pairs(self) -> tuple[tuple[str, str], ...]:
        """Every independent pair (a, b) with a < b, sorted."""
        ev = self.events
        return tuple(
            (a, b) for i, a in enumerate(ev) for b in ev[i + 1 :] if self.independent(a, b)
        )

    def project_word(self, word: Iterable[str], agent: str) -> Word:
        """P_i(w): the events of ``word`` in agent ``agent``'s alphabet, in order (Def. 2.17)."""
        sigma = self.agents[agent]
        return tuple(e for e in word if e in sigma)

    def describe(self) -> str:
        return ", ".join(
            f"{name}={{{','.join(sorted(sigma))}}}" for name, sigma in self.agents.items()
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DistributedAlphabet):
            return NotImplemented
        return dict(self.agents) == dict(other.agents)

    def __hash__(self) -> int:
        return hash(frozenset(self.agents.items()))

    def __repr__(self) -> str:
        return f"DistributedAlphabet({self.describe()})"


# -- automata over events -----------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class EventDFA:
    """A complete DFA over a finite set of events (one event per letter).

    ``events`` is sorted and duplicate-free; ``delta[q, j]`` is the successor of state ``q`` on
    ``events[j]``. ``rejecting`` (derived) holds the states from which no accepting state is
    reachable. Construct with keywords only; the table is copied and made read-only.
    """

    events: tuple[str, ...]
    delta: npt.NDArray[np.int32]
    initial: int
    accepting: frozenset[int]
    rejecting: frozenset[int]

    def __init__(
        self,
        *,
        events: Sequence[str],
        delta: npt.ArrayLike,
        initial: int,
        accepting: Iterable[int],
    ) -> None:
        ev = tuple(events)
        if not ev:
            raise AutomatonError("an event automaton needs at least one event")
        if list(ev) != sorted(set(ev)):
            raise AutomatonError(f"events must be sorted and distinct, got {list(ev)}")
        table = np.array(delta, dtype=np.int32, copy=True)
        if table.ndim != 2 or table.shape[0] == 0 or table.shape[1] != len(ev):
            raise AutomatonError(
                f"delta must have shape (states, {len(ev)}) for events {list(ev)}, "
                f"got {table.shape}"
            )
        n = table.shape[0]
        if table.min() < 0 or table.max() >= n:
            raise AutomatonError(f"delta refers to a state outside 0..{n - 1}")
        if not 0 <= initial < n:
            raise AutomatonError(f"initial state {initial} is outside 0..{n - 1}")
        acc = frozenset(int(q) for q in accepting)
        if any(not 0 <= q < n for q in acc):
            raise AutomatonError(f"accepting states {sorted(acc)} are outside 0..{n - 1}")
        table.setflags(write=False)
        object.__setattr__(self, "events", ev)
        object.__setattr__(self, "delta", table)
        object.__setattr__(self, "initial", int(initial))
        object.__setattr__(self, "accepting", acc)
        object.__setattr__(self, "rejecting", dead_states(table, acc))

    @property
    def num_states(self) -> int:
        return int(self.delta.shape[0])

    def index(self, event: str) -> int:
        try:
            return self.events.index(event)
        except ValueError:
            raise TaskDistributionError(
                f"event {event!r} is not in the automaton's events {list(self.events)}"
            ) from None

    def step(self, state: int, event: str) -> int:
        return int(self.delta[state, self.index(event)])

    def run(self, word: Iterable[str], start: int | None = None) -> list[int]:
        """States visited on a word of events, the start state first."""
        q = self.initial if start is None else start
        states = [q]
        for e in word:
            q = self.step(q, e)
            states.append(q)
        return states

    def accepts(self, word: Iterable[str]) -> bool:
        return self.run(word)[-1] in self.accepting

    @property
    def is_empty(self) -> bool:
        """True when the language is empty (the initial state cannot reach acceptance)."""
        return self.initial in self.rejecting

    def reachable(self) -> npt.NDArray[np.bool_]:
        return reachable_states(self.delta, self.initial)

    def minimize(self) -> EventDFA:
        """The minimal complete DFA of the same language, states numbered in BFS order.

        The numbering visits events in their sorted order, so equal languages over the same
        events give ``==`` automata, and state numbers grow with the length of access words.
        """
        delta, accepting = minimal_table(self.delta, self.initial, self.accepting, self.reachable())
        return EventDFA(events=self.events, delta=delta, initial=0, accepting=accepting)

    def access_words(self) -> dict[int, Word]:
        """A shortest word reaching each reachable state (BFS, events in sorted order)."""
        words: dict[int, Word] = {self.initial: ()}
        queue = deque([self.initial])
        while queue:
            q = queue.popleft()
            for j, e in enumerate(self.events):
                r = int(self.delta[q, j])
                if r not in words:
                    words[r] = (*words[q], e)
                    queue.append(r)
        return words

    def distinguishing_suffix(self, p: int, r: int) -> Word | None:
        """A shortest w with p·w accepting xor r·w accepting (None when p ≡ r)."""
        acc = self.accepting
        seen: dict[tuple[int, int], Word] = {(p, r): ()}
        queue = deque([(p, r)])
        while queue:
            x, y = queue.popleft()
            w = seen[(x, y)]
            if (x in acc) != (y in acc):
                return w
            for j, e in enumerate(self.events):
                nxt = (int(self.delta[x, j]), int(self.delta[y, j]))
                if nxt not in seen:
                    seen[nxt] = (*w, e)
                    queue.append(nxt)
        return None

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, EventDFA):
            return NotImplemented
        return (
            self.events == other.events
            and self.initial == other.initial
            and self.accepting == other.accepting
            and np.array_equal(self.delta, other.delta)
        )

    def __hash__(self) -> int:
        return hash((self.events, self.initial, self.accepting, self.delta.tobytes()))

    def __repr__(self) -> str:
        return (
            f"EventDFA(states={self.num_states}, events={list(self.events)}, "
            f"initial={self.initial}, accepting={sorted(self.accepting)})"
        )


def event_dfa(dfa: DFA, events: Iterable[str]) -> EventDFA:
    """The DFA over 2^AP restricted to the singleton letters {e}, e in ``events``.

    An event that is not among ``dfa.propositions`` is the letter in which none of the
    automaton's propositions holds, i.e. the empty letter. State numbers are those of ``dfa``
    (nothing is minimised), so a run over events maps to a run of ``dfa``.
    """
    if isinstance(events, str):
        raise TaskDistributionError(f"events must be a collection of names, got {events!r}")
    ev = tuple(sorted({_check_name(e, "event") for e in events}))
    if not ev:
        raise TaskDistributionError("an event alphabet must not be empty")
    letters = [dfa.letter((e,)) for e in ev]
    return EventDFA(
        events=ev, delta=dfa.delta[:, letters], initial=dfa.initial, accepting=dfa.accepting
    )


def _require_events(language: EventDFA, alphabet: DistributedAlphabet) -> None:
    if language.events != alphabet.events:
        raise TaskDistributionError(
            f"the automaton's events {list(language.events)} differ from the events of the "
            f"distributed alphabet {list(alphabet.events)} ({alphabet.describe()})"
        )


# -- trace-closedness (Def. 2.19) ---------------------------------------------------------------
@dataclass(frozen=True)
class TraceCounterexample:
    """Two trace-equivalent words u·a·b·w and u·b·a·w of which exactly one is in L."""

    prefix: Word
    pair: tuple[str, str]
    suffix: Word
    accepted: Word
    rejected: Word

    def describe(self) -> str:
        a, b = self.pair
        return (
            f"the words {format_word(self.accepted)} and {format_word(self.rejected)} are "
            f"trace-equivalent ({a} and {b} are independent: no agent owns both) but only "
            f"{format_word(self.accepted)} is in the language"
        )

    def as_json(self) -> dict[str, Any]:
        return {
            "prefix": list(self.prefix),
            "pair": list(self.pair),
            "suffix": list(self.suffix),
            "accepted": list(self.accepted),
            "rejected": list(self.rejected),
        }


@dataclass(frozen=True)
class TraceClosure:
    """The outcome of the diamond check: trace-closed, or a counterexample."""

    trace_closed: bool
    counterexample: TraceCounterexample | None


def check_trace_closed(language: EventDFA, alphabet: DistributedAlphabet) -> TraceClosure:
    """Is L trace-closed over Δ? The diamond δ(q, ab) = δ(q, ba) on the minimal DFA.

    On the minimal DFA the diamond is necessary and sufficient (two different states have
    different residual languages), so a failure at q yields u·a·b·w vs u·b·a·w with u an
    access word of q and w a shortest suffix telling δ(q, ab) from δ(q, ba).
    """
    _require_events(language, alphabet)
    m = language.minimize()
    d = m.delta
    best: tuple[int, int, int] | None = None  # (state, i, j), smallest state first
    for a, b in alphabet.independent_pairs():
        i, j = m.events.index(a), m.events.index(b)
        bad = np.flatnonzero(d[d[:, i], j] != d[d[:, j], i])
        if bad.size and (best is None or int(bad[0]) < best[0]):
            best = (int(bad[0]), i, j)
    if best is None:
        return TraceClosure(trace_closed=True, counterexample=None)
    q, i, j = best
    a, b = m.events[i], m.events[j]
    u = m.access_words()[q]
    p_ab, p_ba = int(d[d[q, i], j]), int(d[d[q, j], i])
    w = m.distinguishing_suffix(p_ab, p_ba)
    assert w is not None  # distinct states of a minimal DFA are distinguishable
    ab, ba = (*u, a, b, *w), (*u, b, a, *w)
    accepted, rejected = (ab, ba) if m.accepts(ab) else (ba, ab)
    return TraceClosure(
        trace_closed=False,
        counterexample=TraceCounterexample(
            prefix=u, pair=(a, b), suffix=w, accepted=accepted, rejected=rejected
        ),
    )


# -- projections (Def. 2.17) --------------------------------------------------------------------
def project(language: EventDFA, sigma: Iterable[str]) -> EventDFA:
    """The minimal DFA of P_i(L) over Σ_i = ``sigma`` (sorted).

    Events outside Σ_i become ε: ε-closure (all-pairs reachability over the ε-events), subset
    construction over Σ_i, then minimisation.
    """
    if isinstance(sigma, str):
        raise TaskDistributionError(f"an alphabet must be a collection of events, got {sigma!r}")
    local = tuple(sorted(set(sigma)))
    if not local:
        raise TaskDistributionError("cannot project onto an empty alphabet")
    unknown = [e for e in local if e not in language.events]
    if unknown:
        raise TaskDistributionError(
            f"cannot project onto {local}: events {unknown} are not in {list(language.events)}"
        )
    n = language.num_states
    cols = [language.events.index(e) for e in local]
    eps = [j for j, e in enumerate(language.events) if e not in local]
    if eps:
        # scipy is imported here, not at module level: it costs about a second to import and
        # every robot process (and `tlswarm replay --robot`) imports this module, most of them
        # without ever projecting a language.
        from scipy.sparse import csr_matrix
        from scipy.sparse.csgraph import shortest_path

        src = np.repeat(np.arange(n), len(eps))
        dst = language.delta[:, eps].ravel()
        graph = csr_matrix((np.ones(src.size), (src, dst)), shape=(n, n))
        closure = np.isfinite(shortest_path(graph, directed=True, unweighted=True))
    else:
        closure = np.eye(n, dtype=bool)
    acc = np.zeros(n, dtype=bool)
    acc[list(language.accepting)] = True
    start = closure[language.initial]
    subsets = [start]
    index = {start.tobytes(): 0}
    rows: list[list[int]] = []
    for s in subsets:  # grows while iterating: breadth-first subset construction
        row = []
        members = np.flatnonzero(s)
        for j in cols:
            target = np.zeros(n, dtype=bool)
            target[language.delta[members, j]] = True
            nxt = closure[target].any(axis=0)
            key = nxt.tobytes()
            if key not in index:
                index[key] = len(subsets)
                subsets.append(nxt)
            row.append(index[key])
        rows.append(row)
    accepting = [k for k, s in enumerate(subsets) if bool((s & acc).any())]
    return EventDFA(events=local, delta=rows, initial=0, accepting=accepting).minimize()


# -- product languages (Def. 2.18) --------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ProductCheck:
    """L = ‖_i P_i(L)? With the local DFAs and, on failure, a shortest word telling them apart.

    ``counterexample`` is a word whose every projection P_i(w) is in P_i(L) but which is not in
    L (L ⊆ ‖_i P_i(L) always holds, so that is the only way the check can fail).
    """

    product_language: bool
    counterexample: Word | None
    local: Mapping[str, EventDFA]
    alphabet: DistributedAlphabet

    def describe(self) -> str:
        if self.counterexample is None:
            return "the language is the product of its projections"
        w = self.counterexample
        seen = "; ".join(
            f"{name} sees {format_word(self.alphabet.project_word(w, name))}"
            for name in self.alphabet.agents
        )
        subject = f"the word {format_word(w)}" if w else format_word(w)
        return (
            f"{subject} is not in the language, yet every agent's projection of it is in "
            f"that agent's local language ({seen})"
        )


def synchronous_product_accepts(
    local: Mapping[str, EventDFA], alphabet: DistributedAlphabet, word: Iterable[str]
) -> bool:
    """Is ``word`` in ‖_i L_i, i.e. is P_i(word) accepted by ``local[i]`` for every agent?"""
    w = tuple(word)
    return all(local[name].accepts(alphabet.project_word(w, name)) for name in alphabet.agents)


def check_product_language(language: EventDFA, alphabet: DistributedAlphabet) -> ProductCheck:
    """Is L = ‖_i P_i(L)? Breadth-first search over L × (local DFAs) for a disagreement."""
    _require_events(language, alphabet)
    m = language.minimize()
    names = list(alphabet.agents)
    local = {name: project(m, alphabet.agents[name]) for name in names}
    dfas = [local[name] for name in names]
    # For each global event, the agents that take part and their column in the local table.
    moves = [
        [(k, dfas[k].events.index(e)) for k, name in enumerate(names) if e in alphabet.agents[name]]
        for e in m.events
    ]
    acc = [d.accepting for d in dfas]

    def in_product(state: tuple[int, ...]) -> bool:
        return all(state[k + 1] in acc[k] for k in range(len(dfas)))

    start = (m.initial, *(d.initial for d in dfas))
    parent: dict[tuple[int, ...], tuple[tuple[int, ...], str] | None] = {start: None}
    queue = deque([start])
    found: tuple[int, ...] | None = None
    while queue:
        state = queue.popleft()
        if (state[0] in m.accepting) != in_product(state):
            found = state
            break
        for j, e in enumerate(m.events):
            nxt = list(state)
            nxt[0] = int(m.delta[state[0], j])
            for k, col in moves[j]:
                nxt[k + 1] = int(dfas[k].delta[state[k + 1], col])
            key = tuple(nxt)
            if key not in parent:
                parent[key] = (state, e)
                queue.append(key)
    frozen_local = MappingProxyType(local)
    if found is None:
        return ProductCheck(
            product_language=True, counterexample=None, local=frozen_local, alphabet=alphabet
        )
    word: list[str] = []
    link = parent[found]
    while link is not None:
        prev, e = link
        word.append(e)
        link = parent[prev]
    return ProductCheck(
        product_language=False,
        counterexample=tuple(reversed(word)),
        local=frozen_local,
        alphabet=alphabet,
    )


# -- the team's task distribution ---------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Distribution:
    """A team task over Δ: L(φ) over Σ*, the two checks, and each agent's local DFA."""

    alphabet: DistributedAlphabet
    language: EventDFA  # minimal DFA of L(φ) ∩ Σ* (good prefixes made of single events)
    trace: TraceClosure
    product: ProductCheck

    @property
    def events(self) -> tuple[str, ...]:
        return self.alphabet.events

    @property
    def trace_closed(self) -> bool:
        return self.trace.trace_closed

    @property
    def product_language(self) -> bool:
        return self.product.product_language

    @property
    def satisfiable(self) -> bool:
        """False when no word of events is a good prefix (e.g. ``F (a & b)``)."""
        return not self.language.is_empty

    @property
    def local(self) -> Mapping[str, EventDFA]:
        """Agent name -> the minimal DFA of P_i(L(φ)) over Σ_i."""
        return self.product.local


def analyse(
    task: str | Formula | DFA,
    alphabets: DistributedAlphabet | Mapping[str, Iterable[str]],
    *,
    propositions: Iterable[str] | None = None,
) -> Distribution:
    """Validate the alphabets against the task and run both checks, without refusing.

    ``task`` is formula text, a parsed formula or a DFA over 2^AP. The known propositions are
    the task's plus ``propositions`` (e.g. every request type of a scenario). Raises
    TaskDistributionError when an alphabet names an unknown proposition or a known proposition
    is in nobody's alphabet; a formula error propagates from the parser.
    """
    alphabet = (
        alphabets
        if isinstance(alphabets, DistributedAlphabet)
        else DistributedAlphabet(agents=alphabets)
    )
    if isinstance(propositions, str):
        raise TaskDistributionError(
            f"propositions must be a collection of names, got the string {propositions!r}"
        )
    extra = () if propositions is None else tuple(propositions)
    if isinstance(task, DFA):
        dfa = task
    else:
        from tlswarm.agents.logic.translate import to_dfa  # the translator is built separately

        dfa = to_dfa(task, propositions=extra or None)
    known = set(dfa.propositions) | set(extra)
    for name, sigma in alphabet.agents.items():
        unknown = sorted(sigma - known)
        if unknown:
            raise TaskDistributionError(
                f"the alphabet of agent {name!r} names {', '.join(map(repr, unknown))}, which "
                f"is not a proposition of the task (known: {', '.join(sorted(known)) or 'none'})"
            )
    unowned = sorted(known - set(alphabet.events))
    if unowned:
        raise TaskDistributionError(
            f"{', '.join(map(repr, unowned))} "
            f"{'is' if len(unowned) == 1 else 'are'} in no agent's alphabet "
            f"({alphabet.describe()}): every proposition of the task needs an owner"
        )
    language = event_dfa(dfa, alphabet.events).minimize()
    return Distribution(
        alphabet=alphabet,
        language=language,
        trace=check_trace_closed(language, alphabet),
        product=check_product_language(language, alphabet),
    )


def distribute(
    task: str | Formula | DFA,
    alphabets: DistributedAlphabet | Mapping[str, Iterable[str]],
    *,
    propositions: Iterable[str] | None = None,
) -> Distribution:
    """Like :func:`analyse`, but refuse a task that is not trace-closed or not a product language.

    This is what a team mission calls at launch: on success every agent plans on
    ``result.local[name]``; otherwise TaskDistributionError says why, with the counterexample.
    """
    result = analyse(task, alphabets, propositions=propositions)
    where = f"over the alphabets {result.alphabet.describe()}"
    if result.trace.counterexample is not None:
        raise TaskDistributionError(
            f"the task is not trace-closed {where}: {result.trace.counterexample.describe()}"
        )
    if not result.product_language:
        raise TaskDistributionError(
            f"the task is not a product language {where}: {result.product.describe()}; "
            "the robots could each finish their part without the team finishing the task"
        )
    return result
