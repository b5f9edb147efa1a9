"""Infinite-horizon CTMDP objectives: unbounded until and long-run average (MECs + HiGHS LPs)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from tlswarm.agents.ctmdp.longrun_iter import mec_gain_iterate, stop_interval
from tlswarm.agents.ctmdp.model import CTMDP, Floats, Ints, Mask, padded_pairs
from tlswarm.core.errors import RuntimeFailure

# Values closer than this count as equal when picking optimal actions from an LP solution.
TIE = 1e-9
# MECs / stopping problems with at most this many state-action pairs go to HiGHS; larger ones
# to value iteration with proven bounds. Why: the LP bases are (sub)generators of policies, and
# on product models like DICE (regions x 2^8 door configurations, one MEC of 6912 states) their
# sparse LU fills in badly (one policy's generator: 17M factor nonzeros, 11 s in SuperLU), so
# the simplex method, refactorising thousands of times, grows like n^3 and more (docs/ctmdp.md).
LP_MAX_PAIRS = 1000
# Default width of the proven interval around iterated gains and stopping values.
ITERATE_TOL = 1e-10
LONGRUN_METHODS = ("auto", "lp", "iterate")
# HiGHS's default feasibility tolerances (1e-7) left the DICE MEC gain 1e-7..1e-6 above the
# proven upper bound (and its policy 2e-7 below the optimum); 1e-9 agrees with the exact gain
# of the policy to 1e-14 at about 1.2x the time.
LP_OPTIONS = {"primal_feasibility_tolerance": 1e-9, "dual_feasibility_tolerance": 1e-9}


@dataclass(frozen=True, kw_only=True, eq=False)
class StationaryResult:
    """Optimal values per state and a stationary policy: ``choice[s]`` a pair index or -1."""

    values: Floats
    choice: Ints
    # proven bound on |values - optimum| where iteration was used; 0 for LP (its tolerance)
    error_bound: float = 0.0


def _successor_graph(model: CTMDP, pair_mask: Mask) -> sp.csr_matrix:
    """State graph of the pairs in pair_mask (an edge s -> s' where some kept pair can jump)."""
    coo = model.rates.tocoo()
    keep = pair_mask[coo.row]
    src = model.pair_state[coo.row[keep]]
    dst = coo.col[keep]
    n = model.n_states
    return sp.csr_matrix((np.ones(src.size), (src, dst)), shape=(n, n))


def maximal_end_components(model: CTMDP) -> tuple[Ints, Mask]:
    """MECs by iterated SCC refinement (de Alfaro 1998).

    Returns (mec id per state, -1 outside every MEC; mask of pairs that stay inside their MEC).
    A pair survives while all its successors lie in its own SCC of the graph of surviving
    pairs; states left without pairs drop out. What remains is the union of the MECs.
    """
    pairs = np.ones(model.n_pairs, dtype=bool)
    coo = model.rates.tocoo()
    alive = np.ones(model.n_states, dtype=bool)
    while True:
        graph = _successor_graph(model, pairs)
        _, comp = connected_components(graph, directed=True, connection="strong")
        comp = np.where(alive, comp, -1)
        # a pair leaves when one of its successors is in another component (or dead)
        src_comp = comp[model.pair_state[coo.row]]
        bad_entry = (src_comp != comp[coo.col]) | (src_comp < 0)
        bad_pair = np.zeros(model.n_pairs, dtype=bool)
        np.logical_or.at(bad_pair, coo.row[bad_entry], True)
        new_pairs = pairs & ~bad_pair
        counts = np.bincount(model.pair_state[new_pairs], minlength=model.n_states)
        new_alive = counts > 0
        if np.array_equal(new_pairs, pairs) and np.array_equal(new_alive, alive):
            break
        pairs, alive = new_pairs, new_alive
    mec = np.full(model.n_states, -1, dtype=np.int64)
    _, ids = np.unique(comp[alive], return_inverse=True)
    mec[alive] = ids
    return mec, pairs


def _attractor_policy(model: CTMDP, values: Floats, optimal: Mask, base: Mask) -> Ints:
    """Pick, among optimal pairs, ones that make progress towards the base states.

    Backward breadth-first search: a state joins when one of its optimal pairs reaches an
    already joined state with positive rate; that pair becomes its choice. This avoids the
    classic trap of optimal-but-stalling actions inside end components.
    """
    choice = np.full(model.n_states, -1, dtype=np.int64)
    joined = base.copy()
    probs = model.probabilities
    while True:
        reach = probs @ joined.astype(np.float64) > 0
        cand = optimal & reach & ~joined[model.pair_state]
        if not cand.any():
            break
        ks = np.flatnonzero(cand)
        states, first = np.unique(model.pair_state[ks], return_index=True)
        choice[states] = ks[first]
        joined[states] = True
    return choice


def _solve(
    c: Floats, a_ub: sp.csr_matrix, b_ub: Floats, bounds: list[tuple[float, float]], what: str
) -> Floats:
    from scipy.optimize import linprog  # here: ~0.3 s and ~15 MB a robot only pays if it solves

    res = linprog(c, A_ub=a_ub, b_ub=b_ub, bounds=bounds, method="highs", options=LP_OPTIONS)
    if res.status != 0:
        raise RuntimeFailure(f"the {what} linear program failed: {res.message}")
    x: Floats = res.x
    return x


def _reach_lp(
    model: CTMDP,
    undecided: Mask,
    fixed: Floats,
    maximise: bool,
) -> Floats:
    """Least (max) / greatest (min) fixed point of x = opt_a P_a x on the undecided states.

    ``fixed`` holds the values of all other states. Max: minimise sum x with x >= P_a x for
    every pair; min: maximise sum x with x <= P_a x. Qualitative precomputation by the caller
    makes the fixed point unique.
    """
    und = np.flatnonzero(undecided)
    x = fixed.astype(np.float64).copy()
    if und.size == 0:
        return x
    col = np.full(model.n_states, -1, dtype=np.int64)
    col[und] = np.arange(und.size)
    pairs = np.flatnonzero(undecided[model.pair_state])
    p = model.probabilities[pairs].tocoo()
    inside = col[p.col] >= 0
    rows = p.row
    # P_a x - x_s split into unknown part (matrix) and known part (constant)
    mat = sp.csr_matrix(
        (p.data[inside], (rows[inside], col[p.col[inside]])), shape=(pairs.size, und.size)
    )
    const = np.zeros(pairs.size)
    np.add.at(const, rows[~inside], p.data[~inside] * fixed[p.col[~inside]])
    own = sp.csr_matrix(
        (np.ones(pairs.size), (np.arange(pairs.size), col[model.pair_state[pairs]])),
        shape=(pairs.size, und.size),
    )
    if maximise:  # P x + const <= x   ->   (P - I) x <= -const
        a_ub, b_ub, c = mat - own, -const, np.ones(und.size)
    else:  # x <= P x + const   ->   (I - P) x <= const
        a_ub, b_ub, c = own - mat, const, -np.ones(und.size)
    x[und] = np.clip(_solve(c, a_ub, b_ub, [(0.0, 1.0)] * und.size, "reachability"), 0, 1)
    return x


def _can_reach(model: CTMDP, sources: Mask, pair_mask: Mask) -> Mask:
    """States from which some kept pair path (through any states) reaches sources."""
    reached = sources.copy()
    probs = model.probabilities
    while True:
        hit = (probs @ reached.astype(np.float64) > 0) & pair_mask
        new = reached.copy()
        new[model.pair_state[hit]] = True
        if np.array_equal(new, reached):
            return reached
        reached = new


def until_unbounded(model: CTMDP, safe: Mask, goal: Mask, *, maximise: bool) -> StationaryResult:
    """P_opt[safe U goal] (no time bound) by graph precomputation and one HiGHS LP."""
    goal = np.asarray(goal, dtype=bool)
    safe = np.asarray(safe, dtype=bool) & ~goal
    pair_ok = safe[model.pair_state]
    # max: zero exactly where no path through safe states reaches goal
    can = _can_reach(model, goal, pair_ok)
    if maximise:
        zero = ~can
    else:
        # min: zero where the controller can avoid goal forever inside safe states: the
        # greatest set Z of safe states with a pair whose successors all stay in Z or leave safe
        zero = ~goal.copy()
        probs = model.probabilities
        while True:
            outside_ok = ~(goal | (safe & ~zero))  # successors that keep value 0
            bad_mass = probs @ (~outside_ok).astype(np.float64)
            stay = pair_ok & (bad_mass <= 0)
            new = ~goal & ~safe
            new[model.pair_state[stay]] = True
            new &= zero
            if np.array_equal(new, zero):
                break
            zero = new
        zero |= ~can
    fixed = goal.astype(np.float64)
    undecided = safe & ~zero
    values = _reach_lp(model, undecided, fixed, maximise)
    q = model.probabilities @ values
    best = _best_pairs(model, q, values, maximise)
    if maximise:
        base = goal | ~safe | zero
        choice = _attractor_policy(model, values, best & pair_ok, base)
        choice[~safe] = -1
        # states of value 0 may do anything; give them their first pair
        z = np.flatnonzero(zero & safe)
        choice[z] = model.pair_ptr[z]
    else:
        choice = _first(model, best, safe)
        # min on zero states: a pair that never leaves the avoiding set
        probs = model.probabilities
        outside_ok = ~(goal | (safe & ~zero))
        stay = pair_ok & (probs @ (~outside_ok).astype(np.float64) <= 0)
        zc = _first(model, stay, zero & safe)
        choice[zero & safe] = zc[zero & safe]
    return StationaryResult(values=values, choice=choice)


def _best_pairs(model: CTMDP, q: Floats, values: Floats, maximise: bool) -> Mask:
    table = padded_pairs(model, np.arange(model.n_states))
    fill = -np.inf if maximise else np.inf
    grid = np.append(q, fill)[table]
    opt = grid.max(axis=1) if maximise else grid.min(axis=1)
    best: Mask = np.abs(q - opt[model.pair_state]) <= TIE
    return best


def _first(model: CTMDP, pair_mask: Mask, states: Mask) -> Ints:
    choice = np.full(model.n_states, -1, dtype=np.int64)
    ks = np.flatnonzero(pair_mask & states[model.pair_state])
    s, first = np.unique(model.pair_state[ks], return_index=True)
    choice[s] = ks[first]
    return choice


def _mec_value(model: CTMDP, states: Mask, pairs: Mask, reward: Mask) -> tuple[float, Floats]:
    """Best long-run fraction of time in reward states inside one MEC, and its frequencies.

    Variables y_k = long-run fraction of time spent in pair k's state with pair k's action.
    Balance: for every state, rate out = rate in: sum_k y_k E_k [src=s] = sum_k y_k R_k(s);
    sum y = 1; maximise sum y_k reward(src_k). Any solution of a strongly connected MEC
    is reachable from every MEC state, so the value is the MEC's.
    """
    ks = np.flatnonzero(pairs & states[model.pair_state])
    idx = np.full(model.n_states, -1, dtype=np.int64)
    mstates = np.flatnonzero(states)
    idx[mstates] = np.arange(mstates.size)
    r = model.rates[ks].tocoo()
    inflow = sp.csr_matrix((r.data, (idx[r.col], r.row)), shape=(mstates.size, ks.size))
    outflow = sp.csr_matrix(
        (model.exit_rates[ks], (idx[model.pair_state[ks]], np.arange(ks.size))),
        shape=(mstates.size, ks.size),
    )
    a_eq = sp.vstack([outflow - inflow, sp.csr_matrix(np.ones((1, ks.size)))]).tocsr()
    b_eq = np.zeros(mstates.size + 1)
    b_eq[-1] = 1.0
    from scipy.optimize import linprog  # here, as in _solve

    res = linprog(
        -reward[model.pair_state[ks]].astype(np.float64),
        A_eq=a_eq,
        b_eq=b_eq,
        bounds=[(0, None)] * ks.size,
        method="highs",
        options=LP_OPTIONS,
    )
    if res.status != 0:
        raise RuntimeFailure(f"the long-run average linear program failed: {res.message}")
    y = np.zeros(model.n_pairs)
    y[ks] = res.x
    return float(-res.fun), y


def long_run_average(
    model: CTMDP,
    target: Mask,
    *,
    maximise: bool,
    method: str = "auto",
    tol: float = ITERATE_TOL,
) -> StationaryResult:
    """S_opt[target]: the optimal expected long-run fraction of time in target states.

    Min is 1 - max of the complement (fractions of time add up to 1 for every policy). Max:
    the gain of each MEC, then the best expected MEC gain reachable: the least x with
    x >= P_a x for all pairs and x >= gain(MEC(s)) on MEC states (an optimal stopping
    problem). ``method``: ``lp`` solves both by HiGHS LPs (one per MEC, one over all states);
    ``iterate`` by value iteration with proven bounds (interval width <= tol); ``auto`` (the
    default) uses LPs up to LP_MAX_PAIRS pairs per problem and iteration beyond.
    """
    if method not in LONGRUN_METHODS:
        raise ValueError(f"unknown long-run method {method!r}; expected one of {LONGRUN_METHODS}")
    target = np.asarray(target, dtype=bool)
    if not maximise:
        res = long_run_average(model, ~target, maximise=True, method=method, tol=tol)
        return StationaryResult(
            values=1.0 - res.values, choice=res.choice, error_bound=res.error_bound
        )
    mec, inside = maximal_end_components(model)
    n_mec = int(mec.max()) + 1
    mec_val = np.zeros(max(n_mec, 1))
    freq = np.zeros(model.n_pairs)
    greedy = np.full(model.n_states, -1, dtype=np.int64)  # stay choice of iterated MECs
    error = 0.0
    # pairs of each MEC, grouped: pairs are sorted by state, so sort by (mec, pair) once
    kin = np.flatnonzero(inside)
    kin = kin[np.argsort(mec[model.pair_state[kin]], kind="stable")]
    bounds = np.searchsorted(mec[model.pair_state[kin]], np.arange(n_mec + 1))
    for j in range(n_mec):
        ks = kin[bounds[j] : bounds[j + 1]]
        if method == "lp" or (method == "auto" and ks.size <= LP_MAX_PAIRS):
            mec_val[j], y = _mec_value(model, mec == j, inside, target)
            freq += y
        else:
            mec_val[j], err, pick = mec_gain_iterate(model, ks, target, tol)
            greedy[model.pair_state[pick]] = pick
            error = max(error, err)
    floor = np.where(mec >= 0, mec_val[np.maximum(mec, 0)], 0.0)
    if method == "lp":
        x = _stop_lp(model, floor)
    else:
        x, err = _stop_values(model, mec, inside, floor, method, tol)
        error = max(error, err)
    q = model.probabilities @ x
    best = _best_pairs(model, q, x, True)
    stop = (mec >= 0) & (np.abs(x - floor) <= TIE)
    choice = _attractor_policy(model, x, best, stop)
    # inside a MEC where staying is optimal: the LP's recurrent pairs, then reach them
    in_mec = (freq > TIE) & inside
    recurrent = np.zeros(model.n_states, dtype=bool)
    recurrent[model.pair_state[in_mec]] = True
    rc = _first(model, in_mec, recurrent)
    stay_choice = _attractor_policy(model, x, inside, recurrent)
    stay_choice[recurrent] = rc[recurrent]
    # iterated MECs: the greedy policy, whose own gain is proven >= the lower bound
    stay_choice[greedy >= 0] = greedy[greedy >= 0]
    choice[stop] = stay_choice[stop]
    return StationaryResult(values=x, choice=choice, error_bound=error)


def _stop_values(
    model: CTMDP, mec: Ints, inside: Mask, floor: Floats, method: str, tol: float
) -> tuple[Floats, float]:
    """The optimal stopping problem over MEC gains, on the states where it is not trivial.

    A MEC whose gain is the best reachable from it keeps its gain (leaving cannot help); on
    DICE that is every state. The rest goes to a restricted LP when small, otherwise to
    interval iteration on the MEC quotient (below).
    """
    graph = _successor_graph(model, np.ones(model.n_pairs, dtype=bool)).tocsr()
    graph.sum_duplicates()
    # best MEC gain reachable from each state (a max-propagation to a fixed point); every
    # state reaches some MEC and every state has a successor, so no row is empty
    reach = np.where(mec >= 0, floor, -1.0)
    while True:
        nxt = np.maximum(reach, np.maximum.reduceat(reach[graph.indices], graph.indptr[:-1]))
        if np.array_equal(nxt, reach):
            break
        reach = nxt
    undecided = ~((mec >= 0) & (reach <= floor))
    x = np.where(undecided, 0.0, floor)
    if not undecided.any():
        return x, 0.0
    pairs = undecided[model.pair_state]
    if method == "auto" and int(pairs.sum()) <= LP_MAX_PAIRS:
        return _stop_lp_restricted(model, undecided, floor, x), 0.0
    return stop_interval(model, mec, inside, floor, undecided, x, tol)


def _stop_lp_restricted(model: CTMDP, undecided: Mask, floor: Floats, fixed: Floats) -> Floats:
    """_stop_lp on the undecided states only, the decided ones as constants."""
    und = np.flatnonzero(undecided)
    col = np.full(model.n_states, -1, dtype=np.int64)
    col[und] = np.arange(und.size)
    pairs = np.flatnonzero(undecided[model.pair_state])
    p = model.probabilities[pairs].tocoo()
    inner = col[p.col] >= 0
    mat = sp.csr_matrix(
        (p.data[inner], (p.row[inner], col[p.col[inner]])), shape=(pairs.size, und.size)
    )
    const = np.zeros(pairs.size)
    np.add.at(const, p.row[~inner], p.data[~inner] * fixed[p.col[~inner]])
    own = sp.csr_matrix(
        (np.ones(pairs.size), (np.arange(pairs.size), col[model.pair_state[pairs]])),
        shape=(pairs.size, und.size),
    )
    bounds = [(float(f), 1.0) for f in floor[und]]
    # P x + const <= x
    xu = _solve(np.ones(und.size), mat - own, -const, bounds, "MEC")
    x = fixed.copy()
    x[und] = np.clip(np.maximum(xu, floor[und]), 0.0, 1.0)
    return x


def _stop_lp(model: CTMDP, floor: Floats) -> Floats:
    """Least x with x >= P_a x (all pairs) and x >= floor: optimal stopping over MEC values."""
    n = model.n_states
    p = model.probabilities
    own = sp.csr_matrix(
        (np.ones(model.n_pairs), (np.arange(model.n_pairs), model.pair_state)),
        shape=(model.n_pairs, n),
    )
    bounds = [(float(f), 1.0) for f in floor]
    x = _solve(np.ones(n), p - own, np.zeros(model.n_pairs), bounds, "MEC")
    return np.clip(np.maximum(x, floor), 0.0, 1.0)
