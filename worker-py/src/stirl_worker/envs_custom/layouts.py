"""PointMaze geometry (docs/algorithms.md §9.1), free of mujoco so plotting code can import it."""

from __future__ import annotations

from dataclasses import asdict, dataclass

ARENA = (0.0, 0.0, 1.0, 1.0)  # (x0, y0, x1, y1): the unit square, walled on its border
START = (0.5, 0.1)
START_NOISE = 0.02  # uniform, per coordinate
GOAL = (0.5, 0.8)  # 0.17 below the top wall, so resting against it is never a success
GOAL_RADIUS = 0.1  # the drawn goal disc; success: ending inside it
POINT_RADIUS = 0.03
WALL_THICKNESS = 0.04


@dataclass(frozen=True)
class MazeLayout:
    """One variant's geometry. Rectangles are (x0, y0, x1, y1) in arena coordinates."""

    anchored: str  # "left" or "right": the edge the inner wall is attached to
    length: float  # ℓ, the inner wall's length along x
    height: float  # h, the inner wall's centre line
    arena: tuple[float, float, float, float] = ARENA
    start: tuple[float, float] = START
    start_noise: float = START_NOISE
    goal: tuple[float, float] = GOAL
    goal_radius: float = GOAL_RADIUS
    point_radius: float = POINT_RADIUS
    wall_thickness: float = WALL_THICKNESS

    def __post_init__(self) -> None:
        if self.anchored not in ("left", "right"):
            raise ValueError(f"anchored must be 'left' or 'right', not {self.anchored!r}")

    @property
    def wall(self) -> tuple[float, float, float, float]:
        """The inner wall's rectangle."""
        half = self.wall_thickness / 2
        if self.anchored == "left":
            x0, x1 = 0.0, self.length
        else:
            x0, x1 = 1.0 - self.length, 1.0
        return (x0, self.height - half, x1, self.height + half)

    @property
    def gap(self) -> tuple[float, float]:
        """The x interval of the opening beside the inner wall's free end."""
        return (self.length, 1.0) if self.anchored == "left" else (0.0, 1.0 - self.length)

    @property
    def border_walls(self) -> tuple[tuple[float, float, float, float], ...]:
        """The four border walls, just outside the arena (the arena's inside stays [0,1]²)."""
        t = self.wall_thickness
        x0, y0, x1, y1 = self.arena
        return (
            (x0 - t, y0 - t, x1 + t, y0),  # bottom
            (x0 - t, y1, x1 + t, y1 + t),  # top
            (x0 - t, y0, x0, y1),  # left
            (x1, y0, x1 + t, y1),  # right
        )

    def to_dict(self) -> dict:
        """Plain-JSON description, with the derived rectangles, for plots and metadata."""
        d = asdict(self)
        d["wall"] = self.wall
        d["gap"] = self.gap
        d["border_walls"] = self.border_walls
        return d


MAZE_VARIANTS: dict[str, MazeLayout] = {
    "stirl/PointMaze-v0": MazeLayout("left", 2 / 3, 1 / 2),  # the original
    "stirl/PointMazeI-v0": MazeLayout("left", 2 / 3, 1 / 3),
    "stirl/PointMazeII-v0": MazeLayout("left", 2 / 3, 2 / 3),
    "stirl/PointMazeIII-v0": MazeLayout("left", 1 / 3, 1 / 2),
    "stirl/PointMazeIV-v0": MazeLayout("right", 2 / 3, 1 / 2),
    "stirl/PointMazeV-v0": MazeLayout("right", 1 / 3, 1 / 2),
}
