"""The joint reference (q, q̇, q̈) that makes an arm's end point follow a path.

- The planar two-link arm on a circle in its own plane: closed form (the paper's), q = IK(p) on
  the elbow-positive branch, q̇ = J⁻¹ ṗ, q̈ = J⁻¹ (p̈ − J̇ q̇). It is the fast path for that arm;
  tests show the general rule below gives the same reference.
- Any arm on a circle: resolved-acceleration inverse kinematics, integrated by RK4 on the time
  grid (substeps of at most MAX_STEP_S), so that q̇ is the derivative of q and q̈ that of q̇:

      q̈ = J⁺ (p̈d − J̇ q̇ + KD (ṗd − J q̇) + KP (pd − p)) + (I − J⁺ J) (kN (q_home − q) − dN q̇)

  J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹ (damped least squares; J the end point's 3 × joints Jacobian, rows the
  arm cannot move along, as z for a planar arm, contribute nothing). The redundancy rule (arms
  with more joints than the task has directions): minimum-norm motion plus a posture term that
  pulls the null-space motion toward the `home` keyframe. The start is the position IK of pd(0)
  by damped Newton steps from `home` with the same posture term, and q̇(0) = J⁺ ṗd(0).
- A joint-space path: q, q̇, q̈ as the path gives them.

A path the arm cannot follow is a `PathError` before any step is taken: a start out of reach, an
end point more than REACH_TOLERANCE_M off the path, a pose within SINGULAR_TOLERANCE of a
singularity (smallest task singular value of J), or a joint outside its range.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from afc_mujoco.arms import portable
from afc_mujoco.arms.arm import Arm, ArmError
from afc_mujoco.arms.kinematics import ArmKinematics, PlanarTwoLinkKinematics, TwoLinkKinematics, two_link_of
from afc_mujoco.arms.path import PAPER_AXES, CirclePath, JointReference, JointSinePath, Path

MAX_STEP_S = 1e-3  # largest RK4 step of the integrated inverse kinematics [s]
DAMPING = 1e-6  # λ of the damped least squares [m/rad]: regularises only the rows the arm cannot move along
TASK_GAIN_S2, TASK_DAMPING_S1 = 2500.0, 100.0  # KP [s^-2], KD [s^-1]: a double pole at 50 rad/s
POSTURE_GAIN_S2, POSTURE_DAMPING_S1 = 25.0, 10.0  # kN [s^-2], dN [s^-1]
REACH_TOLERANCE_M = 1e-6
MAX_REFERENCE_SPEED = 100.0  # [rad/s or m/s]: a joint reference faster than this has run away
SINGULAR_TOLERANCE = 1e-3  # [m/rad]
_NEWTON_STEPS = 200


class PathError(ArmError):
    """The arm cannot follow the path."""


def joint_reference(path: Path, arm: Arm | TwoLinkKinematics, t: np.ndarray) -> JointReference:
    """The arm's joint reference of the path at times t [s] (ascending, from 0)."""
    if isinstance(arm, TwoLinkKinematics):
        if not isinstance(path, CirclePath):
            raise TypeError("the closed-form two-link reference follows a circle")
        return two_link_reference(path, arm, t)
    closed = closed_form_for(arm, path)
    if closed is not None and isinstance(path, CirclePath):  # (a circle whenever closed: for the type checker)
        reference = two_link_reference(path, closed, t)
        _check_ranges(arm, reference)
        return reference
    kinematics = ArmKinematics(arm.load_model())
    if isinstance(path, JointSinePath):
        if len(path.centre) != kinematics.n_joints:
            raise PathError(f"the joint path has {len(path.centre)} joints, the arm {kinematics.n_joints}")
        q, qd, qdd = path.joints(t)
        reference = JointReference(time_s=t, q=q, qd=qd, qdd=qdd, end_point=kinematics.end_point(q))
    else:
        reference = resolved_reference(path, kinematics, np.asarray(arm.description.home), t)
    _check_ranges(arm, reference)
    return reference


@functools.lru_cache(maxsize=16)
def reference_on_grid(path: Path, arm: Arm, timestep_s: float, n_steps: int) -> JointReference:
    """The reference at t_k = k·h, k = 0 … n_steps (cached: batches of one arm and path share it)."""
    return joint_reference(path, arm, np.arange(n_steps + 1) * timestep_s)


@functools.cache
def closed_form_of(arm: Arm) -> TwoLinkKinematics | None:
    """The closed-form kinematics of the arm when it is a planar two-link arm whose `home` posture is on
    the closed form's elbow-positive branch, else None (the general rule then follows `home`)."""
    return two_link_of(arm.load_model()) if arm.description.home[-1] >= 0 else None


@functools.lru_cache(maxsize=8)
def arm_kinematics(arm: Arm) -> ArmKinematics:
    """The arm's kinematics for recordings and traces: MuJoCo's, or the closed form of a
    planar two-link arm (vectorised: it is evaluated at every step) where it gives MuJoCo's numbers."""
    general = ArmKinematics(arm.load_model())
    closed = closed_form_of(arm)
    if closed is None:
        return general
    fast = PlanarTwoLinkKinematics(arm.load_model(), closed)
    q = np.random.default_rng(0).uniform(-math.pi, math.pi, (16, 2))
    same = all(np.allclose(mine(q), theirs(q), rtol=0.0, atol=1e-12) for mine, theirs in (
        (fast.end_point, general.end_point), (fast.jacobian, general.jacobian), (fast.chain, general.chain)))
    return fast if same else general


def closed_form_for(arm: Arm, path: Path) -> TwoLinkKinematics | None:
    """The closed form when it serves this arm on this path (reference and track error): a planar
    two-link arm (`closed_form_of`) on a circle in its plane, the world x-y plane at z = 0; else None."""
    closed = closed_form_of(arm)
    in_plane = isinstance(path, CirclePath) and path.axes == PAPER_AXES and path.centre_m[2] == 0.0
    return closed if in_plane else None


def two_link_reference(path: CirclePath, kinematics: TwoLinkKinematics, t: np.ndarray) -> JointReference:
    """Closed-form reference of a circle in the x-y plane for the planar two-link arm."""
    p, v, a = path.end_point(t)
    try:
        q = kinematics.inverse(p[:, :2])
    except ValueError:
        distance = np.hypot(p[:, 0] - kinematics.base[0], p[:, 1] - kinematics.base[1])
        low, high = abs(kinematics.l1 - kinematics.l2), kinematics.l1 + kinematics.l2
        worst = int(np.argmax(np.maximum(distance - high, low - distance)))
        raise PathError(f"the path leaves the arm's reachable workspace: at t = {t[worst]:.3f} s the end point would "
                        f"be {distance[worst]:.4g} m from the shoulder, the arm reaches {low:.4g} to {high:.4g} m"
                        ) from None
    jac = kinematics.jacobian(q)
    qd = portable.solve_2x2(jac, v[:, :2])  # not np.linalg.solve: its bits vary with the machine's LAPACK kernels
    qdd = portable.solve_2x2(jac, a[:, :2] - kinematics.jacobian_dot_qdot(q, qd))
    return JointReference(time_s=t, q=q, qd=qd, qdd=qdd, end_point=p)


def _pseudo_inverse(jac: np.ndarray) -> np.ndarray:
    """Jᵀ (J Jᵀ + λ² I)⁻¹ (joints, 3)."""
    return np.linalg.solve(jac @ jac.T + DAMPING**2 * np.eye(3), jac).T


def resolved_reference(path: CirclePath, kinematics: ArmKinematics, home: np.ndarray,
                       t: np.ndarray) -> JointReference:
    """The integrated resolved-acceleration reference of a circle (see the module)."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or len(t) == 0 or t[0] < 0 or np.any(np.diff(t) <= 0):
        raise ValueError("reference times must be ascending from 0")
    eye = np.eye(kinematics.n_joints)

    def acceleration(time: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        (pd,), (vd,), (ad,) = path.end_point(np.array([time]))
        p, jac, bias = kinematics.motion(q, qd)
        inverse = _pseudo_inverse(jac)
        task = ad - bias + TASK_DAMPING_S1 * (vd - jac @ qd) + TASK_GAIN_S2 * (pd - p)
        posture = POSTURE_GAIN_S2 * (home - q) - POSTURE_DAMPING_S1 * qd
        return inverse @ task + (eye - inverse @ jac) @ posture

    q, qd = _start(path, kinematics, home)
    task_rank = int((np.linalg.svd(kinematics.jacobian(q), compute_uv=False) > 1e-9).sum())
    out_q, out_qd, out_qdd = (np.empty((len(t), kinematics.n_joints)) for _ in range(3))
    now = 0.0
    for i, target in enumerate(t):
        substeps = int(np.ceil((target - now) / MAX_STEP_S - 1e-9))
        h = (target - now) / max(substeps, 1)
        for _ in range(substeps):
            k1q, k1v = qd, acceleration(now, q, qd)
            k2q, k2v = qd + h / 2 * k1v, acceleration(now + h / 2, q + h / 2 * k1q, qd + h / 2 * k1v)
            k3q, k3v = qd + h / 2 * k2v, acceleration(now + h / 2, q + h / 2 * k2q, qd + h / 2 * k2v)
            k4q, k4v = qd + h * k3v, acceleration(now + h, q + h * k3q, qd + h * k3v)
            q = q + h / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
            qd = qd + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
            now += h
        now = float(target)
        out_q[i], out_qd[i], out_qdd[i] = q, qd, acceleration(now, q, qd)
        if not (np.isfinite(out_qdd[i]).all() and np.abs(out_qd[i]).max() < MAX_REFERENCE_SPEED):
            raise PathError(f"the path leaves the arm's reachable workspace: the inverse kinematics runs away at "
                            f"t = {now:.3f} s")
    end_point, _, _ = path.end_point(t)
    _check_followed(kinematics, out_q, end_point, t, task_rank)
    return JointReference(time_s=t, q=out_q, qd=out_qd, qdd=out_qdd, end_point=end_point)


def _start(path: CirclePath, kinematics: ArmKinematics, home: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """q(0) by damped Newton steps from home, and q̇(0) = J⁺ ṗd(0)."""
    (target,), (velocity,), _ = path.end_point(np.zeros(1))
    q = home.astype(float).copy()
    eye = np.eye(len(q))
    for _ in range(_NEWTON_STEPS):
        p, jac, _ = kinematics.motion(q, np.zeros_like(q))
        inverse = _pseudo_inverse(jac)
        step = inverse @ (target - p) + 0.1 * (eye - inverse @ jac) @ (home - q)
        q = q + step
        if np.linalg.norm(target - p) < 1e-13 and np.linalg.norm(step) < 1e-12:
            break
    miss = float(np.linalg.norm(target - kinematics.end_point(q)))
    if miss > REACH_TOLERANCE_M:
        raise PathError(f"the path's start point {np.round(target, 4).tolist()} m is out of the arm's reach "
                        f"(the nearest end point found is {miss:.3g} m away)")
    _, jac, _ = kinematics.motion(q, np.zeros_like(q))
    return q, _pseudo_inverse(jac) @ velocity


def _check_followed(kinematics: ArmKinematics, q: np.ndarray, end_point: np.ndarray, t: np.ndarray,
                    task_rank: int) -> None:
    miss = np.linalg.norm(kinematics.end_point(q) - end_point, axis=-1)
    worst = int(np.argmax(miss))
    if not miss[worst] <= REACH_TOLERANCE_M:
        raise PathError(f"the path leaves the arm's reachable workspace: at t = {t[worst]:.3f} s the end point "
                        f"is {miss[worst]:.3g} m off it")
    sigma = np.linalg.svd(kinematics.jacobian(q), compute_uv=False)[:, task_rank - 1]
    near = int(np.argmin(sigma))
    if sigma[near] < SINGULAR_TOLERANCE:
        raise PathError(f"the path passes a singular pose at t = {t[near]:.3f} s (smallest singular value of the "
                        f"Jacobian {sigma[near]:.3g} m/rad)")


def _check_ranges(arm: Arm, reference: JointReference) -> None:
    description = arm.description
    for j, (low, high) in enumerate(description.ranges):
        outside = (reference.q[:, j] < low) | (reference.q[:, j] > high)
        if outside.any():
            first = int(np.argmax(outside))
            raise PathError(f"the path takes joint '{description.joints[j]}' to {reference.q[first, j]:.4g}, outside "
                            f"its range [{low:.4g}, {high:.4g}], at t = {reference.time_s[first]:.3f} s")
