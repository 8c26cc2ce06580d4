"""A scenario: one arm, one controller, its disturbances and the simulation settings.

Configuration is frozen and validated when built; a bad value raises `ScenarioError` with a
one-line message naming the parameter.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import mujoco

from afc_mujoco.controllers.base import INERTIA_MODELS, AFCGains, PDGains
from afc_mujoco.disturbances.base import ConstantTorque, Disturbance, HarmonicForce, Spring
from afc_mujoco.arms.model import nominal_payload_mass_kg
from afc_mujoco.arms.path import CirclePath

INTEGRATORS: dict[str, mujoco.mjtIntegrator] = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}


class ScenarioError(ValueError):
    """A scenario parameter is out of its domain."""


@dataclass(frozen=True, kw_only=True)
class SimulationSettings:
    """timestep_s [s], integrator (a key of INTEGRATORS), duration_s [s]."""

    timestep_s: float = 0.001
    integrator: str = "rk4"
    duration_s: float = 10.0

    def __post_init__(self) -> None:
        _require_positive("timestep", self.timestep_s)
        _require_positive("duration", self.duration_s)
        if self.integrator not in INTEGRATORS:
            raise ScenarioError(
                f"unknown integrator '{self.integrator}' (choose from {', '.join(INTEGRATORS)})"
            )
        if self.duration_s < self.timestep_s:
            raise ScenarioError("duration must be at least one timestep")

    @property
    def n_steps(self) -> int:
        """Number of steps: round(duration / timestep)."""
        return int(round(self.duration_s / self.timestep_s))


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """controller: PDGains or AFCGains; disturbances act together; payload_mass_kg None = the MJCF's."""

    controller: PDGains | AFCGains = field(default_factory=AFCGains)
    disturbances: tuple[Disturbance, ...] = ()
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    path: CirclePath = field(default_factory=CirclePath)
    payload_mass_kg: float | None = None

    def __post_init__(self) -> None:
        gains = self.controller
        for name in ("kp", "kd"):
            _require_positive(name, getattr(gains, name))
        if isinstance(gains, AFCGains):
            _require_positive("c", gains.c)
            _require_positive("kc", gains.kc)
            if gains.inertia_model not in INERTIA_MODELS:
                raise ScenarioError(
                    f"unknown inertia model '{gains.inertia_model}' (choose from {', '.join(INERTIA_MODELS)})"
                )
        if self.payload_mass_kg is not None:
            _require_finite_at_least_zero("payload mass", self.payload_mass_kg)
        for dist in self.disturbances:
            _check_disturbance(dist)
        kinds = [d.kind for d in self.disturbances]
        if len(set(kinds)) != len(kinds):
            raise ScenarioError("each disturbance kind may be given once per scenario")

    @property
    def controller_name(self) -> str:
        """'afc' or 'pd'."""
        return "afc" if isinstance(self.controller, AFCGains) else "pd"

    @property
    def controller_group(self) -> tuple[str, str]:
        """Scenarios of one group share one controller object in a batch."""
        gains = self.controller
        return (self.controller_name, gains.inertia_model if isinstance(gains, AFCGains) else "")

    @property
    def disturbance_name(self) -> str:
        """'none' or the kinds joined by '+', e.g. 'spring+torque'."""
        return "+".join(sorted(d.kind for d in self.disturbances)) or "none"

    def parameters(self) -> dict[str, Any]:
        """All parameters as plain JSON-ready data."""
        return {
            "controller": self.controller_name,
            "gains": asdict(self.controller),
            "disturbances": {d.kind: _plain(asdict(d)) for d in self.disturbances},
            "simulation": asdict(self.simulation),
            "path": _plain(asdict(self.path)),
            "payload_mass_kg": self.payload_mass_kg if self.payload_mass_kg is not None
            else nominal_payload_mass_kg(),
        }


# Bounds that keep every number MuJoCo sees finite (far beyond anything a 0.55 kg arm meets).
MAX_DISTURBANCE_TORQUE_NM = 1e4
MAX_DISTURBANCE_FORCE_N = 1e4
MAX_SPRING_STIFFNESS_N_PER_M = 1e5


def _check_disturbance(dist: Disturbance) -> None:
    """Finite values, non-negative stiffness and frequency, magnitudes within the bounds above."""
    for key, value in asdict(dist).items():
        for number in value if isinstance(value, tuple) else (value,):
            if not math.isfinite(number):
                raise ScenarioError(f"{dist.kind} {key} must be finite, got {number}")
    if isinstance(dist, ConstantTorque):
        _require_at_most("torque", max(abs(t) for t in dist.torque_nm), MAX_DISTURBANCE_TORQUE_NM, "N m")
    elif isinstance(dist, HarmonicForce):
        _require_at_most("harmonic amplitude", abs(dist.amplitude_n), MAX_DISTURBANCE_FORCE_N, "N")
        _require_finite_at_least_zero("harmonic frequency", dist.frequency_rad_s)
        if math.hypot(*dist.direction) == 0.0:
            raise ScenarioError("harmonic direction must not be the zero vector")
    elif isinstance(dist, Spring):
        _require_finite_at_least_zero("spring stiffness", dist.stiffness_n_per_m)
        _require_at_most("spring stiffness", dist.stiffness_n_per_m, MAX_SPRING_STIFFNESS_N_PER_M, "N/m")


def _require_at_most(name: str, value: float, bound: float, unit: str) -> None:
    if value > bound:
        raise ScenarioError(f"{name} must be at most {bound:g} {unit} in magnitude, got {value:g}")


def _plain(values: dict[str, Any]) -> dict[str, Any]:
    return {k: list(v) if isinstance(v, tuple) else v for k, v in values.items()}


def _require_positive(name: str, value: float) -> None:
    if not (math.isfinite(value) and value > 0):
        raise ScenarioError(f"{name} must be a positive finite number, got {value}")


def _require_finite_at_least_zero(name: str, value: float) -> None:
    if not (math.isfinite(value) and value >= 0):
        raise ScenarioError(f"{name} must be a finite number >= 0, got {value}")
