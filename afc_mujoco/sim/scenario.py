"""A scenario: one arm, one controller, its disturbances and the simulation settings.

Configuration is frozen and validated when built: a bad value raises `ScenarioError` (or the
parts' `PartError`) with a one-line message naming the parameter.
"""

from __future__ import annotations

import math
from collections.abc import Hashable
from dataclasses import asdict, dataclass, field
from pathlib import Path as FilePath
from typing import Any

import mujoco

from afc_mujoco.arms.arm import Arm, default_arm
from afc_mujoco.arms.path import CirclePath, JointReference, JointSinePath, Path
from afc_mujoco.arms.reference import reference_on_grid
from afc_mujoco.controllers import CONTROLLERS, Controller
from afc_mujoco.controllers.afc import AFCGains
from afc_mujoco.disturbances import DISTURBANCES, Disturbance
from afc_mujoco.errors import AfcMujocoError
from afc_mujoco.parameters import Parameters, param
from afc_mujoco.sensors.settings import USED_ONLY_WITH, ActuatorSettings, SensorSettings

INTEGRATORS: dict[str, mujoco.mjtIntegrator] = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}


class ScenarioError(AfcMujocoError, ValueError):
    """A scenario parameter is out of its domain."""


@dataclass(frozen=True, kw_only=True)
class SimulationSettings(Parameters):
    """How the scenario is simulated: step, integrator, duration."""

    part = "simulation"
    timestep_s: float = param(0.001, unit="s", low=0.0, low_open=True, help="simulation and control step")
    integrator: str = param("rk4", choices=tuple(INTEGRATORS), help="MuJoCo integrator")
    duration_s: float = param(10.0, unit="s", low=0.0, low_open=True, help="simulated time")
    gravity_m_s2: tuple[float, ...] = param((0.0, 0.0, -9.81), unit="m/s^2", low=-1e3, high=1e3, length=3,
                                            help="the world's gravity (x, y, z); the paper's arm moves in the x-y "
                                                 "plane, so the default acts on none of its joints")
    control_substeps: int = param(1, unit="steps", low=1, high=100_000,
                                  help="physics steps per control period: the controller runs every "
                                       "control_substeps × timestep_s and its current is held in between")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.duration_s < self.timestep_s:
            raise ScenarioError("duration must be at least one timestep")

    @property
    def n_steps(self) -> int:
        """Number of physics steps: round(duration / timestep)."""
        return int(round(self.duration_s / self.timestep_s))

    @property
    def control_period_s(self) -> float:
        """The controller's sampling period [s]."""
        return self.control_substeps * self.timestep_s


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """controller: the parameters of a registered controller (e.g. AFCGains); disturbances act
    together, at most one of each kind, made concrete for the arm (`Disturbance.for_arm`); arm: the
    paper's two-link arm by default; path: None = the arm's own (its MJCF's, or the paper's
    circle), checked for reach before any step; payload_mass_kg None = the MJCF's."""

    controller: Parameters = field(default_factory=AFCGains)
    disturbances: tuple[Disturbance, ...] = ()
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    path: Path | None = None
    arm: Arm = field(default_factory=default_arm)
    payload_mass_kg: float | None = None
    sensors: SensorSettings = field(default_factory=SensorSettings)
    actuator: ActuatorSettings = field(default_factory=ActuatorSettings)

    def __post_init__(self) -> None:
        cls = CONTROLLERS.get(self.controller.part) if isinstance(self.controller, Parameters) else None
        if cls is None or not isinstance(self.controller, cls.parameters):
            raise ScenarioError(f"controller parameters {self.controller!r} belong to no registered controller")
        if self.payload_mass_kg is not None:
            mass = self.payload_mass_kg
            if not (isinstance(mass, int | float) and math.isfinite(mass) and mass >= 0):
                raise ScenarioError(f"payload mass must be a finite number >= 0, got {mass}")
        for dist in self.disturbances:
            if not isinstance(dist, Disturbance) or DISTURBANCES.get(dist.name) is not type(dist):
                raise ScenarioError(f"{dist!r} is not a registered disturbance")
        if not isinstance(self.arm, Arm):
            raise ScenarioError(f"{self.arm!r} is not an arm (see afc_mujoco.load_arm)")
        if self.path is None:
            object.__setattr__(self, "path", self.arm.description.path)
        if not isinstance(self.path, CirclePath | JointSinePath):
            raise ScenarioError(f"{self.path!r} is not a path")
        object.__setattr__(self, "disturbances", tuple(d.for_arm(self.arm.n_joints, self.path)
                                                       for d in self.disturbances))
        kinds = [d.name for d in self.disturbances]
        if len(set(kinds)) != len(kinds):
            raise ScenarioError("each disturbance kind may be given once per scenario")
        unused = self.sensors.unused()
        if unused:
            raise ScenarioError(f"sensors.{unused[0]} acts only with {USED_ONLY_WITH[unused[0]].text}: here it would "
                                "have no effect (leave it at its default, or choose that)")
        nyquist = 0.5 / self.simulation.control_period_s
        for name, cutoff in self.sensors.cutoffs_hz().items():
            if cutoff >= nyquist:
                raise ScenarioError(f"sensors.{name} must be below the Nyquist rate {nyquist:g} Hz of the control "
                                    f"period, got {cutoff:g}")
        control_periods = self.simulation.n_steps // self.simulation.control_substeps
        if self.sensors.delay_periods >= control_periods:
            raise ScenarioError(f"sensors.delay_periods must be shorter than the run ({control_periods} control "
                                f"periods), got {self.sensors.delay_periods}")
        if self.actuator.delay_s >= self.simulation.duration_s:
            raise ScenarioError(f"actuator.delay_s must be shorter than the run ({self.simulation.duration_s:g} s), "
                                f"got {self.actuator.delay_s:g}")
        self.reference()  # a path the arm cannot follow fails here, before any step

    @property
    def followed(self) -> Path:
        """The path (resolved: never None)."""
        assert self.path is not None
        return self.path

    def reference(self) -> JointReference:
        """The joint reference at every step (cached per arm, path and time grid)."""
        return reference_on_grid(self.followed, self.arm, self.simulation.timestep_s, self.simulation.n_steps)

    @property
    def payload_kg(self) -> float:
        """The simulated payload mass [kg] (the MJCF's unless given)."""
        return self.payload_mass_kg if self.payload_mass_kg is not None else self.arm.description.payload_mass_kg

    @property
    def controller_name(self) -> str:
        """The controller's registered name, e.g. 'afc'."""
        return self.controller.part

    @property
    def controller_class(self) -> type[Controller]:
        """The registered Controller class that runs this scenario."""
        return CONTROLLERS.get(self.controller_name)

    @property
    def controller_group(self) -> tuple[str, Hashable]:
        """Scenarios of one group share one controller object in a batch."""
        return (self.controller_name, self.controller_class.group(self.controller))

    @property
    def disturbance_name(self) -> str:
        """'none' or the kinds joined by '+', e.g. 'spring+torque'."""
        return "+".join(sorted(d.name for d in self.disturbances)) or "none"

    def parameters(self) -> dict[str, Any]:
        """All parameters as plain JSON-ready data."""
        return {
            "controller": self.controller_name,
            "gains": self.controller.values(),
            "disturbances": {d.name: d.values() for d in self.disturbances},
            "simulation": asdict(self.simulation),
            "arm": {"name": self.arm.name, "file": FilePath(self.arm.file).name, "sha256": self.arm.sha256},
            "path": {"kind": "circle" if isinstance(self.path, CirclePath) else "joint_sine",
                     **{k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self.followed).items()}},
            "payload_mass_kg": self.payload_kg,
            "sensors": self.sensors.values(),
            "actuator": self.actuator.values(),
        }

