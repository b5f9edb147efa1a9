"""Max probability of reaching an accepting DFA state in a MOMDP: bounds, gap and policy.

Point-based value iteration (PBVI, Pineau et al.; MOMDP form after Ong et al. 2010): the lower
bound is a set of alpha-vectors over x_h for each x_v (and, for a finite horizon, for each number
of steps to go), backed up at the beliefs reachable from the roots (breadth-first, up to a
budget). Every alpha-vector is the value of a conditional plan, so the lower bound holds at every
belief. The upper bound starts from the fully observable MDP over (x_v, x_h) (a robot that sees
x_h does at least as well) and is tightened by sawtooth-interpolated upper backups at the same
points (Hauskrecht 2000, HSVI). When the exploration covers every reachable belief the two bounds
meet at the roots: the value is exact. The policy is the one-step lookahead on the lower bound,
which achieves at least the lower bound (induction on the steps to go); ties go to the action
with the shortest expected fully observable distance to acceptance, then to ACTIONS order.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tlswarm.agents.momdp.model import ACTIONS, Momdp, MomdpError

_TIE = 1e-9
_CHUNK = 2_000_000  # float elements per temporary array in the vectorised backups


@dataclass(frozen=True, kw_only=True)
class Bounds:
    """Lower and upper bound on the maximum probability at some belief(s), and their gap."""

    lower: float
    upper: float

    @property
    def gap(self) -> float:
        return max(0.0, self.upper - self.lower)


Floats = npt.NDArray[np.float64]  # beliefs, values, alpha-vectors, weights per placement
# Per action: sources, destinations and per-placement weights of every x_v transition.
_Edges = tuple[list[npt.NDArray[np.int64]], list[npt.NDArray[np.int64]], list[Floats]]


def _key(b: Floats) -> bytes:
    return np.round(b, 12).tobytes()


class Solution:
    """A solved MOMDP: bounds at any belief, the policy, and what the exploration covered.

    ``horizon`` None = unbounded (eventually reach). ``k`` in queries = steps to go (ignored
    when unbounded; clipped to the horizon).
    """

    def __init__(self, model: Momdp, horizon: int | None) -> None:
        self.model = model
        self.horizon = horizon
        n, nh = model.num_states, model.hidden.size
        self.points: list[Floats] = [np.zeros((0, nh)) for _ in range(n)]
        self.depth: list[npt.NDArray[np.int64]] = [np.zeros(0, dtype=np.int64) for _ in range(n)]
        self.keys: list[dict[bytes, int]] = [{} for _ in range(n)]
        self.roots: list[tuple[int, float, Floats]] = []
        self.complete = True
        self.iterations = 0
        self.seconds = 0.0
        stages = 1 if horizon is None else horizon + 1
        self.gamma: list[list[Floats]] = [[] for _ in range(stages)]
        self.corner: list[Floats] = []  # per stage: (n, nh) fully observable MDP values
        # per stage and x_v: the upper bound's (points, values), None where none were backed up
        self.upper_pts: list[list[tuple[Floats, Floats] | None]] = [[] for _ in range(stages)]
        self.dist = _distances(model)

    # -- queries ------------------------------------------------------------------------------
    def _stage(self, k: int | None) -> int:
        if self.horizon is None:
            return 0
        k = self.horizon if k is None else k
        return max(0, min(int(k), self.horizon))

    def lower(self, i: int, b: Floats, k: int | None = None) -> float:
        g = self.gamma[self._stage(k)][i]
        return float((g @ np.asarray(b, dtype=float)).max())

    def upper(self, i: int, b: Floats, k: int | None = None) -> float:
        s = self._stage(k)
        return float(_sawtooth(self, s, i, np.asarray(b, dtype=float)[None, :])[0])

    def bounds(
        self, roots: Sequence[tuple[int, float, Floats]] | None = None, k: int | None = None
    ) -> Bounds:
        """Bounds of the weighted roots (default: the roots solved for) at ``k`` steps to go."""
        roots = self.roots if roots is None else roots
        lo = sum(w * self.lower(i, b, k) for i, w, b in roots)
        hi = sum(w * self.upper(i, b, k) for i, w, b in roots)
        return Bounds(lower=float(lo), upper=float(min(1.0, hi)))

    def covers(self, i: int, b: Floats, k: int | None = None) -> bool:
        """True when ``b`` is one of the beliefs backed up at x_v ``i`` (for ``k`` to go)."""
        j = self.keys[i].get(_key(np.asarray(b, dtype=float)))
        if j is None:
            return False
        if self.horizon is None:
            return True
        if k is not None and k > self.horizon:  # solved for fewer steps than are left
            return False
        return int(self.depth[i][j]) <= self.horizon - self._stage(k)

    def lookahead(self, i: int, b: Floats, k: int | None = None) -> Floats:
        """Lower-bound value of each action at (x_v ``i``, belief ``b``) with ``k`` to go."""
        model = self.model
        s = self._stage(k)
        b = np.asarray(b, dtype=float)
        if model.terminal(i) or (self.horizon is not None and s == 0):
            return np.full(len(ACTIONS), float(model.accepting[i]))
        prev = self.gamma[s - 1] if self.horizon is not None else self.gamma[0]
        out = np.zeros(len(ACTIONS))
        for a in range(len(ACTIONS)):
            for j, w in model.succ[i][a]:
                bw = b * w
                if not bw.any():
                    continue
                g = prev[j]
                if g.shape[0] == 1:
                    out[a] += float(bw @ g[0])
                else:
                    x = model.views[j].z * bw[None, :]
                    out[a] += float((x @ g.T).max(axis=1).sum())
        return out

    def action(self, i: int, b: Floats, k: int | None = None) -> str:
        """The policy: best lookahead action; ties to the shortest expected distance."""
        values = self.lookahead(i, b, k)
        best = values.max()
        ties = [a for a in range(len(ACTIONS)) if values[a] >= best - _TIE]
        if len(ties) == 1:
            return ACTIONS[ties[0]]
        b = np.asarray(b, dtype=float)
        cost = []
        for a in ties:
            c = 0.0
            for j, w in self.model.succ[i][a]:
                d = self.dist[j]
                c += float((b * w * np.where(np.isfinite(d), d, 1e6)).sum())
            cost.append(c)
        return ACTIONS[ties[int(np.argmin(cost))]]


def _distances(model: Momdp) -> Floats:
    """Fewest moves from each x_v to an accepting one per placement, ignoring slips (inf: none)."""
    n, nh = model.num_states, model.hidden.size
    d = np.full((n, nh), np.inf)
    d[model.accepting] = 0.0
    edges = [
        (i, j, w > 0)
        for i in range(n)
        for a in range(len(ACTIONS))
        for j, w in model.succ[i][a]
        if j != i
    ]
    if not edges:
        return d
    src = np.array([e[0] for e in edges])
    dst = np.array([e[1] for e in edges])
    pos = np.array([e[2] for e in edges])
    for _ in range(n):
        cand = np.where(pos, d[dst] + 1.0, np.inf)
        new = d.copy()
        np.minimum.at(new, src, cand)
        if np.array_equal(new, d):
            break
        d = new
    return d


def _edges(model: Momdp) -> _Edges:
    """Per action: sources, destinations and per-placement weights of every x_v transition."""
    out_s, out_d, out_w = [], [], []
    nh = model.hidden.size
    for a in range(len(ACTIONS)):
        s, d, w = [], [], []
        for i in range(model.num_states):
            for j, wj in model.succ[i][a]:
                s.append(i)
                d.append(j)
                w.append(wj)
        out_s.append(np.array(s, dtype=np.int64))
        out_d.append(np.array(d, dtype=np.int64))
        out_w.append(np.array(w).reshape(-1, nh))
    return out_s, out_d, out_w


def _mdp_step(model: Momdp, edges: _Edges, v: Floats) -> Floats:
    """One Bellman step of the fully observable MDP on values ``v`` (n, nh)."""
    best = np.zeros_like(v)
    for s, d, w in zip(*edges, strict=True):
        acc = np.zeros_like(v)
        np.add.at(acc, s, w * v[d])
        best = np.maximum(best, acc)
    best[model.accepting] = 1.0
    best[model.rejecting] = 0.0
    return best


def _mdp_reach(model: Momdp) -> Floats:
    """Unbounded fully observable values: 1 where acceptance is reachable (slip < 1), else 0.

    A failed move leaves the robot where it was, so retrying a move along a shortest path
    succeeds with probability 1 whenever slip < 1: max reachability is qualitative here.
    """
    v = model.accepting[:, None] * np.ones((1, model.hidden.size))
    if model.slip >= 1.0:
        return v
    return np.isfinite(_distances(model)).astype(float)


def _explore(sol: Solution, roots: Sequence[tuple[int, float, Floats]], max_beliefs: int) -> None:
    model = sol.model
    frontier: list[tuple[int, Floats, int]] = []
    count = 0
    pts: list[list[Floats]] = [[] for _ in range(model.num_states)]
    dep: list[list[int]] = [[] for _ in range(model.num_states)]

    def add(i: int, b: Floats, depth: int) -> None:
        nonlocal count
        if model.terminal(i):
            return
        key = _key(b)
        got = sol.keys[i].get(key)
        if got is not None:
            dep[i][got] = min(dep[i][got], depth)
            return
        if count >= max_beliefs:
            sol.complete = False
            return
        sol.keys[i][key] = len(pts[i])
        pts[i].append(b)
        dep[i].append(depth)
        count += 1
        frontier.append((i, b, depth))

    for i, _, b in roots:
        add(i, b, 0)
    head = 0
    limit = math.inf if sol.horizon is None else sol.horizon
    while head < len(frontier) and sol.complete:
        i, b, depth = frontier[head]
        head += 1
        if depth + 1 >= limit:  # beliefs with 0 steps to go need no backup
            continue
        for a in range(len(ACTIONS)):
            for j, w in model.succ[i][a]:
                if model.terminal(j):
                    continue
                joint = model.views[j].z * (b * w)[None, :]
                mass = joint.sum(axis=1)
                for row, m in zip(joint, mass, strict=True):
                    if m > 1e-14:
                        add(j, row / m, depth + 1)
    if head < len(frontier):
        sol.complete = False
    for i in range(model.num_states):
        if pts[i]:
            sol.points[i] = np.array(pts[i])
            sol.depth[i] = np.array(dep[i], dtype=np.int64)


def _backup(model: Momdp, i: int, pts: Floats, prev: list[Floats]) -> Floats:
    """Point-based backup at the beliefs ``pts`` of x_v ``i``: one new alpha-vector per point."""
    m, nh = pts.shape
    best = np.full(m, -1.0)
    alphas = np.zeros((m, nh))
    for a in range(len(ACTIONS)):
        alpha = np.zeros((m, nh))
        for j, w in model.succ[i][a]:
            g = prev[j]
            if g.shape[0] == 1:
                alpha += w * g[0]
                continue
            z = model.views[j].z
            step = max(1, _CHUNK // max(1, z.shape[0] * max(g.shape[0], nh)))
            for lo in range(0, m, step):
                pw = pts[lo : lo + step] * w
                x = pw[:, None, :] * z[None, :, :]
                idx = (x @ g.T).argmax(axis=2)
                alpha[lo : lo + step] += w * (g[idx] * z[None, :, :]).sum(axis=1)
        val = (alpha * pts).sum(axis=1)
        better = val > best + 1e-15
        alphas[better] = alpha[better]
        best[better] = val[better]
    return alphas


def _unique(g: Floats) -> Floats:
    return np.unique(np.round(g, 14), axis=0) if g.shape[0] > 1 else g


def _sawtooth(sol: Solution, s: int, j: int, beliefs: Floats) -> Floats:
    """Sawtooth upper bound at x_v ``j``, stage ``s``: corners interpolated through the points."""
    c: Floats = sol.corner[s][j]
    base: Floats = beliefs @ c
    up = sol.upper_pts[s][j] if sol.upper_pts[s] else None
    if up is None or up[0].shape[0] == 0:
        return base
    pts, u = up
    delta = u - pts @ c  # <= 0 for a useful point
    use = delta < 0
    if not use.any():
        return base
    pts, delta = pts[use], delta[use]
    out = base.copy()
    step = max(1, _CHUNK // max(1, pts.shape[0] * pts.shape[1]))
    with np.errstate(divide="ignore", invalid="ignore"):
        for lo in range(0, beliefs.shape[0], step):
            bb = beliefs[lo : lo + step]
            ratio = np.where(pts[None] > 0, bb[:, None, :] / pts[None], np.inf).min(axis=2)
            out[lo : lo + step] += np.minimum(0.0, (ratio * delta[None, :]).min(axis=1))
    return out


def _upper_backup(sol: Solution, s_prev: int, i: int, pts: Floats) -> Floats:
    model = sol.model
    best = np.zeros(pts.shape[0])
    for a in range(len(ACTIONS)):
        total = np.zeros(pts.shape[0])
        for j, w in model.succ[i][a]:
            pw = pts * w
            if model.terminal(j):
                total += pw.sum(axis=1) * float(model.accepting[j])
                continue
            z = model.views[j].z
            joint = pw[:, None, :] * z[None, :, :]  # (m, n_o, nh)
            mass = joint.sum(axis=2)
            flat = joint.reshape(-1, joint.shape[2])
            fm = mass.reshape(-1)
            ok = fm > 1e-15
            vals = np.zeros(fm.shape[0])
            if ok.any():
                vals[ok] = _sawtooth(sol, s_prev, j, flat[ok] / fm[ok, None]) * fm[ok]
            total += vals.reshape(mass.shape).sum(axis=1)
        best = np.maximum(best, total)
    return best


def solve(
    model: Momdp,
    *,
    horizon: int | None,
    roots: Sequence[tuple[int, float, Floats]] | None = None,
    max_beliefs: int = 20_000,
    upper: bool = True,
    tol: float = 1e-10,
    max_iter: int = 2_000,
) -> Solution:
    """Solve for the maximum probability of acceptance within ``horizon`` moves (None: ever).

    ``roots`` are weighted (x_v, weight, belief) starting points (default: the model's start
    beliefs after the tick-0 reading). With ``upper`` False the upper bound is the fully
    observable MDP alone (cheaper).
    """
    if horizon is not None and (isinstance(horizon, bool) or horizon < 0):
        raise MomdpError(f"horizon must be None or an integer >= 0, got {horizon!r}")
    t0 = time.perf_counter()
    sol = Solution(model, horizon)
    sol.roots = list(model.start_beliefs() if roots is None else roots)
    _explore(sol, sol.roots, max_beliefs)
    n, nh = model.num_states, model.hidden.size
    term0 = [np.ones((1, nh)) if model.accepting[i] else np.zeros((1, nh)) for i in range(n)]
    edges = _edges(model)
    if horizon is not None:
        sol.gamma[0] = term0
        sol.corner.append(model.accepting[:, None] * np.ones((1, nh)))
        sol.upper_pts[0] = [None] * n
        for k in range(1, horizon + 1):
            prev = sol.gamma[k - 1]
            cur = list(prev)
            sol.corner.append(_mdp_step(model, edges, sol.corner[k - 1]))
            ups: list[tuple[Floats, Floats] | None] = [None] * n
            for i in range(n):
                if model.terminal(i) or sol.points[i].shape[0] == 0:
                    continue
                sel = sol.depth[i] <= horizon - k
                if not sel.any():
                    continue
                pts = sol.points[i][sel]
                cur[i] = _unique(_backup(model, i, pts, prev))
                if upper:
                    u = np.minimum(_upper_backup(sol, k - 1, i, pts), pts @ sol.corner[k][i])
                    ups[i] = (pts, u)
            sol.gamma[k] = cur
            sol.upper_pts[k] = ups
        sol.iterations = horizon
    else:
        sol.corner.append(_mdp_reach(model))
        gamma = term0
        ups = [None] * n
        sol.upper_pts[0] = ups
        live = [i for i in range(n) if not model.terminal(i) and sol.points[i].shape[0]]
        lo_vals = {i: np.zeros(sol.points[i].shape[0]) for i in live}
        for it in range(1, max_iter + 1):
            new = list(gamma)
            change = 0.0
            for i in live:
                g = _unique(_backup(model, i, sol.points[i], gamma))
                new[i] = g
                v = (sol.points[i] @ g.T).max(axis=1)
                change = max(change, float(np.abs(v - lo_vals[i]).max()))
                lo_vals[i] = v
            gamma = new
            sol.gamma[0] = gamma
            if upper:
                for i in live:
                    pts = sol.points[i]
                    known = ups[i]
                    old = pts @ sol.corner[0][i] if known is None else known[1]
                    u = np.minimum(old, _upper_backup(sol, 0, i, pts))
                    change = max(change, float(np.abs(u - old).max()))
                    ups[i] = (pts, u)
            sol.iterations = it
            if change < tol:
                break
        sol.gamma[0] = gamma
    sol.seconds = time.perf_counter() - t0
    return sol


def mdp_value(model: Momdp, horizon: int | None) -> Floats:
    """Fully observable values per (x_v, x_h): the upper bound's corners (exposed for tests)."""
    if horizon is None:
        return _mdp_reach(model)
    edges = _edges(model)
    v = model.accepting[:, None] * np.ones((1, model.hidden.size))
    for _ in range(horizon):
        v = _mdp_step(model, edges, v)
    return v


def rollout(sol: Solution, h: int, rng: np.random.Generator, *, horizon: int) -> bool:
    """One run of the policy in the discrete model with the true placement ``h``: satisfied?

    The readings and slips are drawn from ``rng`` with the model's own probabilities; the robot
    updates its belief by Bayes' rule and acts by ``sol.action`` with the steps it has left.
    """
    model = sol.model
    prior = model.hidden.prior

    def read(i: int, b: Floats) -> Floats:
        z = model.views[i].z
        o = int(rng.choice(z.shape[0], p=z[:, h] / z[:, h].sum()))
        post: Floats = b * z[o]
        return post / float(post.sum())

    i = next(i for i, w in model.initial if w[h] > 0)
    w0 = dict(model.initial)[i]
    b = read(i, prior * w0 / float((prior * w0).sum()))
    for k in range(horizon, 0, -1):
        if model.terminal(i):
            break
        a = ACTIONS.index(sol.action(i, b, k))
        succ = model.succ[i][a]
        p = np.array([w[h] for _, w in succ])
        pick = int(rng.choice(len(succ), p=p / p.sum()))
        j, w = succ[pick]
        b = b * w
        b = read(j, b / b.sum())
        i = j
    return bool(model.accepting[i])
