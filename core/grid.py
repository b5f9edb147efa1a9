"""Grid maps: the text format (`#` wall, `.` free, a letter = a labelled free cell) as a value."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from tlswarm.core.errors import TlswarmError

Cell = tuple[int, int]

# The four motion primitives and their (row, col) offsets; order fixes tie-breaking everywhere.
MOVES: dict[str, Cell] = {"N": (-1, 0), "S": (1, 0), "W": (0, -1), "E": (0, 1)}


class MapError(TlswarmError):
    """A map text is malformed: the message gives the line and column of the bad character."""


@dataclass(frozen=True, eq=False)
class Grid:
    """A 4-connected grid of cells; ``free[r, c]`` is False for walls.

    ``letters[r, c]`` is the map character ('#', '.', or a label letter). ``labels[r, c]`` is the
    frozenset of propositions true in the cell (empty for walls and plain free cells). Cells
    outside the text's bounding box are walls: rows shorter than the longest are padded with '#'.
    """

    free: npt.NDArray[np.bool_]
    letters: npt.NDArray[np.str_]
    labels: npt.NDArray[np.object_]  # of frozenset[str]

    @staticmethod
    def parse(text: str, labels: Mapping[str, str] | None = None, *, first_line: int = 1) -> Grid:
        """Parse a map; ``labels`` maps a letter to its proposition (default: the letter itself).

        ``first_line`` is the line of the map's first row in the enclosing file, for messages.
        """
        lines = text.splitlines()
        # A TOML multi-line string may start or end with blank lines; they are not map rows.
        while lines and not lines[0].strip():
            lines.pop(0)
            first_line += 1
        while lines and not lines[-1].strip():
            lines.pop()
        if not lines:
            raise MapError(
                f"line {first_line}: the map is empty; expected rows of '#', '.', letters"
            )
        width = max(len(line.rstrip()) for line in lines)
        rows = len(lines)
        free = np.zeros((rows, width), dtype=bool)
        letters = np.full((rows, width), "#", dtype="<U1")
        cell_labels = np.empty((rows, width), dtype=object)
        empty: frozenset[str] = frozenset()
        cell_labels.fill(empty)
        for r, line in enumerate(lines):
            for c, ch in enumerate(line.rstrip()):
                if ch == "#" or ch == " ":
                    continue
                if ch == ".":
                    free[r, c] = True
                    letters[r, c] = "."
                elif ch.isalpha():
                    free[r, c] = True
                    letters[r, c] = ch
                    name = ch if labels is None else labels.get(ch)
                    if name is None:
                        raise MapError(
                            f"line {first_line + r}, column {c + 1}: letter {ch!r} has no entry "
                            f"in [labels]; expected one of {sorted(labels or {})}"
                        )
                    cell_labels[r, c] = frozenset([name])
                else:
                    raise MapError(
                        f"line {first_line + r}, column {c + 1}: unexpected character {ch!r}; "
                        "expected '#' (wall), '.' (free) or a letter (labelled free cell)"
                    )
        free.setflags(write=False)
        letters.setflags(write=False)
        cell_labels.setflags(write=False)
        return Grid(free=free, letters=letters, labels=cell_labels)

    @property
    def shape(self) -> Cell:
        return (int(self.free.shape[0]), int(self.free.shape[1]))

    @property
    def rows(self) -> int:
        return int(self.free.shape[0])

    @property
    def cols(self) -> int:
        return int(self.free.shape[1])

    def propositions(self) -> tuple[str, ...]:
        """Every proposition that labels some cell, sorted."""
        names: set[str] = set()
        for cell in self.labels.ravel():
            names |= cell
        return tuple(sorted(names))

    def in_bounds(self, cell: Cell) -> bool:
        r, c = cell
        return 0 <= r < self.rows and 0 <= c < self.cols

    def is_free(self, cell: Cell) -> bool:
        return self.in_bounds(cell) and bool(self.free[cell])

    def labels_at(self, cell: Cell) -> frozenset[str]:
        return self.labels[cell] if self.in_bounds(cell) else frozenset()

    def neighbours(self, cell: Cell) -> Iterator[tuple[str, Cell]]:
        """Free 4-neighbours of a cell with the move that reaches them, in MOVES order."""
        r, c = cell
        for move, (dr, dc) in MOVES.items():
            nxt = (r + dr, c + dc)
            if self.is_free(nxt):
                yield move, nxt

    def free_cells(self) -> list[Cell]:
        return [(int(r), int(c)) for r, c in np.argwhere(self.free)]

    def to_text(self) -> str:
        return "\n".join("".join(row) for row in self.letters)


def line_of_sight(free: npt.NDArray[np.bool_], a: Cell, b: Cell) -> bool:
    """True when the segment between the centres of ``a`` and ``b`` crosses no wall of ``free``.

    The one line-of-sight rule of the project: the simulator's sensor and the MOMDP's
    observation model both use it.

    Exact integer supercover walk: every cell whose interior the segment enters, other than the
    two ends, must be free; where the segment passes exactly through a lattice corner it is
    blocked only when both cells beside the corner (off the segment) are walls, a closed crack.
    The end cell itself may be a wall (a wall is seen). Symmetric in ``a`` and ``b``.
    """
    rows, cols = free.shape
    (r, c), (r1, c1) = a, b
    dr, dc = r1 - r, c1 - c
    nr, nc = abs(dr), abs(dc)
    sr = 1 if dr > 0 else -1
    sc = 1 if dc > 0 else -1

    def wall(rr: int, cc: int) -> bool:
        return not (0 <= rr < rows and 0 <= cc < cols and free[rr, cc])

    ir = ic = 0
    while ir < nr or ic < nc:
        # Compare the parameters of the next horizontal and vertical grid-line crossings,
        # (2*ic + 1) / (2*nc) against (2*ir + 1) / (2*nr), in integers.
        lhs = (2 * ic + 1) * nr
        rhs = (2 * ir + 1) * nc
        if lhs == rhs:
            # Through a corner: the two side cells are (r + sr, c) and (r, c + sc).
            if wall(r + sr, c) and wall(r, c + sc):
                return False
            r += sr
            c += sc
            ir += 1
            ic += 1
        elif lhs < rhs:
            c += sc
            ic += 1
        else:
            r += sr
            ir += 1
        if (r, c) != (r1, c1) and wall(r, c):
            return False
    return True
