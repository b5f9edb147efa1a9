"""The controller a CSL synthesis returns (numpy-free: the CLI's small-model path uses it too)."""

from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import dataclass
from typing import Any

# The semantics every time-bounded operator uses (printed by `tlswarm csl`, docs/ctmdp.md).
SCHEDULER = "late: the action may switch at any time (Miller 1968), the same for X<=t and U<=t"


@dataclass(frozen=True, kw_only=True, eq=False)
class Policy:
    """A controller for one probabilistic or long-run operator of the formula.

    ``stationary``: ``actions[0][s]`` is the action to use in state s. ``piecewise`` (U<=t):
    while the remaining time r lies in ``(breakpoints[k], breakpoints[k+1]]`` use
    ``actions[k][s]``. None where no choice matters. ``reset``: the operator is nested, so
    its clock starts when the formula around it is entered (the seed's reset events).
    """

    formula: str
    kind: str
    breakpoints: tuple[float, ...]
    actions: tuple[tuple[str | None, ...], ...]
    reset: bool = False

    def action(self, state: int, remaining: float = math.inf) -> str | None:
        if self.kind == "stationary":
            return self.actions[0][state]
        # the first inner breakpoint >= remaining (numpy's searchsorted, side="left")
        k = bisect_left(self.breakpoints, remaining, 1, max(len(self.breakpoints) - 1, 1)) - 1
        return self.actions[min(k, len(self.actions) - 1)][state]

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"formula": self.formula, "kind": self.kind, "reset": self.reset}
        if self.kind == "stationary":
            out["actions"] = list(self.actions[0])
        else:
            out["remaining_time"] = [
                [self.breakpoints[k], self.breakpoints[k + 1]] for k in range(len(self.actions))
            ]
            out["actions"] = [list(a) for a in self.actions]
        return out


def answer_json(answer: Any, values: list[Any]) -> dict[str, Any]:
    """The JSON of one CSL answer (``synthesis.SynthesisResult`` or ``lite.LiteResult``, the
    same fields), with its per-state ``values`` as a list: one layout for both paths."""
    return {
        "formula": answer.formula,
        "value": answer.value,
        "values": values,
        "policy": answer.policy.to_json() if answer.policy else None,
        "nested": [p.to_json() for p in answer.nested],
        "epsilon": answer.epsilon,
        "error_bound": answer.error_bound,
        "method": answer.method,
        "scheduler": answer.scheduler,
    }
