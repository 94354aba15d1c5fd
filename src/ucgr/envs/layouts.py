"""Maze layouts shared by the point mass and the Brax ant.

A layout is a text grid: ``#`` wall, ``R`` the start (exactly one), ``G`` a goal cell, ``.`` a free
cell that is not a goal. Cell ``(i, j)`` is row ``i``, column ``j``. In world coordinates with cell
size ``size`` the centre of cell ``(i, j)`` is ``(x, y) = (i * size, j * size)`` and the cell spans
``[i*size - size/2, i*size + size/2]`` in x and likewise in y.

Evaluation sets: ``easy`` is every ``G`` cell; ``hard`` is a fixed list for U and Big (DESIGN.md) and,
for Hardest and any user layout, every ``G`` cell whose shortest 4-connected path from ``R`` is at
least ``HARD_FRACTION`` x the longest such path over the ``G`` cells.

Pure numpy; only :meth:`Layout.cell_index_jax` touches JAX (imported lazily).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Optional

import numpy as np

HARD_FRACTION = 0.6
ALLOWED_CHARS = frozenset("#RG.")

Cell = tuple[int, int]


class LayoutError(ValueError):
    """A malformed layout; the message is one line naming the problem."""


def bfs_distances(walls: np.ndarray, start: Cell) -> np.ndarray:
    """(h, w) int64: the shortest 4-connected path length from ``start`` to every cell through
    non-wall cells (``walls`` (h, w) bool); -1 at the other walls and at cells that cannot be
    reached (the start is 0 whatever it holds)."""
    h, w = walls.shape
    dist = np.full((h, w), -1, dtype=np.int64)
    si, sj = start
    dist[si, sj] = 0
    queue = deque([start])
    while queue:
        i, j = queue.popleft()
        for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
            ni, nj = i + di, j + dj
            if 0 <= ni < h and 0 <= nj < w and not walls[ni, nj] and dist[ni, nj] < 0:
                dist[ni, nj] = dist[i, j] + 1
                queue.append((ni, nj))
    return dist


@dataclass(frozen=True)
class Layout:
    """A validated maze grid. Construction validates (raises :class:`LayoutError`).

    ``hard_cells``: an explicit hard evaluation set (must be ``G`` cells); ``None`` means the rule
    "BFS distance >= 0.6 x the longest BFS distance over the G cells".
    """

    name: str
    grid: tuple
    hard_cells: Optional[tuple] = field(default=None, compare=True)

    # ------------------------------------------------------------------ validation
    def __post_init__(self):
        grid = tuple(str(r) for r in self.grid)
        object.__setattr__(self, "grid", grid)
        if self.hard_cells is not None:
            object.__setattr__(
                self, "hard_cells", tuple((int(i), int(j)) for i, j in self.hard_cells))
        where = f"layout {self.name!r}"
        if not grid:
            raise LayoutError(f"{where}: empty grid")
        width = len(grid[0])
        for i, row in enumerate(grid):
            if len(row) != width:
                raise LayoutError(
                    f"{where}: ragged rows: row {i} has width {len(row)}, row 0 has width {width}")
        for i, row in enumerate(grid):
            for j, ch in enumerate(row):
                if ch not in ALLOWED_CHARS:
                    raise LayoutError(
                        f"{where}: unknown character {ch!r} at cell ({i}, {j}); "
                        f"allowed: '#' wall, 'R' start, 'G' goal, '.' free")
        starts = [(i, j) for i, row in enumerate(grid) for j, ch in enumerate(row) if ch == "R"]
        if len(starts) != 1:
            cells = ", ".join(str(c) for c in starts)
            raise LayoutError(
                f"{where}: needs exactly one start 'R', found {len(starts)}"
                + (f" at {cells}" if starts else ""))
        if not any("G" in row for row in grid):
            raise LayoutError(f"{where}: no goal cell 'G'")
        h = len(grid)
        for i, row in enumerate(grid):
            for j, ch in enumerate(row):
                if (i in (0, h - 1) or j in (0, width - 1)) and ch != "#":
                    raise LayoutError(
                        f"{where}: outer border must be all '#', cell ({i}, {j}) is {ch!r}")
        dist = self._dist
        unreachable = [c for c in self.goal_cells if dist[c] < 0]
        if unreachable:
            more = f" (and {len(unreachable) - 1} more)" if len(unreachable) > 1 else ""
            raise LayoutError(
                f"{where}: goal cell {unreachable[0]} is unreachable from the start "
                f"{starts[0]}{more}")
        if self.hard_cells is not None:
            goals = set(self.goal_cells)
            for c in self.hard_cells:
                if c not in goals:
                    raise LayoutError(f"{where}: hard cell {c} is not a 'G' cell")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_text(cls, text: str, name: str, hard_cells=None) -> "Layout":
        """Parse a text grid; blank lines and trailing whitespace are ignored."""
        rows = tuple(line.rstrip() for line in text.splitlines())
        rows = tuple(r for r in rows if r)
        return cls(name=name, grid=rows, hard_cells=hard_cells)

    def to_text(self) -> str:
        return "\n".join(self.grid) + "\n"

    # ------------------------------------------------------------------ static facts
    @property
    def height(self) -> int:
        return len(self.grid)

    @property
    def width(self) -> int:
        return len(self.grid[0])

    @property
    def walls(self) -> np.ndarray:
        """(height, width) bool, True at walls (a fresh copy)."""
        return np.array([[ch == "#" for ch in row] for row in self.grid], dtype=bool)

    @property
    def start(self) -> Cell:
        for i, row in enumerate(self.grid):
            j = row.find("R")
            if j >= 0:
                return (i, j)
        raise LayoutError(f"layout {self.name!r}: no start")  # unreachable after validation

    @property
    def goal_cells(self) -> list:
        """Every ``G`` cell, row-major."""
        return [(i, j) for i, row in enumerate(self.grid) for j, ch in enumerate(row) if ch == "G"]

    @property
    def free_cells(self) -> list:
        """Every non-wall cell (``R``, ``G``, ``.``), row-major."""
        return [(i, j) for i, row in enumerate(self.grid) for j, ch in enumerate(row) if ch != "#"]

    @cached_property
    def _dist(self) -> np.ndarray:
        return bfs_distances(self.walls, self.start)

    def bfs_distance(self) -> np.ndarray:
        """(height, width) int: shortest 4-connected path length from ``R``; -1 at walls and at
        cells that cannot be reached."""
        return self._dist.copy()

    def longest_goal_path(self) -> int:
        """The largest BFS distance from ``R`` over the ``G`` cells."""
        d = self._dist
        return int(max(d[c] for c in self.goal_cells))

    @property
    def easy(self) -> list:
        """The easy evaluation set: every ``G`` cell, row-major."""
        return self.goal_cells

    @property
    def hard(self) -> list:
        """The hard evaluation set (explicit list, or the 0.6 x longest-path rule), row-major
        for the rule."""
        if self.hard_cells is not None:
            return list(self.hard_cells)
        d = self._dist
        threshold = HARD_FRACTION * self.longest_goal_path()
        return [c for c in self.goal_cells if d[c] >= threshold]

    # ------------------------------------------------------------------ coordinates
    @staticmethod
    def cell_center(i: int, j: int, size: float = 1.0) -> tuple:
        """World (x, y) of the centre of cell (i, j)."""
        return (i * size, j * size)

    @staticmethod
    def cell_of(x: float, y: float, size: float = 1.0) -> tuple:
        """The cell (i, j) containing world point (x, y), by rounding (not clipped to the grid)."""
        return (int(np.round(x / size)), int(np.round(y / size)))

    def cell_index_jax(self, xy, size: float = 1.0):
        """JAX version of :meth:`cell_of`: flattened index ``i * width + j`` (int32) of the cell
        containing ``xy[..., :2]``, with i and j clipped to the grid. jit/vmap friendly."""
        import jax.numpy as jnp

        xy = jnp.asarray(xy)
        ij = jnp.round(xy[..., :2] / size).astype(jnp.int32)
        i = jnp.clip(ij[..., 0], 0, self.height - 1)
        j = jnp.clip(ij[..., 1], 0, self.width - 1)
        return (i * self.width + j).astype(jnp.int32)


def load_layout(path, name: Optional[str] = None) -> Layout:
    """Read a layout from a text file; the name defaults to the file's stem."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise LayoutError(f"cannot read layout file {str(p)!r}: {e.strerror or e}") from e
    return Layout.from_text(text, name or p.stem)


U = Layout.from_text(
    """
#####
#RGG#
###G#
#GGG#
#####
""",
    "u",
    hard_cells=((3, 1), (3, 2), (3, 3)),
)

BIG = Layout.from_text(
    """
########
#RG##GG#
#GG#GGG#
##GGG###
#GG#GGG#
#G#GG#G#
#GGG#GG#
########
""",
    "big",
    hard_cells=((1, 5), (1, 6), (2, 5), (2, 6), (5, 3), (5, 6), (6, 2), (6, 3), (6, 5), (6, 6)),
)

HARDEST = Layout.from_text(
    """
############
#RGGG#GGGGG#
#G##G#G#G#G#
#GGGGGG#GGG#
#G####G###G#
#GG#G#GGGGG#
##G#G#G#G###
#GG#GGG#GGG#
############
""",
    "hardest",
)

BUILTIN = {"u": U, "big": BIG, "hardest": HARDEST}
