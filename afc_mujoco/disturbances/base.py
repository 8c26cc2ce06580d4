"""Disturbances of the paper (section 4.2), applied through MuJoCo and hidden from the controller.

| kind      | what it is                                   | how MuJoCo applies it |
| torque    | constant joint torque Td [N m] on each joint | `qfrc_applied`, set once |
| harmonic  | end-point force A sin(ω t) [N] along a world direction | `xfrc_applied` of the payload body, whose centre of mass is the end point, held over each step |
| spring    | linear spring of stiffness k [N/m], zero rest length, from a fixed anchor to the end point | the MJCF tendon `spring` (a passive force MuJoCo evaluates inside every integrator stage) |

Any combination may act at once. `joint_torque` gives the torque the set produces at the joints,
Td = T + Jᵀ (F_harmonic + F_spring), for logging and tests; the controller never calls it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from afc_mujoco.arms.kinematics import TwoLinkKinematics


@dataclass(frozen=True, kw_only=True)
class ConstantTorque:
    """Constant torque [N m] on (shoulder, elbow)."""

    torque_nm: tuple[float, float] = (10.0, 10.0)
    kind = "torque"


@dataclass(frozen=True, kw_only=True)
class HarmonicForce:
    """End-point force amplitude·sin(frequency·t) [N] along the unit world (x, y) direction."""

    amplitude_n: float = 15.0
    frequency_rad_s: float = 5.0
    direction: tuple[float, float] = (1.0, 0.0)
    kind = "harmonic"


@dataclass(frozen=True, kw_only=True)
class Spring:
    """Zero-rest-length spring [N/m] from the world point anchor_m (x, y) [m] to the end point."""

    stiffness_n_per_m: float = 250.0
    anchor_m: tuple[float, float] = (0.25, 0.1)
    kind = "spring"


Disturbance = ConstantTorque | HarmonicForce | Spring
DISTURBANCE_KINDS: dict[str, type[Disturbance]] = {
    "torque": ConstantTorque,
    "harmonic": HarmonicForce,
    "spring": Spring,
}


class DisturbanceSet:
    """The disturbances of each arm of a batch, as per-arm arrays (n = number of arms)."""

    def __init__(self, per_arm: list[tuple[Disturbance, ...]]) -> None:
        n = len(per_arm)
        self.joint_torque_nm = np.zeros((n, 2))
        self.force_amplitude = np.zeros((n, 2))  # amplitude times direction [N]
        self.force_frequency = np.zeros(n)  # [rad/s]
        self.spring_stiffness = np.zeros(n)  # [N/m]
        self.spring_anchor = np.zeros((n, 2))  # [m]
        for i, disturbances in enumerate(per_arm):
            for dist in disturbances:
                if isinstance(dist, ConstantTorque):
                    self.joint_torque_nm[i] = dist.torque_nm
                elif isinstance(dist, HarmonicForce):
                    direction = np.asarray(dist.direction, dtype=float)
                    self.force_amplitude[i] = dist.amplitude_n * direction / np.linalg.norm(direction)
                    self.force_frequency[i] = dist.frequency_rad_s
                else:
                    self.spring_stiffness[i] = dist.stiffness_n_per_m
                    self.spring_anchor[i] = dist.anchor_m
        self.has_force = bool(np.any(self.force_amplitude != 0.0))

    def end_point_force(self, t: float) -> np.ndarray:
        """Harmonic end-point force (n, 2) [N] at time t [s]."""
        return self.force_amplitude * np.sin(self.force_frequency * t)[:, None]

    def spring_force(self, end_point: np.ndarray) -> np.ndarray:
        """Spring force (..., n, 2) [N] on the end point at position end_point (..., n, 2) [m]."""
        return -self.spring_stiffness[:, None] * (end_point - self.spring_anchor)

    def joint_torque(self, kinematics: TwoLinkKinematics, q: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Total disturbance torque (T, n, 2) [N m] at the joints at angles q (T, n, 2), times t (T,)."""
        force = self.force_amplitude * np.sin(self.force_frequency * t[:, None])[..., None]
        force = force + self.spring_force(kinematics.end_point(q))
        jac_t = np.swapaxes(kinematics.jacobian(q), -1, -2)
        return self.joint_torque_nm + (jac_t @ force[..., None])[..., 0]

