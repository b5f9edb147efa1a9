"""Heuristic search value iteration (HSVI2) on a grid MOMDP: bounds tightened where the gap is.

Smith & Simmons 2005 (HSVI2), in the factored MOMDP form of Ong et al. 2010: x_v is observed, so
both bounds live per x_v over the hidden part x_h only. The lower bound is a set of alpha-vectors
per x_v, each the value of a conditional plan; the upper bound is the fully observable MDP at the
corners of the x_h simplex, tightened by sawtooth interpolation through backed-up points. A
trial walks from the root along the action of best upper bound and the observation of largest
weighted excess gap, and backs both bounds up on the way back; trials stop when the root's gap
is at most ``epsilon`` or the budget is spent. Long horizons make the fully observable values
all but equal (the robot that sees x_h almost surely finishes), so near-ties of the upper bound
go to the best lower bound, then to the most likely placement's shortest way (a consistent
heading: expected distances over placements have local minima where trials would oscillate);
a trial is cut at twice the longest fully observable distance from its root, plus slack. Every
other trial plays one placement as the truth, every third breaks near-ties at random (seeded
by the trial count).

Finite horizons are indexed by steps to go ``k``. Reaching an accepting state is monotone in
the steps left (V_k <= V_k+1), so an alpha-vector built for ``s`` steps is a valid lower bound
for every k >= s (its *stage* is recorded: one more than the deepest alpha-vector it uses), and
an upper point backed up for ``s`` steps bounds every k <= s. Without a horizon (None) there is
one stage. The policy is the one-step lookahead on the lower bound; by induction on ``k`` it
achieves at least the lower bound at every belief (docs/momdp.md). Deterministic: the budget is
counted in trials or backups, wall time only when a caller asks for it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from tlswarm.agents.momdp.model import ACTIONS, Momdp, MomdpError
from tlswarm.agents.momdp.plans import MAX_RULES, RULES, UNBOUNDED_STAGES, Plan, build_plan
from tlswarm.agents.momdp.plans import distances as _distances
from tlswarm.agents.momdp.solve import Bounds

Floats = npt.NDArray[np.float64]
Ints = npt.NDArray[np.int64]
Root = tuple[int, float, Floats]  # (x_v, weight, belief)
# A child group of one action: x_v, masses per observation, beliefs, their lower and upper bounds
Kid = tuple[int, Floats, Floats, Floats, Floats]
# One successor x_v of an action, expanded: x_v, P(x_v | h), joint per observation, kept
# masses, their beliefs (Hsvi._expand)
Succ = tuple[int, Floats, Floats, Floats, Floats]
_TIE = 1e-9
_IMPROVE = 1e-12
# solve_start: seeded plans within this of the upper bound are polished by trials of their own
# first (further off, e.g. a plan that crosses a hazard blind, they steer trials down their way)
POLISH_GAP = 0.1
_CORNER_FLOATS = 6_000_000  # corners kept for every stage below this many floats, else a grid


class Hsvi:
    """Bounds on the maximum probability of acceptance, improved by ``improve`` (HSVI trials).

    ``horizon`` None = unbounded (eventually). ``k`` in queries is the number of steps to go
    (ignored when unbounded). Instances grow in place; ``copy`` gives an independent one that
    shares the (immutable) arrays, for a pure caller that must not change an older state.
    """

    def __init__(self, model: Momdp, *, horizon: int | None, plan: Plan | None = None) -> None:
        if horizon is not None and (isinstance(horizon, bool) or int(horizon) < 0):
            raise MomdpError(f"horizon must be None or an integer >= 0, got {horizon!r}")
        self.model = model
        self.horizon = None if horizon is None else int(horizon)
        n, nh = model.num_states, model.hidden.size
        self.accept = model.accepting.astype(float)
        self.terminal = model.accepting | model.rejecting
        self.alphas: list[Floats] = [np.zeros((1, nh)) for _ in range(n)]
        self.alpha_stage: list[Ints] = [np.zeros(1, dtype=np.int64) for _ in range(n)]
        self.points: list[Floats] = [np.zeros((0, nh)) for _ in range(n)]
        self.values: list[Floats] = [np.zeros(0) for _ in range(n)]
        self.point_stage: list[Ints] = [np.zeros(0, dtype=np.int64) for _ in range(n)]
        # A complete plan's exact values (agents/momdp/plans.py): alpha-vectors of every stage.
        self.plan = plan
        self.trials = 0
        self.backups = 0
        self.added = 0  # alpha-vectors and upper points added so far
        self.seconds = 0.0
        self._dist: Floats | None = None
        self._stages, self._corners = _corners(model, self.horizon)
        # stage k -> index of the first stored corner stage >= k
        last = int(self._stages[-1])
        self._corner_of: list[int] = np.searchsorted(
            self._stages, np.arange(last + 1), side="left"
        ).tolist()

    def copy(self) -> Hsvi:
        other = object.__new__(Hsvi)
        other.__dict__.update(self.__dict__)
        for name in ("alphas", "alpha_stage", "points", "values", "point_stage"):
            setattr(other, name, list(getattr(self, name)))
        return other

    # -- stages -------------------------------------------------------------------------------
    def stage(self, k: int | None) -> int:
        """The stage of ``k`` steps to go: k clipped to [0, horizon]; 0 when unbounded."""
        if self.horizon is None:
            return 0
        return self.horizon if k is None else max(0, min(int(k), self.horizon))

    def _below(self, k: int) -> int:
        """Steps to go after one move from stage ``k``."""
        return 0 if self.horizon is None else k - 1

    def _plan_stage(self, k: int) -> int:
        """The plan's stage serving ``k`` steps to go (unbounded: its last, a lower bound on
        P(eventually))."""
        assert self.plan is not None
        return self.plan.last if self.horizon is None else k

    def corner(self, k: int) -> Floats:
        """Fully observable values (n, nh) bounding V_k from above (the next stored stage)."""
        of = self._corner_of
        return self._corners[of[k] if 0 <= k < len(of) else of[0 if k < 0 else -1]]

    # -- bounds at many beliefs of one x_v ----------------------------------------------------
    def lower_many(self, j: int, beliefs: Floats, k: int) -> Floats:
        if self.terminal[j]:
            return np.full(beliefs.shape[0], self.accept[j])
        if self.horizon is not None and k <= 0:
            return np.zeros(beliefs.shape[0])
        a = self.alphas[j][self.alpha_stage[j] <= k]
        out: Floats = (beliefs @ a.T).max(axis=1)
        if self.plan is not None and self.plan.nodes_of[j].size:
            out = np.maximum(out, (beliefs @ self.plan.at(j, self._plan_stage(k))[0].T).max(axis=1))
        return out

    def upper_many(self, j: int, beliefs: Floats, k: int) -> Floats:
        if self.terminal[j]:
            return np.full(beliefs.shape[0], self.accept[j])
        if self.horizon is not None and k <= 0:
            return np.zeros(beliefs.shape[0])
        c = self.corner(k)[j]
        base: Floats = beliefs @ c
        if not self.points[j].shape[0]:
            return np.minimum(base, 1.0)
        sel = self.point_stage[j] >= k
        if not sel.any():
            return np.minimum(base, 1.0)
        pts = self.points[j][sel]
        delta = self.values[j][sel] - pts @ c
        use = delta < 0
        if not use.any():
            return np.minimum(base, 1.0)
        pts, delta = pts[use], delta[use]
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(pts[None] > 0, beliefs[:, None, :] / pts[None], np.inf).min(axis=2)
        out: Floats = base + np.minimum(0.0, (ratio * delta[None, :]).min(axis=1))
        return np.minimum(out, 1.0)

    def lower(self, i: int, b: Floats, k: int | None = None) -> float:
        return float(self.lower_many(i, np.asarray(b, dtype=float)[None, :], self.stage(k))[0])

    def upper(self, i: int, b: Floats, k: int | None = None) -> float:
        return float(self.upper_many(i, np.asarray(b, dtype=float)[None, :], self.stage(k))[0])

    def bounds(self, roots: Sequence[Root], k: int | None = None) -> Bounds:
        lo = sum(w * self.lower(i, b, k) for i, w, b in roots)
        hi = sum(w * self.upper(i, b, k) for i, w, b in roots)
        # Both are exact at convergence; rounding may leave them a few ulps crossed.
        return Bounds(lower=float(lo), upper=float(max(lo, min(1.0, hi))))

    # -- one step of the belief MDP -----------------------------------------------------------
    def children(self, i: int, b: Floats, a: int) -> list[tuple[int, Floats, Floats]]:
        """Per successor x_v ``j`` of action ``a``: (j, masses per observation, beliefs)."""
        return [(j, m, beliefs) for j, _, _, m, beliefs in self._expand(i, b)[a] if m.size]

    def _expand(self, i: int, b: Floats) -> list[list[Succ]]:
        """Per action, per successor x_v ``j``: (j, P(j | h), the joint z_j(o, h) b(h) w(h)
        of every observation (a terminal ``j``: one row), the kept masses (> 1e-15; terminal:
        > 0) and their beliefs). A trial expands a node once, for its choice on the way down
        and its backup on the way back (only the bounds below change in between)."""
        model = self.model
        out: list[list[Succ]] = []
        # A constant P(j | h) (a slip, a blocked move) gives the same arrays for every action
        # that has it: computed once, shared (bounds below are computed once per array).
        shared: dict[tuple[int, float], Succ] = {}
        for a in range(len(ACTIONS)):
            row: list[Succ] = []
            for j, w in model.succ[i][a]:
                c = float(w[0])
                key = (j, c) if (w == c).all() else None
                got = None if key is None else shared.get(key)
                if got is None:
                    bw = b * w
                    if self.terminal[j]:
                        joint = bw[None, :]
                        mass = joint.sum(axis=1)
                        keep = mass > 0
                    else:
                        joint = model.views[j].z * bw[None, :]
                        mass = joint.sum(axis=1)
                        keep = mass > 1e-15
                    m = mass[keep]
                    got = (j, w, joint, m, joint[keep] / m[:, None])
                    if key is not None:
                        shared[key] = got
                row.append(got)
            out.append(row)
        return out

    def _q(self, i: int, b: Floats, k: int) -> tuple[Floats, Floats, list[list[Kid]]]:
        """Lower and upper Q-values of every action and the children with their bounds."""
        return self._q_of(self._expand(i, b), k)

    def _q_of(self, ex: list[list[Succ]], k: int) -> tuple[Floats, Floats, list[list[Kid]]]:
        kb = self._below(k)
        qlo, qup = np.zeros(len(ACTIONS)), np.zeros(len(ACTIONS))
        kids: list[list[Kid]] = []
        done: dict[int, Kid] = {}  # id(beliefs) -> its kid: shared successors once
        for a, succ in enumerate(ex):
            row: list[Kid] = []
            for j, _, _, mass, beliefs in succ:
                if not mass.size:
                    continue
                kid = done.get(id(beliefs))
                if kid is None:
                    lo = self.lower_many(j, beliefs, kb)
                    up = np.maximum(self.upper_many(j, beliefs, kb), lo)
                    kid = done[id(beliefs)] = (j, mass, beliefs, lo, up)
                qlo[a] += float(mass @ kid[3])
                qup[a] += float(mass @ kid[4])
                row.append(kid)
            kids.append(row)
        return qlo, qup, kids

    def lookahead(self, i: int, b: Floats, k: int | None = None) -> Floats:
        """Lower-bound value of each action at (x_v ``i``, belief ``b``) with ``k`` to go."""
        s = self.stage(k)
        if self.terminal[i] or (self.horizon is not None and s == 0):
            return np.full(len(ACTIONS), self.accept[i])
        return self._q(i, np.asarray(b, dtype=float), s)[0]

    def action(self, i: int, b: Floats, k: int | None = None) -> str:
        """The policy: best lookahead on the lower bound; ties to the best lookahead with
        fewer steps to go (half, a quarter, ...), then the shortest expected fully observable
        distance to acceptance, then ACTIONS order."""
        values = self.lookahead(i, b, k)
        ties = [a for a in range(len(ACTIONS)) if values[a] >= values.max() - _TIE]
        s = self.stage(k)
        while len(ties) > 1 and self.horizon is not None and s > 1:
            # Long horizons round values to 1 (waiting in place then ties with heading on,
            # and a robot could wait until the run ends); with fewer steps left the value
            # of time shows. Any tie keeps the guarantee (within _TIE).
            s //= 2
            fewer = self.lookahead(i, b, s)
            top = max(fewer[a] for a in ties)
            ties = [a for a in ties if fewer[a] >= top - _TIE]
        if len(ties) == 1:
            return ACTIONS[ties[0]]
        if self._dist is None:
            self._dist = _distances(self.model)
        dist = self._dist
        b = np.asarray(b, dtype=float)
        cost = []
        for a in ties:
            c = 0.0
            for j, w in self.model.succ[i][a]:
                d = dist[j]
                c += float((b * w * np.where(np.isfinite(d), d, 1e6)).sum())
            cost.append(c)
        return ACTIONS[ties[int(np.argmin(cost))]]

    # -- backups ------------------------------------------------------------------------------
    def backup(self, i: int, b: Floats, k: int, ex: list[list[Succ]] | None = None) -> None:
        """Point-based backup of both bounds at (x_v ``i``, belief ``b``, ``k`` to go): a new
        alpha-vector where it beats the lower bound at ``b``, a new upper point where the
        backed-up upper value is below the sawtooth's. ``ex``: ``_expand(i, b)`` if known."""
        if self.terminal[i] or (self.horizon is not None and k <= 0):
            return
        self.backups += 1
        model = self.model
        kb = self._below(k)
        dead = self.horizon is not None and kb <= 0  # non-terminal successors are worth 0
        best_val, best_alpha, best_stage, best_up = -1.0, np.zeros(0), 0, 0.0
        vectors: dict[int, tuple[Floats, Ints]] = {}  # x_v -> its vectors of stage <= kb
        parts: dict[int, tuple[Floats, int, float]] = {}  # id(joint) -> its share, once
        for succ in self._expand(i, b) if ex is None else ex:
            alpha = np.zeros(model.hidden.size)
            stage, up = 0, 0.0
            for j, w, joint, mass, beliefs in succ:
                if self.terminal[j]:
                    alpha += w * self.accept[j]
                    up += float(joint.sum()) * self.accept[j]
                    continue
                if dead:
                    continue
                part = parts.get(id(joint))
                if part is None:
                    got = vectors.get(j)
                    if got is None:
                        sel = self.alpha_stage[j] <= kb
                        g, gs = self.alphas[j][sel], self.alpha_stage[j][sel]
                        if self.plan is not None and self.plan.nodes_of[j].size:
                            pv, ps = self.plan.at(j, self._plan_stage(kb))
                            g, gs = np.vstack([g, pv]), np.append(gs, np.full(len(pv), ps))
                        got = vectors[j] = (g, gs)
                    g, gs = got
                    idx = (joint @ g.T).argmax(axis=1)
                    u = float(mass @ self.upper_many(j, beliefs, kb)) if mass.size else 0.0
                    part = (model.views[j].z * g[idx]).sum(axis=0), int(gs[idx].max()), u
                    parts[id(joint)] = part
                alpha += w * part[0]
                stage = max(stage, part[1])
                up += part[2]
            val = float(alpha @ b)
            if val > best_val + 1e-15:
                best_val, best_alpha, best_stage = val, alpha, stage
            best_up = max(best_up, up)
        if best_val > self.lower_many(i, b[None, :], k)[0] + _IMPROVE:
            stage = 0 if self.horizon is None else min(k, best_stage + 1)
            # Drop vectors the new one dominates everywhere and at every stage they serve
            # (never the zero vector of stage 0, kept so every stage has one).
            old, olds = self.alphas[i], self.alpha_stage[i]
            keep = ~((old <= best_alpha[None, :]).all(axis=1) & (olds >= stage))
            keep[0] = True
            self.alphas[i] = np.vstack([old[keep], best_alpha[None, :]])
            self.alpha_stage[i] = np.append(olds[keep], stage)
            self.added += 1
        if best_up < self.upper_many(i, b[None, :], k)[0] - _IMPROVE:
            self.points[i] = np.vstack([self.points[i], b[None, :]])
            self.values[i] = np.append(self.values[i], best_up)
            self.point_stage[i] = np.append(self.point_stage[i], k)
            self.added += 1

    # -- trials -------------------------------------------------------------------------------
    def _expected_distance(self, i: int, b: Floats, a: int) -> float:
        if self._dist is None:
            self._dist = _distances(self.model)
        c = 0.0
        for j, w in self.model.succ[i][a]:
            d = self._dist[j]
            c += float((b * w * np.where(np.isfinite(d), d, 1e6)).sum())
        return c

    def _trial_action(
        self,
        i: int,
        b: Floats,
        qlo: Floats,
        qup: Floats,
        truth: int | None = None,
        explore: np.random.Generator | None = None,
    ) -> int:
        """HSVI's action: the best upper Q; near-ties (long horizons make the fully observable
        values all but equal) go to the best lower Q, then the shortest expected distance; in
        an exploring trial, to a random one (so that waiting and reading gets tried too)."""
        ties = [a for a in range(len(ACTIONS)) if qup[a] >= qup.max() - _TIE]
        if len(ties) == 1:
            return ties[0]
        if explore is not None:
            # Half the time wait (a blocked move: one more reading from here), else any tie.
            stays = [a for a in ties if all(j == i for j, _ in self.model.succ[i][a])]
            if stays and explore.random() < 0.25:
                return stays[int(explore.integers(len(stays)))]
            return ties[int(explore.integers(len(ties)))]
        top = max(qlo[a] for a in ties)
        ties = [a for a in ties if qlo[a] >= top - _TIE]
        if len(ties) == 1:
            return ties[0]
        # The most likely placement's distance: a consistent heading (an expected distance
        # over placements can have local minima, where the trials would oscillate).
        h = int(np.argmax(b)) if truth is None else truth
        if self._dist is None:
            self._dist = _distances(self.model)
        dist = self._dist

        def mls(a: int) -> tuple[float, float, int]:
            d = sum(float(w[h]) * min(float(dist[j, h]), 1e6) for j, w in self.model.succ[i][a])
            return (d, self._expected_distance(i, b, a), a)

        return min(ties, key=mls)

    def trial(
        self,
        i: int,
        b: Floats,
        k: int,
        epsilon: float,
        max_depth: int,
        h: int | None = None,
        explore: np.random.Generator | None = None,
    ) -> int:
        """One HSVI trial from (i, b, k): walk down where the excess gap is, back up the path.
        With a placement ``h`` the trial plays it as the truth: successors and readings are
        weighed by their probability under ``h`` (times the excess gap), and the heading is
        ``h``'s shortest way (the most likely reading would otherwise keep contradicting the
        nearest candidate, and the trial circle between candidates). Returns its depth."""
        path: list[tuple[int, Floats, int, list[list[Succ]]]] = []
        while len(path) < max_depth:
            if self.terminal[i] or (self.horizon is not None and k <= 0):
                break
            ex = self._expand(i, b)
            path.append((i, b, k, ex))
            qlo, qup, kids = self._q_of(ex, k)
            if qup.max() - self.lower_many(i, b[None, :], k)[0] <= epsilon:
                break
            a = self._trial_action(i, b, qlo, qup, explore=explore)
            pick, excess = None, 0.0
            for j, mass, beliefs, lo, up in kids[a]:
                if self.terminal[j]:
                    continue
                # P(j, o | h) = b'(h) P(j, o) / b(h): the child's weight were h true
                weight = mass if h is None else beliefs[:, h] * mass / max(float(b[h]), 1e-300)
                score = weight * (up - lo - epsilon)
                o = int(np.argmax(score))
                if score[o] > excess:
                    pick, excess = (j, beliefs[o]), float(score[o])
            if pick is None:
                break
            i, b, k = pick[0], pick[1], self._below(k)
        for node in reversed(path):
            self.backup(*node)
        self.trials += 1
        return len(path)

    def improve(
        self,
        roots: Sequence[Root],
        *,
        k: int | None = None,
        epsilon: float = 0.01,
        max_trials: int = 10_000,
        max_depth: int | None = None,
        max_backups: int | None = None,
        seconds: float | None = None,
        on_trial: Callable[[Hsvi], None] | None = None,
        stop: Callable[[], bool] | None = None,
    ) -> Hsvi:
        """Run trials from the weighted ``roots`` (the one of largest weighted gap first) until
        their gap is at most ``epsilon``, ``max_trials`` trials, ``max_backups`` backups (both
        deterministic budgets; the trial under way is finished), ``stop()`` says so after a
        trial, or ``seconds`` (wall clock: only for benchmarks, it makes the result
        machine-dependent)."""
        t0 = time.perf_counter()
        backups0 = self.backups
        s = self.stage(k)
        if self._dist is None:
            self._dist = _distances(self.model)
        d = self._dist[[i for i, _, _ in roots]]
        far = int(d[np.isfinite(d)].max()) if np.isfinite(d).any() else 0
        if max_depth is None:
            # Trials that wander (long horizons leave the upper bound flat) are cut at twice
            # the longest fully observable distance from a root, plus slack for slips.
            max_depth = 2 * far + 32
            if self.horizon is not None:
                max_depth = min(max_depth, s + 1)
        # Every other trial plays one placement as the truth: the likeliest, discounted by how
        # often it was played (deterministic, so every placement gets its turn); the others
        # follow HSVI's largest excess gap.
        uses = np.zeros(self.model.hidden.size)
        still, before, added = 0, -1.0, self.added
        for n in range(max_trials):
            gaps = [w * (self.upper(i, b, s) - self.lower(i, b, s)) for i, w, b in roots]
            if sum(gaps) <= epsilon:
                break
            # Trials that leave the root's gap as it was and add nothing anywhere (every child
            # within epsilon) are given up after every placement had its turn. (Trials that
            # add vectors deep down go on: a seeded lower bound is beaten at the root only
            # once a whole better plan is backed up.)
            still = still + 1 if sum(gaps) == before and self.added == added else 0
            before, added = sum(gaps), self.added
            if still > max(self.model.hidden.size + 2, 12):
                break
            i, _, b = roots[int(np.argmax(gaps))]
            b = np.asarray(b, dtype=float)
            h: int | None = None
            if n % 2:
                h = int(np.argmax(np.where(b > 0, b / (1.0 + uses), -1.0)))
                uses[h] += 1
            # Every third trial breaks near-ties at random, seeded by the trial count (so the
            # bounds stay a function of the inputs).
            rng = np.random.default_rng(self.trials) if n % 3 == 2 else None
            self.trial(i, b, s, epsilon, max_depth, h, rng)
            if on_trial is not None:
                on_trial(self)
            spent = max_backups is not None and self.backups - backups0 >= max_backups
            if (
                spent
                or (stop is not None and stop())
                or (seconds is not None and time.perf_counter() - t0 > seconds)
            ):
                break
        self.seconds += time.perf_counter() - t0
        return self


def _corners(model: Momdp, horizon: int | None) -> tuple[Ints, list[Floats]]:
    """The fully observable MDP values per stage (or on a grid of stages when they would not
    fit): V_k of the robot that sees x_h, an upper bound on the MOMDP's V_k."""
    n, nh = model.num_states, model.hidden.size
    acc = model.accepting[:, None] * np.ones((1, nh))
    if horizon is None:
        if model.slip >= 1.0:
            return np.zeros(1, dtype=np.int64), [acc]
        return np.zeros(1, dtype=np.int64), [np.isfinite(_distances(model)).astype(float)]
    mats = _action_matrices(model)
    keep_every = 1
    if (horizon + 1) * n * nh > _CORNER_FLOATS:
        keep_every = int(np.ceil((horizon + 1) * n * nh / _CORNER_FLOATS))
    stages, corners = [0], [acc]
    v = acc.reshape(-1, order="F")  # placement-major blocks: index h * n + i
    acc_f = model.accepting.astype(bool)
    rej_f = model.rejecting.astype(bool)
    acc_mask = np.tile(acc_f, nh)
    rej_mask = np.tile(rej_f, nh)
    size = n * nh
    for k in range(1, horizon + 1):
        nxt = (mats @ v).reshape(len(ACTIONS), size).max(axis=0)
        nxt[acc_mask] = 1.0
        nxt[rej_mask] = 0.0
        if np.array_equal(nxt, v):
            # A fixed point of the (deterministic) Bellman step: V_{k-1} = V_k = ... = V_H.
            if stages[-1] == k - 1:
                stages[-1] = horizon
            else:
                stages.append(horizon)
                corners.append(v.reshape(n, nh, order="F").copy())
            break
        v = nxt
        # Stages between two stored ones use the next stored one (V is monotone in k).
        if k % keep_every == 0 or k == horizon or k < 64:
            stages.append(k)
            corners.append(v.reshape(n, nh, order="F").copy())
    return np.array(stages, dtype=np.int64), corners


def _action_matrices(model: Momdp) -> sp.csr_matrix:
    """The actions' block-diagonal (one block per placement) x_v transition matrices, stacked
    (action-major rows), so that one product gives every action's Q-values."""
    n, nh = model.num_states, model.hidden.size
    out = []
    for a in range(len(ACTIONS)):
        rows, cols, vals = [], [], []
        for i in range(n):
            for j, w in model.succ[i][a]:
                nz = np.flatnonzero(w > 0)
                rows.append(nz * n + i)
                cols.append(nz * n + j)
                vals.append(w[nz])
        r = np.concatenate(rows) if rows else np.zeros(0, dtype=np.int64)
        c = np.concatenate(cols) if cols else np.zeros(0, dtype=np.int64)
        v = np.concatenate(vals) if vals else np.zeros(0)
        out.append(sp.csr_matrix((v, (r, c)), shape=(n * nh, n * nh)))
    stacked: sp.csr_matrix = sp.vstack(out).tocsr()
    return stacked


class Bounded(Protocol):
    """Anything with bounds at weighted roots (an ``Hsvi``, a ``Joined``)."""

    def bounds(self, roots: Sequence[Root], k: int | None = None) -> Bounds: ...


class Joined:
    """The bounds of two solvers of one model taken together: per root the larger lower and
    the smaller upper bound (both hold, so their union does)."""

    def __init__(self, one: Hsvi, other: Hsvi) -> None:
        self.one, self.other = one, other

    def bounds(self, roots: Sequence[Root], k: int | None = None) -> Bounds:
        lo = hi = 0.0
        for i, w, b in roots:
            lo += w * max(self.one.lower(i, b, k), self.other.lower(i, b, k))
            hi += w * min(self.one.upper(i, b, k), self.other.upper(i, b, k))
        return Bounds(lower=float(lo), upper=float(max(lo, min(1.0, hi))))


def seeded(model: Momdp, roots: Sequence[Root], *, horizon: int | None, rules: int = RULES) -> Hsvi:
    """A solver whose lower bound starts from the complete plans of agents/momdp/plans.py
    (``rules`` of them, built from ``roots``) instead of 0."""
    stages = UNBOUNDED_STAGES if horizon is None else int(horizon)
    return Hsvi(model, horizon=horizon, plan=build_plan(model, roots, stages, rules=rules))


def solve_start(
    model: Momdp,
    roots: Sequence[Root],
    *,
    horizon: int | None,
    epsilon: float,
    max_backups: int,
    seconds: float | None = None,
    on_trial: Callable[[Bounded], None] | None = None,
) -> Hsvi:
    """The robot's first solve: the seeded plans (a third where the two leave a gap above
    ``epsilon`` and it raises the bound); within ``POLISH_GAP`` of the upper bound, half the
    budget on trials of the seeded solver itself; then (or at once, further off) half the
    rest on plain HSVI trials (guided by their own vectors: a seeded lower bound steers
    trials down the plan's way, past plans that read and wait, e.g. before crossing a hazard
    candidate), whose vectors and upper points join the seeded solver's, then the rest on
    the seeded solver (which mixes both). Every joined vector is a backup of vectors of its
    own set, a subset of the union, so the lookahead policy still achieves the bound."""
    t0 = time.perf_counter()
    sol = seeded(model, roots, horizon=horizon)
    k = None if horizon is None else horizon
    if on_trial is not None:
        on_trial(sol)
    if sum(w * (sol.upper(i, b, k) - sol.lower(i, b, k)) for i, w, b in roots) <= epsilon:
        return sol
    # Short runs (the horizon binds): a third plan, most probable placement per move first,
    # kept only where it raises the start bound (elsewhere the solver and its policy stay
    # exactly the two plans').
    more = seeded(model, roots, horizon=horizon, rules=MAX_RULES)
    if more.bounds(roots, k).lower > sol.bounds(roots, k).lower + _IMPROVE:
        sol = more
        if on_trial is not None:
            on_trial(sol)
        if sum(w * (sol.upper(i, b, k) - sol.lower(i, b, k)) for i, w, b in roots) <= epsilon:
            return sol
    fresh = sol.copy()  # before any trial: the plain phase starts from zero vectors
    budget, half = max_backups, None if seconds is None else seconds / 2
    gap = sum(w * (sol.upper(i, b, k) - sol.lower(i, b, k)) for i, w, b in roots)
    if gap <= POLISH_GAP:
        # Plans this close only need polishing: trials on the seeded solver itself go first
        # (a plain phase from zero spent seconds rebuilding what the plans already give).
        sol.improve(
            roots, epsilon=epsilon, max_backups=max_backups // 2, seconds=half, on_trial=on_trial
        )
        if sum(w * (sol.upper(i, b, k) - sol.lower(i, b, k)) for i, w, b in roots) <= epsilon:
            return sol
        budget = max_backups - sol.backups
        left = None if seconds is None else max(0.0, seconds - (time.perf_counter() - t0))
        half = None if left is None else left / 2
    plain = fresh
    plain.plan = None
    # The union's bounds are known before the join (the lower bound is a max over vectors,
    # and the sawtooth a min over points): stop as soon as they meet epsilon.
    both = Joined(plain, sol)
    plain.improve(
        roots,
        epsilon=epsilon,
        max_backups=budget // 2,
        seconds=half,
        on_trial=None if on_trial is None else lambda _: on_trial(both),
        stop=lambda: both.bounds(roots, k).gap <= epsilon,
    )
    for j in range(model.num_states):
        if plain.alphas[j].shape[0] > 1:
            sol.alphas[j] = np.vstack([sol.alphas[j], plain.alphas[j][1:]])
            sol.alpha_stage[j] = np.append(sol.alpha_stage[j], plain.alpha_stage[j][1:])
        if plain.points[j].shape[0]:
            sol.points[j] = np.vstack([sol.points[j], plain.points[j]])
            sol.values[j] = np.append(sol.values[j], plain.values[j])
            sol.point_stage[j] = np.append(sol.point_stage[j], plain.point_stage[j])
    sol.trials += plain.trials
    sol.backups += plain.backups
    sol.added += plain.added
    if on_trial is not None:
        on_trial(sol)
    left = None if seconds is None else max(0.0, seconds - (time.perf_counter() - t0))
    rest = budget - plain.backups
    if rest > 0 and (left is None or left > 0):
        sol.improve(roots, epsilon=epsilon, max_backups=rest, seconds=left, on_trial=on_trial)
    return sol


def solve_hsvi(
    model: Momdp,
    *,
    horizon: int | None,
    roots: Sequence[Root] | None = None,
    epsilon: float = 0.01,
    max_trials: int = 200,
    seconds: float | None = None,
    on_trial: Callable[[Hsvi], None] | None = None,
    plan: bool = True,
) -> tuple[Hsvi, list[Root]]:
    """Bounds for the weighted ``roots`` (default: the start beliefs after the tick-0 reading)
    with ``horizon`` steps to go (None: unbounded), the lower bound seeded with the complete
    plan unless ``plan`` is False; returns the solver and the roots."""
    rts = list(model.start_beliefs() if roots is None else roots)
    solver = seeded(model, rts, horizon=horizon) if plan else Hsvi(model, horizon=horizon)
    solver.improve(rts, epsilon=epsilon, max_trials=max_trials, seconds=seconds, on_trial=on_trial)
    return solver, rts
