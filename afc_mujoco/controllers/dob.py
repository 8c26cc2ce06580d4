"""Disturbance observer (Ohnishi, "A new servo method in mechatronics", Trans. JSME 1987;
Ohnishi, Shibata & Murakami, IEEE/ASME Trans. Mechatronics 1(1), 1996).

d_raw,k = τ_{k−1} − M̄ θ̈_{k−1}                    what M̄ θ̈ does not explain [N m]
d̂_k = d̂_{k−1} + α (d_raw,k − d̂_{k−1}),  α = 1 − exp(−g h)   Q-filter: first-order low-pass, cutoff g [rad/s]
τ_k = M̄ θ̈ref + d̂_k,   I = τ_k / Kt

τ_{k−1} is the controller's own previous command (a DOB needs no torque sensor), M̄ = c·diag(H(q))
the nominal inertia, θ̈ref AFC's outer loop. With g → ∞ (α = 1) the DOB is AFC (Kc = 1) without a
torque sensor; the Q-filter trades the estimate's bandwidth for noise and for a loop that stays
stable at larger c. Check (tests): after a step in the torque M̄ θ̈ does not explain, d̂ closes
the gap as 1 − (1 − α)^k, i.e. with the filter's time constant 1/g.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from afc_mujoco.controllers.afc import c_param, feedforward_param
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
from afc_mujoco.parameters import Parameters, param


@dataclass(frozen=True, kw_only=True)
class DOBGains(Parameters):
    """Disturbance observer with a first-order Q-filter of cutoff g on AFC's outer loop."""

    part = "dob"
    kp: float = kp_param()
    kd: float = kd_param()
    c: float = c_param(1.0)
    cutoff_rad_s: float = param(100.0, unit="rad/s", low=0.0, low_open=True, help="Q-filter cutoff g")
    feedforward: bool = feedforward_param()
    model: str = model_param()


def q_filter_gain(cutoff_rad_s: np.ndarray, timestep_s: float) -> np.ndarray:
    """α = 1 − exp(−g h): the discrete first-order low-pass with time constant 1/g."""
    return -np.expm1(-cutoff_rad_s * timestep_s)


@law
def dob_torque(qdd_ref: np.ndarray, qdd: np.ndarray, diag_h: np.ndarray, c: np.ndarray, alpha: np.ndarray,
               torque: np.ndarray, inertia: np.ndarray, estimate: np.ndarray, scratch: np.ndarray) -> np.ndarray:
    """τ_k into torque (holding τ_{k−1} on entry); M̄ into inertia; d̂ (holding d̂_{k−1}) into estimate."""
    np.multiply(diag_h, c, inertia)
    np.multiply(inertia, qdd, scratch)
    np.subtract(torque, scratch, scratch)  # d_raw
    np.subtract(scratch, estimate, scratch)
    np.multiply(scratch, alpha, scratch)
    np.add(estimate, scratch, estimate)
    np.multiply(inertia, qdd_ref, torque)
    np.add(torque, estimate, torque)
    return torque


@CONTROLLERS.register
class DOBController(OuterLoopController):
    """Disturbance-observer control of a set of arms (per-arm gains)."""

    name = "dob"
    label = "DOB"
    color = (140, 86, 75)  # brown
    parameters = DOBGains
    signals_exposed = ("disturbance_estimate_nm", "inertia_estimate_kgm2")

    def __init__(self, params: Sequence[DOBGains], context: ControllerContext) -> None:
        super().__init__(params, context)
        self.c = self.per_joint("c")
        self.alpha = q_filter_gain(self.per_joint("cutoff_rad_s"), context.timestep_s)
        self.torque = np.zeros_like(self.kp)  # τ_{k−1}
        self.signals["disturbance_estimate_nm"][...] = 0.0  # d̂_0
        self.form = CompiledForm(
            dob_currents, (self.outer_loop, self.dynamics.handle, self.c, self.alpha, self.kt, self.torque,
                           self.signals["inertia_estimate_kgm2"], self.signals["disturbance_estimate_nm"], self.current),
            applied_torque, (self.current, self.kt, self.torque))


@law
def dob_currents(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, measured_torque: np.ndarray, q_ref: np.ndarray,
                 qd_ref: np.ndarray, qdd_ref: np.ndarray, outer: OuterLoop, dynamics: Dynamics,
                 c: np.ndarray, alpha: np.ndarray, kt: np.ndarray, torque: np.ndarray, inertia: np.ndarray,
                 estimate: np.ndarray, current: np.ndarray) -> np.ndarray:
    """I = τ_k / Kt (n, joints) [A]; M̄ into inertia and d̂ into estimate. The torque sensor is not used."""
    qdd_ref_out = outer_loop_acceleration(q, qd, q_ref, qd_ref, qdd_ref, outer)
    dob_torque(qdd_ref_out, qdd, inertia_diagonal(dynamics, q), c, alpha, torque, inertia, estimate, outer.scratch)
    np.divide(torque, kt, current)
    return current


