"""Long-run averages by iteration with proven bounds: MEC gains and MEC-quotient stopping."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg  # noqa: F401  (sp.linalg.spsolve)
from scipy.sparse.csgraph import connected_components

from tlswarm.agents.ctmdp.model import CTMDP, Floats, Ints, Mask
from tlswarm.core.errors import RuntimeFailure

# After CLASS_FIRST_CHECK value-iteration steps, and again each time the count doubles, the
# greedy policy's closed classes of at most CLASS_MAX_STATES states are solved exactly (one
# sparse LU each) for a tighter lower bound on the gain. Doubling keeps the LU work within a
# log factor; most DICE objectives converge before the first check (under 1200 steps).
CLASS_FIRST_CHECK = 2000
CLASS_MAX_STATES = 20000


def mec_gain_iterate(model: CTMDP, ks: Ints, reward: Mask, tol: float) -> tuple[float, float, Ints]:
    """Gain of one MEC (pairs ks, all inside it) by relative value iteration with proven bounds.

    Uniformised at rate q > max E (a self-loop everywhere makes the chain aperiodic), the
    Bellman step of the discrete-time average-reward MDP is v += d / q with, per state,
    d(s) = max_a [r(s) + sum_s' R(s, a, s') (v(s') - v(s))]. For any v,
    min_s d(s) <= g* <= max_s d(s) (Odoni 1969; Puterman 1994, Thm. 8.5.5) - the optimal gain
    of a MEC is one number, the MEC being communicating - and the policy greedy in d has a
    gain >= min_s d(s) in every state (its limiting matrix is stochastic and P* d_pi = g_pi).
    min d can lag far behind (states far from the best recurrent class of a large MEC, near
    ties), so from time to time the exact gain of the greedy policy's best small
    closed class is a second lower bound; the MEC's states are then steered into that class.
    Returns (midpoint, half-width, chosen pair per MEC state).
    """
    states = model.pair_state[ks]
    mstates, starts = np.unique(states, return_index=True)
    idx = np.full(model.n_states, -1, dtype=np.int64)
    idx[mstates] = np.arange(mstates.size)
    rates = model.rates[ks].tocsr()
    # inside pairs only jump inside the MEC: remap columns to local indices
    loc = sp.csr_matrix(
        (rates.data, idx[rates.indices], rates.indptr), shape=(ks.size, mstates.size)
    )
    src = idx[states]
    exits = model.exit_rates[ks]
    gain_rate = reward[states].astype(np.float64)
    q = 1.1 * float(exits.max())
    v = np.zeros(mstates.size)
    max_steps = 2_000_000
    next_check = CLASS_FIRST_CHECK
    for step in range(max_steps):
        d_pair = gain_rate + loc @ v - exits * v[src]
        d = np.maximum.reduceat(d_pair, starts)
        lo, hi = float(d.min()), float(d.max())
        if hi - lo <= tol:
            break
        if step == next_check:
            next_check *= 2
            pick = _greedy_local(d_pair, d, src)
            gain, members = _best_closed_class(loc, exits, gain_rate, pick)
            if -tol <= hi - gain <= tol:  # above hi would contradict the proven bound
                gain = min(gain, hi)
                choice = _steer_local(loc, src, pick, members)
                return 0.5 * (gain + hi), 0.5 * (hi - gain), ks[choice]
            if members.all() and gain <= hi:
                # one closed class: go on from the policy's own relative values (a policy
                # iteration step); the bounds hold for any v, so this keeps them sound
                v = _bias(loc, exits, gain_rate, pick, gain)
                continue
        v += d / q
        v -= v[0]  # relative values: keep v bounded
    else:
        raise RuntimeFailure(
            f"long-run value iteration on a MEC of {mstates.size} states did not reach width "
            f"{tol:g} in {max_steps} steps (width {hi - lo:.3g})"
        )
    return 0.5 * (lo + hi), 0.5 * (hi - lo), ks[_greedy_local(d_pair, d, src)]


def _greedy_local(d_pair: Floats, d: Floats, src: Ints) -> Ints:
    """Per local state, the first of its pairs attaining d(s) (pairs grouped by state)."""
    hit = np.flatnonzero(d_pair >= d[src])
    _, first = np.unique(src[hit], return_index=True)
    return hit[first]


def _best_closed_class(
    loc: sp.csr_matrix, exits: Floats, gain_rate: Floats, pick: Ints
) -> tuple[float, Mask]:
    """Best exact gain over the closed classes (bottom SCCs) of the policy ``pick`` with at
    most CLASS_MAX_STATES states each: the stationary distribution of each by a sparse solve.
    Returns (-inf, empty mask) when there is none that small."""
    n = loc.shape[1]
    chain = loc[pick].tocsr()  # row s: the rates of state s's chosen pair
    n_comp, comp = connected_components(chain, directed=True, connection="strong")
    coo = chain.tocoo()
    leaves = comp[coo.row] != comp[coo.col]
    closed = np.ones(n_comp, dtype=bool)
    closed[comp[coo.row[leaves]]] = False
    size = np.bincount(comp, minlength=n_comp)
    best, best_members = -np.inf, np.zeros(n, dtype=bool)
    for c in np.flatnonzero(closed & (size <= CLASS_MAX_STATES)):
        members = np.flatnonzero(comp == c)
        sub = chain[members][:, members]
        gen = (sub - sp.diags(exits[pick[members]])).T.tolil()
        gen[0, :] = 1.0  # normalisation replaces one (redundant) balance row
        rhs = np.zeros(members.size)
        rhs[0] = 1.0
        mu = np.atleast_1d(sp.linalg.spsolve(gen.tocsc(), rhs)) if members.size > 1 else rhs
        # stationary probabilities spanning hundreds of orders of magnitude (a policy that
        # drifts hard into one region) defeat the LU: keep only solutions that check out
        resid = np.abs(mu @ sub - mu * exits[pick[members]]).max(initial=0.0)
        if mu.min() < -1e-12 or abs(mu.sum() - 1.0) > 1e-9 or resid > 1e-12 * exits.max():
            continue
        gain = float(np.clip(mu, 0.0, None) @ gain_rate[pick[members]])
        if gain > best:
            best, best_members = gain, comp == c
    return best, best_members


def _bias(loc: sp.csr_matrix, exits: Floats, gain_rate: Floats, pick: Ints, gain: float) -> Floats:
    """Relative values h of an irreducible policy: Q_pi h = gain - r, h(0) = 0."""
    n = loc.shape[1]
    gen = (loc[pick] - sp.diags(exits[pick])).tolil()
    gen[0, :] = 0.0
    gen[0, 0] = 1.0
    rhs = gain - gain_rate[pick]
    rhs[0] = 0.0
    h = np.asarray(sp.linalg.spsolve(gen.tocsc(), rhs)).reshape(n)
    return h if np.all(np.isfinite(h)) else np.zeros(n)


def _steer_local(loc: sp.csr_matrix, src: Ints, pick: Ints, members: Mask) -> Ints:
    """The policy on a closed class, and elsewhere an attractor into it over the MEC's pairs:
    each state joins with a pair that reaches joined states, so the class is reached almost
    surely and its gain is every state's."""
    choice = np.full(members.size, -1, dtype=np.int64)
    choice[members] = pick[members]
    joined = members.copy()
    while not joined.all():
        cand = (loc @ joined.astype(np.float64) > 0) & ~joined[src]
        ks = np.flatnonzero(cand)
        if ks.size == 0:  # cannot happen inside a MEC; guards the loop
            raise RuntimeFailure("a MEC state cannot reach the closed class of its policy")
        s, first = np.unique(src[ks], return_index=True)
        choice[s] = ks[first]
        joined[s] = True
    return choice


def stop_interval(
    model: CTMDP,
    mec: Ints,
    inside: Mask,
    floor: Floats,
    undecided: Mask,
    fixed: Floats,
    tol: float,
) -> tuple[Floats, float]:
    """Interval iteration (Haddad & Monmege 2018) for the stopping problem, width <= tol.

    Each undecided MEC collapses to one node that may stop (its gain) or take a pair of its
    states that leaves it; other states stay as they are. The quotient has no end component
    but stopping (one would extend a MEC), so the Bellman operator has one fixed point and
    iterating it from below (0 / gains) and from above (1) brackets the value at every step.
    """
    und = np.flatnonzero(undecided)
    node = np.full(model.n_states, -1, dtype=np.int64)
    free = und[mec[und] < 0]
    node[free] = np.arange(free.size)
    mecs, mec_node = np.unique(mec[und[mec[und] >= 0]], return_inverse=True)
    node[und[mec[und] >= 0]] = free.size + mec_node
    n_nodes = free.size + mecs.size
    gain = np.zeros(int(mec.max()) + 1)
    gain[mec[mec >= 0]] = floor[mec >= 0]  # one gain per MEC
    stop_val = np.concatenate([np.zeros(free.size), gain[mecs]])
    # the pairs that matter: all pairs of free states, leaving pairs of MEC states
    ks = np.flatnonzero(undecided[model.pair_state] & ~inside)
    ks = ks[np.argsort(node[model.pair_state[ks]], kind="stable")]
    pnode = node[model.pair_state[ks]]
    p = model.probabilities[ks].tocoo()
    inner = node[p.col] >= 0
    mat = sp.csr_matrix(
        (p.data[inner], (p.row[inner], node[p.col[inner]])), shape=(ks.size, n_nodes)
    )
    const = np.zeros(ks.size)
    np.add.at(const, p.row[~inner], p.data[~inner] * fixed[p.col[~inner]])
    has = np.zeros(n_nodes, dtype=bool)
    has[pnode] = True
    starts = np.searchsorted(pnode, np.flatnonzero(has))

    def step(y: Floats) -> Floats:
        out = stop_val.copy()
        if ks.size:
            best = np.maximum.reduceat(mat @ y + const, starts)
            out[has] = np.maximum(out[has], best)
        return out

    lo, hi = stop_val.copy(), np.ones(n_nodes)
    max_steps = 2_000_000
    for _ in range(max_steps):
        width = float(np.max(hi - lo))
        if width <= tol:
            break
        lo, hi = step(lo), np.maximum(step(hi), lo)
    else:
        raise RuntimeFailure(
            f"interval iteration for the long-run stopping problem did not reach width {tol:g} "
            f"in {max_steps} steps (width {width:.3g})"
        )
    x = fixed.copy()
    x[und] = 0.5 * (lo + hi)[node[und]]
    return np.clip(x, 0.0, 1.0), 0.5 * width
