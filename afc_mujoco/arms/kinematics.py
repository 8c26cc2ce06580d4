"""Kinematics: closed form for the planar two-link arm (its fast path), MuJoCo's for any arm.

Angles [rad]: theta1 of the upper arm from the world x axis, theta2 of the forearm relative to
the upper arm, both about +z. Positions [m] in the world x-y plane. Leading axes broadcast.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from afc_mujoco.arms import portable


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
        t2 = portable.arccos(cos2)  # the same bits on every machine (module `portable`), as np.sin and np.cos are
        t1 = portable.arctan2(dy, dx) - portable.arctan2(self.l2 * np.sin(t2), self.l1 + self.l2 * np.cos(t2))
        return np.stack([t1, t2], axis=-1)


class ArmKinematics:
    """Kinematics of any arm by MuJoCo on the arm's own model: end point from site `tip`, Jacobian
    from `mj_jacSite`, J̇ q̇ from `mj_jacDot`, and the chain's joint positions (for drawing).

    Arrays (..., joints) in, (..., 3) or (..., 3, joints) out, in the world frame [m]. Leading axes
    are looped over (one MuJoCo call per sample): for references, recordings and tests, not the loop.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.tip = model.site("tip").id
        self.tip_body = int(model.site_bodyid[self.tip])
        self.n_joints = model.nv
        self.joint_bodies = model.jnt_bodyid[np.argsort(model.jnt_dofadr)]

    def _pose(self, q: np.ndarray, qd: np.ndarray | None = None) -> None:
        self.data.qpos[:] = q
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        if qd is not None:
            self.data.qvel[:] = qd
            mujoco.mj_comVel(self.model, self.data)

    def _each(self, q: np.ndarray, width: tuple[int, ...], one: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
        flat = np.asarray(q, dtype=float).reshape(-1, self.n_joints)
        out = np.empty((len(flat), *width))
        for i, row in enumerate(flat):
            out[i] = one(row)
        return out.reshape(*np.shape(q)[:-1], *width)

    def end_point(self, q: np.ndarray) -> np.ndarray:
        """End-point position (..., 3) [m]."""
        def one(row: np.ndarray) -> np.ndarray:
            self._pose(row)
            return self.data.site_xpos[self.tip]
        return self._each(q, (3,), one)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """d(end point)/dq (..., 3, joints)."""
        jac = np.empty((3, self.n_joints))

        def one(row: np.ndarray) -> np.ndarray:
            self._pose(row)
            mujoco.mj_jacSite(self.model, self.data, jac, None, self.tip)
            return jac
        return self._each(q, (3, self.n_joints), one)

    def wrench_jacobian(self, q: np.ndarray) -> np.ndarray:
        """(..., 6, joints): the end point's translational rows, then the tip body's rotational rows."""
        jac = np.empty((6, self.n_joints))

        def one(row: np.ndarray) -> np.ndarray:
            self._pose(row)
            mujoco.mj_jacSite(self.model, self.data, jac[:3], jac[3:], self.tip)
            return jac
        return self._each(q, (6, self.n_joints), one)

    def chain(self, q: np.ndarray) -> np.ndarray:
        """Positions (..., joints + 1, 3) [m] of each joint's axis point, then the end point."""
        joints = np.argsort(self.model.jnt_dofadr)

        def one(row: np.ndarray) -> np.ndarray:
            self._pose(row)
            return np.vstack([self.data.xanchor[joints], self.data.site_xpos[self.tip]])
        return self._each(q, (self.n_joints + 1, 3), one)

    def motion(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """At one state: end point (3,), Jacobian (3, joints) and J̇ q̇ (3,)."""
        self._pose(q, qd)
        jac, jac_dot = np.empty((3, self.n_joints)), np.empty((3, self.n_joints))
        mujoco.mj_jacSite(self.model, self.data, jac, None, self.tip)
        mujoco.mj_jacDot(self.model, self.data, jac_dot, None, self.data.site_xpos[self.tip], self.tip_body)
        return self.data.site_xpos[self.tip].copy(), jac, jac_dot @ qd


class PlanarTwoLinkKinematics(ArmKinematics):
    """`ArmKinematics` of a planar two-link arm in closed form (`TwoLinkKinematics`), vectorised over
    poses: each point keeps the height z [m] it has at q = 0 (hinges about z)."""

    def __init__(self, model: mujoco.MjModel, closed: TwoLinkKinematics) -> None:
        super().__init__(model)
        self.closed = closed
        self.heights = super().chain(np.zeros(2))[:, 2]  # (3,) base, elbow, end point [m]

    def end_point(self, q: np.ndarray) -> np.ndarray:
        """End-point position (..., 3) [m]."""
        return self._lift(self.closed.end_point(q)[..., None, :], self.heights[2:])[..., 0, :]

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """d(end point)/dq (..., 3, 2): the planar Jacobian, no z row."""
        planar = self.closed.jacobian(q)
        return np.concatenate([planar, np.zeros((*planar.shape[:-2], 1, 2))], axis=-2)

    def chain(self, q: np.ndarray) -> np.ndarray:
        """Base, elbow and end point (..., 3, 3) [m]."""
        base = np.broadcast_to(np.asarray(self.closed.base), (*np.shape(q)[:-1], 2))
        return self._lift(np.stack([base, self.closed.elbow(q), self.closed.end_point(q)], axis=-2), self.heights)

    @staticmethod
    def _lift(points: np.ndarray, heights: np.ndarray) -> np.ndarray:
        """Points (..., k, 2) at heights (k,) as (..., k, 3)."""
        return np.concatenate([points, np.broadcast_to(heights[:, None], (*points.shape[:-1], 1))], axis=-1)


def two_link_of(model: mujoco.MjModel) -> TwoLinkKinematics | None:
    """The closed-form kinematics of a planar two-link arm (hinges about world z, links along +x at
    q = 0, moving in the plane z = 0), or None when the arm is not one: the closed form must give MuJoCo's end point to 1e-12 m
    at random poses. Link lengths are the norms of the file's offsets (body, joint and site
    positions from one joint to the next), as the file writes them."""
    if model.nv != 2 or any(model.jnt_type != mujoco.mjtJoint.mjJNT_HINGE):
        return None
    shoulder, elbow = (int(model.jnt_bodyid[j]) for j in np.argsort(model.jnt_dofadr))
    tip = model.site("tip").id
    upper, fore = _offset(model, shoulder, elbow), _offset(model, elbow, int(model.site_bodyid[tip]))
    if upper is None or fore is None:
        return None
    upper, fore = upper + model.jnt_pos[model.body_jntadr[elbow]], fore + model.site_pos[tip]
    base = ArmKinematics(model).chain(np.zeros(2))[0]
    if abs(base[2]) > 1e-12:  # its fast paths (references, track error) take the plane z = 0
        return None
    closed = TwoLinkKinematics(l1=float(np.linalg.norm(upper)), l2=float(np.linalg.norm(fore)),
                               base=(float(base[0]), float(base[1])))
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, (8, 2))
    points = ArmKinematics(model).end_point(q)
    if np.abs(closed.end_point(q) - points[:, :2]).max() > 1e-12 or np.abs(points[:, 2]).max() > 1e-12:
        return None
    return closed


def _offset(model: mujoco.MjModel, ancestor: int, body: int) -> np.ndarray | None:
    """Sum of body positions from ancestor (excluded) down to body (included); None if body does not
    descend from ancestor."""
    total = np.zeros(3)
    while body != ancestor:
        if body == 0:
            return None
        total += model.body_pos[body]
        body = int(model.body_parentid[body])
    return total
