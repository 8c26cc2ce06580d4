"""The outer loop that model-based controllers share: a reference acceleration from the joint errors.

θ̈ref = Kp (θd − θ) + Kd (θ̇d − θ̇) [+ θ̈d with feed-forward]; Kp [s^-2], Kd [s^-1]. The paper's AFC
gains (Kp = 750 s^-2, Kd = 500 s^-1) are the defaults of every controller built on this loop, so
that they differ only in how they turn θ̈ref into a torque.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar, NamedTuple

import numpy as np

from afc_mujoco.controllers.base import ControllerContext, LawController
from afc_mujoco.kernel.law import law
from afc_mujoco.parameters import Parameters, param

PAPER_KP_S2 = 750.0  # the paper's AFC outer loop
PAPER_KD_S1 = 500.0


def kp_param() -> float:
    """The outer loop's position gain, the paper's by default."""
    return param(PAPER_KP_S2, unit="s^-2", low=0.0, low_open=True, help="outer-loop position gain Kp")


def kd_param() -> float:
    """The outer loop's velocity gain, the paper's by default."""
    return param(PAPER_KD_S1, unit="s^-1", low=0.0, low_open=True, help="outer-loop velocity gain Kd")


@law
def reference_acceleration(q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray, qd_ref: np.ndarray,
                           qdd_ref: np.ndarray, kp: np.ndarray, kd: np.ndarray, feedforward: np.ndarray,
                           use_feedforward: bool, out: np.ndarray, scratch: np.ndarray) -> np.ndarray:
    """θ̈ref (n, joints) [rad/s^2] into out; feedforward (n, joints) of 0/1 per arm, used if use_feedforward.

    q, qd: measured (n, joints); q_ref, qd_ref, qdd_ref: the reference (joints,); kp, kd: (n, joints).
    """
    np.subtract(q_ref, q, out)
    np.multiply(out, kp, out)
    np.subtract(qd_ref, qd, scratch)
    np.multiply(scratch, kd, scratch)
    np.add(out, scratch, out)
    if use_feedforward:
        np.multiply(feedforward, qdd_ref, scratch)
        np.add(out, scratch, out)
    return out


@law
def applied_torque(current: np.ndarray, asked: np.ndarray, kt: np.ndarray, torque: np.ndarray) -> None:
    """τ_{k−1} of the next instant (into torque) is what the saturated drive applied, current·Kt, where the drive
    cut the command (current ≠ asked); elsewhere τ_k stays as computed, since (τ/Kt)·Kt may differ from τ by a
    rounding. For the laws that use their own last command (TDC, DOB)."""
    torque[:, :] = np.where(current != asked, current * kt, torque)


class OuterLoop(NamedTuple):
    """The outer loop's arrays for the laws, each (n, joints): gains, feed-forward (used if use_feedforward),
    and the buffers of θ̈ref (qdd_ref) and a scratch."""

    kp: np.ndarray
    kd: np.ndarray
    feedforward: np.ndarray
    use_feedforward: bool
    qdd_ref: np.ndarray
    scratch: np.ndarray


@law
def outer_loop_acceleration(q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray, qd_ref: np.ndarray,
                            qdd_ref: np.ndarray, loop: OuterLoop) -> np.ndarray:
    """θ̈ref (n, joints) [rad/s^2] into loop.qdd_ref (see `reference_acceleration`)."""
    return reference_acceleration(q, qd, q_ref, qd_ref, qdd_ref, loop.kp, loop.kd, loop.feedforward,
                                  loop.use_feedforward, loop.qdd_ref, loop.scratch)


class OuterLoopController(LawController):
    """Base of the controllers on this outer loop (AFC, CTC, TDC, DOB): per-arm Kp, Kd (and
    feed-forward, always on where `always_feedforward`), the assumed Kt, the dynamics model the
    parameters' `model` names, and the buffers of θ̈ref and the current, each (n, joints).
    `outer_loop` holds them for the laws (`OuterLoop`)."""

    always_feedforward: ClassVar[bool] = False

    def __init__(self, params: Sequence[Parameters], context: ControllerContext) -> None:
        super().__init__(params, context)
        self.kp, self.kd = self.per_joint("kp"), self.per_joint("kd")
        if self.always_feedforward:
            self.feedforward, use_feedforward = np.ones_like(self.kp), True
        else:
            self.feedforward = self.per_joint("feedforward")
            use_feedforward = any(p.feedforward for p in params)  # type: ignore[attr-defined]
        self.kt = context.kt
        self.dynamics = context.dynamics(params[0].model)  # type: ignore[attr-defined]
        self.qdd_ref, self.scratch, self.current = (np.zeros_like(self.kp) for _ in range(3))
        self.outer_loop = OuterLoop(self.kp, self.kd, self.feedforward, use_feedforward, self.qdd_ref, self.scratch)
