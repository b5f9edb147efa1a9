"""Continuous-time MDPs (seed Def. 2.2): the validated model value and its MODEL.json format."""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, TypeVar, cast

import numpy as np
import numpy.typing as npt

from tlswarm.agents.ctmdp.limits import (
    MAX_RATE,
    MAX_STATES,
    MAX_TRANSITIONS,
    MIN_RATE,
    check_file,
    check_size,
    rate_problem,
)
from tlswarm.agents.ctmdp.sparse import Csr, Index
from tlswarm.core.errors import TlswarmError

Floats = npt.NDArray[np.float64]  # rates, probabilities, values
Ints = npt.NDArray[np.int64]  # state, pair and action indices
Mask = npt.NDArray[np.bool_]  # a set of states (labels) or of pairs
_Scalar = TypeVar("_Scalar", bound=np.generic)

# Relative tolerance for "the exit rates of two actions are equal" (local uniformity, Def. 2.2).
UNIFORM_RTOL = 1e-9


class CTMDPError(TlswarmError):
    """A CTMDP model (MODEL.json or built in code) is malformed; the message names the bad item."""


@dataclass(frozen=True)
class Transition:
    """One rate entry R(src, action, dst) = rate of a CTMDP."""

    src: int
    action: str
    dst: int
    rate: float


def _readonly(array: npt.NDArray[_Scalar]) -> npt.NDArray[_Scalar]:
    array = np.ascontiguousarray(array)
    array.setflags(write=False)
    return array


@dataclass(frozen=True, kw_only=True, eq=False)
class CTMDP:
    """A CTMDP with states 0..n-1, named actions and rates R(s, a, s').

    Choices are stored as state-action *pairs*, sorted by state: pair k belongs to state
    ``pair_state[k]`` and action ``actions[pair_action[k]]``; ``rates`` is the sparse
    (n_pairs x n_states) matrix of R (a scipy CSR matrix, built on first use; ``csr`` holds
    the same arrays without scipy, which time-bounded queries never import). Exit rates and
    jump probabilities are derived. Build one with :meth:`from_transitions` or
    :meth:`from_json`; ``rates=`` takes a scipy sparse matrix or a ``sparse.Csr``.
    """

    n_states: int
    initial: int
    labels: Mapping[str, Mask]
    actions: tuple[str, ...]
    pair_state: Ints
    pair_action: Ints
    rates: Any = field(repr=False)
    csr: Csr = field(init=False, repr=False)  # the rates' arrays (set in __post_init__)

    def __post_init__(self) -> None:
        if self.n_states < 1:
            raise CTMDPError(f"a CTMDP needs at least one state, got {self.n_states}")
        if not 0 <= self.initial < self.n_states:
            raise CTMDPError(f"initial state {self.initial} is not in 0..{self.n_states - 1}")
        ps = np.asarray(self.pair_state, dtype=np.int64)
        pa = np.asarray(self.pair_action, dtype=np.int64)
        if ps.ndim != 1 or ps.shape != pa.shape:
            raise CTMDPError("pair_state and pair_action must be 1-D arrays of equal length")
        if ps.size and (np.any(np.diff(ps) < 0) or ps[0] < 0 or ps[-1] >= self.n_states):
            raise CTMDPError("pairs must be sorted by state and name states in range")
        counts = np.bincount(ps, minlength=self.n_states)
        blocking = np.flatnonzero(counts == 0)
        if blocking.size:
            raise CTMDPError(
                f"state {int(blocking[0])} has no outgoing transition (blocking); every state "
                "needs at least one (give absorbing states a self-loop)"
            )
        rates = _as_csr(self.rates)
        if rates.shape != (ps.size, self.n_states):
            raise CTMDPError(f"rates must have shape ({ps.size}, {self.n_states})")
        if not np.all(np.isfinite(rates.data)) or np.any(rates.data < 0):
            raise CTMDPError("rates must be finite and non-negative")
        empty = np.flatnonzero(np.diff(rates.indptr) == 0)
        if empty.size:
            k = int(empty[0])
            raise CTMDPError(
                f"state {int(ps[k])}, action {self.actions[pa[k]]!r} has no positive rate"
            )
        labels = {}
        for name, mask in self.labels.items():
            m = np.asarray(mask, dtype=bool)
            if m.shape != (self.n_states,):
                raise CTMDPError(f"label {name!r} must be a boolean mask over {self.n_states}")
            labels[str(name)] = _readonly(m)
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "actions", tuple(self.actions))
        object.__setattr__(self, "pair_state", _readonly(ps))
        object.__setattr__(self, "pair_action", _readonly(pa))
        object.__setattr__(self, "csr", rates)
        # ``rates`` (scipy) is made from ``csr`` when first read (the cached property below)
        del self.__dict__["rates"]

    # ---- derived quantities -------------------------------------------------------------

    @property
    def n_pairs(self) -> int:
        return int(self.pair_state.size)

    @cached_property
    def pair_ptr(self) -> Ints:
        """Pairs of state s are ``pair_ptr[s]:pair_ptr[s+1]`` (CSR-style row groups)."""
        counts = np.bincount(self.pair_state, minlength=self.n_states)
        return _readonly(np.concatenate([[0], np.cumsum(counts)]))

    @cached_property
    def exit_rates(self) -> Floats:
        """E(s, a) per pair (Def. 2.2), self-loops included."""
        return _readonly(self.csr.row_sums())

    @cached_property
    def probabilities(self) -> Any:  # a scipy.sparse.csr_matrix
        """P(s, a, s') = R(s, a, s') / E(s, a) per pair."""
        import scipy.sparse as sp

        return sp.csr_matrix(sp.diags(1.0 / self.exit_rates) @ self.rates)

    @cached_property
    def max_exit_rate(self) -> float:
        return float(self.exit_rates.max())

    def nonuniform_state(self) -> int | None:
        """The first state whose actions have different exit rates, or None (locally uniform)."""
        e = self.exit_rates
        hi = np.maximum.reduceat(e, self.pair_ptr[:-1])
        lo = np.minimum.reduceat(e, self.pair_ptr[:-1])
        bad = np.flatnonzero(hi - lo > UNIFORM_RTOL * hi)
        return int(bad[0]) if bad.size else None

    def state_exit_rates(self, *, method: str) -> Floats:
        """E(s) per state for a locally uniform CTMDP; a clear error naming the state otherwise."""
        s = self.nonuniform_state()
        if s is not None:
            lo, hi = self.pair_ptr[s], self.pair_ptr[s + 1]
            detail = ", ".join(
                f"{self.actions[self.pair_action[k]]}: {self.exit_rates[k]:g}"
                for k in range(lo, hi)
            )
            raise CTMDPError(
                f"state {s} is not locally uniform ({detail}); method {method!r} needs equal "
                "exit rates for all actions of a state (Def. 2.2) - use method 'unif'"
            )
        return _readonly(self.exit_rates[self.pair_ptr[:-1]])

    def label(self, name: str) -> Mask:
        try:
            return self.labels[name]
        except KeyError:
            known = ", ".join(sorted(self.labels)) or "none"
            raise CTMDPError(f"unknown label {name!r} (the model has: {known})") from None

    def pair_name(self, k: int) -> str:
        return self.actions[int(self.pair_action[k])]

    def transitions(self) -> list[Transition]:
        r = self.csr
        rows = np.repeat(np.arange(r.shape[0]), np.diff(r.indptr))
        return [
            Transition(int(self.pair_state[k]), self.pair_name(int(k)), int(c), float(v))
            for k, c, v in zip(rows, r.indices, r.data, strict=True)
        ]

    # ---- construction -------------------------------------------------------------------

    @classmethod
    def from_transitions(
        cls,
        *,
        n_states: int,
        initial: int,
        labels: Mapping[str, Iterable[int]],
        transitions: Sequence[Transition | tuple[int, str, int, float]],
        max_states: int = MAX_STATES,
        max_transitions: int = MAX_TRANSITIONS,
    ) -> CTMDP:
        """Build from rate entries (src, action, dst, rate); duplicate entries are errors.
        ``max_states`` and ``max_transitions``: the limits (docs/ctmdp.md "Limits")."""
        check_size(
            n_states,
            len(transitions),
            where="the model",
            max_states=max_states,
            max_transitions=max_transitions,
        )
        rows, r_idx, c_idx, vals = _rate_entries(transitions, n_states)
        action_names, new_row, pair_state, pair_action = _pair_layout(rows, n_states)
        rates = _csr_of(
            new_row[np.asarray(r_idx, dtype=np.int64)],
            np.asarray(c_idx, dtype=np.int64),
            np.asarray(vals, dtype=np.float64),
            (len(rows), n_states),
        )
        return cls(
            n_states=n_states,
            initial=initial,
            labels=_label_masks(labels, n_states),
            actions=action_names,
            pair_state=pair_state,
            pair_action=pair_action,
            rates=rates,
        )

    @classmethod
    def from_json(
        cls,
        data: object,
        *,
        source: str = "MODEL.json",
        max_states: int = MAX_STATES,
        max_transitions: int = MAX_TRANSITIONS,
    ) -> CTMDP:
        """Validate the MODEL.json object (see docs/ctmdp.md) and build the model."""
        if not isinstance(data, dict):
            raise CTMDPError(f"{source}: the top level must be a JSON object")
        allowed = {"states", "initial", "labels", "transitions", "description"}
        extra = sorted(set(data) - allowed)
        if extra:
            raise CTMDPError(
                f"{source}: unknown key {extra[0]!r}; expected states, initial, labels, "
                "transitions (and optional description)"
            )
        for key in ("states", "transitions"):
            if key not in data:
                raise CTMDPError(f"{source}: missing key {key!r}")
        n = data["states"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise CTMDPError(f"{source}: 'states' must be a positive integer, got {n!r}")
        initial = data.get("initial", 0)
        if isinstance(initial, bool) or not isinstance(initial, int) or not 0 <= initial < n:
            raise CTMDPError(f"{source}: 'initial' must be a state in 0..{n - 1}, got {initial!r}")
        labels = data.get("labels", {})
        if not isinstance(labels, dict):
            raise CTMDPError(f"{source}: 'labels' must be an object name -> [state, ...]")
        for name, states in labels.items():
            if not name:
                raise CTMDPError(f"{source}: label names must be non-empty")
            if '"' in name:
                raise CTMDPError(f"{source}: label {name!r} must not contain a double quote")
            if not isinstance(states, list):
                raise CTMDPError(f"{source}: labels[{name!r}] must be a list of states")
        trans = data["transitions"]
        if not isinstance(trans, list):
            raise CTMDPError(f"{source}: 'transitions' must be a list")
        # before any array of that size: 'states' = 10^12 is a message, not a MemoryError
        check_size(
            n, len(trans), where=source, max_states=max_states, max_transitions=max_transitions
        )
        entries = []
        for i, tr in enumerate(trans):
            if not isinstance(tr, dict):
                raise CTMDPError(f"{source}: transitions[{i}] must be an object")
            need = {"from", "action", "to", "rate"}
            if set(tr) != need:
                missing = sorted(need - set(tr))
                what = f"misses {missing[0]!r}" if missing else f"has {sorted(set(tr) - need)[0]!r}"
                raise CTMDPError(
                    f"{source}: transitions[{i}] {what}; expected keys from, action, to, rate"
                )
            entries.append((tr["from"], tr["action"], tr["to"], tr["rate"]))
        try:
            return cls.from_transitions(
                n_states=n,
                initial=initial,
                labels=labels,
                transitions=entries,
                max_states=max_states,
                max_transitions=max_transitions,
            )
        except CTMDPError as error:
            raise CTMDPError(f"{source}: {error}") from None

    @classmethod
    def load(
        cls,
        path: str | Path,
        *,
        max_states: int = MAX_STATES,
        max_transitions: int = MAX_TRANSITIONS,
    ) -> CTMDP:
        """Read MODEL.json; its size is checked against ``max_transitions`` before reading."""
        path = Path(path)
        check_file(path, max_transitions)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as error:
            raise CTMDPError(f"cannot read model {str(path)!r}: {error.strerror}") from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as error:
            raise CTMDPError(
                f"{path}: not valid JSON at line {error.lineno}, column {error.colno}: {error.msg}"
            ) from None
        return cls.from_json(
            data, source=str(path), max_states=max_states, max_transitions=max_transitions
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "states": self.n_states,
            "initial": self.initial,
            "labels": {k: np.flatnonzero(v).tolist() for k, v in sorted(self.labels.items())},
            "transitions": [
                {"from": t.src, "action": t.action, "to": t.dst, "rate": t.rate}
                for t in self.transitions()
            ],
        }


def _rates_scipy(model: CTMDP) -> Any:
    """The scipy CSR matrix of the rates (imports scipy.sparse on first use)."""
    return model.csr.to_scipy()


# ``CTMDP.rates`` after construction: a cached property over ``csr`` (the dataclass field of
# that name is the constructor's argument only; __post_init__ moves it into ``csr``).
_rates_property = cached_property(_rates_scipy)
_rates_property.__set_name__(CTMDP, "rates")
CTMDP.rates = _rates_property


def _csr_of(rows: Ints, cols: Ints, vals: Floats, shape: tuple[int, int]) -> Csr:
    """CSR arrays of distinct (row, col) entries, columns sorted in each row (scipy's
    canonical form), built with numpy alone."""
    order = np.lexsort((cols, rows))
    itype = np.int32 if max(shape) < 2**31 - 1 and vals.size < 2**31 - 1 else np.int64
    indptr = np.zeros(shape[0] + 1, dtype=itype)
    np.cumsum(np.bincount(rows, minlength=shape[0]), out=indptr[1:])
    indices: Index = cols[order].astype(itype)
    return Csr(parts=(cast(Index, indptr), indices, vals[order]), shape=shape)


def _as_csr(rates: Any) -> Csr:
    """A ``Csr`` of any sparse matrix: ours as it is, scipy's canonicalised (duplicates
    summed, zeros dropped)."""
    if isinstance(rates, Csr):
        return Csr(
            parts=(rates.indptr, rates.indices, np.asarray(rates.data, dtype=np.float64)),
            shape=rates.shape,
        )
    import scipy.sparse as sp

    m = sp.csr_matrix(rates, dtype=np.float64)
    m.sum_duplicates()
    m.eliminate_zeros()
    return Csr(parts=(m.indptr, m.indices, m.data), shape=m.shape)


def padded_pairs(model: CTMDP, states: Ints) -> Ints:
    """A (len(states), max actions) matrix of pair indices; -1 pads states with fewer actions.

    Vectorised max/argmax over each state's actions is a dense row operation on this table.
    """
    ptr = model.pair_ptr
    lo = ptr[states]
    cnt = ptr[states + 1] - lo
    width = int(cnt.max()) if states.size else 1
    cols = np.arange(width)
    table = lo[:, None] + cols[None, :]
    table[cols[None, :] >= cnt[:, None]] = -1
    return table


def markov_automaton_drn(model: CTMDP, labels: Mapping[str, Mask], *, late: bool = True) -> str:
    """The CTMDP as a Markov automaton in Storm's explicit DRN text (for checking against Storm).

    ``late=True`` (needs local uniformity): state s becomes a Markovian state with exit rate
    E(s) followed by a probabilistic state n + s where the action is chosen *after* the delay,
    knowing the time - the seed's late total-time-positional policies (Def. 2.3).
    ``late=False``: state s is a probabilistic state choosing the action *on entering*, each
    action a leading to a Markovian state n + k (k its pair) with rate E(s, a) (early policies;
    their optimum can be lower). Labels hold on all copies of s, so time in s counts for
    long-run averages.
    """
    n, m = model.n_states, model.n_pairs
    probs = model.probabilities
    names = sorted(labels)
    for name in names:
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
            raise CTMDPError(f"label {name!r} cannot be written to DRN (use an identifier)")

    def tags(s: int, initial: bool) -> str:
        out = [nm for nm in names if labels[nm][s]]
        if initial and s == model.initial:
            out.insert(0, "init")
        return (" " + " ".join(out)) if out else ""

    def dist(k: int, offset: int) -> list[str]:
        lo, hi = probs.indptr[k], probs.indptr[k + 1]
        return [
            f"\t\t{offset + int(c)} : {float(v)!r}"
            for c, v in zip(probs.indices[lo:hi], probs.data[lo:hi], strict=True)
        ]

    ptr = model.pair_ptr
    body: list[str] = []
    if late:
        e_state = model.state_exit_rates(method="late Markov-automaton export")
        total, choices = 2 * n, n + m
        for s in range(n):
            body += [f"state {s} !{float(e_state[s])!r}{tags(s, True)}", "\taction 0"]
            body.append(f"\t\t{n + s} : 1")
        for s in range(n):
            body.append(f"state {n + s} !0{tags(s, False)}")
            for j, k in enumerate(range(ptr[s], ptr[s + 1])):
                body.append(f"\taction {j}")
                body += dist(k, 0)
    else:
        total, choices = n + m, 2 * m
        for s in range(n):
            body.append(f"state {s} !0{tags(s, True)}")
            for j, k in enumerate(range(ptr[s], ptr[s + 1])):
                body += [f"\taction {j}", f"\t\t{n + k} : 1"]
        for k in range(m):
            s = int(model.pair_state[k])
            body += [f"state {n + k} !{float(model.exit_rates[k])!r}{tags(s, False)}", "\taction 0"]
            body += dist(k, 0)
    head = [
        "// CTMDP as Markov automaton (tlswarm)",
        "@type: Markov Automaton",
        "@parameters",
        "",
        "@reward_models",
        "",
        "@nr_states",
        str(total),
        "@nr_choices",
        str(choices),
        "@model",
    ]
    return "\n".join(head + body) + "\n"


# ---- from_transitions' parts ---------------------------------------------------------------


def _rate_entries(
    transitions: Sequence[Transition | tuple[int, str, int, float]], n_states: int
) -> tuple[dict[tuple[int, str], int], list[int], list[int], list[float]]:
    """Checked entries: (state, action) -> row in first-seen order, and each entry's row,
    destination and rate."""
    rows: dict[tuple[int, str], int] = {}
    seen: dict[tuple[int, str, int], int] = {}
    r_idx: list[int] = []
    c_idx: list[int] = []
    vals: list[float] = []
    for i, tr in enumerate(transitions):
        src, action, dst, rate = (
            (tr.src, tr.action, tr.dst, tr.rate) if isinstance(tr, Transition) else tr
        )
        # The common case by exact types first (isinstance against numpy's abstract scalar
        # classes was most of reading a large MODEL.json); anything else takes the checks
        # below, which name what is wrong.
        if (
            type(src) is int
            and type(dst) is int
            and type(action) is str
            and (type(rate) is float or type(rate) is int)
            and 0 <= src < n_states
            and 0 <= dst < n_states
            and action
            and MIN_RATE <= rate <= MAX_RATE
        ):
            key3 = (src, action, dst)
            if key3 not in seen:
                seen[key3] = i
                row = rows.setdefault((src, action), len(rows))
                r_idx.append(row)
                c_idx.append(dst)
                vals.append(float(rate))
                continue
        where = f"transitions[{i}]"
        for key, v in (("from", src), ("to", dst)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise CTMDPError(f"{where}: {key!r} must be a state number, got {v!r}")
            if not 0 <= v < n_states:
                raise CTMDPError(f"{where}: {key!r} = {v} is not a state in 0..{n_states - 1}")
        if not isinstance(action, str) or not action:
            raise CTMDPError(f"{where}: 'action' must be a non-empty string, got {action!r}")
        if (
            isinstance(rate, bool)
            or not isinstance(rate, (int, float, np.floating, np.integer))
            or not math.isfinite(rate)
            or rate <= 0
        ):
            raise CTMDPError(
                f"{where}: rate {rate!r} (from {src}, action {action!r}, to {dst}) must be "
                "a positive finite number"
            )
        problem = rate_problem(float(rate))
        if problem is not None:
            raise CTMDPError(
                f"{where}: rate {rate!r} (from {src}, action {action!r}, to {dst}) {problem}"
            )
        key3 = (int(src), action, int(dst))
        if key3 in seen:
            raise CTMDPError(
                f"{where} repeats transitions[{seen[key3]}] (from {src}, action {action!r}, "
                f"to {dst}); give each (from, action, to) once"
            )
        seen[key3] = i
        rows.setdefault((int(src), action), len(rows))
        r_idx.append(rows[(int(src), action)])
        c_idx.append(int(dst))
        vals.append(float(rate))
    return rows, r_idx, c_idx, vals


def _pair_layout(
    rows: dict[tuple[int, str], int], n_states: int
) -> tuple[tuple[str, ...], Ints, Ints, Ints]:
    """Sorted action names, and the pairs sorted by (state, action): each first-seen row's
    new place, and the pairs' states and action indices. Every state needs a pair."""
    action_names = tuple(sorted({a for _, a in rows}))
    a_index = {a: j for j, a in enumerate(action_names)}
    order = sorted(rows, key=lambda sa: (sa[0], a_index[sa[1]]))
    new_row = np.empty(len(rows), dtype=np.int64)
    for k, sa in enumerate(order):
        new_row[rows[sa]] = k
    pair_state = np.array([s for s, _ in order], dtype=np.int64)
    pair_action = np.array([a_index[a] for _, a in order], dtype=np.int64)
    # (bincount, not setdiff1d: numpy's unique imports numpy.ma, ~50 ms of start-up)
    missing = np.flatnonzero(np.bincount(pair_state, minlength=n_states) == 0)
    if missing.size:
        raise CTMDPError(
            f"state {int(missing[0])} has no outgoing transition (blocking); every state "
            "needs at least one (give absorbing states a self-loop)"
        )
    return action_names, new_row, pair_state, pair_action


def _label_masks(labels: Mapping[str, Iterable[int]], n_states: int) -> dict[str, Mask]:
    masks = {}
    for name, states in labels.items():
        mask = np.zeros(n_states, dtype=bool)
        for s in states:
            if isinstance(s, bool) or not isinstance(s, (int, np.integer)):
                raise CTMDPError(f"labels[{name!r}]: {s!r} is not a state number")
            if not 0 <= s < n_states:
                raise CTMDPError(f"labels[{name!r}]: state {s} is not in 0..{n_states - 1}")
            mask[s] = True
        masks[name] = mask
    return masks
