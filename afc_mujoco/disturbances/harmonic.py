"""Harmonic end-point force (the paper's "horizontal harmonic force 15 sin(5t) N at the end of link 2")."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from afc_mujoco.arms.kinematics import ArmKinematics
from afc_mujoco.arms.model import BatchModel
from afc_mujoco.arms.path import CirclePath, Path
from afc_mujoco.disturbances.base import DISTURBANCES, Applier, Disturbance, in_space
from afc_mujoco.errors import PartError
from afc_mujoco.kernel.law import law
from afc_mujoco.parameters import param

MAX_DISTURBANCE_FORCE_N = 1e4


@DISTURBANCES.register
@dataclass(frozen=True, kw_only=True)
class HarmonicForce(Disturbance):
    """End-point force A sin(ω t) [N] along a world (x, y) direction, through `xfrc_applied` of the
    payload body (whose centre of mass is the end point), held over each step."""

    name = "harmonic"
    label = "harmonic force"
    controller_sees = "nothing directly; it acts on the end point, the sensors see its effect on the joints"
    amplitude_n: float = param(15.0, unit="N", low=-MAX_DISTURBANCE_FORCE_N, high=MAX_DISTURBANCE_FORCE_N,
                               help="harmonic end-point force amplitude A in A sin(ω t)")
    frequency_rad_s: float = param(5.0, unit="rad/s", low=0.0, help="harmonic force frequency ω")
    direction: tuple[float, ...] = param((), unit="-",
                                         help="world (x, y[, z]) direction of the force, normalised (default: the "
                                              "circle's first axis u, for the paper's circle x, its 'horizontal')")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.direction and math.hypot(*self.direction) == 0.0:
            raise PartError("harmonic.direction must not be the zero vector")

    def for_arm(self, n_joints: int, path: Path) -> HarmonicForce:
        """The direction as a world vector: the circle's u axis (a joint path: world x) unless given."""
        if not self.direction:
            u = tuple(path.axes[:3]) if isinstance(path, CirclePath) else (1.0, 0.0, 0.0)
            return dataclasses.replace(self, direction=u)
        return dataclasses.replace(self, direction=in_space(self.direction, "harmonic.direction"))

    def force(self, time_s: np.ndarray) -> np.ndarray:
        """The force (T, 3) [N] at instants time_s (T,)."""
        return self.amplitude_n * self.unit_direction * np.sin(self.frequency_rad_s * time_s)[:, None]

    @property
    def unit_direction(self) -> np.ndarray:
        """The force's unit direction (3,) in the world; not yet made concrete for an arm (outside a
        Scenario), world x (the paper's 'horizontal')."""
        direction = np.asarray(in_space(self.direction or (1.0, 0.0, 0.0), "harmonic.direction"), dtype=float)
        return direction / np.linalg.norm(direction)

    def joint_torque(self, kinematics: ArmKinematics, q: np.ndarray, qd: np.ndarray,
                     time_s: np.ndarray) -> np.ndarray:
        """Jᵀ(q) F(t)."""
        return (np.swapaxes(kinematics.jacobian(q), -1, -2) @ self.force(time_s)[..., None])[..., 0]


class _HarmonicApplier(Applier):
    """Writes A sin(ω t) each step straight into `xfrc_applied` of the payloads (a view when evenly spaced)."""

    per_step = True
    forces_only = True

    def __init__(self, per_arm: list[Disturbance | None], batch: BatchModel, data: mujoco.MjData) -> None:
        super().__init__(per_arm, batch, data)
        n = len(per_arm)
        self.amplitude = np.zeros((n, 3))  # amplitude times unit direction [N]
        self.frequency = np.zeros(n)  # [rad/s]
        for arm, d in enumerate(per_arm):
            if isinstance(d, HarmonicForce):
                self.amplitude[arm] = d.amplitude_n * d.unit_direction
                self.frequency[arm] = d.frequency_rad_s
        self.frequency = self.frequency[:, None]  # (n, 1)
        self.phase = np.empty((n, 1))
        body = batch.payload_body
        first, stride = int(body[0]), int(body[1] - body[0]) if n > 1 else 1
        evenly = stride > 0 and np.array_equal(body, first + stride * np.arange(n))
        self.target = data.xfrc_applied[first::stride][:n, :3] if evenly else None  # (n, 3) view

    def before_step(self, k: int, t: float) -> None:
        if self.target is not None:
            harmonic_force(k, t, self.frequency, self.amplitude, self.phase, self.target)
        else:
            np.multiply(self.frequency, t, self.phase)
            self.data.xfrc_applied[self.batch.payload_body, :3] = self.amplitude * np.sin(self.phase)

    def compiled(self) -> tuple[Callable[..., None], tuple[object, ...]] | None:
        if self.target is None:
            return None
        return harmonic_force, (self.frequency, self.amplitude, self.phase, self.target)

    def freeze(self, arms: np.ndarray) -> None:
        self.amplitude[arms] = 0.0
        self.data.xfrc_applied[self.batch.payload_body[arms]] = 0.0


@law
def harmonic_force(k: int, t: float, frequency: np.ndarray, amplitude: np.ndarray, phase: np.ndarray,
                   target: np.ndarray) -> None:
    """A sin(ω t) (n, 3) [N] into target; frequency ω and phase (n, 1), amplitude A times direction (n, 3)."""
    np.multiply(frequency, t, phase)
    np.sin(phase, phase)
    np.multiply(amplitude, phase, target)


HarmonicForce.applier = _HarmonicApplier
