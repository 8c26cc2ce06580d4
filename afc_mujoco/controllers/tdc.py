"""Time-delay control (Youcef-Toumi & Ito, "A time delay controller for systems with unknown
dynamics", ASME J. Dyn. Sys. Meas. Control 112, 1990).

τ_k = τ_{k−1} − M̄ θ̈_{k−1} + M̄ (θ̈d + Kp e + Kd ė),   I = τ_k / Kt

The unknown dynamics are estimated from one step ago: τ_{k−1} is the controller's own previous
command (no torque sensor needed) and θ̈_{k−1} the measured acceleration over the last step.
M̄ = c·diag(H(q)), as AFC's IN. With ideal actuators the command is what the torque sensor reads,
so TDC with Kp, Kd, c equal to AFC's is AFC with feed-forward and Kc = 1: the same law, written
from the other side (tests check it to machine precision). They part where the actuator does
not do what it is told.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from afc_mujoco.controllers.afc import c_param
from afc_mujoco.controllers.base import (
    CONTROLLERS,
    CompiledForm,
    ControllerContext,
    model_param,
)
from afc_mujoco.controllers.dynamics import Dynamics, inertia_diagonal
from afc_mujoco.controllers.outer_loop import (
    OuterLoop,
    OuterLoopController,
    applied_torque,
    kd_param,
    kp_param,
    outer_loop_acceleration,
)
from afc_mujoco.kernel.law import law
from afc_mujoco.parameters import Parameters


@dataclass(frozen=True, kw_only=True)
class TDCGains(Parameters):
    """Time-delay control with M̄ = c·diag(H); the outer loop always has feed-forward."""

    part = "tdc"
    kp: float = kp_param()
    kd: float = kd_param()
    c: float = c_param(0.8)
    model: str = model_param()


@law
def tdc_torque(qdd_ref: np.ndarray, qdd: np.ndarray, diag_h: np.ndarray, c: np.ndarray, torque: np.ndarray,
               inertia: np.ndarray, estimate: np.ndarray, scratch: np.ndarray) -> np.ndarray:
    """τ_k into torque (n, joints) [N m], which holds τ_{k−1} on entry; M̄ into inertia, τ_{k−1} − M̄ θ̈ into estimate."""
    np.multiply(diag_h, c, inertia)
    np.multiply(inertia, qdd, scratch)
    np.subtract(torque, scratch, estimate)
    np.multiply(inertia, qdd_ref, torque)
    np.add(torque, estimate, torque)
    return torque


@CONTROLLERS.register
class TDCController(OuterLoopController):
    """Time-delay control of a set of arms (per-arm gains)."""

    name = "tdc"
    label = "TDC"
    color = (255, 127, 14)  # orange
    parameters = TDCGains
    always_feedforward = True
    signals_exposed = ("disturbance_estimate_nm", "inertia_estimate_kgm2")

    def __init__(self, params: Sequence[TDCGains], context: ControllerContext) -> None:
        super().__init__(params, context)
        self.c = self.per_joint("c")
        self.torque = np.zeros_like(self.kp)  # τ_{k−1}: nothing commanded before the first step
        self.form = CompiledForm(
            tdc_currents, (self.outer_loop, self.dynamics.handle, self.c, self.kt, self.torque,
                           self.signals["inertia_estimate_kgm2"], self.signals["disturbance_estimate_nm"], self.current),
            applied_torque, (self.current, self.kt, self.torque))


@law
def tdc_currents(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, measured_torque: np.ndarray, q_ref: np.ndarray,
                 qd_ref: np.ndarray, qdd_ref: np.ndarray, outer: OuterLoop, dynamics: Dynamics,
                 c: np.ndarray, kt: np.ndarray, torque: np.ndarray, inertia: np.ndarray, estimate: np.ndarray,
                 current: np.ndarray) -> np.ndarray:
    """I = τ_k / Kt (n, joints) [A]; M̄ into inertia and τ_{k−1} − M̄ θ̈_{k−1} into estimate. The torque sensor
    is not used."""
    qdd_ref_out = outer_loop_acceleration(q, qd, q_ref, qd_ref, qdd_ref, outer)
    tdc_torque(qdd_ref_out, qdd, inertia_diagonal(dynamics, q), c, torque, inertia, estimate, outer.scratch)
    np.divide(torque, kt, current)
    return current
