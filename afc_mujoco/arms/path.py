"""Paths an arm follows: the paper's circle in a stated plane, or a joint-space path.

Circle: p(t) = c + r sin(ω t) u + r cos(ω t) v with ω = v_t / r; u, v orthonormal directions of
its plane. The paper's (eqs. 7-8): centre (0.25, 0.1, 0) m, u = x, v = y, r = 0.1 m, tangential
speed 0.2 m/s, so x = cx + r sin(ω t), y = cy + r cos(ω t). `reference.joint_reference` turns a
path into the joint reference (q, q̇, q̈) of an arm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PAPER_AXES = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
_ORTHONORMAL_TOLERANCE = 1e-9


@dataclass(frozen=True, kw_only=True)
class CirclePath:
    """Circle traced from c + r v towards +u; centre [m] (x, y, z), radius [m], speed [m/s],
    axes (ux, uy, uz, vx, vy, vz) [-] orthonormal."""

    centre_m: tuple[float, ...] = (0.25, 0.1, 0.0)
    radius_m: float = 0.1
    speed_m_s: float = 0.2
    axes: tuple[float, ...] = PAPER_AXES

    def __post_init__(self) -> None:
        if len(self.centre_m) != 3 or len(self.axes) != 6:
            raise ValueError("a circle needs a centre (x, y, z) and axes (ux, uy, uz, vx, vy, vz)")
        numbers = (*self.centre_m, *self.axes, self.radius_m, self.speed_m_s)
        if not all(math.isfinite(x) for x in numbers):
            raise ValueError("the circle's numbers must be finite")
        if self.radius_m <= 0 or self.speed_m_s <= 0:
            raise ValueError("the circle's radius and speed must be > 0")
        w = self.speed_m_s / self.radius_m
        if not math.isfinite(w * w * self.radius_m):  # ω, ω² and r ω², or they overflow in end_point
            raise ValueError(f"the circle's speed {self.speed_m_s:g} m/s over its radius {self.radius_m:g} m "
                             "gives an angular rate or acceleration too large to represent")
        u, v = np.asarray(self.axes).reshape(2, 3)
        if max(abs(u @ u - 1), abs(v @ v - 1), abs(u @ v)) > _ORTHONORMAL_TOLERANCE:
            raise ValueError("the circle's axes u, v must be orthonormal")

    @property
    def angular_rate_rad_s(self) -> float:
        """ω = v / r [rad/s]."""
        return self.speed_m_s / self.radius_m

    @property
    def plane(self) -> np.ndarray:
        """(2, 3): the in-plane unit directions u, v."""
        return np.asarray(self.axes, dtype=float).reshape(2, 3)

    def end_point(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Desired position, velocity, acceleration of the end point at times t [s]: each (len(t), 3)."""
        w, r = self.angular_rate_rad_s, self.radius_m
        s, c = np.sin(w * t), np.cos(w * t)
        u, v = self.plane
        p = np.asarray(self.centre_m) + (r * s)[:, None] * u + (r * c)[:, None] * v
        vel = (r * w * c)[:, None] * u + (-r * w * s)[:, None] * v
        acc = (-r * w**2 * s)[:, None] * u + (-r * w**2 * c)[:, None] * v
        return p, vel, acc

    def in_plane(self, points: np.ndarray) -> np.ndarray:
        """Coordinates (..., 2) [m] of world points (..., 3) along u and v (for the paper's circle: x, y)."""
        return points @ self.plane.T


@dataclass(frozen=True, kw_only=True)
class JointSinePath:
    """A joint-space path: q(t) = q0 + A sin(ω t) on each joint; q0 [rad or m] (joints,),
    amplitude A (joints,), frequency ω [rad/s]."""

    centre: tuple[float, ...]
    amplitude: tuple[float, ...]
    frequency_rad_s: float = 1.0

    def __post_init__(self) -> None:
        if len(self.centre) != len(self.amplitude) or not self.centre:
            raise ValueError("a joint path needs one centre and one amplitude per joint")
        if not all(math.isfinite(x) for x in (*self.centre, *self.amplitude, self.frequency_rad_s)):
            raise ValueError("the joint path's numbers must be finite")
        w = self.frequency_rad_s
        if not all(math.isfinite(a * w * w) for a in (*self.amplitude, 1.0)):  # q̈ overflows otherwise
            raise ValueError(f"the joint path's frequency {w:g} rad/s with its amplitudes gives an "
                             "acceleration too large to represent")

    def joints(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, q̇, q̈ (len(t), joints) at times t [s]."""
        w, amplitude = self.frequency_rad_s, np.asarray(self.amplitude)
        s, c = np.sin(w * t)[:, None], np.cos(w * t)[:, None]
        return np.asarray(self.centre) + amplitude * s, amplitude * w * c, -amplitude * w**2 * s


Path = CirclePath | JointSinePath


@dataclass(frozen=True)
class JointReference:
    """Desired joint angle [rad], velocity [rad/s], acceleration [rad/s^2] and end point [m] at each time."""

    time_s: np.ndarray  # (T,)
    q: np.ndarray  # (T, joints)
    qd: np.ndarray  # (T, joints)
    qdd: np.ndarray  # (T, joints)
    end_point: np.ndarray  # (T, 3)
