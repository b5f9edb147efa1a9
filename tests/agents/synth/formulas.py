"""Seeded random scLTL formulas and partitions for the synthesis tests and benchmark."""

from __future__ import annotations

import random
import re

from tlswarm.agents.logic.syntax import (
    FALSE,
    TRUE,
    Eventually,
    Formula,
    Next,
    NotProp,
    Prop,
    Until,
    conj,
    disj,
)

_KEYWORDS = {"X", "F", "U", "true", "false"}


def spot_syntax(text: str) -> str:
    """Our printer's text in Spot syntax (same operators and precedence, names quoted)."""
    return re.sub(
        r"[A-Za-z_][A-Za-z0-9_]*",
        lambda m: m.group() if m.group() in _KEYWORDS else f'"{m.group()}"',
        text,
    )


def random_formula(rng: random.Random, props: tuple[str, ...], depth: int) -> Formula:
    if depth == 0 or rng.random() < 0.2:
        r = rng.random()
        if r < 0.03:
            return TRUE
        if r < 0.06:
            return FALSE
        p = rng.choice(props)
        return Prop(name=p) if r < 0.7 else NotProp(name=p)
    op = rng.choice(("&", "|", "|", "X", "F", "F", "U"))
    sub = lambda: random_formula(rng, props, depth - 1)  # noqa: E731
    if op == "&":
        return conj(sub(), sub())
    if op == "|":
        return disj(sub(), sub())
    if op == "X":
        return Next(arg=sub())
    if op == "F":
        return Eventually(arg=sub())
    return Until(left=sub(), right=sub())


def random_case(
    rng: random.Random, props: tuple[str, ...] = ("a", "b", "c", "d"), depth: int = 4
) -> tuple[str, list[str]]:
    """A formula's text and a random subset of its propositions as inputs."""
    f = random_formula(rng, props, rng.randint(1, depth))
    text = str(f)
    names = sorted({m for m in re.findall(r"[A-Za-z_][A-Za-z0-9_]*", text)} - _KEYWORDS)
    inputs = [p for p in names if rng.random() < 0.5]
    return text, inputs
