"""A synthesis problem's specification: the formula, its DFA and the input/output partition."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tlswarm.agents.logic.dfa import DFA
from tlswarm.agents.logic.parser import parse
from tlswarm.agents.logic.syntax import NAME_PATTERN, RESERVED, Formula
from tlswarm.agents.logic.translate import LocalTables, to_dfa_tables
from tlswarm.core.errors import TlswarmError

Int64s = npt.NDArray[np.int64]


class SynthInputError(TlswarmError):
    """A synthesis request is unusable: a bad partition, a map label that is an input, ..."""


def mentioned(text: str) -> tuple[str, ...]:
    """The proposition names written in a formula's text, sorted.

    Taken from the text, not the normal form: ``a | !a`` normalises to ``true`` but still
    mentions ``a``, so ``--inputs a`` is accepted for it (the user wrote ``a``).
    """
    names = {m.group() for m in NAME_PATTERN.finditer(text)}
    return tuple(sorted(n for n in names if n not in RESERVED and n not in ("true", "false")))


def spread(bits: Sequence[int]) -> Int64s:
    """``out[v]``: the DFA letter with exactly the bits ``bits[j]`` for which ``v >> j & 1``."""
    if len(bits) <= 8:  # by doubling in plain Python: numpy's per-call cost dominates here
        small = [0]
        for b in bits:
            small += [x | 1 << b for x in small]
        return np.array(small, dtype=np.int64)
    values = np.arange(1 << len(bits), dtype=np.int64)
    out = np.zeros_like(values)
    for j, b in enumerate(bits):
        out |= ((values >> j) & 1) << b
    return out


@dataclass(frozen=True, eq=False)
class Spec:
    """An scLTL task with its propositions split into environment inputs and robot outputs.

    ``inputs`` and ``outputs`` are sorted and partition the formula's mentioned propositions
    (every proposition that is not an input is an output). An *input letter* ``i`` is a bitmask
    over ``inputs`` (bit ``j`` = ``inputs[j]`` holds), an *output letter* a bitmask over
    ``outputs``; ``in_letter[i] | out_letter[o]`` is the DFA letter they make together.
    """

    text: str
    formula: Formula
    dfa: DFA
    tables: LocalTables
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    in_letter: Int64s
    out_letter: Int64s

    def __init__(self, *, text: str, inputs: Iterable[str]) -> None:
        formula = parse(text)  # FormulaError (a TlswarmError) with the column
        names = mentioned(text)
        ins = tuple(sorted(set(inputs)))
        unknown = [p for p in ins if p not in names]
        if unknown:
            raise SynthInputError(
                f"input {unknown[0]!r} is not a proposition of the formula",
                where="--inputs",
                expected=f"some of {list(names)}" if names else "no inputs (it has none)",
            )
        dfa, tables = to_dfa_tables(formula, names)
        outs = tuple(p for p in dfa.propositions if p not in ins)
        index = {p: k for k, p in enumerate(dfa.propositions)}
        object.__setattr__(self, "text", text)
        object.__setattr__(self, "formula", formula)
        object.__setattr__(self, "dfa", dfa)
        object.__setattr__(self, "tables", tables)
        object.__setattr__(self, "inputs", ins)
        object.__setattr__(self, "outputs", outs)
        for name, arr in (
            ("in_letter", spread([index[p] for p in ins])),
            ("out_letter", spread([index[p] for p in outs])),
        ):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @staticmethod
    def of(text: str, inputs: Iterable[str], outputs: Iterable[str] | None = None) -> Spec:
        """The spec with ``outputs``, when given, checked: disjoint from ``inputs``, and the two
        together exactly the formula's propositions."""
        ins = list(inputs)
        spec = Spec(text=text, inputs=ins)
        if outputs is not None:
            outs = set(outputs)
            both = sorted(set(ins) & outs)
            if both:
                raise SynthInputError(
                    f"proposition {both[0]!r} is both an input and an output",
                    where="--outputs",
                    expected="disjoint --inputs and --outputs",
                )
            names = set(spec.dfa.propositions)
            stray = sorted(outs - names)
            if stray:
                raise SynthInputError(
                    f"output {stray[0]!r} is not a proposition of the formula",
                    where="--outputs",
                    expected=f"some of {sorted(names)}",
                )
            missing = sorted(names - outs - set(ins))
            if missing:
                raise SynthInputError(
                    f"proposition {missing[0]!r} is in neither --inputs nor --outputs",
                    where="--outputs",
                    expected="every proposition of the formula in exactly one of them",
                )
        return spec

    @property
    def num_inputs(self) -> int:
        return 1 << len(self.inputs)

    @property
    def num_outputs(self) -> int:
        return 1 << len(self.outputs)

    def input_names(self, i: int) -> list[str]:
        return [p for j, p in enumerate(self.inputs) if i >> j & 1]

    def output_names(self, o: int) -> list[str]:
        return [p for j, p in enumerate(self.outputs) if o >> j & 1]

    def output_of(self, names: Iterable[str]) -> int:
        """The output letter of a set of names (names outside ``outputs`` are ignored)."""
        return sum(1 << j for j, p in enumerate(self.outputs) if p in set(names))

    def input_of(self, names: Iterable[str]) -> int:
        return sum(1 << j for j, p in enumerate(self.inputs) if p in set(names))
