"""Hypothesis strategies for scLTL formulas (up to five propositions) and finite words."""

from __future__ import annotations

from hypothesis import strategies as st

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

PROPS = ("a", "b", "c", "d", "e")


def literals(props: tuple[str, ...] = PROPS) -> st.SearchStrategy[Formula]:
    names = st.sampled_from(props)
    return st.one_of(
        names.map(lambda p: Prop(name=p)),
        names.map(lambda p: NotProp(name=p)),
        st.sampled_from([TRUE, FALSE]),
    )


def formulas(props: tuple[str, ...] = PROPS, max_leaves: int = 8) -> st.SearchStrategy[Formula]:
    """Normalised scLTL formulas over ``props`` (via the smart constructors)."""

    def extend(children: st.SearchStrategy[Formula]) -> st.SearchStrategy[Formula]:
        pair = st.tuples(children, children)
        return st.one_of(
            pair.map(lambda fg: conj(*fg)),
            pair.map(lambda fg: disj(*fg)),
            children.map(lambda f: Next(arg=f)),
            children.map(lambda f: Eventually(arg=f)),
            pair.map(lambda fg: Until(left=fg[0], right=fg[1])),
        )

    return st.recursive(literals(props), extend, max_leaves=max_leaves)


def letters(props: tuple[str, ...] = PROPS) -> st.SearchStrategy[frozenset[str]]:
    return st.frozensets(st.sampled_from(props))


def words(
    props: tuple[str, ...] = PROPS, max_size: int = 8, min_size: int = 0
) -> st.SearchStrategy[list[frozenset[str]]]:
    return st.lists(letters(props), min_size=min_size, max_size=max_size)
