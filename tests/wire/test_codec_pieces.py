"""decode_fast's memo of single list items (an Obs's readings, a Share's cells): strict values."""

from __future__ import annotations

import json

from hypothesis import given, settings
from hypothesis import strategies as st

from tests.wire.test_codec_fast import outcome
from tlswarm.wire import codec
from tlswarm.wire.codec import decode, decode_fast, encode
from tlswarm.wire.messages import Obs, Reading, Share

# Labels that look like the cut between two items, or like JSON syntax.
_TRICKY = ["a", "b", '},{"cell":', "}", "{", '"', "\\", "],", 'x"},{"cell":[1,2]']
_readings = st.builds(
    Reading,
    cell=st.tuples(st.integers(0, 3), st.integers(0, 3)),
    free=st.booleans(),
    labels=st.lists(st.sampled_from(_TRICKY), max_size=2, unique=True).map(tuple),
)
_SHARED: dict = {}


def _part(reading: Reading) -> bytes:
    text = codec.encode(reading)
    assert text.startswith(b'{"cell":') and text.endswith(b"}")
    return text[len(b'{"cell":') : -1]


def _obs(readings: tuple[Reading, ...], tick: int) -> Obs:
    return Obs(
        tick=tick, robot=0, pose=(1.5, 1.5, 0.0), cell=(1, 1), readings=readings, neighbours=()
    )


@given(st.lists(_readings, min_size=1, max_size=6).map(tuple), st.integers(0, 50))
@settings(max_examples=300, deadline=None)
def test_lists_of_remembered_items_decode_as_strictly(cells, tick) -> None:
    for m in (_obs(cells, tick), Share(tick=tick, robot=2, cells=cells)):
        data = encode(m)
        assert decode_fast(type(m), data, _SHARED) == m == decode(type(m), data)
        # The same items in another list (reversed, one dropped): every item a memo hit.
        other = type(m)(**_fields(m, cells[::-1][1:] or cells))
        data = encode(other)
        assert decode_fast(type(other), data, _SHARED) == other == decode(type(other), data)


def _fields(m: Obs | Share, cells: tuple[Reading, ...]) -> dict:
    """The fields of ``m`` with its list of readings replaced."""
    values = {f: getattr(m, f) for f in m.__dataclass_fields__}
    values["readings" if isinstance(m, Obs) else "cells"] = cells
    return values


def _respaced(data: bytes) -> list[bytes]:
    """The same Obs written in ways the codec does not write: the pieces must not be trusted."""
    tree = json.loads(data)
    items = tree["readings"]
    out = [json.dumps(tree, sort_keys=True, separators=(", ", ":")).encode()]
    reordered = [dict(reversed(list(i.items()))) for i in items]
    out.append(json.dumps({**tree, "readings": reordered}, separators=(",", ":")).encode())
    extra = [{**i, "z": {"cell": 1}} for i in items]
    out.append(
        json.dumps({**tree, "readings": extra}, sort_keys=True, separators=(",", ":")).encode()
    )
    mixed = [*items, 5]
    out.append(
        json.dumps({**tree, "readings": mixed}, sort_keys=True, separators=(",", ":")).encode()
    )
    return out


@given(st.lists(_readings, min_size=1, max_size=4).map(tuple))
@settings(max_examples=150, deadline=None)
def test_other_writings_of_the_items_get_the_strict_value_or_error(cells) -> None:
    data = encode(_obs(cells, 3))
    decode_fast(Obs, data, _SHARED)  # its items are remembered
    for variant in _respaced(data):
        assert outcome(lambda c, p: decode_fast(c, p, _SHARED), Obs, variant) == outcome(
            decode, Obs, variant
        )


def test_items_are_remembered_one_by_one() -> None:
    memo: dict = {}
    first = (Reading(cell=(0, 1), free=True), Reading(cell=(0, 2), free=False))
    decode_fast(Obs, encode(_obs(first, 1)), memo)
    # An item is remembered by its text less its first key (`{"cell":`) and closing `}`.
    pieces = {k for caches in memo.values() for k in caches[2]}
    assert pieces == {_part(r) for r in first}
    moved = (first[1], Reading(cell=(0, 3), free=True, labels=("a",)))
    got = decode_fast(Obs, encode(_obs(moved, 2)), memo)
    items = next(iter(memo.values()))[2]
    assert got.readings[0] is items[_part(first[1])]  # the remembered item itself
