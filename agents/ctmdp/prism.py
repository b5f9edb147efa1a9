"""PRISM's explicit model files (.tra with .lab and .sta beside it) read as a CTMDP."""

from __future__ import annotations

import math
import re
from pathlib import Path

from tlswarm.agents.ctmdp.drn import ModelFormatError
from tlswarm.agents.ctmdp.limits import (
    MAX_STATES,
    MAX_TRANSITIONS,
    LimitError,
    check_file,
    rate_problem,
)
from tlswarm.agents.ctmdp.model import CTMDP, CTMDPError

_LAB_DECL = re.compile(r'^(\d+)="([^"]*)"$')


def _read(path: Path) -> list[str]:
    try:
        return path.read_text(encoding="utf-8").splitlines()
    except OSError as error:
        raise ModelFormatError(f"cannot read model {str(path)!r}: {error.strerror}") from None
    except UnicodeDecodeError:
        raise ModelFormatError(f"{path}: not UTF-8 text") from None


def _int(text: str, where: str, what: str) -> int:
    if not text.isdigit():
        raise ModelFormatError(f"{where}: {what} {text!r} must be a non-negative integer")
    return int(text)


def _rate(text: str, where: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ModelFormatError(f"{where}: rate {text!r} is not a number") from None
    if not (math.isfinite(v) and v > 0):
        raise ModelFormatError(f"{where}: rate {text!r} must be a positive finite number")
    problem = rate_problem(v)
    if problem is not None:
        raise ModelFormatError(f"{where}: rate {text!r} {problem}")
    return v


def read_tra(
    lines: list[str], source: str, *, max_states: int = MAX_STATES
) -> tuple[int, list[tuple[int, str, int, float]]]:
    """Rate entries of a .tra file: the CTMC layout (header ``STATES TRANSITIONS``, lines
    ``SRC DST RATE``) or the nondeterministic one (header ``STATES CHOICES TRANSITIONS``,
    lines ``SRC CHOICE DST RATE [ACTION]``, PRISM's MDP layout with rates for probabilities).
    Choices without an action name are named by their index (``c0``, ``c1``, ...)."""
    body = [(no, ln.split()) for no, ln in enumerate(lines, start=1) if ln.strip()]
    if not body:
        raise ModelFormatError(f"{source}: empty file; expected a header line")
    hno, head = body[0]
    hwhere = f"{source}, line {hno}"
    if len(head) not in (2, 3):
        raise ModelFormatError(
            f"{hwhere}: header {' '.join(head)!r}; expected 'STATES TRANSITIONS' (CTMC) or "
            "'STATES CHOICES TRANSITIONS' (CTMDP)"
        )
    nums = [_int(h, hwhere, "header field") for h in head]
    n, n_trans = nums[0], nums[-1]
    nondet = len(head) == 3
    if n < 1:
        raise ModelFormatError(f"{hwhere}: a model needs at least one state")
    if n > max_states:  # before the .lab reader allocates a mask of n states
        raise LimitError(
            f"header: {n:,} states are more than the limit of {max_states:,}",
            where=hwhere,
            expected=f"at most {max_states:,}; raise it with max_states= (tlswarm csl "
            "--max-states)",
        )
    trans: list[tuple[int, str, int, float]] = []
    names: dict[tuple[int, int], str] = {}
    seen: dict[tuple[int, str, int], int] = {}
    for no, parts in body[1:]:
        where = f"{source}, line {no}"
        width = (4, 5) if nondet else (3,)
        if len(parts) not in width:
            want = "SRC CHOICE DST RATE [ACTION]" if nondet else "SRC DST RATE"
            raise ModelFormatError(f"{where}: expected '{want}', got {' '.join(parts)!r}")
        src = _int(parts[0], where, "source state")
        if nondet:
            choice = _int(parts[1], where, "choice index")
            dst = _int(parts[2], where, "target state")
            rate = _rate(parts[3], where)
            action = parts[4] if len(parts) == 5 else f"c{choice}"
            known = names.setdefault((src, choice), action)
            if known != action:
                raise ModelFormatError(
                    f"{where}: choice {choice} of state {src} is named {known!r} earlier, "
                    f"{action!r} here"
                )
        else:
            dst = _int(parts[1], where, "target state")
            rate = _rate(parts[2], where)
            action = "tau"
        for state, what in ((src, "source"), (dst, "target")):
            if state >= n:
                raise ModelFormatError(f"{where}: {what} state {state} is not in 0..{n - 1}")
        first = seen.setdefault((src, action, dst), no)
        if first != no:
            raise ModelFormatError(
                f"{where}: repeats line {first} (state {src}, action {action!r}, to {dst})"
            )
        trans.append((src, action, dst, rate))
    if len(trans) != n_trans:
        raise ModelFormatError(
            f"{hwhere}: header says {n_trans} transitions, the file has {len(trans)}"
        )
    if nondet and len(names) != nums[1]:
        raise ModelFormatError(
            f"{hwhere}: header says {nums[1]} choices, the file has {len(names)}"
        )
    return n, trans


def read_lab(lines: list[str], source: str, n: int) -> tuple[dict[str, list[int]], int | None]:
    """Labels of a .lab file (``0="init" 1="goal"`` then ``STATE: I J ...``) and the state
    labelled init, if any."""
    body = [(no, ln.strip()) for no, ln in enumerate(lines, start=1) if ln.strip()]
    if not body:
        return {}, None
    hno, head = body[0]
    decl: dict[int, str] = {}
    for tok in head.split():
        m = _LAB_DECL.match(tok)
        if not m:
            raise ModelFormatError(
                f'{source}, line {hno}: {tok!r}; expected label declarations like 0="init"'
            )
        decl[int(m.group(1))] = m.group(2)
    labels: dict[str, list[int]] = {name: [] for name in decl.values()}
    for no, ln in body[1:]:
        where = f"{source}, line {no}"
        state_text, colon, rest = ln.partition(":")
        if not colon:
            raise ModelFormatError(f"{where}: expected 'STATE: LABEL ...', got {ln[:40]!r}")
        state = _int(state_text.strip(), where, "state")
        if state >= n:
            raise ModelFormatError(f"{where}: state {state} is not in 0..{n - 1}")
        for tok in rest.split():
            k = _int(tok, where, "label index")
            if k not in decl:
                raise ModelFormatError(f"{where}: label index {k} is not declared on line {hno}")
            labels[decl[k]].append(state)
    inits = labels.pop("init", [])
    labels.pop("deadlock", None)
    if len(inits) > 1:
        raise ModelFormatError(f"{source}: {len(inits)} states labelled init; expected one")
    return labels, (inits[0] if inits else None)


def check_sta(lines: list[str], source: str, n: int) -> None:
    """A .sta file (``(x,y)`` then ``STATE:(vx,vy)``) must list the states 0..n-1 in order."""
    body = [(no, ln.strip()) for no, ln in enumerate(lines, start=1) if ln.strip()]
    if not body:
        return
    hno, head = body[0]
    if not (head.startswith("(") and head.endswith(")")):
        raise ModelFormatError(f"{source}, line {hno}: expected the variables, like (x,y)")
    for k, (no, ln) in enumerate(body[1:]):
        state_text, colon, _ = ln.partition(":")
        if not colon or state_text.strip() != str(k):
            raise ModelFormatError(f"{source}, line {no}: expected '{k}:(...)', got {ln[:40]!r}")
    if len(body) - 1 != n:
        raise ModelFormatError(f"{source}: {len(body) - 1} states listed; the .tra has {n}")


def load_explicit(
    path: str | Path, *, max_states: int = MAX_STATES, max_transitions: int = MAX_TRANSITIONS
) -> CTMDP:
    """Read MODEL.tra with MODEL.lab (labels, the initial state; else state 0) and MODEL.sta
    (checked only) when they exist beside it. The .tra file's size, then its header's
    state and transition counts, are checked against the limits before the work."""
    tra = Path(path)
    check_file(tra, max_transitions)
    n, trans = read_tra(_read(tra), str(tra), max_states=max_states)
    labels: dict[str, list[int]] = {}
    initial: int | None = None
    lab = tra.with_suffix(".lab")
    if lab.exists():
        labels, initial = read_lab(_read(lab), str(lab), n)
    sta = tra.with_suffix(".sta")
    if sta.exists():
        check_sta(_read(sta), str(sta), n)
    try:
        return CTMDP.from_transitions(
            n_states=n,
            initial=initial or 0,
            labels=labels,
            transitions=trans,
            max_states=max_states,
            max_transitions=max_transitions,
        )
    except CTMDPError as error:
        raise ModelFormatError(f"{tra}: {error}") from None
