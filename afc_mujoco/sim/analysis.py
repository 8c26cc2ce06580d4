"""Where AFC breaks: the discrete closed loop, linearised at frozen poses along the path.

Per step of length h the controller holds the motor torque u_k; the measured torque and
acceleration it uses are one step old. At a frozen pose, with the Coriolis terms and the
reference's motion left out, the loop is linear in x_k = (e_k, ė_k, u_{k−1}) [rad, rad/s, N m]:

    u_k     = −IN·Kp·e_k − IN·Kd·ė_k + Kc·(I − IN·H⁻¹)·u_{k−1}     (AFC, eqs. 3-5, IN = c·diag(H))
    ė_{k+1} = ė_k + h·H⁻¹·u_k
    e_{k+1} = e_k + h·ė_k + h²/2·H⁻¹·u_k                            (exact for a held torque)

It is stable at that pose while the spectral radius of the 6x6 map is below 1. With the outer
gains set to zero only the inner loop u_k = (I − c·diag(H)·H⁻¹)·u_{k−1} is left, stable while
c < 2/λmax(diag(H)·H⁻¹): the one-step-delay bound. The outer loop (Kd·h = 0.5 at the paper's
gains and 1 ms) lowers the limit further; `critical_c` finds it.
"""

from __future__ import annotations

import numpy as np

from afc_mujoco.arms.kinematics import TwoLinkKinematics
from afc_mujoco.arms.model import ArmVariant, build_batch
from afc_mujoco.arms.path import CirclePath, joint_reference
from afc_mujoco.controllers import AFCGains
from afc_mujoco.controllers.dynamics import DynamicsModel
from afc_mujoco.sim.scenario import INTEGRATORS


def coupling_eigenvalues(h: np.ndarray) -> np.ndarray:
    """Eigenvalues (..., 2) of diag(H)·H⁻¹ for inertia matrices h (..., 2, 2), ascending."""
    d = np.diagonal(h, axis1=-2, axis2=-1)[..., :, None] * np.linalg.inv(h)
    return np.sort(np.linalg.eigvals(d).real, axis=-1)


def path_inertia(path: CirclePath, *, payload_mass_kg: float | None = None, samples: int = 360) -> np.ndarray:
    """H (samples, 2, 2) [kg m^2] of the simulated arm at poses spread over one revolution of the path."""
    batch = build_batch([ArmVariant(payload_mass_kg=payload_mass_kg)], timestep_s=0.001,
                        integrator=INTEGRATORS["rk4"])
    kinematics = TwoLinkKinematics.from_model(batch.model, "arm0/")
    period = 2 * np.pi / path.angular_rate_rad_s
    ref = joint_reference(path, kinematics, np.linspace(0.0, period, samples, endpoint=False))
    dynamics = DynamicsModel(batch, slice(None))
    return np.stack([dynamics.mass_matrix(q[None])[0].copy() for q in ref.q])


def c_bound_along_path(path: CirclePath, *, payload_mass_kg: float | None = None,
                       samples: int = 720) -> np.ndarray:
    """The inner loop's one-step-delay bound 2/λmax(diag(H)·H⁻¹) at each sampled pose: (samples,)."""
    return 2.0 / coupling_eigenvalues(path_inertia(path, payload_mass_kg=payload_mass_kg, samples=samples))[:, -1]


def afc_loop_matrix(h: np.ndarray, gains: AFCGains, timestep_s: float) -> np.ndarray:
    """The 6x6 map x_k -> x_{k+1} of the linearised discrete AFC loop at inertia h (2, 2)."""
    inertia = gains.c * np.diag(np.diag(h))
    h_inv = np.linalg.inv(h)
    eye, zero = np.eye(2), np.zeros((2, 2))
    control = np.hstack([-gains.kp * inertia, -gains.kd * inertia, gains.kc * (eye - inertia @ h_inv)])
    step = timestep_s
    error = np.hstack([eye, step * eye, zero]) + (step * step / 2) * h_inv @ control
    rate = np.hstack([zero, eye, zero]) + step * h_inv @ control
    return np.vstack([error, rate, control])


def spectral_radius(h: np.ndarray, gains: AFCGains, timestep_s: float) -> float:
    """Largest |eigenvalue| of the loop map at inertia h: below 1 means stable at that pose."""
    return float(np.max(np.abs(np.linalg.eigvals(afc_loop_matrix(h, gains, timestep_s)))))


def critical_c(inertias: np.ndarray, gains: AFCGains, timestep_s: float, *, tolerance: float = 1e-4) -> float:
    """Smallest c [-] at which the loop is unstable at some pose of inertias (S, 2, 2), by bisection.

    Searches c in (0, 4]; returns 4.0 if the loop is stable at every pose up to there.
    """
    def unstable(c: float) -> bool:
        trial = AFCGains(kp=gains.kp, kd=gains.kd, c=c, kc=gains.kc)
        return any(spectral_radius(h, trial, timestep_s) > 1.0 for h in inertias)

    low, high = 0.0, 4.0
    if not unstable(high):
        return high
    while high - low > tolerance:
        middle = (low + high) / 2
        low, high = (low, middle) if unstable(middle) else (middle, high)
    return high
