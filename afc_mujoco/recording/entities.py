"""Rerun recordings (.rrd) of a run: every series as whole columns, and a layout like the paper's figures.

One file holds every scenario of a run (`bench`: all eight cases), so AFC and PD share one
timeline and the views can set them side by side. The scenarios of a file share one arm, one
path and one simulation setting, so the reference they all follow is logged once, under
`/reference`. Series "(joints)" have one column per joint of the arm, in dof order, named in
legends by the joint names of its MJCF file (the paper's arm: shoulder, elbow):

| entity                        | archetype           | samples                  | what |
| ----------------------------- | ------------------- | ------------------------ | ---- |
| `/reference/arm`              | AnyValues           | static                   | the arm (`name`), its `joints` and the plane of the 2D views (`plane_u`, `plane_v`, `plane_names`) |
| `/reference/plane/desired`    | LineStrips2D        | static                   | desired end-point path in the plane [m] |
| `/reference/plane/legend`     | Points2D            | static                   | the 2D views' legend entry of the desired path: a marker and its label [m] |
| `/reference/joints/angle_rad` | Scalars (joints)    | t_0 … t_n                | desired joint angles [rad] |

Each scenario lives under `/{controller}/{disturbance}` (`disturbance` is the scenario's
disturbance name with `+` written as `_`, e.g. `spring_torque`):

| entity (under the case)       | archetype           | samples                  | what |
| ----------------------------- | ------------------- | ------------------------ | ---- |
| `info`                        | TextDocument, AnyValues | static               | parameters (JSON), verdict and metrics [m] |
| `plane/actual`                | LineStrips2D        | static                   | actual end-point path in the plane [m] |
| `plane/arm`                   | LineStrips2D        | ARM_RATE_HZ              | the arm: each joint's axis point, then the end point, in the plane [m] |
| `plane/legend`                | Points2D            | static                   | the 2D views' legend entries of the case's path and arm [m] |
| `track_error_mm`              | Scalars             | t_0 … t_n                | end-point track error [mm] (t_0: the start, not in the metrics) |
| `joints/angle_rad`            | Scalars (joints)    | t_0 … t_n                | joint angles [rad] |
| `joints/error_rad`            | Scalars (joints)    | t_0 … t_n                | desired − actual angle [rad] |
| `joints/current_a`            | Scalars (joints)    | t_0 … t_{n-1}            | motor current [A], held over each step |
| `joints/torque_nm`            | Scalars (joints)    | t_0 … t_{n-1}            | joint torque measured during each step [N m] |
| `disturbance/true_nm`         | Scalars (joints)    | t_0 … t_{n-1}            | Td of the applied disturbances [N m] (each kind's `joint_torque`; absent when one kind cannot tell it from the state, e.g. a payload change) |
| `disturbance/estimate_nm`     | Scalars (joints)    | t_0 … t_{n-1}            | controllers that estimate it (AFC, TDC, DOB): −Td*, the estimate of Td [N m] (see below) |
| `inertia/estimate_kgm2`       | Scalars (joints)    | t_0 … t_{n-1}            | the same controllers: IN = c·diag(H) at the measured angles [kg m^2] |
| `inertia/diag_h_kgm2`         | Scalars (joints)    | t_0 … t_{n-1}            | the same controllers: diag(H) of the simulated arm [kg m^2] |
| `sensors/acceleration_seen_rad_s2`, `sensors/torque_seen_nm` | Scalars (joints) | t_0 … t_{n-1} | sensors not ideal only: the acceleration [rad/s^2] and joint torque [N m] the controller saw at each control instant (held in between) |
| `sensors/acceleration_ideal_rad_s2`, `sensors/torque_ideal_nm` | Scalars (joints) | t_0 … t_{n-1} | the same instants with ideal sensors (Δq̇/T of the true velocity, the true torque reading): side by side, what the chain does |

The 2D views show the plane of the path (module `plane`; the paper's circle: the world's x-y
plane), its v up.

AFC's Td* = Tq − IN·θ̈ is the torque it adds to cancel the disturbance: with this project's
sign (a disturbance adds to the motor torque, H θ̈ + C = Tq + Td) it estimates −Td, so the
recording logs −Td* to lay the estimate over the truth. Td* of step k is computed at t_k from
the torque and acceleration measured over step k−1, so it lags Td by one step. Which
controllers log it is what they declare (`Controller.signals_exposed`); colours and legends are
the controllers' own (`Controller.color`, `Controller.label`): a controller's first joint's
series, its path and legend entry in its colour, each later joint's series in a lighter tint of
it, the last joint's and the arm in `light` (the paper's arm: the shoulder in the colour, the
elbow light); references and truths in greys, the first joint's darkest.

In the plane, lines that may lie on each other are nested: the desired path widest and lowest,
then each controller's path thinner and higher, the first controller of the file on top
(`plane_radius`, `PLANE_DRAW_ORDER`); the arms above the paths in the same way.

The timeline is `sim_time` (simulated time, a duration). A scenario that diverged is logged up
to its last state before the divergence (`diverged_at_s` in its `info`), not frozen afterwards.
The recording's property `run` holds the command and the versions. The default blueprint is
stored in the file and made active.

Two writers give the same file. `write_recording` logs a run's kept traces after it, in this
process. `StreamedRecording` (what `bench` and `run` use) starts a second process that imports
rerun while this one simulates; `simulate(..., on_block=...)` hands it the traces block by block
(`simulation.TraceBlock`), and it logs each block, or a backlog of them, as whole columns
(`send_columns`, one call per entity), so that the series of an entity come in a few chunks
that readers join. When the run ends, only the last block, each case's `info` and static path,
and the flush are left to wait for.
Files are written under a temporary name in the same folder and renamed into place, so a
failure or an interruption never leaves a file under the final name.
"""


from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from afc_mujoco.arms.arm import Arm
from afc_mujoco.arms.model import ArmVariant, build_batch
from afc_mujoco.controllers import CONTROLLERS
from afc_mujoco.controllers.dynamics import DynamicsModel
from afc_mujoco.disturbances.base import joint_torque
from afc_mujoco.recording.plane import arm_kinematics, run_reference
from afc_mujoco.sim.scenario import Scenario

RGB = tuple[int, int, int]
RECORDING_FILE = "recording.rrd"
APPLICATION_ID = "afc_mujoco"
TIMELINE = "sim_time"
ARM_RATE_HZ = 50.0
TRUTH_GREYS = (125, 190)  # grey levels of the first and the last joint's references and truths
LIGHT = 0.6  # the last joint's tint: this far from a controller's colour to white
DESIRED_COLOR: RGB = (150, 150, 150)  # the desired path in the plane
MEASURED = "measured"  # what an entity needs: sensors that are not ideal (the chain's truth and output)
# Every scalar entity of a case: path under the case -> (legend of its series, the controller signal
# it needs). "{C}" is the controller's label, so that legends stay clear where views set controllers
# side by side; a legend with "{J}" (the joint's name) or "{H}" (the joint's diagonal entry of H,
# e.g. H22) names one series per joint, one without them the entity's single series.
SCALAR_ENTITIES: dict[str, tuple[str, str | None]] = {
    "track_error_mm": ("{C} track error", None),
    "joints/angle_rad": ("{C} {J}", None),
    "joints/error_rad": ("{C} {J}", None),
    "joints/current_a": ("{C} {J}", None),
    "joints/torque_nm": ("{C} {J}", None),
    "disturbance/true_nm": ("Td {J} (true)", None),
    "disturbance/estimate_nm": ("−Td* {J} ({C})", "disturbance_estimate_nm"),
    "inertia/estimate_kgm2": ("IN {J} ({C})", "inertia_estimate_kgm2"),
    "inertia/diag_h_kgm2": ("{H} (true)", "inertia_estimate_kgm2"),
    "sensors/acceleration_ideal_rad_s2": ("θ̈ {J} (ideal sensors)", MEASURED),
    "sensors/acceleration_seen_rad_s2": ("θ̈ {J} ({C} sees)", MEASURED),
    "sensors/torque_ideal_nm": ("Tq {J} (ideal sensor)", MEASURED),
    "sensors/torque_seen_nm": ("Tq {J} ({C} sees)", MEASURED),
}
REFERENCE_SERIES = "{J} desired"  # legend of /reference/joints/angle_rad
TRUTHS = {"disturbance/true_nm", "inertia/diag_h_kgm2", "sensors/acceleration_ideal_rad_s2",
          "sensors/torque_ideal_nm"}  # what only the simulation knows: in greys
STATIC_ENTITIES = ("info", "plane/actual", "plane/legend")
REFERENCE = "/reference"
REFERENCE_PATHS = (f"{REFERENCE}/arm", f"{REFERENCE}/plane/desired", f"{REFERENCE}/plane/legend",
                   f"{REFERENCE}/joints/angle_rad")
# Draw order in the plane (higher on top): the desired path, then the paths, the arms, the legend.
PLANE_DRAW_ORDER = {"desired": 10.0, "actual": 20.0, "arm": 40.0, "legend": 60.0}
RANGE_STEPS = 1000  # steps of the run (at most) at which `reference_range` looks
FEW_POSES = 8  # copies of the arm in a `BatchDynamics` for states looked at once (a fit, the ranges)
ROW_POSES = 32  # and for diag(H) at every recorded row of an arm without the closed-form fit


def case_path(scenario: Scenario) -> str:
    """Entity path of a scenario: `/{controller}/{disturbance}`, '+' in the name written as '_'."""
    return f"/{scenario.controller_name}/{scenario.disturbance_name.replace('+', '_')}"


def controller_color(name: str) -> RGB:
    """The RGB colour (0-255) of a controller's paths and first joint's series."""
    return CONTROLLERS.get(name).color


def tint(color: RGB, fraction: float) -> RGB:
    """A colour `fraction` of the way to white."""
    return tuple(int(round(c + fraction * (255 - c))) for c in color)  # type: ignore[return-value]


def light(color: RGB) -> RGB:
    """A light tint of a colour, LIGHT of the way to white: a controller's last joint's series and its arm."""
    return tint(color, LIGHT)


def controller_label(name: str) -> str:
    """The controller's name in legends, e.g. 'AFC'."""
    return CONTROLLERS.get(name).label


def series_names(entity: str, controller: str, joints: Sequence[str]) -> tuple[str, ...]:
    """Legend names of a scalar entity's series for an arm of these joints, e.g. ('AFC shoulder', 'AFC elbow').

    entity: a key of SCALAR_ENTITIES, or 'reference' for `/reference/joints/angle_rad`.
    """
    legend = REFERENCE_SERIES if entity == "reference" else SCALAR_ENTITIES[entity][0]
    if "{C}" in legend:
        legend = legend.replace("{C}", controller_label(controller))
    if "{J}" not in legend and "{H}" not in legend:
        return (legend,)
    wide = len(joints) >= 10  # H1010 would not read: H10,10
    return tuple(legend.replace("{J}", joint).replace("{H}", f"H{i},{i}" if wide else f"H{i}{i}")
                 for i, joint in enumerate(joints, start=1))


def series_colors(entity: str, controller: str, n_joints: int) -> tuple[RGB, ...]:
    """Colours of a scalar entity's series: greys for references and truths (the first joint's
    darkest), for a controller's its colour at its first joint (and its track error), each later
    joint a lighter tint of it, the last `light`."""
    share = [j / (n_joints - 1) if n_joints > 1 else 0.0 for j in range(n_joints)]
    if entity == "reference" or entity in TRUTHS:
        dark, pale = TRUTH_GREYS
        return tuple((level, level, level) for level in (int(round(dark + s * (pale - dark))) for s in share))
    color = controller_color(controller)
    return (color,) if entity == "track_error_mm" else tuple(tint(color, LIGHT * s) for s in share)


def controller_ranks(scenarios: Sequence[Scenario]) -> dict[str, int]:
    """Each controller's place among a file's controllers, in order of appearance (0: drawn on top)."""
    return {name: i for i, name in enumerate(dict.fromkeys(s.controller_name for s in scenarios))}


def plane_radius(rank: int | None, controllers: int, *, arm: bool = False) -> float:
    """Half the width [ui points] of a path (or, with arm, of an arm) in the plane: the controller
    of rank 0 thinnest, each later one 1.25 wider, the desired path (rank None) wider than all, so
    that lines lying on each other all show; arms 0.75 wider than paths."""
    return 1.0 + 1.25 * (controllers if rank is None else rank) + (0.75 if arm else 0.0)


def plane_draw_order(kind: str, rank: int | None, controllers: int) -> float:
    """Draw order of a thing in the plane (kind: a key of PLANE_DRAW_ORDER): the controller of rank 0 highest."""
    return PLANE_DRAW_ORDER[kind] + (0 if rank is None else controllers - rank)


def documented_paths(scenario: Scenario) -> list[str]:
    """Every entity path a recording holds for this scenario (the table in the module docstring)."""
    root = case_path(scenario)
    signals = scenario.controller_class.signals_exposed
    paths = [f"{root}/{p}" for p in (*STATIC_ENTITIES, "plane/arm")]
    paths += [f"{root}/{p}" for p, (_, needs) in SCALAR_ENTITIES.items()
              if (needs is None or needs in signals or (needs == MEASURED and not scenario.sensors.ideal))
              and not (p == "disturbance/true_nm" and not has_true_disturbance(scenario))]
    return paths


def has_true_disturbance(scenario: Scenario) -> bool:
    """Whether every disturbance of the scenario can tell its joint torque from the state."""
    q = np.zeros((1, scenario.arm.n_joints))
    return true_disturbance(scenario, q, q, np.zeros(1)) is not None


# --- derived series: only a simulation knows them -------------------------------------------------

def true_disturbance(scenario: Scenario, q: np.ndarray, qd: np.ndarray, time_s: np.ndarray) -> np.ndarray | None:
    """Td (k, joints) [N m] at the joints of the scenario's disturbances acting together, at instants
    time_s (k,) [s], angles q and velocities qd (k, joints); None where a kind cannot tell it.

    The recording evaluates it at t_0 … t_{n-1} and the states at those instants, as the
    simulation holds the inputs over each step.
    """
    return joint_torque(scenario.disturbances, arm_kinematics(scenario.arm), q, qd, time_s)


def plant_inertia_diagonal(scenario: Scenario, q: np.ndarray) -> np.ndarray:
    """diag(H(q)) (n, joints) [kg m^2, or kg for slides] of the simulated arm (the scenario's payload)
    at angles q (n, joints)."""
    return inertia_diagonal_of(scenario.arm, scenario.payload_kg)(q)


@lru_cache(maxsize=8)
def inertia_diagonal_of(arm: Arm, payload_mass_kg: float) -> Callable[[np.ndarray], np.ndarray]:
    """diag(H) of an arm with this payload [kg], vectorised over poses: the planar two-link fit where it
    holds (`PlanarInertiaDiagonal`), else MuJoCo's on a batch of the arm (`BatchDynamics`)."""
    fit = PlanarInertiaDiagonal.of(arm, payload_mass_kg)
    return fit or batch_dynamics(arm, payload_mass_kg, None, poses=ROW_POSES).inertia_diagonal


def reference_range(scenario: Scenario, entity: str, joint: int | None = None) -> tuple[float, float] | None:
    """(min, max) along the scenario's desired motion over its run of the desired angles
    ('reference' [rad]), of a truth (`disturbance/true_nm` [N m], `inertia/diag_h_kgm2` [kg m^2]) or
    of what −Td* estimates (`disturbance/estimate_nm` [N m]: Td − (H θ̈ + C θ̇ + g − IN θ̈), the
    torque IN θ̈ leaves unexplained besides Td, IN = c·diag(H), c the controller's or 1), at a joint
    (its index in dof order; None: every joint); None where the disturbance cannot be told from the
    state. The recorded series, taken along the actual motion, are within the track error of it
    (−Td*: and of the sensors', the estimate's one-step lag)."""
    reference = run_reference(scenario)
    stride = max(1, scenario.simulation.n_steps // RANGE_STEPS)
    t, q, qd, qdd = (x[::stride] for x in (reference.time_s, reference.q, reference.qd, reference.qdd))
    values: np.ndarray | None = q
    if entity == "inertia/diag_h_kgm2":
        values = plant_inertia_diagonal(scenario, q)
    elif entity in ("disturbance/true_nm", "disturbance/estimate_nm"):
        values = true_disturbance(scenario, q, qd, t)
        if values is not None and entity == "disturbance/estimate_nm":
            dynamics = batch_dynamics(scenario.arm, scenario.payload_kg, scenario.simulation.gravity_m_s2)
            inertia = float(getattr(scenario.controller, "c", 1.0)) * plant_inertia_diagonal(scenario, q)
            values = values - (dynamics.inverse_dynamics(q, qd, qdd) - inertia * qdd)
    if values is None:
        return None
    picked = values if joint is None else values[:, joint]
    return float(picked.min()), float(picked.max())


def batch_dynamics(arm: Arm, payload_mass_kg: float, gravity_m_s2: tuple[float, ...] | None, *,
                   poses: int = FEW_POSES) -> BatchDynamics:
    """The arm's `BatchDynamics` with this payload [kg] and gravity [m/s^2] (None: the MJCF's), one per
    distinct gravity (the MJCF's, asked for by value, is the same batch: each costs a model compilation)
    and number of poses."""
    if gravity_m_s2 is not None and tuple(gravity_m_s2) == _mjcf_gravity(arm):
        gravity_m_s2 = None
    return _batch_dynamics(arm, payload_mass_kg, gravity_m_s2, poses)


@lru_cache(maxsize=8)
def _mjcf_gravity(arm: Arm) -> tuple[float, ...]:
    return tuple(float(g) for g in arm.load_model().opt.gravity)


@lru_cache(maxsize=8)
def _batch_dynamics(arm: Arm, payload_mass_kg: float, gravity_m_s2: tuple[float, ...] | None,
                    poses: int) -> BatchDynamics:
    return BatchDynamics(arm, payload_mass_kg, gravity_m_s2, poses)


class BatchDynamics:
    """An arm's rigid-body dynamics at many states as MuJoCo computes them (`DynamicsModel`), `poses`
    states per call on a batch of that many copies of the arm: diag(H) and inverse dynamics.

    Compiling the batch costs in proportion to its copies, while a call costs mostly its fixed part:
    few copies for states looked at once, more for every row of a recording."""

    def __init__(self, arm: Arm, payload_mass_kg: float, gravity_m_s2: tuple[float, ...] | None,
                 poses: int) -> None:
        model = arm.load_model()
        self.poses = poses
        batch = build_batch([ArmVariant(payload_mass_kg=payload_mass_kg)] * poses, timestep_s=model.opt.timestep,
                            integrator=model.opt.integrator, gravity_m_s2=gravity_m_s2, arm=arm)
        self.dynamics = DynamicsModel(batch, slice(None))
        self.n_joints = batch.n_joints

    def inertia_diagonal(self, q: np.ndarray) -> np.ndarray:
        """diag(H) (..., joints) [kg m^2, or kg for slides] at poses q (..., joints)."""
        return self._each(self.dynamics.inertia_diagonal, q)

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """τ = H(q) q̈ + C(q, q̇) q̇ + g(q) (..., joints) [N m, or N for slides] at states (..., joints) each."""
        return self._each(self.dynamics.inverse_dynamics, q, qd, qdd)

    def _each(self, evaluate: Callable[..., np.ndarray], *states: np.ndarray) -> np.ndarray:
        """evaluate's (poses, joints) result of `poses` rows of each state at a time, for every row (..., joints)."""
        flat = [np.asarray(x, dtype=float).reshape(-1, self.n_joints) for x in states]
        out = np.empty_like(flat[0])
        rows = [np.zeros((self.poses, self.n_joints)) for _ in states]
        for start in range(0, len(out), self.poses):
            count = len(out[start:start + self.poses])
            for buffer, x in zip(rows, flat, strict=True):
                buffer[:count] = x[start:start + count]
            out[start:start + count] = evaluate(*rows)[:count]
        return out.reshape(np.shape(states[0]))


@dataclass(frozen=True)
class PlanarInertiaDiagonal:
    """diag(H) of a planar two-link arm as MuJoCo computes it, in closed form over many poses.

    In a plane H does not depend on θ1, and H11(θ2) = a + b cos θ2 + c sin θ2, H22 constant: three
    evaluations fix a, b, c and H22 exactly. `of` checks the fit against MuJoCo at other poses, and
    gives none for an arm that breaks the assumption.
    """

    a: float
    b: float
    c: float
    h22: float

    @staticmethod
    def of(arm: Arm, payload_mass_kg: float) -> PlanarInertiaDiagonal | None:
        """The fit for an arm with this payload [kg]; None unless it is a planar two-link arm."""
        if arm.n_joints != 2 or any(arm.description.slide):
            return None
        dynamics = batch_dynamics(arm, payload_mass_kg, None)

        def diagonal(q1: float, q2: float) -> np.ndarray:
            return dynamics.inertia_diagonal(np.array([q1, q2]))

        h0, h90, h180 = diagonal(0.0, 0.0), diagonal(0.0, math.pi / 2), diagonal(0.0, math.pi)
        a = 0.5 * (h0[0] + h180[0])
        fit = PlanarInertiaDiagonal(a=a, b=0.5 * (h0[0] - h180[0]), c=h90[0] - a, h22=h0[1])
        for q1, q2 in ((0.7, 0.3), (-2.1, 2.4), (1.9, -1.2)):
            if not np.allclose(fit(np.array([[q1, q2]]))[0], diagonal(q1, q2), rtol=1e-12, atol=1e-15):
                return None
        return fit

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """diag(H) (..., 2) at poses q (..., 2)."""
        q2 = q[..., 1]
        h11 = self.a + self.b * np.cos(q2) + self.c * np.sin(q2)
        return np.stack([h11, np.full_like(h11, self.h22)], axis=-1)
