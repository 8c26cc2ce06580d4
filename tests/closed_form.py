"""Independent oracle: the two-link arm in closed form, typed in from the paper's numbers.

Nothing here imports afc_mujoco. Angles [rad]: theta1 from the world x axis, theta2 relative,
both about +z; positions [m] in the world x-y plane, base at the origin.

Dynamics: H(q) q'' + c(q, q') = tau (motor + disturbance + J^T F at the end point), with
M2 = m2 + mp, S2 = m2 lc2 + mp l2, J2 = I2 + m2 lc2^2 + mp l2^2,
H11 = I1 + m1 lc1^2 + me l1^2 + M2 l1^2 + J2 + 2 l1 S2 cos t2, H12 = J2 + l1 S2 cos t2, H22 = J2,
h = l1 S2 sin t2, c = (-h (2 w1 w2 + w2^2), h w1^2).
"""

from __future__ import annotations

import numpy as np

# Paper's table (NOTES.md): lengths [m], masses [kg], torque constant [N m/A].
L1 = 0.25
L2 = 0.2236
M1 = 0.3
M2 = 0.25
M_SHOULDER_MOTOR = 1.3
M_ELBOW_MOTOR = 0.8
M_PAYLOAD = 0.1
KT = 0.263
# Uniform rods: centre of mass at l/2, Izz = m l^2 / 12 about the centre.
LC1 = L1 / 2
LC2 = L2 / 2
I1 = M1 * L1**2 / 12
I2 = M2 * L2**2 / 12

# The paper's circle (eqs. 7-8) and the spring anchor default.
CENTRE = (0.25, 0.1)
RADIUS = 0.1
OMEGA = 2.0  # [rad/s] = 0.2 m/s / 0.1 m


def _terms(payload: float) -> tuple[float, float, float, float]:
    m2_total = M2 + payload
    s2 = M2 * LC2 + payload * L2
    j2 = I2 + M2 * LC2**2 + payload * L2**2
    base11 = I1 + M1 * LC1**2 + M_ELBOW_MOTOR * L1**2 + m2_total * L1**2 + j2
    return base11, s2, j2, m2_total


def inertia_matrix(q2, payload: float = M_PAYLOAD) -> np.ndarray:
    """H (..., 2, 2) [kg m^2] at elbow angle(s) q2 [rad]."""
    base11, s2, j2, _ = _terms(payload)
    c = np.cos(np.asarray(q2, dtype=float))
    h11 = base11 + 2 * L1 * s2 * c
    h12 = j2 + L1 * s2 * c
    h22 = np.full_like(c, j2)
    return np.stack([np.stack([h11, h12], -1), np.stack([h12, h22], -1)], -2)


def coriolis(q, qd, payload: float = M_PAYLOAD) -> np.ndarray:
    """c(q, q') (..., 2) [N m]: H q'' + c = tau."""
    q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
    _, s2, _, _ = _terms(payload)
    h = L1 * s2 * np.sin(q[..., 1])
    w1, w2 = qd[..., 0], qd[..., 1]
    return np.stack([-h * (2 * w1 * w2 + w2**2), h * w1**2], -1)


def kinetic_energy(q, qd, payload: float = M_PAYLOAD) -> np.ndarray:
    qd = np.asarray(qd, dtype=float)
    hm = inertia_matrix(np.asarray(q)[..., 1], payload)
    return 0.5 * np.einsum("...i,...ij,...j->...", qd, hm, qd)


def end_point(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    t1, t12 = q[..., 0], q[..., 0] + q[..., 1]
    return np.stack([L1 * np.cos(t1) + L2 * np.cos(t12), L1 * np.sin(t1) + L2 * np.sin(t12)], -1)


def jacobian(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    t1, t12 = q[..., 0], q[..., 0] + q[..., 1]
    a, b = L1 * np.sin(t1), L2 * np.sin(t12)
    c, d = L1 * np.cos(t1), L2 * np.cos(t12)
    return np.stack([np.stack([-a - b, -b], -1), np.stack([c + d, d], -1)], -2)


def inverse_kinematics(p) -> np.ndarray:
    """Elbow-positive IK by the law of cosines."""
    p = np.asarray(p, dtype=float)
    x, y = p[..., 0], p[..., 1]
    r2 = x * x + y * y
    q2 = np.arccos((r2 - L1**2 - L2**2) / (2 * L1 * L2))
    # angle between the base-to-point line and the upper arm, again by the law of cosines
    alpha = np.arccos((r2 + L1**2 - L2**2) / (2 * L1 * np.sqrt(r2)))
    q1 = np.arctan2(y, x) - alpha
    return np.stack([q1, q2], -1)


def circle(t):
    """Desired end point, velocity, acceleration at times t: x = cx + r sin 2t, y = cy + r cos 2t."""
    t = np.asarray(t, dtype=float)
    s, c = np.sin(OMEGA * t), np.cos(OMEGA * t)
    p = np.stack([CENTRE[0] + RADIUS * s, CENTRE[1] + RADIUS * c], -1)
    v = np.stack([RADIUS * OMEGA * c, -RADIUS * OMEGA * s], -1)
    a = np.stack([-RADIUS * OMEGA**2 * s, -RADIUS * OMEGA**2 * c], -1)
    return p, v, a


def joint_reference(t):
    """q, q', q'' of the circle: IK, then q' = J^-1 p', q'' = J^-1 (p'' - J' q')."""
    p, v, a = circle(t)
    q = inverse_kinematics(p)
    jac = jacobian(q)
    qd = np.linalg.solve(jac, v[..., None])[..., 0]
    t1, t12 = q[..., 0], q[..., 0] + q[..., 1]
    w1, w12 = qd[..., 0], qd[..., 0] + qd[..., 1]
    jdot_qd = np.stack(
        [
            -L1 * np.cos(t1) * w1**2 - L2 * np.cos(t12) * w12**2,
            -L1 * np.sin(t1) * w1**2 - L2 * np.sin(t12) * w12**2,
        ],
        -1,
    )
    qdd = np.linalg.solve(jac, (a - jdot_qd)[..., None])[..., 0]
    return q, qd, qdd
