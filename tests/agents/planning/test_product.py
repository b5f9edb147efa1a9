"""Product planning against independent oracles: a dict/deque BFS and networkx Dijkstra."""

from __future__ import annotations

import itertools
from collections import deque
from collections.abc import Callable, Hashable, Sequence

import networkx as nx
import numpy as np
import pytest

from tlswarm.agents.logic.dfa import DFA
from tlswarm.agents.logic.translate import to_dfa
from tlswarm.agents.planning.product import PlanningError, ProductPlanner, plan, plan_from
from tlswarm.agents.planning.transition_system import TransitionSystem
from tlswarm.core.grid import Grid

# -- DFAs built here, independently of agents.logic.translate ---------------------------------


def dfa_from_step(
    propositions: Sequence[str],
    initial: Hashable,
    step: Callable[[Hashable, frozenset[str]], Hashable],
    good: Callable[[Hashable], bool],
    limit: int = 400,
) -> DFA | None:
    """Explore a step function over every letter of 2^AP into a DFA (None past ``limit``)."""
    props = tuple(sorted(propositions))
    letters = [
        frozenset(p for i, p in enumerate(props) if m >> i & 1) for m in range(1 << len(props))
    ]
    index = {initial: 0}
    order = [initial]
    rows = []
    for state in order:
        row = []
        for letter in letters:
            nxt = step(state, letter)
            if nxt not in index:
                if len(order) >= limit:
                    return None
                index[nxt] = len(order)
                order.append(nxt)
            row.append(index[nxt])
        rows.append(row)
    accepting = [i for i, s in enumerate(order) if good(s)]
    return DFA(propositions=props, delta=rows, initial=0, accepting=accepting)


def sequence_dfa(props: Sequence[str], alphabet: Sequence[str] | None = None) -> DFA:
    """F(p1 & F(p2 & ... F pk)): state i = how many targets were reached (several per letter)."""

    def step(i: int, letter: frozenset[str]) -> int:
        while i < len(props) and props[i] in letter:
            i += 1
        return i

    dfa = dfa_from_step(alphabet or sorted(set(props)), 0, step, lambda i: i == len(props))
    assert dfa is not None
    return dfa


def conjunction_dfa(props: Sequence[str]) -> DFA:
    """F p1 & ... & F pk: state = the set of targets seen."""
    dfa = dfa_from_step(
        props, frozenset(), lambda s, a: s | (a & set(props)), lambda s: s == set(props)
    )
    assert dfa is not None
    return dfa


# Formulas as tuples, turned into DFAs by formula progression (Bacchus-Kabanza), with
# and/or kept flat, sorted and deduplicated so that the set of residuals stays finite.
TRUE: tuple = ("true",)
FALSE: tuple = ("false",)


def _mk(op: str, items) -> tuple:
    unit, zero = (TRUE, FALSE) if op == "and" else (FALSE, TRUE)
    flat: set = set()
    for f in items:
        if f == zero:
            return zero
        if f == unit:
            continue
        flat |= set(f[1]) if f[0] == op else {f}
    if not flat:
        return unit
    if len(flat) == 1:
        return next(iter(flat))
    return (op, frozenset(flat))


def progress(f: tuple, letter: frozenset[str]) -> tuple:
    kind = f[0]
    if kind in ("true", "false"):
        return f
    if kind == "ap":
        return TRUE if f[1] in letter else FALSE
    if kind == "not":
        return FALSE if f[1] in letter else TRUE
    if kind in ("and", "or"):
        return _mk(kind, [progress(g, letter) for g in f[1]])
    if kind == "X":
        return f[1]
    if kind == "F":
        return _mk("or", [progress(f[1], letter), f])
    if kind == "U":
        return _mk("or", [progress(f[2], letter), _mk("and", [progress(f[1], letter), f])])
    raise AssertionError(kind)


def atoms(f: tuple) -> set[str]:
    if f[0] in ("ap", "not"):
        return {f[1]}
    if f[0] in ("and", "or"):
        return set().union(*(atoms(g) for g in f[1]))
    return set().union(*(atoms(g) for g in f[1:] if isinstance(g, tuple)))


def progression_dfa(f: tuple, props: Sequence[str]) -> DFA | None:
    return dfa_from_step(props, f, progress, lambda g: g == TRUE, limit=200)


def F(f):
    return ("F", f)


def AP(p):
    return ("ap", p)


def AND(*fs):
    return _mk("and", fs)


def OR(*fs):
    return _mk("or", fs)


def random_formula(rng: np.random.Generator, props: Sequence[str], depth: int, positive: bool):
    """A random formula; ``positive``: only F, &, | over atoms (insertion-closed under a top F)."""
    if depth == 0 or rng.random() < 0.25:
        p = str(rng.choice(list(props)))
        return ("not", p) if not positive and rng.random() < 0.3 else AP(p)
    ops = ["F", "and", "or"] if positive else ["F", "and", "or", "X", "U"]
    op = str(rng.choice(ops))
    sub = lambda: random_formula(rng, props, depth - 1, positive)  # noqa: E731
    if op == "F":
        return F(sub())
    if op == "X":
        return ("X", sub())
    if op == "U":
        return ("U", sub(), sub())
    return _mk(op, [sub(), sub()])


def random_text(rng: np.random.Generator, props: str, depth: int, positive: bool) -> str:
    """A random formula as text for the parser; ``positive`` uses only F, &, | over atoms."""
    if depth == 0 or rng.random() < 0.3:
        p = str(rng.choice(list(props)))
        return f"!{p}" if not positive and rng.random() < 0.3 else p
    ops = ["F", "&", "|"] if positive else ["F", "&", "|", "X", "U"]
    op = str(rng.choice(ops))
    if op in ("F", "X"):
        return f"{op} ({random_text(rng, props, depth - 1, positive)})"
    a = random_text(rng, props, depth - 1, positive)
    b = random_text(rng, props, depth - 1, positive)
    return f"({a}) {op} ({b})"


# -- maps and oracles ------------------------------------------------------------------------


def random_grid(rng: np.random.Generator, rows: int, cols: int, props: Sequence[str]) -> Grid:
    chars = []
    for _ in range(rows):
        line = []
        for _ in range(cols):
            x = rng.random()
            line.append("#" if x < 0.22 else (str(rng.choice(list(props))) if x < 0.34 else "."))
        chars.append("".join(line))
    return Grid.parse("\n".join(chars))


def oracle_bfs(grid: Grid, dfa: DFA, start, q0: int | None = None):
    """Plain FIFO BFS over explicit (cell, q) pairs; goal tested when dequeued."""
    q = dfa.step(dfa.initial, dfa.letter(grid.labels_at(start))) if q0 is None else q0
    if q in dfa.rejecting:
        return None
    first = (start, q)
    parent = {first: None}
    queue = deque([first])
    while queue:
        node = queue.popleft()
        cell, q = node
        if q in dfa.accepting:
            path = []
            while node is not None:
                path.append(node[0])
                node = parent[node]
            return path[::-1]
        for _, nxt in grid.neighbours(cell):
            child = (nxt, dfa.step(q, dfa.letter(grid.labels_at(nxt))))
            if child not in parent and child[1] not in dfa.rejecting:
                parent[child] = node
                queue.append(child)
    return None


def check_path(grid: Grid, dfa: DFA, path, q0: int | None = None) -> None:
    """Moves between free 4-neighbours and a word that the DFA accepts."""
    assert all(grid.is_free(c) for c in path)
    for a, b in itertools.pairwise(path):
        assert abs(a[0] - b[0]) + abs(a[1] - b[1]) == 1
    word = [grid.labels_at(c) for c in path]
    if q0 is None:
        assert dfa.accepts(word)
    else:
        assert dfa.run(word[1:], start=q0)[-1] in dfa.accepting


FIXED = [
    sequence_dfa(["a", "b"]),
    sequence_dfa(["a", "b", "c"]),
    sequence_dfa(["a", "b", "a", "c"]),
    conjunction_dfa(["a", "b", "c"]),
    progression_dfa(("U", ("not", "a"), AP("b")), ["a", "b"]),
    progression_dfa(OR(("U", ("not", "a"), AP("c")), ("U", ("not", "b"), AP("d"))), "abcd"),
    progression_dfa(F(AND(AP("a"), ("X", AP("b")))), ["a", "b"]),
    progression_dfa(AND(F(AP("c")), ("U", ("not", "c"), AP("a"))), ["a", "c"]),
]


def random_dfas(rng: np.random.Generator, count: int) -> list[DFA]:
    out = []
    while len(out) < count:
        f = random_formula(rng, "abc", 3, positive=False)
        if f in (TRUE, FALSE):
            continue
        dfa = progression_dfa(f, sorted(atoms(f)) or ["a"])
        if dfa is not None:
            out.append(dfa)
    return out


# -- tests -----------------------------------------------------------------------------------


def test_hand_built_dfas_are_what_they_claim() -> None:
    seq = sequence_dfa(["a", "b"])
    assert seq.accepts([{"a"}, set(), {"b"}]) and seq.accepts([{"a", "b"}])
    assert not seq.accepts([{"b"}, {"a"}])
    until = FIXED[4]
    assert until.accepts([set(), {"b"}]) and not until.accepts([{"a"}, {"b"}])
    assert until.run([{"a"}])[-1] in until.rejecting


def test_costs_and_paths_equal_a_plain_bfs_on_random_maps() -> None:
    rng = np.random.default_rng(20240601)
    dfas = FIXED + random_dfas(rng, 12)
    checked = satisfiable = 0
    for trial in range(60):
        grid = random_grid(rng, int(rng.integers(3, 11)), int(rng.integers(3, 11)), "abcd")
        cells = grid.free_cells()
        if not cells:
            continue
        ts = TransitionSystem.from_grid(grid)
        dfa = dfas[trial % len(dfas)]
        planner = ProductPlanner(ts, dfa)
        for k in rng.choice(len(cells), size=min(3, len(cells)), replace=False):
            start = cells[int(k)]
            want = oracle_bfs(grid, dfa, start)
            got = planner.plan(start)
            assert got.satisfiable == (want is not None)
            checked += 1
            if want is None:
                assert got.cost is None and got.path == []
                continue
            satisfiable += 1
            assert got.cost == len(want) - 1
            # The documented tie-breaking: the same path a FIFO BFS in MOVES order finds.
            assert got.path == want
            check_path(grid, dfa, got.path)
            assert got.dfa_states == dfa.run(
                [grid.labels_at(c) for c in got.path[1:]], got.dfa_states[0]
            )
            assert got == plan(ts, dfa, start)
    assert checked > 100 and 0.2 * checked < satisfiable < checked


def test_random_formulas_through_the_translator() -> None:
    rng = np.random.default_rng(99)
    checked = satisfiable = 0
    for _ in range(40):
        text = random_text(rng, "abcd", 3, positive=False)
        dfa = to_dfa(text)
        grid = random_grid(rng, int(rng.integers(3, 10)), int(rng.integers(3, 10)), "abcd")
        cells = grid.free_cells()
        if not cells:
            continue
        planner = ProductPlanner(TransitionSystem.from_grid(grid), dfa)
        for k in rng.choice(len(cells), size=min(3, len(cells)), replace=False):
            start = cells[int(k)]
            want = oracle_bfs(grid, dfa, start)
            got = planner.plan(start)
            checked += 1
            assert got.satisfiable == (want is not None), text
            if want is not None:
                satisfiable += 1
                assert got.cost == len(want) - 1 and got.path == want, text
                check_path(grid, dfa, got.path)
    assert checked > 60 and satisfiable > 10


def test_plan_from_continues_an_already_read_prefix() -> None:
    rng = np.random.default_rng(11)
    for trial in range(40):
        grid = random_grid(rng, 8, 8, "abc")
        cells = grid.free_cells()
        dfa = FIXED[trial % 4]
        ts = TransitionSystem.from_grid(grid)
        planner = ProductPlanner(ts, dfa)
        for q in range(dfa.num_states):
            start = cells[int(rng.integers(len(cells)))]
            want = oracle_bfs(grid, dfa, start, q0=q)
            got = planner.plan_from(start, q)
            assert got == plan_from(ts, dfa, start, q)
            if want is None:
                assert not got.satisfiable
                continue
            assert got.cost == len(want) - 1 and got.path == want
            assert got.dfa_states[0] == q
            check_path(grid, dfa, got.path, q0=q)
    # An accepting DFA state is satisfied where the robot stands; a rejecting one never is.
    dfa = FIXED[4]
    grid = Grid.parse("b..")
    ts = TransitionSystem.from_grid(grid)
    good = next(iter(dfa.accepting))
    bad = next(iter(dfa.rejecting))
    assert plan_from(ts, dfa, (0, 2), good).path == [(0, 2)]
    assert plan_from(ts, dfa, (0, 2), good).cost == 0
    assert not plan_from(ts, dfa, (0, 2), bad).satisfiable
    with pytest.raises(PlanningError, match="outside"):
        plan_from(ts, dfa, (0, 2), dfa.num_states)


def test_start_label_is_read_first() -> None:
    grid = Grid.parse("ab.")
    ts = TransitionSystem.from_grid(grid)
    p = plan(ts, sequence_dfa(["a", "b"]), (0, 0))
    assert p.cost == 1 and p.path == [(0, 0), (0, 1)]
    assert plan(ts, sequence_dfa(["a"]), (0, 0)).cost == 0
    assert not plan(ts, FIXED[4], (0, 0)).satisfiable  # !a U b: the start already reads a


def explicit_product(ts: TransitionSystem, dfa: DFA, start: int, q0: int) -> nx.DiGraph:
    """The reachable product as a networkx graph with a virtual goal node."""
    g = nx.DiGraph()
    seen = {(start, q0)}
    todo = [(start, q0)]
    while todo:
        s, q = todo.pop()
        if q in dfa.accepting:
            g.add_edge((s, q), "goal", weight=0.0)
            continue
        for k in range(ts.indptr[s], ts.indptr[s + 1]):
            t = int(ts.indices[k])
            nq = dfa.step(q, dfa.letter(ts.labels(t)))
            if nq in dfa.rejecting:
                continue
            w = 1.0 if ts.weights is None else float(ts.weights[k])
            g.add_edge((s, q), (t, nq), weight=w)
            if (t, nq) not in seen:
                seen.add((t, nq))
                todo.append((t, nq))
    return g


def test_weighted_graphs_equal_networkx_dijkstra_on_the_explicit_product() -> None:
    rng = np.random.default_rng(5)
    dfas = FIXED + random_dfas(rng, 6)
    found = 0
    for trial in range(40):
        n = int(rng.integers(4, 25))
        directed = trial % 2 == 1
        g = nx.gnp_random_graph(n, 0.2, seed=int(rng.integers(1 << 30)), directed=directed)
        for v in g.nodes:
            g.nodes[v]["labels"] = [p for p in "abcd" if rng.random() < 0.15]
        for u, v in g.edges:
            g.edges[u, v]["weight"] = float(rng.integers(1, 20)) / 4.0
        ts = TransitionSystem.from_graph(g)
        dfa = dfas[trial % len(dfas)]
        for start in list(g.nodes)[:3]:
            got = plan(ts, dfa, start)
            s = ts.index(start)
            q0 = dfa.step(dfa.initial, dfa.letter(ts.labels(s)))
            if q0 in dfa.rejecting:
                assert not got.satisfiable
                continue
            prod = explicit_product(ts, dfa, s, q0)
            try:
                want = nx.dijkstra_path_length(prod, (s, q0), "goal") if (s, q0) in prod else None
            except nx.NetworkXNoPath:
                want = None
            if q0 in dfa.accepting:
                want = 0.0
            assert got.satisfiable == (want is not None), (trial, start)
            if want is None:
                continue
            found += 1
            assert got.cost == pytest.approx(want)
            assert got.path[0] == start
            weight = sum(g.edges[u, v]["weight"] for u, v in itertools.pairwise(got.path))
            assert weight == pytest.approx(got.cost)
            assert dfa.accepts([g.nodes[v]["labels"] for v in got.path])
    assert found > 10


def test_unweighted_graph_uses_moves_and_matches_grid_planning() -> None:
    grid = Grid.parse("a.#\n..b\n#..")
    g = nx.grid_2d_graph(*grid.shape)
    g.remove_nodes_from([c for c in list(g.nodes) if not grid.is_free(c)])
    for v in g.nodes:
        g.nodes[v]["labels"] = sorted(grid.labels_at(v))
    dfa = sequence_dfa(["a", "b"])
    via_graph = plan(TransitionSystem.from_graph(g), dfa, (2, 2))
    via_grid = plan(TransitionSystem.from_grid(grid), dfa, (2, 2))
    assert isinstance(via_graph.cost, int)
    assert via_graph.cost == via_grid.cost == 7


def test_reach_reports_every_reachable_product_state() -> None:
    rng = np.random.default_rng(8)
    grid = random_grid(rng, 9, 9, "abc")
    ts = TransitionSystem.from_grid(grid)
    dfa = sequence_dfa(["a", "b", "c"])
    start = grid.free_cells()[0]
    reach = ProductPlanner(ts, dfa).reach(start, 0)
    # Oracle: BFS over the explicit product, accepting states not expanded.
    dist = {(start, 0): 0}
    queue = deque([(start, 0)])
    while queue:
        cell, q = queue.popleft()
        if q in dfa.accepting:
            continue
        for _, nxt in grid.neighbours(cell):
            child = (nxt, dfa.step(q, dfa.letter(grid.labels_at(nxt))))
            if child not in dist and child[1] not in dfa.rejecting:
                dist[child] = dist[(cell, q)] + 1
                queue.append(child)
    got = {(ts.key(s), q): int(reach.dist[s, q]) for s, q in np.argwhere(reach.reached()).tolist()}
    assert got == dist
    for (cell, q), d in dist.items():
        path = reach.path_to(ts.index(cell), q)
        assert len(path) == d + 1 and ts.key(path[-1]) == cell
