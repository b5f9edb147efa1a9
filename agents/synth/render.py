"""Synthesis results as the public JSON object, Graphviz dot and human text."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from tlswarm.agents.logic.guards import guard
from tlswarm.agents.synth.counter import Moore, Tc
from tlswarm.agents.synth.game import MOVE_NAMES
from tlswarm.agents.synth.mealy import Mealy
from tlswarm.agents.synth.synthesis import Result


def _names(letter: int, props: tuple[str, ...]) -> list[str]:
    return [p for j, p in enumerate(props) if letter >> j & 1]


def _move_name(code: int, on_grid: bool) -> str:
    return MOVE_NAMES[code] if on_grid else ("stay" if code == 0 else f"succ{code - 1}")


def mealy_transitions(m: Mealy, on_grid: bool = True) -> list[dict[str, Any]]:
    """One entry per (state, answer, next state), its input letters as a guard and a list."""
    out: list[dict[str, Any]] = []
    for s in range(m.num_states):
        groups: dict[tuple[int, int, int], list[int]] = {}
        for i in range(m.next.shape[1]):
            mv = -1 if m.move is None else int(m.move[s, i])
            key = (int(m.output[s, i]), mv, int(m.next[s, i]))
            groups.setdefault(key, []).append(i)
        for (o, mv, t), letters in sorted(groups.items(), key=lambda kv: kv[1][0]):
            entry: dict[str, Any] = {
                "from": s,
                "guard": guard(letters, m.inputs),
                "inputs": [_names(i, m.inputs) for i in letters],
                "output": _names(o, m.outputs),
                "to": t,
            }
            if mv >= 0:
                entry["move"] = _move_name(mv, on_grid)
            out.append(entry)
    return out


def moore_states(c: Moore) -> list[dict[str, Any]]:
    return [{"state": s, "input": _names(int(c.letter[s]), c.inputs)} for s in range(c.num_states)]


def moore_transitions(c: Moore, on_grid: bool = True) -> list[dict[str, Any]]:
    """Without a map: one entry per (state, next state), the robot's output letters as a guard
    over the outputs. On a map: one entry per (state, move), with the labels it emits."""
    out: list[dict[str, Any]] = []
    for s in range(c.num_states):
        answers = np.flatnonzero(c.next[s] >= 0).tolist()
        if c.on_map:
            for a in answers:
                out.append(
                    {
                        "from": s,
                        "move": _move_name(a, on_grid),
                        "output": _names(int(c.read[s, a]), c.outputs),
                        "to": int(c.next[s, a]),
                    }
                )
            continue
        groups: dict[int, list[int]] = {}
        for a in answers:
            groups.setdefault(int(c.next[s, a]), []).append(a)
        for t, letters in sorted(groups.items()):
            out.append({"from": s, "guard": guard(letters, c.outputs), "to": t})
    return out


def tc_json(tc: Tc) -> dict[str, Any]:
    return {
        "states": tc.num_states,
        "initial": 0,
        "labels": [_names(int(v), tc.inputs) for v in tc.label.tolist()],
        # Tc as a plain transition system: the distinct (from, to) pairs, answers merged.
        "edges": sorted(
            {
                (s, int(tc.to[k]))
                for s in range(tc.num_states)
                for k in range(int(tc.indptr[s]), int(tc.indptr[s + 1]))
            }
        ),
    }


def result_json(result: Result, formula: str, start: Any = None) -> dict[str, Any]:
    """The public JSON object of ``tlswarm synth --json`` (docs/synth.md)."""
    spec = result.spec
    on_grid = result.arena.ts is None or result.arena.ts.cells is not None
    obj: dict[str, Any] = {
        "formula": formula,
        "inputs": list(spec.inputs),
        "outputs": list(spec.outputs),
        "realizable": result.realizable,
    }
    if start is not None:
        obj["start"] = [int(x) for x in start]
    if result.mealy is not None:
        m = result.mealy
        obj["steps"] = m.steps
        obj["mealy"] = {
            "states": m.num_states,
            "initial": 0,
            "transitions": mealy_transitions(m, on_grid),
        }
    if result.counter is not None and result.tc is not None:
        c = result.counter
        obj["counter_strategy"] = {
            "states": c.num_states,
            "initial": 0,
            "outputs": moore_states(c),
            "transitions": moore_transitions(c, on_grid),
        }
        obj["tc"] = tc_json(result.tc)
    return obj


def _edge_label(entry: dict[str, Any]) -> str:
    out = ",".join(entry["output"]) if "output" in entry else ""
    if "move" in entry:
        head = entry.get("guard", "")
        tail = entry["move"] + (f" [{out}]" if out else "")
        return f"{head} / {tail}" if head else tail
    return f"{entry['guard']} / {{{out}}}" if "output" in entry else entry["guard"]


def result_dot(result: Result, formula: str) -> str:
    """Graphviz text: the Mealy machine (edges ``inputs / answer``) or the Moore machine
    (states show the environment's letter, edges the robot's answers)."""
    obj = result_json(result, formula)
    lines = ["digraph synth {", "  rankdir=LR;", f"  label={json.dumps(formula)};"]
    lines.append('  start [shape=point, label=""];')
    if "mealy" in obj:
        for s in range(obj["mealy"]["states"]):
            lines.append(f'  m{s} [shape=circle, label="{s}"];')
        edges = obj["mealy"]["transitions"]
    else:
        cs = obj["counter_strategy"]
        for st in cs["outputs"]:
            text = "{" + ",".join(st["input"]) + "}"
            lines.append(
                f'  m{st["state"]} [shape=box, style=rounded, color="red", '
                f"label={json.dumps(str(st['state']) + ': ' + text)}];"
            )
        edges = cs["transitions"]
    lines.append("  start -> m0;")
    for e in edges:
        lines.append(f"  m{e['from']} -> m{e['to']} [label={json.dumps(_edge_label(e))}];")
    lines.append("}")
    return "\n".join(lines)


def _count(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def result_text(result: Result, formula: str) -> str:
    obj = result_json(result, formula)
    head = [
        f"formula: {formula}",
        f"inputs (environment): {', '.join(obj['inputs']) or '(none)'}",
        f"outputs (robot): {', '.join(obj['outputs']) or '(none)'}",
    ]
    if "mealy" in obj:
        m = obj["mealy"]
        head.append(
            f"realizable: the robot wins within {_count(obj['steps'], 'step')}; "
            f"Mealy strategy with {_count(m['states'], 'state')} (initial 0):"
        )
        head += [f"  {e['from']} -> {e['to']}  {_edge_label(e)}" for e in m["transitions"]]
    else:
        c = obj["counter_strategy"]
        head.append(
            "unrealizable: the environment's Moore counter-strategy has "
            f"{_count(c['states'], 'state')} (initial 0); state: input it sets; edges: the "
            "robot's answers"
        )
        head += [f"  {st['state']}: {{{','.join(st['input'])}}}" for st in c["outputs"]]
        head += [f"  {e['from']} -> {e['to']}  {_edge_label(e)}" for e in c["transitions"]]
    return "\n".join(head)
