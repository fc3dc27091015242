"""Random NavNet floor plans: walls, furniture, goal and textures from an integer seed.

``generate_layout(seed)`` is a pure function of the seed: it draws every random
number from ``numpy.random.default_rng(seed)`` in a fixed order, so the same seed
gives the same layout on any machine and numpy version that keeps the PCG64
stream (numpy >= 1.17).

Generation:
    1. Border walls, then recursive room division of the interior: dividing walls
       lie on even rows/columns and doorways on odd ones, so every room stays
       reachable; some doorways are widened.
    2. A few extra wall segments and pillars, each kept only if the free space stays
       4-connected (flood fill), and a few knocked-through walls that add loops.
    3. Furniture: 23 kinds, one cell each, placed preferably against walls, each kept
       only if the free space stays connected with the objects counted as obstacles
       (so Tasks B and C never block a passage completely).
    4. Goal: uniformly among the free cells whose mean shortest-path distance to all
       free cells is in the top quarter, so goals lie farther away than a random cell.
    5. Texture parameters for walls and floor, and a colour per object.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from .grid import GRID_SIZE, HEADINGS, all_pairs_distances, is_connected

__all__ = [
    "FURNITURE",
    "PATTERNS",
    "TextureParams",
    "PlacedObject",
    "Layout",
    "generate_layout",
]

#: The 23 household furniture kinds (each has its own 3-D shape in ``scene.py``).
FURNITURE = (
    "chair",
    "armchair",
    "stool",
    "table",
    "coffee_table",
    "desk",
    "bed",
    "sofa",
    "bench",
    "wardrobe",
    "bookshelf",
    "cabinet",
    "dresser",
    "nightstand",
    "tv_stand",
    "floor_lamp",
    "plant",
    "fridge",
    "stove",
    "washing_machine",
    "toilet",
    "bathtub",
    "piano",
)

#: Procedural texture patterns understood by ``scene.py``.
PATTERNS = ("plain", "stripes", "checker", "bricks", "planks", "noise", "dots")


@dataclass(frozen=True)
class TextureParams:
    """Parameters of a procedural texture.

    Attributes:
        pattern: one of ``PATTERNS``.
        color_a: base RGB colour in [0, 1].
        color_b: second RGB colour in [0, 1] (pattern colour).
        scale: pattern repeats per wall cell / floor cell (>= 1).
        seed: seed of the texture's own noise.
    """

    pattern: str = "plain"
    color_a: tuple[float, float, float] = (0.8, 0.8, 0.8)
    color_b: tuple[float, float, float] = (0.6, 0.6, 0.6)
    scale: int = 2
    seed: int = 0

    def __post_init__(self) -> None:
        if self.pattern not in PATTERNS:
            raise ValueError(f"pattern must be one of {PATTERNS}, got {self.pattern!r}")
        if int(self.scale) < 1:
            raise ValueError(f"scale must be >= 1, got {self.scale}")


@dataclass(frozen=True)
class PlacedObject:
    """One piece of furniture occupying one grid cell.

    Attributes:
        kind: one of ``FURNITURE``.
        cell: ``(i, j)`` grid cell.
        yaw: rotation about the vertical axis in radians, counter-clockwise from
            east (+j); the object's front faces this direction.
        color: main RGB colour in [0, 1].
    """

    kind: str
    cell: tuple[int, int]
    yaw: float = 0.0
    color: tuple[float, float, float] = (0.55, 0.4, 0.28)

    def __post_init__(self) -> None:
        if self.kind not in FURNITURE:
            raise ValueError(f"kind must be one of the {len(FURNITURE)} FURNITURE kinds, got {self.kind!r}")
        if len(self.cell) != 2:
            raise ValueError(f"cell must be (i, j), got {self.cell!r}")
        object.__setattr__(self, "cell", (int(self.cell[0]), int(self.cell[1])))
        object.__setattr__(self, "yaw", float(self.yaw))


@dataclass(frozen=True, eq=False)
class Layout:
    """A NavNet environment: walls, furniture, goal and textures.

    Attributes:
        seed: the seed it was generated from (any int for hand-made layouts).
        walls: ``(M, N)`` bool, True = wall (read-only copy).
        objects: placed furniture, at most one per cell, never on a wall or the goal.
        goal: ``(i, j)`` goal cell (free, not an object).
        wall_texture: texture of the walls.
        floor_texture: texture of the floor.
        wall_height: wall height in cells (metres: one cell = 1 m).

    Example:
        >>> walls = np.zeros((5, 5), bool); walls[0] = walls[-1] = walls[:, 0] = walls[:, -1] = True
        >>> lay = Layout(seed=0, walls=walls, objects=(PlacedObject("chair", (2, 2)),), goal=(1, 1))
        >>> int(lay.object_mask.sum()), lay.shape
        (1, (5, 5))
    """

    seed: int
    walls: np.ndarray
    objects: tuple[PlacedObject, ...] = ()
    goal: tuple[int, int] = (1, 1)
    wall_texture: TextureParams = field(default_factory=TextureParams)
    floor_texture: TextureParams = field(
        default_factory=lambda: TextureParams("checker", (0.7, 0.7, 0.65), (0.5, 0.5, 0.45), 1, 0)
    )
    wall_height: float = 1.6

    def __post_init__(self) -> None:
        walls = np.asarray(self.walls)
        if walls.ndim != 2 or min(walls.shape) < 3:
            raise ValueError(f"walls must be a 2-D (M, N) grid with M, N >= 3, got shape {walls.shape}")
        walls = walls.astype(bool).copy()
        walls.setflags(write=False)
        object.__setattr__(self, "walls", walls)
        object.__setattr__(self, "seed", int(self.seed))
        objects = tuple(self.objects)
        for obj in objects:
            if not isinstance(obj, PlacedObject):
                raise TypeError(f"objects must be PlacedObject instances, got {type(obj).__name__}")
        object.__setattr__(self, "objects", objects)
        m, n = walls.shape
        cells = [obj.cell for obj in objects]
        for i, j in cells:
            if not (0 <= i < m and 0 <= j < n) or walls[i, j]:
                raise ValueError(f"object cell ({i}, {j}) must be a free cell inside the {m} x {n} grid")
        if len(set(cells)) != len(cells):
            raise ValueError("objects must occupy distinct cells")
        goal = (int(self.goal[0]), int(self.goal[1]))
        if not (0 <= goal[0] < m and 0 <= goal[1] < n) or walls[goal] or goal in set(cells):
            raise ValueError(f"goal {goal} must be a free cell (no wall, no object) inside the grid")
        object.__setattr__(self, "goal", goal)

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape ``(M, N)``."""
        return (int(self.walls.shape[0]), int(self.walls.shape[1]))

    @property
    def object_mask(self) -> np.ndarray:
        """``(M, N)`` bool, True where a piece of furniture stands."""
        mask = np.zeros(self.shape, dtype=bool)
        for obj in self.objects:
            mask[obj.cell] = True
        return mask

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Layout):
            return NotImplemented
        return (
            self.seed == other.seed
            and np.array_equal(self.walls, other.walls)
            and self.objects == other.objects
            and self.goal == other.goal
            and self.wall_texture == other.wall_texture
            and self.floor_texture == other.floor_texture
            and self.wall_height == other.wall_height
        )

    __hash__ = object.__hash__

    def __reduce__(self):
        # rebuild through __init__ so an unpickled layout is validated and read-only again
        return (
            self.__class__,
            (self.seed, self.walls, self.objects, self.goal, self.wall_texture, self.floor_texture, self.wall_height),
        )


# ---------------------------------------------------------------- generation


def _divide(walls: np.ndarray, rng: np.random.Generator, r0: int, r1: int, c0: int, c1: int, depth: int) -> None:
    """Recursively split the room of interior cells rows r0..r1, cols c0..c1 (inclusive, odd bounds)."""
    h, w = r1 - r0 + 1, c1 - c0 + 1
    area = h * w
    # Large rooms are always split; medium ones sometimes, so room sizes vary.
    if depth > 0 and (area < 16 or (area < 60 and rng.random() < 0.45) or (area < 110 and rng.random() < 0.15)):
        return
    horizontal = h > w if h != w else bool(rng.random() < 0.5)
    lo, hi = (r0, r1) if horizontal else (c0, c1)
    candidates = []
    for pos in range(lo + 1, hi, 2):  # even positions between odd bounds
        a, b = pos - lo, hi - pos
        if min(a, b) >= 3 or (min(a, b) == 1 and max(a, b) >= 5):
            candidates.append(pos)
    if not candidates:
        return
    # Favour splits near the middle.
    centre = (lo + hi) / 2
    weights = np.array([1.0 / (1.0 + abs(p - centre)) for p in candidates])
    pos = int(candidates[rng.choice(len(candidates), p=weights / weights.sum())])
    span_lo, span_hi = (c0, c1) if horizontal else (r0, r1)
    doors = list(range(span_lo, span_hi + 1, 2))  # odd positions along the wall
    n_doors = 1 if (span_hi - span_lo) < 8 or rng.random() < 0.6 else 2
    chosen = rng.choice(len(doors), size=min(n_doors, len(doors)), replace=False)
    line = np.ones(span_hi - span_lo + 1, dtype=bool)
    for k in np.atleast_1d(chosen):
        d = doors[int(k)] - span_lo
        line[d] = False
        if rng.random() < 0.35:  # widen the doorway by one cell
            side = d + (1 if rng.random() < 0.5 else -1)
            if 0 <= side < len(line):
                line[side] = False
    if horizontal:
        walls[pos, span_lo : span_hi + 1] |= line
        _divide(walls, rng, r0, pos - 1, c0, c1, depth + 1)
        _divide(walls, rng, pos + 1, r1, c0, c1, depth + 1)
    else:
        walls[span_lo : span_hi + 1, pos] |= line
        _divide(walls, rng, r0, r1, c0, pos - 1, depth + 1)
        _divide(walls, rng, r0, r1, pos + 1, c1, depth + 1)


def _extra_walls(walls: np.ndarray, rng: np.random.Generator) -> None:
    """Add short wall segments / pillars and knock a few holes, keeping free space connected."""
    m, n = walls.shape
    for _ in range(int(rng.integers(2, 7))):
        length = int(rng.integers(1, 5))
        i, j = int(rng.integers(1, m - 1)), int(rng.integers(1, n - 1))
        di, dj = HEADINGS[int(rng.integers(4))]
        trial = walls.copy()
        for k in range(length):
            ci, cj = i + k * di, j + k * dj
            if 1 <= ci < m - 1 and 1 <= cj < n - 1:
                trial[ci, cj] = True
        if trial.sum() > walls.sum() and is_connected(trial) and (~trial).sum() >= 120:
            walls[:] = trial
    # Knock through interior wall cells between two free cells (loops, shortcuts).
    for _ in range(int(rng.integers(0, 4))):
        i, j = int(rng.integers(2, m - 2)), int(rng.integers(2, n - 2))
        if walls[i, j]:
            ns = ~walls[i - 1, j] and ~walls[i + 1, j] and walls[i, j - 1] and walls[i, j + 1]
            ew = ~walls[i, j - 1] and ~walls[i, j + 1] and walls[i - 1, j] and walls[i + 1, j]
            if ns or ew:
                walls[i, j] = False


def _random_color(rng: np.random.Generator, lo: float, hi: float, sat: float) -> tuple[float, float, float]:
    """A random RGB colour with brightness in [lo, hi] and saturation up to ``sat``."""
    hue = rng.random()
    s = rng.random() * sat
    v = lo + (hi - lo) * rng.random()
    rgb = np.array([abs(((hue * 6 + k) % 6) - 3) - 1 for k in (0, 4, 2)]).clip(0, 1)
    rgb = v * (1 - s + s * rgb)
    return tuple(round(float(x), 4) for x in rgb)


def _random_texture(rng: np.random.Generator, patterns: tuple[str, ...], bright: tuple[float, float]) -> TextureParams:
    pattern = patterns[int(rng.integers(len(patterns)))]
    a = _random_color(rng, bright[0], bright[1], 0.55)
    b = tuple(round(float(x), 4) for x in np.clip(np.array(a) * (0.55 + 0.3 * rng.random()), 0, 1))
    if rng.random() < 0.35:  # a contrasting second colour now and then
        b = _random_color(rng, bright[0] * 0.6, bright[1] * 0.8, 0.6)
    return TextureParams(pattern, a, b, int(rng.integers(1, 5)), int(rng.integers(2**31)))


_WOOD = ((0.55, 0.38, 0.22), (0.4, 0.26, 0.14), (0.7, 0.55, 0.38), (0.3, 0.2, 0.12))


def _object_color(kind: str, rng: np.random.Generator) -> tuple[float, float, float]:
    if kind in ("fridge", "stove", "washing_machine", "toilet", "bathtub"):
        g = 0.75 + 0.2 * rng.random()
        return (round(g, 4), round(g, 4), round(min(1.0, g + 0.03), 4))
    if kind == "plant":
        return (round(0.15 + 0.15 * rng.random(), 4), round(0.45 + 0.25 * rng.random(), 4), round(0.15 * rng.random(), 4))
    if kind in ("sofa", "armchair", "bed") or rng.random() < 0.3:
        return _random_color(rng, 0.35, 0.85, 0.8)
    base = np.array(_WOOD[int(rng.integers(len(_WOOD)))]) * (0.85 + 0.3 * rng.random())
    return tuple(round(float(x), 4) for x in base.clip(0, 1))


def _place_objects(walls: np.ndarray, rng: np.random.Generator) -> tuple[PlacedObject, ...]:
    m, n = walls.shape
    count = int(rng.integers(10, 21))
    occupied = walls.copy()
    objects: list[PlacedObject] = []
    # wall_next[l, i, j]: the neighbour of (i, j) in direction l is a wall (border cells are walls).
    padded = np.pad(walls, 1, constant_values=True)
    wall_next = np.stack([padded[1 + di : 1 + di + m, 1 + dj : 1 + dj + n] for di, dj in HEADINGS])
    against_wall = wall_next.any(axis=0)
    for _ in range(count * 4):  # bounded number of attempts
        if len(objects) == count:
            break
        free = np.argwhere(~occupied)
        # Furniture stands against walls three times as often as in the open.
        weights = np.where(against_wall[free[:, 0], free[:, 1]], 3.0, 1.0)
        k = int(rng.choice(len(free), p=weights / weights.sum()))
        i, j = int(free[k][0]), int(free[k][1])
        wall_dirs = [l for l in range(4) if wall_next[l, i, j]]
        trial = occupied.copy()
        trial[i, j] = True
        if not is_connected(trial):
            continue
        kind = FURNITURE[int(rng.integers(len(FURNITURE)))]
        if wall_dirs:  # back to the wall: face the opposite way
            back = wall_dirs[int(rng.integers(len(wall_dirs)))]
            facing = (back + 2) % 4
        else:
            facing = int(rng.integers(4))
        yaw = facing * math.pi / 2
        objects.append(PlacedObject(kind, (i, j), yaw, _object_color(kind, rng)))
        occupied = trial
    return tuple(objects)


def _choose_goal(occupied: np.ndarray, rng: np.random.Generator) -> tuple[int, int]:
    cells, dist = all_pairs_distances(occupied)
    # Integer sums rank like means and compare exactly on every machine.
    total = dist.sum(axis=1)
    threshold = np.quantile(total, 0.75)
    far = cells[total >= threshold]
    i, j = far[int(rng.integers(len(far)))]
    return (int(i), int(j))


def generate_layout(seed: int, size: int = GRID_SIZE) -> Layout:
    """Generate a random NavNet environment as a pure function of ``seed``.

    Args:
        seed: non-negative integer seed.
        size: grid side (odd, >= 9); the paper uses 19.

    Returns:
        A ``Layout`` whose free space is 4-connected both with and without the
        furniture counted as obstacles.

    Raises:
        ValueError: on a negative or non-integer seed or a bad size.

    Example:
        >>> lay = generate_layout(7)
        >>> lay.walls.shape, len(lay.objects) >= 10, lay == generate_layout(7)
        ((19, 19), True, True)
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative int, got {seed!r}")
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 9 or size % 2 == 0:
        raise ValueError(f"size must be an odd int >= 9, got {size!r}")
    rng = np.random.default_rng(int(seed))
    walls = np.zeros((size, size), dtype=bool)
    walls[0, :] = walls[-1, :] = walls[:, 0] = walls[:, -1] = True
    _divide(walls, rng, 1, size - 2, 1, size - 2, 0)
    _extra_walls(walls, rng)
    if not is_connected(walls):  # cannot happen by construction; checked for safety
        raise RuntimeError(f"layout {seed} has disconnected free space")
    objects = _place_objects(walls, rng)
    occupied = walls.copy()
    for obj in objects:
        occupied[obj.cell] = True
    goal = _choose_goal(occupied, rng)
    wall_texture = _random_texture(rng, ("plain", "stripes", "bricks", "checker", "noise", "dots"), (0.45, 0.95))
    floor_texture = _random_texture(rng, ("checker", "planks", "noise", "plain", "stripes"), (0.3, 0.8))
    wall_height = round(float(1.4 + 0.6 * rng.random()), 4)
    return Layout(int(seed), walls, objects, goal, wall_texture, floor_texture, wall_height)


def replace(layout: Layout, **changes) -> Layout:
    """``dataclasses.replace`` for layouts (validates again)."""
    return dataclasses.replace(layout, **changes)
