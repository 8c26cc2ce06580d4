"""Computed-torque control (inverse-dynamics control; Spong, Hutchinson & Vidyasagar, *Robot
Modeling and Control*, 2006, sec. 9.3; Craig, *Introduction to Robotics*, ch. 10).

τ = H(q) (θ̈d + Kp e + Kd ė) + C(q, q̇) q̇ + g(q),   I = τ / Kt

with H, C q̇ and g from MuJoCo's recursive Newton-Euler (`mj_rne`) on the controller's own model
at the measured state: "plant" (exact, payload changes included) or "nominal" (the MJCF's arm).
With an exact model and no disturbance the error obeys ë + Kd ė + Kp e = 0; the gains are AFC's
outer loop (Kp = 750 s^-2, Kd = 500 s^-1), so CTC and AFC differ only in how they get the torque:
CTC from a model, AFC from measurements. Check (tests): at the reference state its torque equals
`mj_inverse` of the reference motion.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from afc_mujoco.controllers.base import (
    CONTROLLERS,
    CompiledForm,
    ControllerContext,
    model_param,
)
from afc_mujoco.controllers.dynamics import Dynamics, inverse_dynamics
from afc_mujoco.controllers.outer_loop import (
    OuterLoop,
    OuterLoopController,
    kd_param,
    kp_param,
    outer_loop_acceleration,
)
from afc_mujoco.kernel.law import law
from afc_mujoco.parameters import Parameters


@dataclass(frozen=True, kw_only=True)
class CTCGains(Parameters):
    """τ = H(q)(θ̈d + Kp e + Kd ė) + C q̇ + g, the model chosen by `model`."""

    part = "ctc"
    kp: float = kp_param()
    kd: float = kd_param()
    model: str = model_param()


@CONTROLLERS.register
class CTCController(OuterLoopController):
    """Computed-torque control of a set of arms (per-arm gains)."""

    name = "ctc"
    label = "CTC"
    color = (148, 103, 189)  # purple
    parameters = CTCGains
    always_feedforward = True

    def __init__(self, params: Sequence[CTCGains], context: ControllerContext) -> None:
        super().__init__(params, context)
        self.form = CompiledForm(ctc_currents, (self.outer_loop, self.dynamics.handle, self.kt, self.current))


@law
def ctc_currents(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, torque: np.ndarray, q_ref: np.ndarray,
                 qd_ref: np.ndarray, qdd_ref: np.ndarray, outer: OuterLoop, dynamics: Dynamics,
                 kt: np.ndarray, current: np.ndarray) -> np.ndarray:
    """I = inverse dynamics(q, q̇, θ̈ref) / Kt (n, joints) [A]."""
    qdd_ref_out = outer_loop_acceleration(q, qd, q_ref, qd_ref, qdd_ref, outer)
    np.divide(inverse_dynamics(dynamics, q, qd, qdd_ref_out), kt, current)
    return current
