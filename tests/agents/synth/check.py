"""Independent model checkers for synthesised machines: products with the DFA, nothing else.

They use only the DFA of good prefixes (``to_dfa``) and the map's free cells and labels, never
the game or its ranks, so a wrong game, strategy or minimisation shows up as a failed check.
"""

from __future__ import annotations

from collections import deque

from tlswarm.agents.logic.dfa import DFA
from tlswarm.agents.synth.counter import Moore, Tc
from tlswarm.agents.synth.mealy import Mealy
from tlswarm.core.grid import MOVES, Grid

OFFSETS = {"stay": (0, 0), **MOVES}
NAMES = tuple(OFFSETS)  # stay, N, S, W, E: the move codes of the synth machines


def names(letter: int, props: tuple[str, ...]) -> set[str]:
    return {p for j, p in enumerate(props) if letter >> j & 1}


def labels_of(grid: Grid, cell: tuple[int, int]) -> set[str]:
    return set(grid.labels[cell])


def legal_moves(grid: Grid, cell: tuple[int, int]) -> dict[int, tuple[int, int]]:
    out = {}
    for code, name in enumerate(NAMES):
        dr, dc = OFFSETS[name]
        t = (cell[0] + dr, cell[1] + dc)
        if grid.in_bounds(t) and grid.is_free(t):
            out[code] = t
    return out


def check_mealy(
    m: Mealy, dfa: DFA, grid: Grid | None = None, start: tuple[int, int] | None = None
) -> int:
    """Every run of ``m`` against every input sequence reaches acceptance, never a rejecting
    state, within ``m.steps`` letters, and (on a map) never moves into a wall and emits exactly
    the labels of the cell it enters. Returns the longest number of letters any run needs."""
    n_in = 1 << len(m.inputs)
    init = (0, dfa.initial, start)
    seen = {init}
    queue = deque([init])
    succ: dict[tuple, set] = {}
    while queue:
        node = queue.popleft()
        s, q, cell = node
        if q in dfa.accepting:
            continue
        succ[node] = set()
        for i in range(n_in):
            t, o, mv = m.step(s, i)
            out_names = names(o, m.outputs)
            new_cell = None
            if grid is not None:
                assert mv is not None and cell is not None
                moves = legal_moves(grid, cell)
                assert mv in moves, f"move {NAMES[mv]} from {cell} enters a wall"
                new_cell = moves[mv]
                want = labels_of(grid, new_cell) & set(m.outputs)
                assert out_names == want, f"output {out_names} but the cell has {want}"
            q2 = dfa.step(q, dfa.letter(names(i, m.inputs) | out_names))
            assert q2 not in dfa.rejecting, "a run of the strategy reads a bad prefix"
            nxt = (t, q2, new_cell)
            succ[node].add(nxt)
            if nxt not in seen:
                seen.add(nxt)
                queue.append(nxt)
    # No cycle among non-accepting product states: every run accepts within bounded steps.
    depth: dict[tuple, int] = {}
    on_stack: set[tuple] = set()

    def longest(node: tuple) -> int:
        stack = [(node, iter(succ.get(node, ())))]
        on_stack.add(node)
        while stack:
            v, it = stack[-1]
            for w in it:
                if w in on_stack:
                    raise AssertionError("a run of the strategy loops without accepting")
                if w not in depth:
                    on_stack.add(w)
                    stack.append((w, iter(succ.get(w, ()))))
                    break
            else:
                stack.pop()
                on_stack.discard(v)
                depth[v] = 1 + max((depth[w] for w in succ.get(v, ())), default=-1)
        return depth[node]

    worst = longest(init)
    assert worst <= m.steps, f"a run needs {worst} letters, more than the bound {m.steps}"
    return worst


def check_counter(
    c: Moore, tc: Tc, dfa: DFA, grid: Grid | None = None, start: tuple[int, int] | None = None
) -> int:
    """Every play of the counter-strategy against every robot answer (any output letter, or
    any legal move on the map) stays out of the DFA's accepting states; Tc has exactly the
    machine's transitions. Returns the number of product states explored."""
    n_out = 1 << len(c.outputs)
    init = (0, dfa.initial, start)
    seen = {init}
    queue = deque([init])
    while queue:
        s, q, cell = queue.popleft()
        assert q not in dfa.accepting
        env = names(int(c.letter[s]), c.inputs)
        if grid is None:
            answers = {o: (o, None) for o in range(n_out)}
        else:
            assert cell is not None
            answers = {
                code: (dfa_out(grid, t, c.outputs), t)
                for code, t in legal_moves(grid, cell).items()
            }
        available = {a for a in range(c.next.shape[1]) if c.next[s, a] >= 0}
        assert available == set(answers), f"answers {available}, legal {set(answers)}"
        for a, (o, new_cell) in answers.items():
            assert int(c.read[s, a]) == o
            q2 = dfa.step(q, dfa.letter(env | names(o, c.outputs)))
            assert q2 not in dfa.accepting, "the robot beats the counter-strategy"
            nxt = (int(c.next[s, a]), q2, new_cell)
            if nxt not in seen:
                seen.add(nxt)
                queue.append(nxt)
    # No run of Tc itself is ever accepted: its product with the DFA, read off Tc's own
    # labels (the environment's letter) and edge outputs.
    tc_seen = {(0, dfa.initial)}
    tc_queue = deque(tc_seen)
    while tc_queue:
        m, q = tc_queue.popleft()
        for k in range(int(tc.indptr[m]), int(tc.indptr[m + 1])):
            env = names(int(tc.label[m]), tc.inputs) | names(int(tc.read[k]), tc.outputs)
            q2 = dfa.step(q, dfa.letter(env))
            assert q2 not in dfa.accepting, "a run of Tc is accepted"
            if (int(tc.to[k]), q2) not in tc_seen:
                tc_seen.add((int(tc.to[k]), q2))
                tc_queue.append((int(tc.to[k]), q2))
    # Tc preserves the machine's structure (Def. 2.15).
    for s in range(c.num_states):
        assert int(tc.label[s]) == int(c.letter[s])
        ks = range(int(tc.indptr[s]), int(tc.indptr[s + 1]))
        assert {(int(tc.answer[k]), int(tc.to[k])) for k in ks} == {
            (a, int(c.next[s, a])) for a in range(c.next.shape[1]) if c.next[s, a] >= 0
        }
    return len(seen)


def dfa_out(grid: Grid, cell: tuple[int, int], outputs: tuple[str, ...]) -> int:
    lab = labels_of(grid, cell)
    return sum(1 << j for j, p in enumerate(outputs) if p in lab)
