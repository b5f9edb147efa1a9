"""Hypothesis strategies for every wire message (written out by hand, not from the annotations)."""

from __future__ import annotations

from hypothesis import strategies as st

from tlswarm.wire.messages import (
    Clock,
    Cmd,
    Control,
    Door,
    Event,
    Meta,
    Obs,
    Reading,
    Seen,
    Share,
    Status,
)

ints = st.integers(min_value=0, max_value=10**6)
floats = st.floats(allow_nan=False, allow_infinity=False, width=64)
text = st.text(max_size=12)
names = st.text(alphabet="abcxyz_", min_size=1, max_size=6)
cells = st.tuples(st.integers(-5, 60), st.integers(-5, 60))
small = {"max_size": 4}

readings = st.builds(
    Reading, cell=cells, free=st.booleans(), labels=st.lists(names, **small).map(tuple)
)
doors = st.builds(Door, cell=cells, open=st.booleans())
seen = st.builds(Seen, robot=ints, cell=cells, contact=st.booleans())
json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | floats | text,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(text, inner, max_size=3),
    max_leaves=6,
)

messages = st.one_of(
    st.builds(
        Meta,
        tick=ints,
        run_id=names,
        name=text,
        seed=st.integers(0, 2**63),
        scenario=text,
        robots=st.lists(ints, **small).map(tuple),
        versions=st.dictionaries(names, text, max_size=3),
        wall_started=floats,
        control_period=st.floats(1e-3, 10.0),
    ),
    st.builds(Clock, tick=ints, time=floats, final=st.booleans()),
    st.builds(
        Obs,
        tick=ints,
        robot=ints,
        pose=st.tuples(floats, floats, floats),
        cell=cells,
        readings=st.lists(readings, **small).map(tuple),
        neighbours=st.lists(ints, **small).map(tuple),
        doors=st.lists(doors, **small).map(tuple),
        served=st.lists(names, **small).map(tuple),
        failed=st.lists(ints, **small).map(tuple),
        robots=st.lists(seen, **small).map(tuple),
    ),
    st.builds(
        Cmd,
        tick=ints,
        robot=ints,
        action=st.sampled_from(["stay", "N", "S", "E", "W", "serve"]),
        serve=st.lists(names, **small).map(tuple),
        done=st.booleans(),
    ),
    st.builds(
        Share,
        tick=ints,
        robot=ints,
        cells=st.lists(readings, **small).map(tuple),
        served=st.lists(names, **small).map(tuple),
        proposals=st.lists(st.dictionaries(text, json_values, max_size=3), **small).map(tuple),
        intent=st.lists(cells, **small).map(tuple),
        priority=ints,
        yields=st.none() | ints,
        meet=st.none() | cells,
        stuck=st.booleans(),
        wants=st.lists(cells, **small).map(tuple),
    ),
    st.builds(
        Status,
        tick=ints,
        robot=ints,
        dfa_state=ints,
        verdict=st.sampled_from(["good", "bad", "inconclusive"]),
        outcome=st.sampled_from(["running", "satisfied", "unsatisfiable", "failed"]),
        mode=st.sampled_from(["plan", "frontier", "idle"]),
        plan=st.lists(cells, **small).map(tuple),
        frontier=st.none() | cells,
        reason=text,
        wall_planning_ms=floats,
    ),
    st.builds(Event, tick=ints, kind=names, robot=st.none() | ints, detail=text),
    st.builds(Control, tick=ints, action=st.sampled_from(["start", "stop"]), reason=text),
)
