"""The environment's Moore counter-strategy (Def. 2.15) and its transition system Tc."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tlswarm.agents.synth.game import Solution, _gather
from tlswarm.agents.synth.mealy import quotient, refine

Int64s = npt.NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class Moore:
    """The environment's strategy as a Moore transducer whose input is the robot's answer.

    State ``m`` emits the input letter ``letter[m]`` (a bitmask over ``inputs``; it depends on
    the state only). The robot then answers with ``a``: an output letter without a map, a move
    code of ``game.MOVE_NAMES`` on one; ``next[m, a]`` is the next state (-1: the robot cannot
    answer ``a`` there, a move into a wall) and ``read[m, a]`` the robot's output letter. No
    play of this machine ever satisfies the task (the DFA never accepts).
    """

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    on_map: bool
    letter: Int64s
    next: Int64s
    read: Int64s

    def __init__(
        self,
        *,
        inputs: tuple[str, ...],
        outputs: tuple[str, ...],
        on_map: bool,
        letter: Int64s,
        next: Int64s,
        read: Int64s,
    ) -> None:
        nxt = np.array(next, dtype=np.int64)
        lam = np.array(letter, dtype=np.int64)
        rd = np.array(read, dtype=np.int64)
        n = lam.size
        if nxt.ndim != 2 or nxt.shape[0] != n or rd.shape != nxt.shape or n == 0:
            raise ValueError("Moore tables have inconsistent shapes")
        if nxt.max() >= n or np.any((nxt < 0).all(axis=1)):
            raise ValueError("Moore next table out of range or a state without answers")
        for name, arr in (("letter", lam), ("next", nxt), ("read", rd)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "inputs", tuple(inputs))
        object.__setattr__(self, "outputs", tuple(outputs))
        object.__setattr__(self, "on_map", bool(on_map))

    @classmethod
    def trusted(
        cls,
        *,
        inputs: tuple[str, ...],
        outputs: tuple[str, ...],
        on_map: bool,
        letter: Int64s,
        next: Int64s,
        read: Int64s,
    ) -> Moore:
        """A machine from read-only int64 tables built consistent here (checks and copies
        skipped)."""
        self = object.__new__(cls)
        for name, value in (
            ("inputs", tuple(inputs)),
            ("outputs", tuple(outputs)),
            ("on_map", bool(on_map)),
            ("letter", letter),
            ("next", next),
            ("read", read),
        ):
            object.__setattr__(self, name, value)
        return self

    @property
    def num_states(self) -> int:
        return int(self.letter.size)

    def minimize(self) -> Moore:
        """The minimal equivalent machine: same letters after every sequence of answers."""
        sig = np.column_stack([self.letter, self.read * (self.next >= 0) - (self.next < 0)])
        block = refine(sig, self.next)
        new_next, (letter, read) = quotient(block, 0, self.next, self.letter, self.read)
        return Moore(
            inputs=self.inputs,
            outputs=self.outputs,
            on_map=self.on_map,
            letter=letter,
            next=new_next,
            read=np.where(new_next >= 0, read, 0),
        )

    def tc(self) -> Tc:
        """The transition system Tc of Def. 2.15: Moore's states and transitions, each state
        labelled with its input letter, each edge with the robot's answer."""
        src, answer = np.nonzero(self.next >= 0)  # row-major: per state, answers in order
        indptr = np.zeros(self.num_states + 1, dtype=np.int64)
        np.cumsum(np.bincount(src, minlength=self.num_states), out=indptr[1:])
        return Tc(
            inputs=self.inputs,
            outputs=self.outputs,
            on_map=self.on_map,
            label=self.letter,
            indptr=indptr,
            to=self.next[src, answer],
            answer=answer.astype(np.int64),
            read=self.read[src, answer],
        )


@dataclass(frozen=True, eq=False)
class Tc:
    """A finite transition system whose runs are the counter-strategy's plays: state ``m``
    carries the environment's letter ``label[m]``; its edges ``indptr[m]..indptr[m+1]`` go to
    ``to[k]`` when the robot answers ``answer[k]`` emitting output letter ``read[k]``. The
    word of a run ``m0 -k0-> m1 -k1-> ...`` is ``(label[m0] | read[k0]) (label[m1] | read[k1])
    ...`` over inputs and outputs; initial state 0."""

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    on_map: bool
    label: Int64s
    indptr: Int64s
    to: Int64s
    answer: Int64s
    read: Int64s

    @property
    def num_states(self) -> int:
        return int(self.label.size)


def extract(solution: Solution, inputs: tuple[str, ...], outputs: tuple[str, ...]) -> Moore:
    """The environment's trap strategy on the game nodes it can reach from the initial node
    (all outside the robot's attractor), as a Moore machine (not yet minimised)."""
    if solution.realizable:
        raise ValueError("a counter-strategy needs an unrealizable game")
    a = solution.arena
    # a free arena's answers are its output letters (replayed below); a map's its move codes
    replay = a.answers is not None and a.delta is not None
    n_choices = 1 if replay or not a.choice.size else int(a.choice.max()) + 1
    seen = np.zeros(a.n_env, dtype=bool)
    seen[a.initial] = True
    layer = np.array([a.initial], dtype=np.int64)
    nodes: list[Int64s] = []
    letters: list[Int64s] = []
    rows: list[tuple[Int64s, Int64s]] = []
    while layer.size:
        i = solution.environment_choice(layer)
        edges, owner = _gather(a.indptr, layer * a.n_in + i)
        nodes.append(layer)
        letters.append(i)
        rows.append((edges, owner))
        targets = np.unique(a.edge_target(edges))
        layer = targets[~seen[targets]]
        seen[layer] = True
    order = np.concatenate(nodes)
    remap = np.full(a.n_env, -1, dtype=np.int64)
    remap[order] = np.arange(order.size, dtype=np.int64)
    nxt = np.full((order.size, n_choices), -1, dtype=np.int64)
    read = np.zeros((order.size, n_choices), dtype=np.int64)
    lam = np.concatenate(letters)
    if replay:
        assert a.answers is not None and a.delta is not None
        # A free arena merged answers with one successor: replay every output letter.
        n_choices = a.answers.shape[1]
        nxt = remap[a.delta[a.dfa[order][:, None], a.answers[lam]]]
        read = np.broadcast_to(np.arange(n_choices, dtype=np.int64), nxt.shape).copy()
    else:
        base = 0
        for layer_nodes, (edges, owner) in zip(nodes, rows, strict=True):
            state = base + owner
            nxt[state, a.choice[edges]] = remap[a.target[edges]]
            read[state, a.choice[edges]] = a.emitted[edges]
            base += layer_nodes.size
    return Moore(
        inputs=inputs,
        outputs=outputs,
        on_map=a.ts is not None,
        letter=lam,
        next=nxt,
        read=read,
    )
