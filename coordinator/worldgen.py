"""World generator: seeded building maps of rooms, doors, corridors and labelled request cells."""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage, spatial

from tlswarm.core.errors import TlswarmError
from tlswarm.core.grid import Cell, Grid

MIN_ROOM = 3  # the smallest room interior, in cells, along either side
MAX_SIDE = 1000  # a larger map is almost surely a typo; the planner would not cope anyway
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
# Four-connectivity, the robots' motion model: diagonal neighbours are not connected.
_FOUR = np.array([[0, 1, 0], [1, 1, 1], [0, 1, 0]], dtype=bool)


class WorldError(TlswarmError):
    """Bad world-generator arguments: the message names the argument and what was expected."""


@dataclass(frozen=True, kw_only=True)
class Room:
    """A room's interior rectangle, rows ``top..bottom`` and columns ``left..right`` inclusive."""

    top: int
    left: int
    bottom: int
    right: int

    def cells(self) -> list[Cell]:
        return [
            (r, c)
            for r in range(self.top, self.bottom + 1)
            for c in range(self.left, self.right + 1)
        ]


@dataclass(frozen=True, kw_only=True)
class World:
    """A generated map: its text (grid.py format), the letter -> request type table, and parts."""

    rows: int
    cols: int
    text: str
    labels: dict[str, str]
    rooms: tuple[Room, ...]
    doors: tuple[Cell, ...]
    corridors: tuple[Cell, ...]
    requests: dict[str, tuple[Cell, ...]]

    def grid(self) -> Grid:
        return Grid.parse(self.text, self.labels)

    def start_cells(self, n: int, rng: np.random.Generator) -> tuple[Cell, ...]:
        """``n`` distinct free cells for robots: not labelled, not doorways, drawn from ``rng``."""
        taken = {c for cells in self.requests.values() for c in cells} | set(self.doors)
        lines = self.text.splitlines()
        free = [
            (r, c)
            for r, line in enumerate(lines)
            for c, ch in enumerate(line)
            if ch == "." and (r, c) not in taken
        ]
        if n > len(free):
            raise WorldError(
                f"{n} robots do not fit in the {self.rows}x{self.cols} world: only "
                f"{len(free)} free unlabelled cells"
            )
        order = rng.permutation(len(free))[:n]
        return tuple(free[int(i)] for i in order)


@dataclass(frozen=True)
class _Split:
    """One partition step: ``line`` is the separating row (or column) index."""

    horizontal: bool  # True: the separator is a row; the two sides are above and below
    line: int
    lo: int  # the span of the separator along its own direction, inclusive
    hi: int
    corridor: bool  # a corridor row/column flanked by two walls instead of a single wall


def parse_size(text: str) -> tuple[int, int]:
    """``"ROWSxCOLS"`` -> (rows, cols), each between MIN_ROOM + 2 and MAX_SIDE."""
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not match:
        raise WorldError(f"size {text!r}: expected ROWSxCOLS, e.g. 30x40")
    rows, cols = int(match.group(1)), int(match.group(2))
    for name, value in (("rows", rows), ("columns", cols)):
        if not MIN_ROOM + 2 <= value <= MAX_SIDE:
            raise WorldError(
                f"size {text!r}: {name} must be between {MIN_ROOM + 2} and {MAX_SIDE}, got {value}"
            )
    return rows, cols


def parse_requests(text: str) -> tuple[tuple[str, int], ...]:
    """``"sample=2,base=1"`` -> (("sample", 2), ("base", 1)); an empty text is no requests."""
    out: list[tuple[str, int]] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        name, eq, count = (s.strip() for s in part.partition("="))
        if not eq or not _NAME.match(name) or not count.isdigit():
            raise WorldError(
                f"requests {text!r}: bad item {part!r}; expected TYPE=COUNT with TYPE a "
                "proposition name and COUNT a non-negative integer"
            )
        if any(name == n for n, _ in out):
            raise WorldError(f"requests {text!r}: type {name!r} is given twice")
        out.append((name, int(count)))
    return tuple(out)


def assign_letters(names: Sequence[str]) -> dict[str, str]:
    """Map letter -> request type: a type's own first letter when free, else the next free one."""
    pool = [chr(c) for c in range(ord("a"), ord("z") + 1)]
    pool += [ch.upper() for ch in pool]
    if len(names) > len(pool):
        raise WorldError(f"{len(names)} request types: a map has letters for at most {len(pool)}")
    used: dict[str, str] = {}
    for name in names:
        wanted = [ch for ch in name if ch.isalpha()] + [ch.swapcase() for ch in name[:1]]
        letter = next((ch for ch in wanted if ch not in used), None)
        if letter is None:
            letter = next(ch for ch in pool if ch not in used)
        used[letter] = name
    return used


def generate(
    *,
    rows: int,
    cols: int,
    rooms: int | None,
    requests: Mapping[str, int] | Sequence[tuple[str, int]] = (),
    rng: np.random.Generator,
) -> World:
    """A walled map of ``rooms`` rooms joined by doors and corridors; every free cell connected.

    ``rooms=None`` picks one room per ~80 interior cells (as many as fit).

    The interior is split recursively (binary space partitioning, always the largest room
    first); large splits leave a one-cell corridor between two walls, small ones a single wall.
    Each split gets a door across every wall it made, so by induction every room is reachable;
    a final pass carves a passage should any free cell still be cut off.
    """
    if not (MIN_ROOM + 2 <= rows <= MAX_SIDE and MIN_ROOM + 2 <= cols <= MAX_SIDE):
        raise WorldError(
            f"size {rows}x{cols}: rows and columns must be between {MIN_ROOM + 2} and {MAX_SIDE}"
        )
    if rooms is not None and rooms < 1:
        raise WorldError(f"rooms: expected a positive integer, got {rooms}")
    items = tuple(requests.items()) if isinstance(requests, Mapping) else tuple(requests)
    for name, count in items:
        if not _NAME.match(name):
            raise WorldError(f"request type {name!r}: expected a proposition name (identifier)")
        if count < 0:
            raise WorldError(f"request type {name!r}: expected a non-negative count, got {count}")
    leaves, splits = _partition(rows, cols, rooms, rng)
    free = np.zeros((rows, cols), dtype=bool)
    for room in leaves:
        free[room.top : room.bottom + 1, room.left : room.right + 1] = True
    corridor_cells: list[Cell] = []
    for split in splits:
        if split.corridor:
            cells = _line(split, split.line, split.lo, split.hi)
            corridor_cells += cells
            for cell in cells:
                free[cell] = True
    doors: list[Cell] = []
    for split in splits:
        walls = [split.line - 1, split.line + 1] if split.corridor else [split.line]
        for wall in walls:
            doors += _doors(free, split, wall, rng)
        if split.corridor:
            doors += _corridor_ends(free, split)
    doors += _reconnect(free)
    letters = assign_letters([name for name, _ in items])
    placed = _place_requests(free, leaves, set(doors), items, rng)
    chars = np.where(free, ".", "#").astype("<U1")
    by_name = {name: letter for letter, name in letters.items()}
    for name, cells_of_name in placed.items():
        for cell in cells_of_name:
            chars[cell] = by_name[name]
    text = "\n".join("".join(row) for row in chars)
    return World(
        rows=rows,
        cols=cols,
        text=text,
        labels=letters,
        rooms=tuple(leaves),
        doors=tuple(sorted(set(doors))),
        corridors=tuple(corridor_cells),
        requests=placed,
    )


def _partition(
    rows: int, cols: int, rooms: int | None, rng: np.random.Generator
) -> tuple[list[Room], list[_Split]]:
    leaves = [Room(top=1, left=1, bottom=rows - 2, right=cols - 2)]
    interior = (rows - 2) * (cols - 2)
    target = max(1, interior // 80) if rooms is None else rooms
    splits: list[_Split] = []
    while len(leaves) < target:
        splittable = [i for i, room in enumerate(leaves) if _can_split(room)]
        if not splittable and rooms is None:
            break
        if not splittable:
            raise WorldError(
                f"rooms: {rooms} rooms do not fit in {rows}x{cols}; at most {len(leaves)} rooms "
                f"of at least {MIN_ROOM}x{MIN_ROOM} cells fit"
            )
        areas = np.array([_area(leaves[i]) for i in splittable])
        biggest = [i for i, a in zip(splittable, areas, strict=True) if a == areas.max()]
        index = biggest[int(rng.integers(len(biggest)))]
        room = leaves.pop(index)
        height, width = room.bottom - room.top + 1, room.right - room.left + 1
        # Split across the longer side, so rooms stay roughly square.
        horizontal = height >= width
        length = height if horizontal else width
        # Corridors only where the room is big (the top of the partition): the building's halls.
        corridor = length >= 2 * MIN_ROOM + 3 and _area(room) * 4 >= interior
        start = room.top if horizontal else room.left
        margin = MIN_ROOM + (1 if corridor else 0)
        lo, hi = start + margin, start + length - 1 - margin
        # Stay in the middle half when there is room: balanced splits, fewer slivers.
        quarter = (hi - lo) // 4
        line = int(rng.integers(lo + quarter, hi - quarter + 1))
        gap = 2 if corridor else 1
        if horizontal:
            a = Room(top=room.top, left=room.left, bottom=line - gap, right=room.right)
            b = Room(top=line + gap, left=room.left, bottom=room.bottom, right=room.right)
            splits.append(_Split(True, line, room.left, room.right, corridor))
        else:
            a = Room(top=room.top, left=room.left, bottom=room.bottom, right=line - gap)
            b = Room(top=room.top, left=line + gap, bottom=room.bottom, right=room.right)
            splits.append(_Split(False, line, room.top, room.bottom, corridor))
        leaves[index:index] = [a, b]
    return leaves, splits


def _area(room: Room) -> int:
    return (room.bottom - room.top + 1) * (room.right - room.left + 1)


def _can_split(room: Room) -> bool:
    height, width = room.bottom - room.top + 1, room.right - room.left + 1
    return max(height, width) >= 2 * MIN_ROOM + 1


def _line(split: _Split, index: int, lo: int, hi: int) -> list[Cell]:
    return [(index, k) if split.horizontal else (k, index) for k in range(lo, hi + 1)]


def _doors(free: np.ndarray, split: _Split, wall: int, rng: np.random.Generator) -> list[Cell]:
    """Open one door (two on long walls, sometimes) where both sides of ``wall`` are free."""
    candidates = []
    for cell in _line(split, wall, split.lo, split.hi):
        r, c = cell
        a, b = ((r - 1, c), (r + 1, c)) if split.horizontal else ((r, c - 1), (r, c + 1))
        if free[a] and free[b]:
            candidates.append(cell)
    if not candidates:
        return []  # cannot happen for MIN_ROOM >= 2; _reconnect covers it regardless
    count = 2 if len(candidates) >= 12 and rng.random() < 0.3 else 1
    picks = rng.choice(len(candidates), size=count, replace=False)
    opened = [candidates[int(i)] for i in picks]
    for cell in opened:
        free[cell] = True
    return opened


def _corridor_ends(free: np.ndarray, split: _Split) -> list[Cell]:
    """Join a corridor to whatever lies past the wall at each of its ends (often a hall)."""
    opened = []
    for end, beyond in ((split.lo - 1, split.lo - 2), (split.hi + 1, split.hi + 2)):
        cell = (split.line, end) if split.horizontal else (end, split.line)
        past = (split.line, beyond) if split.horizontal else (beyond, split.line)
        inside = 0 < past[0] < free.shape[0] - 1 and 0 < past[1] < free.shape[1] - 1
        if inside and free[past] and not free[cell]:
            free[cell] = True
            opened.append(cell)
    return opened


def _reconnect(free: np.ndarray) -> list[Cell]:
    """Carve straight passages until the free cells form one 4-connected component."""
    carved: list[Cell] = []
    while True:
        labels, count = ndimage.label(free, structure=_FOUR)
        if count <= 1:
            return carved
        main = np.argwhere(labels == 1)
        other = np.argwhere(labels == 2)
        # The closest pair (Manhattan) of cells across the two components.
        dist, nearest = spatial.cKDTree(main).query(other, p=1)
        j = int(np.argmin(dist))
        (r0, c0), (r1, c1) = main[int(nearest[j])], other[j]
        path = [(r0, c) for c in range(min(c0, c1), max(c0, c1) + 1)]
        path += [(r, c1) for r in range(min(r0, r1), max(r0, r1) + 1)]
        for cell in path:
            if not free[cell]:
                free[cell] = True
                carved.append((int(cell[0]), int(cell[1])))


def _place_requests(
    free: np.ndarray,
    leaves: list[Room],
    doors: set[Cell],
    items: tuple[tuple[str, int], ...],
    rng: np.random.Generator,
) -> dict[str, tuple[Cell, ...]]:
    """Requests go inside rooms, spread over them: rooms taken in a random round-robin order."""
    pools = []
    for room in leaves:
        cells = [c for c in room.cells() if free[c] and c not in doors]
        pools.append([cells[int(i)] for i in rng.permutation(len(cells))])
    total = sum(count for _, count in items)
    capacity = sum(len(p) for p in pools)
    if total > capacity:
        raise WorldError(
            f"requests: {total} request cells do not fit in {len(leaves)} rooms "
            f"({capacity} room cells)"
        )
    order = [int(i) for i in rng.permutation(len(pools))]
    placed: dict[str, tuple[Cell, ...]] = {}
    turn = 0
    for name, count in items:
        cells = []
        while len(cells) < count:
            pool = pools[order[turn % len(order)]]
            turn += 1
            if pool:
                cells.append(pool.pop())
        placed[name] = tuple(cells)
    return placed
