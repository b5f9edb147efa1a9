"""Storm's explicit DRN format (CTMCs, Markov automata as stormpy exports them) as a CTMDP."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

from tlswarm.agents.ctmdp.limits import MAX_STATES, MAX_TRANSITIONS, check_file, rate_problem
from tlswarm.agents.ctmdp.model import CTMDP, CTMDPError

# Joint choices of the immediate states one jump of a Markovian state reaches (the CTMDP's
# actions there) are enumerated; beyond this many the model is refused rather than blown up.
MAX_JOINT = 4096
# Labels Storm adds itself: they hold where the model says nothing.
_STORM_LABELS = {"init", "deadlock"}
_NOLABEL = "__NOLABEL__"  # Storm's name for a choice without an action label


class ModelFormatError(CTMDPError):
    """A model file in another tool's format is malformed; the message names file and line."""


@dataclass
class _State:
    line: int
    rate: float | None  # exit rate of a Markovian state; None for an immediate state
    labels: tuple[str, ...]
    choices: list[tuple[str, list[tuple[int, float]]]] = field(default_factory=list)


def _number(text: str, where: str) -> float:
    try:
        v = float(Fraction(text)) if "/" in text else float(text)
    except (ValueError, ZeroDivisionError):
        raise ModelFormatError(f"{where}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise ModelFormatError(f"{where}: {text!r} must be finite")
    return v


def _strip_rewards(tokens: list[str]) -> list[str]:
    """Drop a reward vector ``[r1, r2]`` (possibly split over tokens) from a line's tokens."""
    out: list[str] = []
    depth = 0
    for tok in tokens:
        if tok.startswith("[") or depth:
            depth += tok.count("[") - tok.count("]")
            continue
        out.append(tok)
    return out


def read_drn(text: str, *, source: str = "MODEL.drn", **limits: int) -> CTMDP:
    """Parse DRN text (``@type: CTMC`` or ``Markov Automaton``) into a CTMDP.

    A CTMC's entries are rates; each state gets its one action. In a Markov automaton a
    Markovian state (``!rate``) has one distribution, an immediate state (no rate, or
    ``!0``) a choice between distributions that takes no time. Immediate states are
    eliminated: the CTMDP's actions in a Markovian state are the joint choices of the
    immediate states its jump reaches, each with its rates into Markovian states. Under
    the late scheduler class (the action in effect at the jump counts, docs/ctmdp.md) this
    is exact: choosing at the jump knowing the target is choosing on arrival there.
    """
    lines = text.splitlines()
    header: dict[str, tuple[int, str]] = {}
    states: dict[int, _State] = {}
    current: _State | None = None
    in_model = False
    expect_value: str | None = None
    for no, raw in enumerate(lines, start=1):
        where = f"{source}, line {no}"
        line = raw.strip()
        if not line or line.startswith("//"):
            if expect_value == "@parameters" or expect_value == "@reward_models":
                expect_value = None  # an empty value line
            continue
        if expect_value is not None:
            header[expect_value] = (no, line)
            expect_value = None
            continue
        if line.startswith("@"):
            key, _, value = line.partition(":")
            key = key.strip()
            if key in ("@type", "@value_type"):
                header[key] = (no, value.strip())
            elif key == "@model":
                in_model = True
            elif key in ("@parameters", "@reward_models", "@nr_states", "@nr_choices"):
                if value.strip():
                    header[key] = (no, value.strip())
                else:
                    expect_value = key
            else:
                raise ModelFormatError(
                    f"{where}: unknown section {key!r}; expected @type, @value_type, "
                    "@parameters, @reward_models, @nr_states, @nr_choices, @model"
                )
            continue
        if not in_model:
            raise ModelFormatError(f"{where}: {line[:40]!r} before @model")
        tokens = line.split()
        if tokens[0] == "state":
            current = _state_line(tokens, where, no, states)
        elif tokens[0] == "action":
            if current is None:
                raise ModelFormatError(f"{where}: 'action' before any 'state'")
            rest = _strip_rewards(tokens[1:])
            if len(rest) != 1:
                raise ModelFormatError(f"{where}: expected 'action NAME [rewards]'")
            current.choices.append((rest[0], []))
        else:
            if current is None or not current.choices:
                raise ModelFormatError(
                    f"{where}: expected 'state ...', 'action ...' or 'TARGET : VALUE', "
                    f"got {line[:40]!r}"
                )
            dst, colon, val = line.partition(":")
            if not colon or not dst.strip().isdigit():
                raise ModelFormatError(f"{where}: expected 'TARGET : VALUE', got {line[:40]!r}")
            v = _number(val.strip(), where)
            if v < 0:
                raise ModelFormatError(f"{where}: negative value {val.strip()}")
            current.choices[-1][1].append((int(dst), v))
    return _build(header, states, source, limits)


def _state_line(tokens: list[str], where: str, no: int, states: dict[int, _State]) -> _State:
    if len(tokens) < 2 or not tokens[1].isdigit():
        raise ModelFormatError(f"{where}: expected 'state ID [!RATE] [rewards] [labels]'")
    sid = int(tokens[1])
    if sid in states:
        raise ModelFormatError(f"{where}: state {sid} again (first at line {states[sid].line})")
    if sid != len(states):
        raise ModelFormatError(f"{where}: state {sid} out of order; expected {len(states)}")
    rest = _strip_rewards(tokens[2:])
    rate: float | None = None
    if rest and rest[0].startswith("!"):
        rate = _number(rest[0][1:], where)
        if rate < 0:
            raise ModelFormatError(f"{where}: negative exit rate {rest[0][1:]}")
        rest = rest[1:]
        if rate == 0.0:
            rate = None
        elif (problem := rate_problem(rate)) is not None:
            raise ModelFormatError(f"{where}: exit rate {rate!r} {problem}")
    labels = tuple(t.strip('"') for t in rest)
    st = _State(line=no, rate=rate, labels=labels)
    states[sid] = st
    return st


def _build(
    header: dict[str, tuple[int, str]],
    states: dict[int, _State],
    source: str,
    limits: dict[str, int],
) -> CTMDP:
    if "@type" not in header:
        raise ModelFormatError(f"{source}: no '@type:' line")
    tline, kind = header["@type"]
    if kind not in ("CTMC", "Markov Automaton", "MA"):
        raise ModelFormatError(
            f"{source}, line {tline}: @type {kind!r} is not continuous-time; expected CTMC or "
            "Markov Automaton"
        )
    if "@value_type" in header and header["@value_type"][1] not in ("double", "rational"):
        vline, vt = header["@value_type"]
        raise ModelFormatError(f"{source}, line {vline}: value type {vt!r}; expected double")
    if "@parameters" in header and header["@parameters"][1]:
        pline, ps = header["@parameters"]
        raise ModelFormatError(
            f"{source}, line {pline}: parametric models ({ps}) are not supported"
        )
    if not states:
        raise ModelFormatError(f"{source}: no states after @model")
    n = len(states)
    if "@nr_states" in header:
        nline, nv = header["@nr_states"]
        if not nv.isdigit() or int(nv) != n:
            raise ModelFormatError(f"{source}, line {nline}: @nr_states {nv} but {n} states given")
    for sid, st in states.items():
        if not st.choices:
            raise ModelFormatError(f"{source}, line {st.line}: state {sid} has no action")
        for _, dist in st.choices:
            if not dist:
                raise ModelFormatError(f"{source}, line {st.line}: state {sid} has an empty action")
            for dst, _ in dist:
                if dst >= n:
                    raise ModelFormatError(
                        f"{source}, line {st.line}: state {sid} goes to {dst}, not in 0..{n - 1}"
                    )
    if kind == "CTMC":
        return _ctmc(states, source, limits)
    return _ma(states, source, limits)


def _initial(states: dict[int, _State], source: str) -> int:
    inits = [s for s, st in states.items() if "init" in st.labels]
    if len(inits) != 1:
        raise ModelFormatError(f"{source}: expected one state labelled init, found {len(inits)}")
    return inits[0]


def _labels(states: dict[int, _State], keep: dict[int, int]) -> dict[str, list[int]]:
    out: dict[str, list[int]] = {}
    for sid, st in states.items():
        if sid in keep:
            for lab in st.labels:
                if lab not in _STORM_LABELS:
                    out.setdefault(lab, []).append(keep[sid])
    return out


def _unique(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for nm in names:
        k = seen.get(nm, 0)
        seen[nm] = k + 1
        out.append(nm if k == 0 else f"{nm}#{k}")
    return out


def _ctmc(states: dict[int, _State], source: str, limits: dict[str, int]) -> CTMDP:
    trans: list[tuple[int, str, int, float]] = []
    for sid, st in states.items():
        if len(st.choices) != 1:
            raise ModelFormatError(
                f"{source}, line {st.line}: a CTMC state has one action, state {sid} has "
                f"{len(st.choices)}"
            )
        name, dist = st.choices[0]
        trans += [(sid, name, d, v) for d, v in _merge(dist).items() if v > 0]
    keep = {s: s for s in states}
    labels = _labels(states, keep)
    return _checked(len(states), _initial(states, source), labels, trans, source, limits)


def _merge(dist: list[tuple[int, float]]) -> dict[int, float]:
    out: dict[int, float] = {}
    for d, v in dist:
        out[d] = out.get(d, 0.0) + v
    return out


Outcome = tuple[str, dict[int, float]]  # joint choice name, distribution over Markovian states


def _ma(states: dict[int, _State], source: str, limits: dict[str, int]) -> CTMDP:
    markov = [s for s, st in states.items() if st.rate is not None]
    index = {s: k for k, s in enumerate(markov)}
    memo: dict[int, list[Outcome]] = {}
    active: set[int] = set()

    def outcomes(u: int) -> list[Outcome]:
        """Every distribution over Markovian states an immediate state u can lead to."""
        if u in memo:
            return memo[u]
        st = states[u]
        if u in active:
            raise ModelFormatError(
                f"{source}, line {st.line}: immediate state {u} lies on a cycle of immediate "
                "states (no time passes on it); not supported"
            )
        active.add(u)
        found: dict[tuple[tuple[int, float], ...], Outcome] = {}
        for j, (name, dist) in enumerate(st.choices):
            # unlabelled choices are named by their state and place: "17.2"
            own = f"{u}.{j}" if name == _NOLABEL else name
            for sub_name, sub in _combine(_merge(dist), outcomes, states, source, st.line):
                label = f"{own}/{sub_name}" if sub_name else own
                found.setdefault(_key(sub), (label, sub))
        active.discard(u)
        memo[u] = list(found.values())
        return memo[u]

    trans: list[tuple[int, str, int, float]] = []
    for s in markov:
        st = states[s]
        if len(st.choices) != 1:
            raise ModelFormatError(
                f"{source}, line {st.line}: Markovian state {s} has {len(st.choices)} actions; "
                "expected one distribution"
            )
        rate = st.rate
        assert rate is not None
        joint = _combine(_merge(st.choices[0][1]), outcomes, states, source, st.line)
        own = st.choices[0][0]
        names = _unique([own] if len(joint) == 1 else [nm or own for nm, _ in joint])
        for nm, (_, dist) in zip(names, joint, strict=True):
            trans += [(index[s], nm, index[d], rate * p) for d, p in dist.items() if p > 0]
    init = _initial(states, source)
    if init not in index:
        outs = outcomes(init)
        heads = [o for o in outs if len(o[1]) == 1]
        if len(outs) != 1 or not heads:
            raise ModelFormatError(
                f"{source}, line {states[init].line}: the initial state {init} is immediate and "
                f"leads to {len(outs)} distribution(s) over Markovian states; a CTMDP starts in "
                "one state (expected one choice into one Markovian state)"
            )
        init_m = index[next(iter(heads[0][1]))]
    else:
        init_m = index[init]
    _check_immediate_labels(states, markov, outcomes, source)
    return _checked(len(markov), init_m, _labels(states, index), trans, source, limits)


def _own(st: _State) -> frozenset[str]:
    return frozenset(lab for lab in st.labels if lab not in _STORM_LABELS)


def _check_immediate_labels(
    states: dict[int, _State],
    markov: list[int],
    outcomes: Callable[[int], list[Outcome]],
    source: str,
) -> None:
    """Eliminating an immediate state loses its labels unless they repeat those of the
    Markovian states around it: every Markovian state whose jump reaches it (through
    immediate states; the late encoding's copies of a state), or every Markovian state it
    leads to (entry states). Otherwise the model is refused."""
    before: dict[int, set[frozenset[str]]] = {}
    for m in markov:
        todo = [d for d, _ in states[m].choices[0][1]]
        seen: set[int] = set()
        while todo:
            u = todo.pop()
            if u in seen or states[u].rate is not None:
                continue
            seen.add(u)
            before.setdefault(u, set()).add(_own(states[m]))
            todo += [d for _, dist in states[u].choices for d, _ in dist]
    for u, st in states.items():
        mine = _own(st)
        if st.rate is not None or not mine:
            continue
        if before.get(u) == {mine}:
            continue
        after = {_own(states[x]) for _, d in outcomes(u) for x in d}
        if after != {mine}:
            raise ModelFormatError(
                f"{source}, line {st.line}: immediate state {u} carries labels "
                f"{sorted(mine)} that the Markovian states before or after it do not; labels "
                "must hold where time passes"
            )


def _combine(
    dist: dict[int, float],
    outcomes: Callable[[int], list[Outcome]],
    states: dict[int, _State],
    source: str,
    line: int,
) -> list[Outcome]:
    """Resolve the immediate states of one distribution: every joint choice and its result,
    named by the choices made where there was more than one."""
    results: list[tuple[list[str], dict[int, float]]] = [([], {})]
    for d, p in sorted(dist.items()):
        if states[d].rate is not None:
            for _, acc in results:
                acc[d] = acc.get(d, 0.0) + p
            continue
        subs = outcomes(d)
        if len(results) * len(subs) > MAX_JOINT:
            raise ModelFormatError(
                f"{source}, line {line}: more than {MAX_JOINT} joint choices of the immediate "
                "states one jump reaches; not supported"
            )
        nxt: list[tuple[list[str], dict[int, float]]] = []
        for names, acc in results:
            for sub_name, sub in subs:
                merged = dict(acc)
                for x, q in sub.items():
                    merged[x] = merged.get(x, 0.0) + p * q
                nxt.append(([*names, sub_name] if len(subs) > 1 else names, merged))
        results = nxt
    return [("|".join(names), acc) for names, acc in results]


def _key(dist: dict[int, float]) -> tuple[tuple[int, float], ...]:
    return tuple(sorted((d, round(p, 15)) for d, p in dist.items()))


def _checked(
    n: int,
    initial: int,
    labels: dict[str, list[int]],
    trans: list[tuple[int, str, int, float]],
    source: str,
    limits: dict[str, int],
) -> CTMDP:
    try:
        return CTMDP.from_transitions(
            n_states=n, initial=initial, labels=labels, transitions=trans, **limits
        )
    except CTMDPError as error:
        raise ModelFormatError(f"{source}: {error}") from None


def load_drn(
    path: str | Path, *, max_states: int = MAX_STATES, max_transitions: int = MAX_TRANSITIONS
) -> CTMDP:
    """Read a DRN file; its size is checked against ``max_transitions`` before reading."""
    path = Path(path)
    check_file(path, max_transitions)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ModelFormatError(f"cannot read model {str(path)!r}: {error.strerror}") from None
    except UnicodeDecodeError:
        raise ModelFormatError(f"{path}: not UTF-8 text") from None
    return read_drn(text, source=str(path), max_states=max_states, max_transitions=max_transitions)
