"""The outer loop that model-based controllers share: a reference acceleration from the joint errors.

θ̈ref = Kp (θd − θ) + Kd (θ̇d − θ̇) [+ θ̈d with feed-forward]; Kp [s^-2], Kd [s^-1]. The paper's AFC
gains (Kp = 750 s^-2, Kd = 500 s^-1) are the defaults of every controller built on this loop, so
that they differ only in how they turn θ̈ref into a torque.
"""

from __future__ import annotations

import numpy as np

from afc_mujoco.parameters import param

PAPER_KP_S2 = 750.0  # the paper's AFC outer loop
PAPER_KD_S1 = 500.0


def kp_param() -> float:
    """The outer loop's position gain, the paper's by default."""
    return param(PAPER_KP_S2, unit="s^-2", low=0.0, low_open=True, help="outer-loop position gain Kp")


def kd_param() -> float:
    """The outer loop's velocity gain, the paper's by default."""
    return param(PAPER_KD_S1, unit="s^-1", low=0.0, low_open=True, help="outer-loop velocity gain Kd")


def reference_acceleration(q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray, qd_ref: np.ndarray,
                           qdd_ref: np.ndarray, kp: np.ndarray, kd: np.ndarray, feedforward: np.ndarray | None,
                           out: np.ndarray, scratch: np.ndarray) -> np.ndarray:
    """θ̈ref (n, joints) [rad/s^2] into out; feedforward (n, joints) of 0/1 per arm, or None for none.

    q, qd: measured (n, joints); q_ref, qd_ref, qdd_ref: the reference (joints,); kp, kd: (n, joints).
    """
    np.subtract(q_ref, q, out=out)
    out *= kp
    np.subtract(qd_ref, qd, out=scratch)
    scratch *= kd
    out += scratch
    if feedforward is not None:
        np.multiply(feedforward, qdd_ref, out=scratch)
        out += scratch
    return out
