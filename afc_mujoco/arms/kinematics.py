"""Closed-form kinematics of the planar two-link arm, with link lengths read from the model.

Angles [rad]: theta1 of the upper arm from the world x axis, theta2 of the forearm relative to
the upper arm, both about +z. Positions [m] in the world x-y plane. Leading axes broadcast.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np


@dataclass(frozen=True)
class TwoLinkKinematics:
    """Forward and inverse kinematics; l1, l2 [m], base (x, y) [m]."""

    l1: float
    l2: float
    base: tuple[float, float] = (0.0, 0.0)

    @classmethod
    def from_model(cls, model: mujoco.MjModel, prefix: str = "") -> TwoLinkKinematics:
        """Read the link lengths from the compiled model's body offsets, by name."""
        l1 = float(np.linalg.norm(model.body(f"{prefix}forearm").pos))
        l2 = float(np.linalg.norm(model.body(f"{prefix}payload").pos))
        x, y, _ = model.body(f"{prefix}upper_arm").pos
        return cls(l1=l1, l2=l2, base=(float(x), float(y)))

    def end_point(self, q: np.ndarray) -> np.ndarray:
        """End-point position (..., 2) [m] of joint angles q (..., 2)."""
        t1, t12 = q[..., 0], q[..., 0] + q[..., 1]
        x = self.base[0] + self.l1 * np.cos(t1) + self.l2 * np.cos(t12)
        y = self.base[1] + self.l1 * np.sin(t1) + self.l2 * np.sin(t12)
        return np.stack([x, y], axis=-1)

    def elbow(self, q: np.ndarray) -> np.ndarray:
        """Elbow position (..., 2) [m]."""
        t1 = q[..., 0]
        return np.stack(
            [self.base[0] + self.l1 * np.cos(t1), self.base[1] + self.l1 * np.sin(t1)], axis=-1
        )

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """d(end point)/dq, shape (..., 2, 2) [m/rad]."""
        t1, t12 = q[..., 0], q[..., 0] + q[..., 1]
        s1, c1, s12, c12 = np.sin(t1), np.cos(t1), np.sin(t12), np.cos(t12)
        row_x = np.stack([-self.l1 * s1 - self.l2 * s12, -self.l2 * s12], axis=-1)
        row_y = np.stack([self.l1 * c1 + self.l2 * c12, self.l2 * c12], axis=-1)
        return np.stack([row_x, row_y], axis=-2)

    def jacobian_dot_qdot(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """(dJ/dt) q̇, shape (..., 2) [m/s^2]: the end point's acceleration at zero q̈."""
        t1, t12 = q[..., 0], q[..., 0] + q[..., 1]
        w1, w12 = qd[..., 0], qd[..., 0] + qd[..., 1]
        x = -self.l1 * np.cos(t1) * w1**2 - self.l2 * np.cos(t12) * w12**2
        y = -self.l1 * np.sin(t1) * w1**2 - self.l2 * np.sin(t12) * w12**2
        return np.stack([x, y], axis=-1)

    def inverse(self, p: np.ndarray) -> np.ndarray:
        """Joint angles (..., 2) [rad] reaching end point p (..., 2), elbow-positive branch.

        Raises ValueError when a point lies outside the annulus the arm can reach.
        """
        dx, dy = p[..., 0] - self.base[0], p[..., 1] - self.base[1]
        r2 = dx**2 + dy**2
        cos2 = (r2 - self.l1**2 - self.l2**2) / (2 * self.l1 * self.l2)
        if np.any(np.abs(cos2) > 1.0):
            raise ValueError("path leaves the arm's reachable workspace")
        t2 = np.arccos(cos2)
        t1 = np.arctan2(dy, dx) - np.arctan2(self.l2 * np.sin(t2), self.l1 + self.l2 * np.cos(t2))
        return np.stack([t1, t2], axis=-1)
