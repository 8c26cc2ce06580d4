"""PID joint control with anti-windup: the textbook answer to a constant disturbance torque.

τ = Kp e + Ki ∫e dt + Kd ė per joint (e = θd − θ), current I = τ / Kt. The integral is the
rectangle sum of e·h and is clamped so that |Ki ∫e| never exceeds `integral_limit_nm`
(anti-windup by clamping; Spong, Hutchinson & Vidyasagar, *Robot Modeling and Control*, 2006,
sec. 8.3 (PID compensator), and Åström & Hägglund, *PID Controllers*, 1995, sec. 3.5).

Tuning rule (pole placement on each joint taken alone, J s² θ = τ): the closed loop
J s³ + Kd s² + Kp s + Ki has a triple pole at −ω, so Kp = 3ω²J, Kd = 3ωJ, Ki = ω³J, with J the
joint's diagonal inertia H_ii of the controller's model at the path's start and ω =
√(750 s^-2) ≈ 27.4 rad/s by default: the natural frequency of AFC's outer loop (Kp = 750 s^-2).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from afc_mujoco.controllers.base import (
    CONTROLLERS,
    CompiledForm,
    ControllerContext,
    LawController,
    model_param,
)
from afc_mujoco.controllers.outer_loop import PAPER_KP_S2
from afc_mujoco.controllers.pd import pd_torque
from afc_mujoco.kernel.law import law
from afc_mujoco.parameters import Parameters, param


@dataclass(frozen=True, kw_only=True)
class PIDGains(Parameters):
    """Triple-pole PID per joint (module docstring): bandwidth ω, integral clamp, model for J."""

    part = "pid"
    bandwidth_rad_s: float = param(math.sqrt(PAPER_KP_S2), unit="rad/s", low=0.0, low_open=True,
                                   help="ω of the triple closed-loop pole at −ω (default: √Kp of AFC's outer loop)")
    integral_limit_nm: float = param(50.0, unit="N m", low=0.0, low_open=True,
                                     help="anti-windup: the largest torque the integral term may give")
    model: str = model_param()


def pid_gains(bandwidth_rad_s: np.ndarray, inertia: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Kp [N m/rad], Ki [N m/(rad s)], Kd [N m s/rad]) placing a triple pole at −ω for inertia J (n, joints)."""
    w = bandwidth_rad_s
    return 3.0 * w * w * inertia, w * w * w * inertia, 3.0 * w * inertia


@law
def pid_torque(q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray, qd_ref: np.ndarray, kp: np.ndarray,
               ki: np.ndarray, kd: np.ndarray, integral: np.ndarray, integral_low: np.ndarray,
               integral_high: np.ndarray, h: float, out: np.ndarray, scratch: np.ndarray) -> np.ndarray:
    """τ (n, joints) [N m] into out; integral (n, joints) [rad s] is advanced by e·h and clamped to its bounds."""
    pd_torque(q, qd, q_ref, qd_ref, kp, kd, out, scratch)
    np.subtract(q_ref, q, scratch)
    np.multiply(scratch, h, scratch)
    np.add(integral, scratch, integral)
    np.clip(integral, integral_low, integral_high, integral)
    np.multiply(ki, integral, scratch)
    np.add(out, scratch, out)
    return out


@law
def pid_currents(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, torque: np.ndarray, q_ref: np.ndarray,
                 qd_ref: np.ndarray, qdd_ref: np.ndarray, kp: np.ndarray, ki: np.ndarray, kd: np.ndarray,
                 integral: np.ndarray, integral_before: np.ndarray, integral_low: np.ndarray,
                 integral_high: np.ndarray, h: float, kt: np.ndarray, current: np.ndarray,
                 scratch: np.ndarray) -> np.ndarray:
    """I = τ / Kt (n, joints) [A]; the integral before this instant into integral_before."""
    integral_before[:, :] = integral
    pid_torque(q, qd, q_ref, qd_ref, kp, ki, kd, integral, integral_low, integral_high, h, current, scratch)
    np.divide(current, kt, current)
    return current


@law
def pid_commanded(current: np.ndarray, asked: np.ndarray, integral: np.ndarray, integral_before: np.ndarray) -> None:
    """Anti-windup at a saturated drive (conditional integration): where the drive cut the command
    (current ≠ asked), this instant's integration is undone."""
    integral[:, :] = np.where(current != asked, integral_before, integral)


@CONTROLLERS.register
class PIDController(LawController):
    """PID joint control of a set of arms, gains from the tuning rule of the module docstring."""

    name = "pid"
    label = "PID"
    color = (44, 160, 44)  # green
    parameters = PIDGains

    def __init__(self, params: Sequence[PIDGains], context: ControllerContext) -> None:
        super().__init__(params, context)
        start_pose = np.broadcast_to(context.reference.q[0], (context.n_arms, context.n_joints))
        inertia = context.dynamics(params[0].model).inertia_diagonal(start_pose).copy()
        self.kp, self.ki, self.kd = pid_gains(self.per_joint("bandwidth_rad_s"), inertia)
        self.integral_bound = integral_bound = self.per_joint("integral_limit_nm") / self.ki  # [rad s]
        self.integral = np.zeros_like(self.kp)
        self.integral_before = np.zeros_like(self.kp)  # the integral before this instant's step
        self.kt, self.h = context.kt, context.timestep_s
        self.current, self.scratch = np.zeros_like(self.kp), np.zeros_like(self.kp)
        self.form = CompiledForm(
            pid_currents, (self.kp, self.ki, self.kd, self.integral, self.integral_before, -integral_bound,
                           integral_bound, self.h, self.kt, self.current, self.scratch),
            pid_commanded, (self.current, self.integral, self.integral_before))
