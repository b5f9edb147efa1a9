"""The MOMDP of one robot on a grid whose regions of interest are uncertain (DESIGN §5, Def. 2.5).

Observable part x_v = (cell, DFA state); hidden part x_h = a placement of the uncertain
propositions on their candidate cells (static: regions do not move). Actions N, S, E, W; a move
into a wall or off the known map leaves the robot where it is; a move *slips* (leaves the robot
in its cell) with probability ``slip``. The word is the labels of the cells the robot enters (its
start cell first); staying adds no letter, as in chapter 4.

Observations: after every tick the sensor reports, for each visible candidate cell and uncertain
proposition, whether the label is there, with false-positive/false-negative rates (possibly by
distance). The robot's own cell is read exactly: that is what makes the DFA state observable
(x_v), as DESIGN §5 fixes. Readings of other cells or of certain propositions carry no
information on x_h, so the model leaves them out. Beliefs are distributions over placements.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tlswarm.agents.logic.dfa import DFA
from tlswarm.core.errors import TlswarmError
from tlswarm.core.grid import MOVES, Cell, line_of_sight
from tlswarm.core.scenario import Confusion, Uncertain
from tlswarm.wire.messages import Reading

Floats = npt.NDArray[np.float64]  # probabilities per placement, beliefs, likelihoods

ACTIONS: tuple[str, ...] = ("N", "S", "E", "W")
MAX_VIEW_BITS = 14  # uncertain (cell, proposition) pairs in view of one cell: 2^14 observations
_EMPTY: frozenset[str] = frozenset()


class MomdpError(TlswarmError):
    """A MOMDP was asked for with inconsistent parts (bad prior, candidate on a wall, ...)."""


@dataclass(frozen=True, kw_only=True)
class SensorModel:
    """The label sensor: range in cells (Euclidean between centres, line of sight) and rates.

    ``false_positive`` = P(a label the cell lacks is reported), ``false_negative`` = P(a label
    the cell holds is not reported). ``by_distance``, when given, overrides both per distance
    band: entry ``k`` holds ``(fp, fn)`` for cells at distance in (k, k+1], the last entry beyond.
    ``confusion``, when given, replaces the bits: a cell emits one observation class and the
    reported class follows the table's row of its true class (Fig. 5.1; every uncertain
    proposition must be a class, and a candidate cell holds no other class). The robot's own
    cell (distance 0) is always exact.
    """

    range: int = 2
    false_positive: float = 0.0
    false_negative: float = 0.0
    by_distance: tuple[tuple[float, float], ...] = ()
    confusion: Confusion | None = None

    @property
    def exact(self) -> bool:
        """No reading is ever wrong."""
        if self.confusion is not None:
            return self.confusion.exact
        pairs = [(self.false_positive, self.false_negative), *self.by_distance]
        return not any(fp or fn for fp, fn in pairs)

    def __post_init__(self) -> None:
        if isinstance(self.range, bool) or not isinstance(self.range, int) or self.range < 0:
            raise MomdpError(f"sensor range must be an integer >= 0, got {self.range!r}")
        pairs = [(self.false_positive, self.false_negative), *self.by_distance]
        for fp, fn in pairs:
            if not (0.0 <= fp <= 1.0 and 0.0 <= fn <= 1.0):
                raise MomdpError(f"sensor rates must lie in [0, 1], got fp={fp!r} fn={fn!r}")

    def rates(self, d2: int) -> tuple[float, float]:
        """(fp, fn) for a cell at squared distance ``d2`` from the robot."""
        if d2 == 0:
            return (0.0, 0.0)
        if not self.by_distance:
            return (self.false_positive, self.false_negative)
        band = max(0, math.ceil(math.sqrt(d2)) - 1)
        return self.by_distance[min(band, len(self.by_distance) - 1)]

    @staticmethod
    def from_confusion(
        range: int, confusion: Mapping[str, Mapping[str, float]], label: str
    ) -> SensorModel:
        """From a confusion matrix {true: {reported: p}} over ``label`` and ``"none"``."""
        try:
            fn = float(confusion[label]["none"])
            fp = float(confusion["none"][label])
        except KeyError as error:
            raise MomdpError(
                f"confusion matrix lacks entry {error}; expected rows {label!r} and 'none'"
            ) from None
        return SensorModel(range=range, false_positive=fp, false_negative=fn)


@dataclass(frozen=True, eq=False)
class Hidden:
    """x_h: a finite set of placements with a prior.

    ``holds[h, k, p]`` says placement ``h`` puts proposition ``props[p]`` on ``cells[k]``.
    Placements of zero prior are dropped at construction.
    """

    cells: tuple[Cell, ...]
    props: tuple[str, ...]
    holds: npt.NDArray[np.bool_]
    prior: Floats

    def __init__(
        self,
        *,
        cells: Sequence[Cell],
        props: Sequence[str],
        holds: npt.ArrayLike,
        prior: npt.ArrayLike,
    ) -> None:
        h = np.array(holds, dtype=bool, copy=True)
        pr = np.array(prior, dtype=float, copy=True)
        if h.ndim != 3 or h.shape[1:] != (len(cells), len(props)) or h.shape[0] != pr.shape[0]:
            raise MomdpError(
                f"holds has shape {h.shape}; expected ({pr.shape[0]}, {len(cells)}, {len(props)})"
            )
        if pr.size == 0 or (pr < 0).any() or abs(pr.sum() - 1.0) > 1e-9:
            raise MomdpError(f"the prior must be non-negative and sum to 1, got {pr.tolist()}")
        keep = pr > 0
        h, pr = h[keep], pr[keep] / pr[keep].sum()
        h.setflags(write=False)
        pr.setflags(write=False)
        object.__setattr__(self, "cells", tuple((int(r), int(c)) for r, c in cells))
        object.__setattr__(self, "props", tuple(props))
        object.__setattr__(self, "holds", h)
        object.__setattr__(self, "prior", pr)

    @property
    def size(self) -> int:
        return int(self.prior.shape[0])

    @property
    def informative(self) -> npt.NDArray[np.bool_]:
        """``[k, p]``: whether proposition ``p`` at ``cells[k]`` differs between placements
        (only those readings carry information on x_h; the others cancel in Bayes' rule)."""
        out = np.logical_and(self.holds.any(axis=0), ~self.holds.all(axis=0))
        return np.asarray(out, dtype=bool)

    @staticmethod
    def none() -> Hidden:
        """No uncertainty: one placement, nothing uncertain."""
        return Hidden(cells=(), props=(), holds=np.zeros((1, 0, 0), dtype=bool), prior=[1.0])

    @staticmethod
    def from_regions(regions: Iterable[Uncertain]) -> Hidden:
        """Independent regions, each on exactly one of its candidate cells with its prior.

        A region has ``name`` (the proposition), ``candidates`` and ``prior``, as in
        ``core.scenario.Uncertain``. Placements = the product of the regions' candidates.
        """
        regions = list(regions)
        if not regions:
            return Hidden.none()
        props = tuple(sorted({r.name for r in regions}))
        cells = tuple(sorted({(c[0], c[1]) for r in regions for c in r.candidates}))
        kidx = {c: k for k, c in enumerate(cells)}
        pidx = {p: i for i, p in enumerate(props)}
        choices = [range(len(r.candidates)) for r in regions]
        rows, prior = [], []
        for pick in itertools.product(*choices):
            holds = np.zeros((len(cells), len(props)), dtype=bool)
            p = 1.0
            for region, j in zip(regions, pick, strict=True):
                r, c = region.candidates[j]
                holds[kidx[(r, c)], pidx[region.name]] = True
                p *= float(region.prior[j])
            rows.append(holds)
            prior.append(p)
        return Hidden(cells=cells, props=props, holds=np.array(rows), prior=prior)

    @staticmethod
    def independent(cell_priors: Mapping[tuple[Cell, str], float]) -> Hidden:
        """Independent per-cell labels ``(cell, prop) -> P(prop holds there)``: 2^n placements."""
        keys = sorted(cell_priors)
        cells = tuple(sorted({(c[0], c[1]) for c, _ in keys}))
        props = tuple(sorted({p for _, p in keys}))
        kidx = {c: k for k, c in enumerate(cells)}
        pidx = {p: i for i, p in enumerate(props)}
        rows, prior = [], []
        for bits in itertools.product((False, True), repeat=len(keys)):
            holds = np.zeros((len(cells), len(props)), dtype=bool)
            p = 1.0
            for (cell, prop), bit in zip(keys, bits, strict=True):
                q = float(cell_priors[(cell, prop)])
                if not 0.0 <= q <= 1.0:
                    raise MomdpError(f"prior of {prop!r} at {list(cell)} is {q}; expected [0, 1]")
                holds[kidx[(cell[0], cell[1])], pidx[prop]] = bit
                p *= q if bit else 1.0 - q
            rows.append(holds)
            prior.append(p)
        return Hidden(cells=cells, props=props, holds=np.array(rows), prior=prior)


def likelihood(
    hidden: Hidden, sensor: SensorModel, cell: Cell, readings: Iterable[Reading]
) -> Floats:
    """P(these readings | h) from the robot at ``cell``: exact Bayes factor for the belief.

    A reading has ``cell``, ``free`` and ``labels`` (like ``wire.messages.Reading``); only the
    uncertain propositions on candidate cells count, each reading an independent draw.
    """
    out = np.ones(hidden.size)
    if not hidden.props:
        return out
    kidx = {c: k for k, c in enumerate(hidden.cells)}
    if sensor.confusion is not None:
        return _class_likelihood(hidden, sensor.confusion, kidx, cell, readings)
    for r in readings:
        v = (int(r.cell[0]), int(r.cell[1]))
        k = kidx.get(v)
        if k is None or not r.free:
            continue
        names = set(r.labels)
        d2 = (v[0] - cell[0]) ** 2 + (v[1] - cell[1]) ** 2
        fp, fn = sensor.rates(d2)
        for p, prop in enumerate(hidden.props):
            if not hidden.informative[k, p]:
                continue  # the same under every placement: a constant factor, cancels
            has = hidden.holds[:, k, p]
            rep = prop in names
            out = out * np.where(has, 1.0 - fn if rep else fn, fp if rep else 1.0 - fp)
    return out


def candidate_classes(hidden: Hidden, confusion: Confusion) -> npt.NDArray[np.int64]:
    """``[h, k]``: the index (in ``confusion.classes``) of the class candidate cell ``k``
    emits under placement ``h``: the uncertain proposition placed there, else "none"."""
    missing = sorted(set(hidden.props) - set(confusion.classes))
    if missing:
        raise MomdpError(
            f"uncertain propositions {missing} are no class of the confusion table "
            f"{list(confusion.classes)}; expected a row for each"
        )
    pidx = np.array([confusion.index(p) for p in hidden.props], dtype=np.int64)
    count = hidden.holds.sum(axis=2)
    if (count > 1).any():
        h, k = (int(x) for x in np.argwhere(count > 1)[0])
        raise MomdpError(
            f"placement {h} puts two classes on candidate {list(hidden.cells[k])}; expected "
            "one class per cell"
        )
    none = len(confusion.classes) - 1
    placed = (hidden.holds * (pidx[None, None, :] + 1)).sum(axis=2)  # 0: nothing placed
    return np.where(placed > 0, placed - 1, none).astype(np.int64)


def _class_likelihood(
    hidden: Hidden,
    confusion: Confusion,
    kidx: Mapping[Cell, int],
    cell: Cell,
    readings: Iterable[Reading],
) -> Floats:
    """``likelihood`` under a confusion table: one class read per candidate cell."""
    truth = candidate_classes(hidden, confusion)
    matrix = np.array(confusion.matrix)
    out = np.ones(hidden.size)
    for r in readings:
        v = (int(r.cell[0]), int(r.cell[1]))
        k = kidx.get(v)
        if k is None or not r.free:
            continue
        seen = confusion.index(confusion.class_of(frozenset(r.labels)))
        if v == (int(cell[0]), int(cell[1])):
            out = out * (truth[:, k] == seen)  # the own cell reads exactly
        else:
            out = out * matrix[truth[:, k], seen]
    return out


def visible(free: npt.NDArray[np.bool_], cell: Cell, radius: int) -> list[Cell]:
    """Cells within ``radius`` and line of sight of ``cell`` (itself included), row-major."""
    rows, cols = free.shape
    r, c = cell
    out = []
    for dr in range(-radius, radius + 1):
        for dc in range(-radius, radius + 1):
            v = (r + dr, c + dc)
            near = dr * dr + dc * dc <= radius * radius
            if near and 0 <= v[0] < rows and 0 <= v[1] < cols and line_of_sight(free, cell, v):
                out.append(v)
    return out


@dataclass(frozen=True, eq=False)
class View:
    """What the sensor can say about x_h from one cell: the observation likelihoods.

    ``pairs`` are the visible, informative (candidate index, proposition index) pairs (a pair
    that is the same under every placement says nothing on x_h); observation ``o`` is a
    row of ``bits`` (reported or not, per pair); ``z[o, h]`` = P(o | cell, h). Only observations
    possible under some placement are kept.
    """

    pairs: tuple[tuple[int, int], ...]
    bits: npt.NDArray[np.bool_]
    z: Floats
    # Under a confusion table: pairs are (candidate index, -1) and observation ``o`` is the row
    # ``classes[o]`` of reported class indices, one per pair (``bits`` is then empty).
    classes: npt.NDArray[np.int64] | None = None


class Momdp:
    """The MOMDP of DESIGN §5 on a known free mask; x_v enumerated from the start cell.

    ``free`` is the map the robot plans on (unknown cells count as walls); ``labels`` the labels
    it takes as certain there (the uncertain propositions are removed from every cell; where they
    are is x_h). ``succ[i][a]`` lists ``(j, w)``: x_v successor index and its probability per
    placement. ``views[i]`` is the View from x_v ``i``'s cell.
    """

    def __init__(
        self,
        *,
        free: npt.ArrayLike,
        labels: npt.NDArray[np.object_],
        dfa: DFA,
        hidden: Hidden,
        sensor: SensorModel,
        slip: float,
        start: Cell,
        start_state: int | None = None,
    ) -> None:
        self.free = np.array(free, dtype=bool, copy=True)
        self.free.setflags(write=False)
        self.dfa = dfa
        self.hidden = hidden
        self.sensor = sensor
        if not 0.0 <= slip <= 1.0:
            raise MomdpError(f"slip must lie in [0, 1], got {slip!r}")
        self.slip = float(slip)
        self.start = (int(start[0]), int(start[1]))
        rows, cols = self.free.shape
        if not (0 <= self.start[0] < rows and 0 <= self.start[1] < cols and self.free[self.start]):
            raise MomdpError(f"start cell {list(self.start)} is not a free cell of the map")
        for cell in hidden.cells:
            # A candidate may lie in the unknown part (a wall to the planner until sensed).
            if not (0 <= cell[0] < rows and 0 <= cell[1] < cols):
                raise MomdpError(f"candidate cell {list(cell)} is outside the {rows}x{cols} map")
        uncertain = set(hidden.props)
        self._base: dict[Cell, int] = {}
        for r, c in np.argwhere(self.free).tolist():
            names = labels[r, c] if labels is not None else _EMPTY
            self._base[(r, c)] = dfa.letter(set(names) - uncertain)
        self._kidx = {c: k for k, c in enumerate(hidden.cells)}
        self._truth = (
            candidate_classes(hidden, sensor.confusion)
            if sensor.confusion is not None and hidden.props
            else np.zeros((hidden.size, len(hidden.cells)), dtype=np.int64)
        )
        pbits = np.array(
            [1 << dfa.propositions.index(p) if p in dfa.propositions else 0 for p in hidden.props],
            dtype=np.int64,
        )
        # Letter of each candidate cell under each placement: base | uncertain bits there.
        self._cand_letter = {
            c: self._base.get(c, 0) | (hidden.holds[:, k, :].astype(np.int64) * pbits).sum(axis=1)
            if pbits.size
            else np.full(hidden.size, self._base.get(c, 0), dtype=np.int64)
            for c, k in self._kidx.items()
        }
        # The initial x_v depends on x_h only through the start cell's letter.
        self.start_state = dfa.initial if start_state is None else int(start_state)
        q0 = self._next_q(self.start_state, self.start)
        if start_state is not None:
            q0 = np.full(hidden.size, self.start_state, dtype=np.int64)
        self.states: list[tuple[Cell, int]] = []
        self.index: dict[tuple[Cell, int], int] = {}
        self.initial: list[tuple[int, Floats]] = []  # (x_v, P(x_v | h)) at tick 0
        for q in sorted(set(q0.tolist())):
            self.initial.append((self._add((self.start, q)), (q0 == q).astype(float)))
        self.succ: list[list[list[tuple[int, Floats]]]] = []
        i = 0
        while i < len(self.states):
            self.succ.append([self._successors(i, a) for a in ACTIONS])
            i += 1
        self.accepting = np.array([q in dfa.accepting for _, q in self.states], dtype=bool)
        self.rejecting = np.array([q in dfa.rejecting for _, q in self.states], dtype=bool)
        self._views: dict[Cell, View] = {}
        self.views = [self.view(c) for c, _ in self.states]

    # -- construction -------------------------------------------------------------------------
    def _add(self, xv: tuple[Cell, int]) -> int:
        got = self.index.get(xv)
        if got is None:
            got = len(self.states)
            self.index[xv] = got
            self.states.append(xv)
        return got

    def _next_q(self, q: int, cell: Cell) -> npt.NDArray[np.int64]:
        """DFA state after entering ``cell`` from ``q``, per placement."""
        letters = self._cand_letter.get(cell)
        if letters is None:
            return np.full(self.hidden.size, self.dfa.step(q, self._base[cell]), dtype=np.int64)
        row: npt.NDArray[np.int64] = self.dfa.delta[q, letters].astype(np.int64)
        return row

    def _successors(self, i: int, action: str) -> list[tuple[int, Floats]]:
        cell, q = self.states[i]
        n = self.hidden.size
        if q in self.dfa.accepting or q in self.dfa.rejecting:
            return [(i, np.ones(n))]  # absorbing
        dr, dc = MOVES[action]
        target = (cell[0] + dr, cell[1] + dc)
        rows, cols = self.free.shape
        if not (0 <= target[0] < rows and 0 <= target[1] < cols and self.free[target]):
            return [(i, np.ones(n))]
        moved = 1.0 - self.slip
        out: list[tuple[int, Floats]] = []
        if self.slip > 0:
            out.append((i, np.full(n, self.slip)))
        if moved > 0:
            q2 = self._next_q(q, target)
            for qq in sorted(set(q2.tolist())):
                out.append((self._add((target, qq)), (q2 == qq) * moved))
        return out

    def view(self, cell: Cell) -> View:
        got = self._views.get(cell)
        if got is not None:
            return got
        hidden = self.hidden
        if self.sensor.confusion is not None:
            got = self._class_view(cell, self.sensor.confusion)
            self._views[cell] = got
            return got
        pairs, rates = [], []
        info = hidden.informative
        if hidden.props:
            for v in visible(self.free, cell, self.sensor.range):
                k = self._kidx.get(v)
                if k is None:
                    continue
                d2 = (v[0] - cell[0]) ** 2 + (v[1] - cell[1]) ** 2
                for p in range(len(hidden.props)):
                    if not info[k, p]:
                        continue  # a reading that cannot tell placements apart
                    pairs.append((k, p))
                    rates.append(self.sensor.rates(d2))
        if len(pairs) > MAX_VIEW_BITS:
            raise MomdpError(
                f"{len(pairs)} uncertain (cell, label) pairs are in view of {list(cell)}; "
                f"at most {MAX_VIEW_BITS} are supported (fewer candidates or a shorter range)"
            )
        combos = list(itertools.product((0, 1), repeat=len(pairs)))
        bits = np.array(combos, dtype=bool).reshape(len(combos), len(pairs))
        z = np.ones((bits.shape[0], hidden.size))
        for col, ((k, p), (fp, fn)) in enumerate(zip(pairs, rates, strict=True)):
            has = hidden.holds[:, k, p][None, :]
            rep = bits[:, col][:, None]
            z *= np.where(has, np.where(rep, 1.0 - fn, fn), np.where(rep, fp, 1.0 - fp))
        keep = z.max(axis=1) > 0
        got = View(pairs=tuple(pairs), bits=bits[keep], z=z[keep])
        self._views[cell] = got
        return got

    def _class_view(self, cell: Cell, confusion: Confusion) -> View:
        """The View under a confusion table: each visible candidate cell whose class differs
        between placements reports one class; observations are the possible class tuples."""
        truth = self._truth
        matrix = np.array(confusion.matrix)
        exact = np.eye(len(confusion.classes))
        ks, likes, cols = [], [], []
        for v in visible(self.free, cell, self.sensor.range):
            k = self._kidx.get(v)
            if k is None or (truth[:, k] == truth[0, k]).all():
                continue  # not a candidate, or the same class under every placement
            like = (exact if v == cell else matrix)[truth[:, k]]  # [h, reported]; own: exact
            possible = np.flatnonzero(like.max(axis=0) > 0)  # reports some placement allows
            ks.append(k)
            likes.append(like[:, possible])
            cols.append(possible)
        combos = math.prod(len(c) for c in cols)
        if combos > 1 << MAX_VIEW_BITS:
            raise MomdpError(
                f"{combos} class readings are possible in view of {list(cell)}; at most "
                f"{1 << MAX_VIEW_BITS} are supported (fewer candidates or a shorter range)"
            )
        n = self.hidden.size
        z = np.ones((1, n))
        for like in likes:  # row-major over the cells' reports, as itertools.product
            z = (z[:, None, :] * like.T[None, :, :]).reshape(-1, n)
        combos_list = list(itertools.product(*cols))  # [()] when no candidate is in view
        observed = np.array(combos_list, dtype=np.int64).reshape(len(combos_list), len(ks))
        keep = z.max(axis=1) > 0
        return View(
            pairs=tuple((k, -1) for k in ks),
            bits=np.zeros((int(keep.sum()), 0), dtype=bool),
            z=z[keep],
            classes=observed[keep],
        )

    # -- queries ------------------------------------------------------------------------------
    @property
    def num_states(self) -> int:
        return len(self.states)

    def terminal(self, i: int) -> bool:
        return bool(self.accepting[i] or self.rejecting[i])

    def likelihood(self, cell: Cell, readings: Iterable[Reading]) -> Floats:
        """P(these readings | h), see ``likelihood``."""
        return likelihood(self.hidden, self.sensor, cell, readings)

    def letters(self, cell: Cell) -> npt.NDArray[np.int64]:
        """The letter of ``cell`` under each placement (the word's letter on entering it)."""
        got = self._cand_letter.get(cell)
        if got is None:
            return np.full(self.hidden.size, self._base[cell], dtype=np.int64)
        return np.asarray(got, dtype=np.int64)

    def initial_beliefs(self) -> list[tuple[int, float, Floats]]:
        """(x_v, weight, belief) before the tick-0 reading: P(x_v0) and b0 given x_v0."""
        out = []
        for i, w in self.initial:
            joint = self.hidden.prior * w
            mass = float(joint.sum())
            if mass > 0:
                out.append((i, mass, joint / mass))
        return out

    def start_beliefs(self) -> list[tuple[int, float, Floats]]:
        """(x_v, weight, belief) after the tick-0 reading, one per possible first observation."""
        out = []
        for i, mass, b in self.initial_beliefs():
            z = self.views[i].z
            joint = z * b[None, :]
            for row in joint:
                p = float(row.sum())
                if p > 1e-15:
                    out.append((i, mass * p, row / p))
        return out

    def next_q(self, i: int, cell: Cell) -> npt.NDArray[np.int64]:
        """DFA states per placement after entering ``cell`` from x_v ``i`` (for online use)."""
        return self._next_q(self.states[i][1], cell)


def to_drn(model: Momdp, horizon: int | None) -> str:
    """The same MOMDP as a POMDP in Storm's explicit DRN format, for ``Pmax=? [F "goal"]``.

    States are (x_v, x_h, last observation[, steps taken]); a POMDP observation is (x_v, last
    observation[, steps]), so the robot sees x_v and its readings but not x_h. State 0 draws
    (x_h, first observation). Accepting x_v go to one "goal" state; rejecting ones, and with a
    horizon every non-goal state after ``horizon`` moves, go to one absorbing "fail" state.
    """
    index: dict[tuple[int, int, int, int], int] = {}
    order: list[tuple[int, int, int, int]] = []
    goal, fail = 1, 2
    obs_ids: dict[tuple[int, int, int], int] = {}

    def sid(i: int, h: int, o: int, t: int) -> int:
        if model.accepting[i]:
            return goal
        if model.rejecting[i] or (horizon is not None and t >= horizon):
            return fail
        key = (i, h, o, t if horizon is not None else 0)
        got = index.get(key)
        if got is None:
            got = 3 + len(order)
            index[key] = got
            order.append(key)
        return got

    def arrive(i: int, h: int, p: float, t: int, acc: dict[int, float]) -> None:
        z = model.views[i].z[:, h]
        for o in np.flatnonzero(z > 0):
            s = sid(i, h, int(o), t)
            acc[s] = acc.get(s, 0.0) + p * float(z[o])

    init: dict[int, float] = {}
    for i, w in model.initial:
        for h in range(model.hidden.size):
            p = float(model.hidden.prior[h] * w[h])
            if p > 0:
                arrive(i, h, p, 0, init)
    lines = ["@type: POMDP", "@parameters", "", "@reward_models", ""]
    body = ["state 0 {0} init", "\taction init"]
    body += [f"\t\t{s} : {p!r}" for s, p in sorted(init.items())]
    body += ["state 1 {1} goal", "\taction loop", "\t\t1 : 1", "state 2 {2} fail"]
    body += ["\taction loop", "\t\t2 : 1"]
    choices = 3
    head = 0
    while head < len(order):
        i, h, o, t = order[head]
        head += 1
        obs = obs_ids.setdefault((i, o, t), 3 + len(obs_ids))
        body.append(f"state {head + 2} {{{obs}}}")
        for a, name in enumerate(ACTIONS):
            acc: dict[int, float] = {}
            for j, w in model.succ[i][a]:
                if w[h] > 0:
                    arrive(j, h, float(w[h]), t + 1, acc)
            body.append(f"\taction {name}")
            body += [f"\t\t{s} : {p!r}" for s, p in sorted(acc.items())]
            choices += 1
    n = 3 + len(order)
    lines += ["@nr_states", str(n), "@nr_choices", str(choices), "@model"]
    return "\n".join(lines + body) + "\n"
