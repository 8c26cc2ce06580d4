"""The paper's circular end-point path and its joint-space reference.

x = cx + r sin(ω t), y = cy + r cos(ω t) with ω = v / r (paper eqs. 7-8: centre (0.25, 0.1) m,
r = 0.1 m, tangential speed v = 0.2 m/s). The joint reference comes from inverse kinematics on
the elbow-positive branch: q = IK(p), q̇ = J⁻¹ ṗ, q̈ = J⁻¹ (p̈ − J̇ q̇).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from afc_mujoco.arms.kinematics import TwoLinkKinematics


@dataclass(frozen=True, kw_only=True)
class CirclePath:
    """Circle traced clockwise from its top point; centre [m], radius [m], speed [m/s]."""

    centre_m: tuple[float, float] = (0.25, 0.1)
    radius_m: float = 0.1
    speed_m_s: float = 0.2

    @property
    def angular_rate_rad_s(self) -> float:
        """ω = v / r [rad/s]."""
        return self.speed_m_s / self.radius_m

    def end_point(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired position, velocity, acceleration of the end point at times t [s]: each (len(t), 2)."""
        w, r = self.angular_rate_rad_s, self.radius_m
        s, c = np.sin(w * t), np.cos(w * t)
        p = np.stack([self.centre_m[0] + r * s, self.centre_m[1] + r * c], axis=-1)
        v = np.stack([r * w * c, -r * w * s], axis=-1)
        a = np.stack([-r * w**2 * s, -r * w**2 * c], axis=-1)
        return p, v, a


@dataclass(frozen=True)
class JointReference:
    """Desired joint angle [rad], velocity [rad/s], acceleration [rad/s^2] and end point [m] at each time."""

    time_s: np.ndarray  # (T,)
    q: np.ndarray  # (T, 2)
    qd: np.ndarray  # (T, 2)
    qdd: np.ndarray  # (T, 2)
    end_point: np.ndarray  # (T, 2)


def joint_reference(path: CirclePath, kinematics: TwoLinkKinematics, t: np.ndarray) -> JointReference:
    """Joint-space reference of the path at times t [s] by IK and the arm's Jacobian."""
    p, v, a = path.end_point(t)
    q = kinematics.inverse(p)
    jac = kinematics.jacobian(q)
    qd = np.linalg.solve(jac, v[..., None])[..., 0]
    qdd = np.linalg.solve(jac, (a - kinematics.jacobian_dot_qdot(q, qd))[..., None])[..., 0]
    return JointReference(time_s=t, q=q, qd=qd, qdd=qdd, end_point=p)
