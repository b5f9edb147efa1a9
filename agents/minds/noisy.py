"""The chapter-5 robot step: belief over uncertain regions, MOMDP policy, frontier fallback.

A mind of ``minds.base`` (``step(state, obs, inbox) -> (state, cmd, share, status)``, pure and
deterministic). Each tick the robot

1. learns walls and free cells from its readings (exact) and the certain labels of cells it had
   not known; the labels of uncertain propositions go only into its belief;
2. reads its own cell exactly (DESIGN §5: the DFA state is observable) and advances the DFA on
   entering a cell; updates its belief over placements by Bayes' rule from every reading;
3. bounds P(task satisfied before the run ends) from its cell, DFA state and belief with the
   steps the run has left (``max_ticks``; or without a horizon) by HSVI (``momdp.hsvi``); the
   bounds of the first solve are kept and improved from each new belief (so the guarantee of
   later ticks is the conditional value the same policy achieves), and re-solved only when the
   map changes;
4. follows the policy; but when the guaranteed probability from the current belief is below the
   task's threshold and the map has frontier cells, it follows the shortest (nominal) path to the
   frontier that keeps the best probability of not reaching a bad prefix (then the best expected
   future aspect, fewer moves, (row, col)).

Without noise (no slip, no false readings, no [uncertain] table) it *is* the chapter-4 step.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, replace
from typing import ClassVar, Literal, cast

import numpy as np
import numpy.typing as npt

from tlswarm.agents.logic.dfa import DFA
from tlswarm.agents.logic.monitor import Monitor
from tlswarm.agents.minds import common
from tlswarm.agents.minds.base import MindKind, StepResult
from tlswarm.agents.minds.single import RobotState, SingleMind
from tlswarm.agents.momdp.hsvi import Hsvi, solve_start
from tlswarm.agents.momdp.model import Hidden, Momdp, SensorModel, likelihood
from tlswarm.agents.momdp.solve import Bounds
from tlswarm.agents.planning.explore import Knowledge
from tlswarm.core.errors import TlswarmError
from tlswarm.core.grid import MOVES, Cell
from tlswarm.core.scenario import Scenario
from tlswarm.wire.messages import Action, Cmd, Mode, Obs, Outcome, Share, Status, Verdict

DEFAULT_BELIEFS = 4000  # backups (belief points) of the first solve; deterministic budget
TICK_BELIEFS = 150  # backups per later tick that improve the bounds from the new belief
EPSILON = 0.01  # trials stop once the gap at the root is at most this
Horizon = int | Literal["run", "unbounded"] | None


@dataclass(frozen=True, eq=False)
class NoisyMind:
    """What a chapter-5 robot is given at launch: task, priors, sensor and motion models, and
    the map it knows before sensing (without the uncertain propositions: the scenario's map
    marks where they truly are, which the robot does not know)."""

    kind: ClassVar[MindKind] = "noisy"
    transposable: ClassVar[bool] = False  # the belief is over placements of grid cells

    robot: int
    task: str
    dfa: DFA
    monitor: Monitor
    chapter4: SingleMind
    hidden: Hidden
    sensor: SensorModel
    slip: float
    threshold: float | None
    horizon: int | None  # moves the guarantee covers from tick 0; None: unbounded
    run_moves: int  # moves whose outcome the robot sees in the run: max_ticks - 1
    max_beliefs: int
    start: Knowledge
    tick_beliefs: int = TICK_BELIEFS
    epsilon: float = EPSILON

    @property
    def exact(self) -> bool:
        """No noise and nothing uncertain: the robot is the chapter-4 robot."""
        return self.slip == 0.0 and self.sensor.exact and not self.hidden.props

    @classmethod
    def build(
        cls,
        scenario: Scenario,
        robot: int,
        *,
        horizon: Horizon = None,
        max_beliefs: int = DEFAULT_BELIEFS,
    ) -> NoisyMind:
        """Robot ``robot``'s mind. ``horizon``: ``"run"`` (None: the default) = the moves the
        run has, max_ticks - 1 (the robot answers max_ticks observations; the last move's
        outcome is never seen), so the guarantee is P(task satisfied before the run ends);
        ``"unbounded"`` = P(eventually); an integer = P(within that many moves). ``max_beliefs``
        caps the backups of the first solve (a deterministic budget)."""
        task = scenario.task_of(robot)
        if task is None:
            raise TlswarmError(f"robot {robot} has no task", where=scenario.source)
        if horizon is None:
            horizon = scenario.horizon  # the scenario's [task] horizon ("run" unless it says)
        hidden = Hidden.from_regions(scenario.uncertain)
        base = SingleMind.for_task(robot, task, common.start_knowledge(scenario))
        run_moves = max(0, scenario.max_ticks - 1)
        h: int | None
        if horizon is None or horizon == "run":
            h = run_moves
        elif horizon == "unbounded":
            h = None
        elif isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 0:
            raise TlswarmError(
                f"horizon {horizon!r}",
                where=scenario.source,
                expected='"run", "unbounded" or an integer >= 0 (moves)',
            )
        else:
            h = int(horizon)
        return cls(
            robot=robot,
            task=task,
            dfa=base.dfa,
            monitor=base.monitor,
            chapter4=base,
            hidden=hidden,
            sensor=SensorModel(
                range=int(scenario.sensing.range),
                false_positive=float(scenario.sensing.false_positive),
                false_negative=float(scenario.sensing.false_negative),
                confusion=scenario.sensing.confusion,
            ),
            slip=float(scenario.motion.slip),
            threshold=scenario.threshold,
            horizon=h,
            run_moves=run_moves,
            max_beliefs=max_beliefs,
            start=common.start_knowledge(scenario, frozenset(hidden.props)),
        )

    def initial(self) -> NoisyState:
        if self.exact:
            ch4 = self.chapter4.initial()
            return NoisyState(knowledge=ch4.knowledge, chapter4=ch4)
        return NoisyState(knowledge=self.start)

    def step(self, state: NoisyState, obs: Obs, inbox: tuple[Share, ...]) -> StepResult[NoisyState]:
        return step(self, state, obs, inbox)


@dataclass(frozen=True, eq=False)
class NoisyState:
    """What a chapter-5 robot has learnt. ``probability`` is the guaranteed probability of
    satisfaction its first plan computed (the run summary's ``probability``)."""

    knowledge: Knowledge
    chapter4: RobotState | None = None
    cell: Cell | None = None
    dfa_state: int | None = None
    belief: np.ndarray | None = None
    steps_left: int | None = None  # steps to go of the guarantee this tick (None: unbounded)
    model: Momdp | None = None
    solution: Hsvi | None = None
    bounds: Bounds | None = None
    probability: float | None = None
    guarantee: str = ""  # the start guarantee in words, its horizon named (for the summary)
    replans: int = 0
    outcome: Outcome = "running"
    reason: str = ""
    decided_tick: int | None = None


@dataclass(frozen=True)
class _Move:
    """This tick's choice: the move, the Status mode, plan and frontier."""

    action: Action = "stay"
    mode: Mode = "idle"
    plan: tuple[Cell, ...] = ()
    frontier: Cell | None = None


def _paths(knowledge: Knowledge, start: Cell) -> dict[Cell, list[Cell]]:
    """Shortest paths (BFS, MOVES order) through known free cells from ``start``."""
    prev: dict[Cell, Cell | None] = {start: None}
    queue = deque([start])
    rows, cols = knowledge.shape
    while queue:
        cell = queue.popleft()
        for dr, dc in MOVES.values():
            nxt = (cell[0] + dr, cell[1] + dc)
            inside = 0 <= nxt[0] < rows and 0 <= nxt[1] < cols
            if inside and knowledge.free[nxt] and nxt not in prev:
                prev[nxt] = cell
                queue.append(nxt)
    out: dict[Cell, list[Cell]] = {}
    for cell in prev:
        path: list[Cell] = []
        at: Cell | None = cell
        while at is not None:
            path.append(at)
            at = prev[at]
        out[cell] = path[::-1]
    return out


def _frontier(
    mind: NoisyMind, state: NoisyState, i_cell: Cell, q: int, b: npt.NDArray[np.float64]
) -> tuple[tuple[float, float, int, Cell], list[Cell], float] | None:
    """The frontier that keeps the best probability of satisfaction, and its nominal path."""
    model = state.model
    assert model is not None
    paths = _paths(state.knowledge, i_cell)
    aspect = np.array(
        [
            math.inf if (a := mind.monitor.future_aspect(k)) is None else float(a)
            for k in range(mind.dfa.num_states)
        ]
    )
    best: tuple[tuple[float, float, int, Cell], list[Cell], float] | None = None
    for r, c in np.argwhere(state.knowledge.frontier_mask()).tolist():
        path = paths.get((r, c))
        if path is None:
            continue
        qs = np.full(model.hidden.size, q, dtype=np.int64)
        for cell in path[1:]:
            qs = mind.dfa.delta[qs, model.letters(cell)].astype(np.int64)
        bad = np.array([int(x) in mind.dfa.rejecting for x in qs])
        keep = float(b[~bad].sum())
        asp = aspect[qs]
        fut = float((b * np.where(np.isfinite(asp), asp, 1e6)).sum())
        key = (-keep, -fut, len(path), (int(r), int(c)))
        if best is None or key < best[0]:
            best = (key, path, keep)
    return best


def step(
    mind: NoisyMind, state: NoisyState, obs: Obs, inbox: tuple[Share, ...]
) -> StepResult[NoisyState]:
    """One tick of a chapter-5 robot (see the module docstring). Pure."""
    if mind.exact:
        ch4 = state.chapter4 or RobotState(knowledge=state.knowledge)
        ch4, cmd, share, status = mind.chapter4.step(ch4, obs, inbox)
        return replace(state, chapter4=ch4, knowledge=ch4.knowledge), cmd, share, status
    strip = frozenset(mind.hidden.props)
    knowledge = common.merge(
        state.knowledge, inbox, obs.readings, keep_known=True, strip=strip
    ).knowledge
    cell = common.cell_of(obs)
    own = next((r for r in obs.readings if tuple(r.cell) == cell), None)
    here = frozenset(own.labels) if own is not None else knowledge.labels[cell]  # own cell: exact
    q = state.dfa_state
    if q is None or cell != state.cell:
        q = mind.dfa.step(mind.dfa.initial if q is None else q, mind.dfa.letter(here))
    belief = mind.hidden.prior if state.belief is None else state.belief
    post = belief * likelihood(mind.hidden, mind.sensor, cell, obs.readings)
    note = ""
    if post.sum() > 0:
        belief = post / post.sum()
    else:
        note = "; readings contradict the model (belief kept)"
    state = replace(state, knowledge=knowledge, cell=cell, dfa_state=q, belief=belief)
    verdict = cast(Verdict, str(mind.monitor.verdict[q]))
    move = _Move(plan=(cell,))
    if state.outcome == "running" and (decided := common.outcome_of(verdict)) is not None:
        reason = common.REASON_OF[verdict]
        if state.guarantee:
            reason += f" (guaranteed at the start: {state.guarantee})"
        state = replace(state, outcome=decided, reason=reason, decided_tick=obs.tick)
    elif state.outcome == "running":
        state, move, reason = _plan(mind, state, cell, q, belief, obs.tick)
        state = replace(state, reason=reason + note)
    done = state.outcome != "running"
    cmd = Cmd(
        tick=obs.tick, robot=mind.robot, action=move.action if not done else "stay", done=done
    )
    share = Share(tick=obs.tick, robot=mind.robot, cells=tuple(obs.readings))
    status = Status(
        tick=obs.tick,
        robot=mind.robot,
        dfa_state=q,
        verdict=verdict,
        outcome=state.outcome,
        mode=move.mode,
        plan=common.capped(move.plan),
        frontier=move.frontier,
        reason=state.reason,
        probability=state.probability,
    )
    return state, cmd, share, status


def steps_to_go(mind: NoisyMind, tick: int) -> tuple[int | None, str]:
    """Steps to go of the guarantee at ``tick`` and the horizon in words. An asked horizon
    shorter than the run, once passed, gives way to the run's remaining moves."""
    left = max(0, mind.run_moves - tick)
    if mind.horizon is None:
        return None, "eventually (no horizon)"
    k = mind.horizon - tick
    if k > 0 and mind.horizon < mind.run_moves:
        return k, f"within {k} moves (the asked horizon of {mind.horizon})"
    if k <= 0 and mind.horizon < mind.run_moves:
        return left, f"before the run ends ({left} moves left; the asked horizon has passed)"
    return left, f"before the run ends ({left} moves left of max_ticks {mind.run_moves + 1})"


def _plan(
    mind: NoisyMind, state: NoisyState, cell: Cell, q: int, belief: np.ndarray, tick: int
) -> tuple[NoisyState, _Move, str]:
    """Bound (or reuse and improve the bounds of) the MOMDP from the robot's cell, DFA state
    and belief; follow the policy, or the frontier fallback when the guarantee is below the
    threshold. The state (model, solver, bounds, steps to go), the move and its reason."""
    knowledge = state.knowledge
    steps, words = steps_to_go(mind, tick)
    model = state.model
    if model is None or not np.array_equal(model.free, knowledge.free):
        model = None
    if model is None or (cell, q) not in model.index:
        model = Momdp(
            free=knowledge.free,
            labels=knowledge.labels,
            dfa=mind.dfa,
            hidden=mind.hidden,
            sensor=mind.sensor,
            slip=mind.slip,
            start=cell,
            start_state=q,
        )
        state = replace(state, model=model, solution=None)
    i = model.index[(cell, q)]
    root = [(i, 1.0, belief)]
    sol = state.solution
    fresh = (
        sol is None
        or sol.model is not model
        or (steps is not None and (sol.horizon is None or steps > sol.horizon))
    )
    if fresh:
        sol = solve_start(
            model, root, horizon=steps, epsilon=mind.epsilon, max_backups=mind.max_beliefs
        )
        state = replace(state, replans=state.replans + 1)
    else:
        assert sol is not None
        if sol.upper(i, belief, steps) - sol.lower(i, belief, steps) > mind.epsilon:
            # Improve a copy (the older state stays as it was: steps are pure). Bounds only
            # tighten, so the policy still achieves every guarantee reported before.
            sol = sol.copy()
            sol.improve(root, k=steps, epsilon=mind.epsilon, max_backups=mind.tick_beliefs)
    state = replace(state, solution=sol)
    bounds = Bounds(lower=sol.lower(i, belief, steps), upper=sol.upper(i, belief, steps))
    if state.probability is None:
        state = replace(
            state, probability=bounds.lower, guarantee=f"P >= {bounds.lower:.4f} {words}"
        )
    state = replace(state, bounds=bounds, steps_left=steps)
    where = f"P in [{bounds.lower:.4f}, {bounds.upper:.4f}] {words}"
    if fresh and state.replans > 1:
        where += "; re-solved (the map changed)"
    below = mind.threshold is not None and bounds.lower < mind.threshold
    pick = _frontier(mind, state, cell, q, belief) if below else None
    if pick is not None and len(pick[1]) > 1:
        _, path, keep = pick
        frontier = path[-1]
        reason = (
            f"{where} is below the threshold {mind.threshold}; frontier {list(frontier)} at "
            f"{len(path) - 1} moves keeps P(no bad prefix) = {keep:.4f}"
        )
        move = _Move(common.action_towards(cell, path[1]), "frontier", tuple(path), frontier)
        return state, move, reason
    action = sol.action(i, belief, steps)
    dr, dc = MOVES[action]
    nxt = (cell[0] + dr, cell[1] + dc)
    rows, cols = knowledge.shape
    inside = 0 <= nxt[0] < rows and 0 <= nxt[1] < cols
    plan = (cell, nxt) if inside and knowledge.free[nxt] else (cell,)
    reason = f"MOMDP policy: {where}"
    if below:
        reason += f", below the threshold {mind.threshold} and no frontier left"
    return state, _Move(cast(Action, action), "plan", plan), reason
