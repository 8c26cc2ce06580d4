"""The plane of a recording's 2D views, and the arm in it along the desired motion.

The plane (`Plane`) is the path's: a world point p shows at (u·p, v·p) [m] (`CirclePath.in_plane`;
the paper's circle: x, y), v up. A joint-space path has no plane: its views show the world plane
(x-y, x-z or y-z) that drops the axis along which the arm's joints and end point move least over
the run (a planar arm's own plane). The rulers name the axes (`x`, `−z`, …; `u`, `v` for
directions that are not the world's). The arm is drawn as its chain (`ArmKinematics.chain`: each
joint's axis point, then the end point), and the views show its whole reach (`plane_bounds`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from afc_mujoco.arms.arm import Arm
from afc_mujoco.arms.path import CirclePath, JointReference, Path
from afc_mujoco.arms.reference import PathError, arm_kinematics, reference_on_grid
from afc_mujoco.sim.scenario import Scenario

# Legend entries in the plane, as fractions of the larger side of the part shown: the first one's
# distance from the left and top edges, the rows' spacing, the second column's offset.
LEGEND_LEFT, LEGEND_TOP, LEGEND_ROW, LEGEND_COLUMN = 0.08, 0.05, 0.08, 0.22
LEGEND_LABEL = 0.07  # the room a label (centred on its marker) takes right of it, likewise
MAX_LEGEND = 0.75  # the largest share of the side a legend is given room above the drawing for
REACH_POSES = 720  # poses per period of the path that `plane_bounds` looks at


@dataclass(frozen=True)
class Plane:
    """The plane of the 2D views: a world point p shows at (u·p, v·p) [m], v up; names: the rulers' ('x', 'y')."""

    axes: tuple[float, ...]  # (ux, uy, uz, vx, vy, vz), orthonormal
    names: tuple[str, str]

    def project(self, points: np.ndarray) -> np.ndarray:
        """Coordinates (..., 2) [m] of world points (..., 3) (for a circle: its `CirclePath.in_plane`)."""
        return np.asarray(points) @ np.reshape(self.axes, (2, 3)).T


def plane_of(scenario: Scenario) -> Plane:
    """The plane of the scenario's 2D views (see the module docstring)."""
    return _plane(scenario.arm, scenario.followed, scenario.simulation.timestep_s, scenario.simulation.n_steps)


@lru_cache(maxsize=8)
def _plane(arm: Arm, path: Path, timestep_s: float, n_steps: int) -> Plane:
    if isinstance(path, CirclePath):
        u, v = path.plane
        return Plane(axes=path.axes, names=(_axis_name(u, "u"), _axis_name(v, "v")))
    points = _reach(arm, path, timestep_s, n_steps).reshape(-1, 3)
    dropped = min((2, 1, 0), key=lambda axis: float(np.ptp(points[:, axis])))  # ties: z, then y
    kept = [axis for axis in range(3) if axis != dropped]
    return Plane(axes=tuple(float(x) for x in np.eye(3)[kept].ravel()), names=("xyz"[kept[0]], "xyz"[kept[1]]))


def _axis_name(direction: np.ndarray, otherwise: str) -> str:
    """'x', '−z', …: a world axis's name for a direction along one; `otherwise` for any other."""
    axis = int(np.argmax(np.abs(direction)))
    if abs(abs(direction[axis]) - 1.0) > 1e-12:
        return otherwise
    return ("" if direction[axis] > 0 else "−") + "xyz"[axis]


@dataclass(frozen=True)
class PlaneBounds:
    """The part of the plane the 2D views show: ranges [m] along the plane's u (right) and v (up)."""

    x_m: tuple[float, float]
    y_m: tuple[float, float]
    plane: Plane

    def legend_position(self, row: int, column: int = 0) -> tuple[float, float]:
        """Where a legend entry sits [m]: rows down from the top-left corner; column 0 (the paths)
        and column 1 (the arms) side by side (LEGEND_*, in proportion to the part shown)."""
        side = self.side_m
        return (self.x_m[0] + side * (LEGEND_LEFT + LEGEND_COLUMN * column),
                self.y_m[1] - side * (LEGEND_TOP + LEGEND_ROW * row))

    @property
    def side_m(self) -> float:
        """The larger side of the part shown [m]."""
        return max(self.x_m[1] - self.x_m[0], self.y_m[1] - self.y_m[0])

    def legend_corner(self, rows: int) -> tuple[float, float]:
        """The right and the bottom edge [m] of the part of the top-left corner a legend of `rows` rows covers."""
        side = self.side_m
        return (self.x_m[0] + side * (LEGEND_LEFT + LEGEND_COLUMN + LEGEND_LABEL),
                self.y_m[1] - side * (LEGEND_TOP + LEGEND_ROW * (rows - 0.5)))


def file_bounds(scenarios: Sequence[Scenario]) -> PlaneBounds:
    """`plane_bounds` of a file's scenarios: its legend has a row for the desired path and one per controller."""
    return plane_bounds(scenarios[0], legend_rows=1 + len({s.controller_name for s in scenarios}))


@lru_cache(maxsize=8)  # the layout asks for a file's bounds once per column of views
def plane_bounds(scenario: Scenario, margin_m: float = 0.05, legend_rows: int = 0) -> PlaneBounds:
    """The arm's whole reach along the scenario's path, in its plane: every joint's axis point and
    the end point along the desired motion over the run and at least one period of the path, with
    margin_m around them [m]; raised where they would lie under a legend of legend_rows rows in
    the top-left corner, so that it sits above them (the paper's arm leaves the corner free)."""
    plane = plane_of(scenario)
    reach = _reach(scenario.arm, scenario.followed, scenario.simulation.timestep_s, scenario.simulation.n_steps)
    along = np.linspace(0.0, 1.0, 9)[:, None]  # the joints, the end point and the links between them
    drawn = plane.project(reach[:, :-1, None] + along * np.diff(reach, axis=1)[:, :, None]).reshape(-1, 2)
    low, high = drawn.min(axis=0) - margin_m, drawn.max(axis=0) + margin_m
    bounds = PlaneBounds(x_m=(float(low[0]), float(high[0])), y_m=(float(low[1]), float(high[1])), plane=plane)
    fits = LEGEND_TOP + LEGEND_ROW * (legend_rows - 0.5) < MAX_LEGEND  # else it stays over the drawing
    for _ in range(100 if legend_rows and fits else 0):  # raising the top may widen the side, and the legend: settle
        right, bottom = bounds.legend_corner(legend_rows)
        under = drawn[drawn[:, 0] < right, 1]
        if not len(under) or under.max() + 0.5 * margin_m < bottom:
            break
        bounds = replace(bounds, y_m=(bounds.y_m[0], bounds.y_m[1] + float(under.max()) + margin_m - bottom))
    return bounds


@lru_cache(maxsize=8)
def _reach(arm: Arm, path: Path, timestep_s: float, n_steps: int) -> np.ndarray:
    """The arm's chain (poses, joints + 1, 3) [m] at REACH_POSES per period along the reference of the
    run and at least one period of the path (of the run alone where the arm cannot follow the path
    that long)."""
    rate = path.angular_rate_rad_s if isinstance(path, CirclePath) else abs(path.frequency_rad_s)
    period_steps = math.ceil(2.0 * math.pi / rate / timestep_s) if rate > 0 else n_steps
    reference = _run_reference((arm, path, timestep_s, n_steps))
    if period_steps > n_steps:
        try:
            reference = reference_on_grid(path, arm, timestep_s, period_steps)
        except PathError:
            pass
    stride = max(1, period_steps // REACH_POSES)
    return arm_kinematics(arm).chain(np.concatenate([reference.q[::stride], reference.q[-1:]]))


# A recording process is handed the run's reference (computed by the process that simulates) rather
# than integrating it again: at most one, keyed by (arm, path, timestep [s], steps).
_handed: dict[tuple[Arm, Path, float, int], JointReference] = {}


def hand_reference(scenario: Scenario, reference: JointReference) -> None:
    """Give this process the scenario's `Scenario.reference()`, computed in another one."""
    _handed.clear()
    _handed[_motion(scenario)] = reference


def run_reference(scenario: Scenario) -> JointReference:
    """The scenario's joint reference over its run (`Scenario.reference`, or the one handed to this process)."""
    return _run_reference(_motion(scenario))


def _motion(scenario: Scenario) -> tuple[Arm, Path, float, int]:
    return scenario.arm, scenario.followed, scenario.simulation.timestep_s, scenario.simulation.n_steps


def _run_reference(motion: tuple[Arm, Path, float, int]) -> JointReference:
    handed = _handed.get(motion)
    arm, path, timestep_s, n_steps = motion
    return handed if handed is not None else reference_on_grid(path, arm, timestep_s, n_steps)
