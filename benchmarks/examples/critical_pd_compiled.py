"""A user's controller that the compiled loop runs: critical PD again, its law in numpy calls numba compiles."""

from dataclasses import dataclass

import numpy as np

from afc_mujoco.controllers.base import CompiledForm, LawController
from afc_mujoco.kernel.law import law
from afc_mujoco.parameters import Parameters, param


@dataclass(frozen=True, kw_only=True)
class CriticalPDGains(Parameters):
    part = "critical_pd_compiled"
    kp: float = param(700.0, unit="N m/rad", low=0.0, low_open=True, help="position gain Kp")


@law
def critical_pd_currents(q, qd, qdd, torque, q_ref, qd_ref, qdd_ref, kp, kd, kt, current, scratch):
    """I = (Kp (θd − θ) + Kd (θ̇d − θ̇)) / Kt into current; outputs are passed positionally (numba's rule)."""
    np.subtract(q_ref, q, current)
    np.multiply(current, kp, current)
    np.subtract(qd_ref, qd, scratch)
    np.multiply(scratch, kd, scratch)
    np.add(current, scratch, current)
    np.divide(current, kt, current)
    return current


class CriticalPDCompiled(LawController):
    """τ = Kp e + Kd ė with Kd = 2 √(Kp H_ii), H_ii of the nominal arm at the path's start."""

    name, label, color = "critical_pd_compiled", "critical PD (compiled)", (23, 190, 207)
    parameters = CriticalPDGains

    def __init__(self, params, context):
        super().__init__(params, context)
        start = np.broadcast_to(context.reference.q[0], (context.n_arms, context.n_joints))
        inertia = context.dynamics("nominal").inertia_diagonal(start)  # [kg m^2], (arms, joints)
        kp = self.per_joint("kp")
        kd = 2.0 * np.sqrt(kp * inertia)
        current, scratch = np.zeros_like(kp), np.zeros_like(kp)
        self.form = CompiledForm(critical_pd_currents, (kp, kd, context.kt, current, scratch))
