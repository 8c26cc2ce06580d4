"""Where AFC breaks: the discrete closed loop, linearised at frozen poses along the path.

Per step of length h the controller holds the motor torque u_k; the measured torque and
acceleration it uses are one step old. At a frozen pose, with the Coriolis terms and the
reference's motion left out, the loop is linear in x_k = (e_k, ė_k, u_{k−1}) [rad, rad/s, N m]:

    u_k     = −IN·Kp·e_k − IN·Kd·ė_k + Kc·(I − IN·H⁻¹)·u_{k−1}     (AFC, eqs. 3-5, IN = c·diag(H))
    ė_{k+1} = ė_k + h·H⁻¹·u_k
    e_{k+1} = e_k + h·ė_k + h²/2·H⁻¹·u_k                            (exact for a held torque)

It is stable at that pose while the spectral radius of the 3N x 3N map (N joints) is below 1. With the outer
gains set to zero only the inner loop u_k = (I − c·diag(H)·H⁻¹)·u_{k−1} is left, stable while
c < 2/λmax(diag(H)·H⁻¹): the one-step-delay bound. The outer loop (Kd·h = 0.5 at the paper's
gains and 1 ms) lowers the limit further; `critical_c` finds it.

With sensors (`LoopSensors`: a measurement delay of d control periods, first-order low-pass
sections on the acceleration and on the torque channel, velocity from differenced angles) the
loop is still linear; `afc_loop_map` builds its map by applying one period of the linear loop,
written here independently of the simulation's sensor chain, to each unit state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from afc_mujoco.arms.arm import Arm, default_arm
from afc_mujoco.arms.model import ArmVariant, build_batch
from afc_mujoco.arms.path import CirclePath
from afc_mujoco.arms.reference import joint_reference
from afc_mujoco.controllers import AFCGains
from afc_mujoco.controllers.dynamics import DynamicsModel
from afc_mujoco.sensors.settings import SensorSettings
from afc_mujoco.sim.scenario import INTEGRATORS


def coupling_eigenvalues(h: np.ndarray) -> np.ndarray:
    """Eigenvalues (..., joints) of diag(H)·H⁻¹ for inertia matrices h (..., joints, joints), ascending."""
    d = np.diagonal(h, axis1=-2, axis2=-1)[..., :, None] * np.linalg.inv(h)
    return np.sort(np.linalg.eigvals(d).real, axis=-1)


def path_inertia(path: CirclePath | None = None, *, arm: Arm | None = None, payload_mass_kg: float | None = None,
                 samples: int = 360) -> np.ndarray:
    """H (samples, joints, joints) [kg m^2] of the simulated arm (default: the paper's) at poses spread over
    one revolution of the path (default: the arm's)."""
    arm = arm or default_arm()
    path = path or arm.description.path
    batch = build_batch([ArmVariant(payload_mass_kg=payload_mass_kg)], timestep_s=0.001,
                        integrator=INTEGRATORS["rk4"], arm=arm)
    period = 2 * np.pi / path.angular_rate_rad_s
    ref = joint_reference(path, arm, np.linspace(0.0, period, samples, endpoint=False))
    dynamics = DynamicsModel(batch, slice(None))
    return np.stack([dynamics.mass_matrix(q[None])[0].copy() for q in ref.q])


def c_bound_along_path(path: CirclePath | None = None, *, arm: Arm | None = None,
                       payload_mass_kg: float | None = None, samples: int = 720) -> np.ndarray:
    """The inner loop's one-step-delay bound 2/λmax(diag(H)·H⁻¹) at each sampled pose: (samples,)."""
    inertias = path_inertia(path, arm=arm, payload_mass_kg=payload_mass_kg, samples=samples)
    return 2.0 / coupling_eigenvalues(inertias)[:, -1]


def afc_loop_matrix(h: np.ndarray, gains: AFCGains, timestep_s: float) -> np.ndarray:
    """The 3N x 3N map x_k -> x_{k+1} of the linearised discrete AFC loop at inertia h (N, N)."""
    inertia = gains.c * np.diag(np.diag(h))
    h_inv = np.linalg.inv(h)
    n = len(h)
    eye, zero = np.eye(n), np.zeros((n, n))
    control = np.hstack([-gains.kp * inertia, -gains.kd * inertia, gains.kc * (eye - inertia @ h_inv)])
    step = timestep_s
    error = np.hstack([eye, step * eye, zero]) + (step * step / 2) * h_inv @ control
    rate = np.hstack([zero, eye, zero]) + step * h_inv @ control
    return np.vstack([error, rate, control])


@dataclass(frozen=True)
class LoopSensors:
    """The linear parts of the measurement chain, as `SensorSettings` sets them (noise, bias and
    quantisation are not linear and left out): delay [control periods], low-pass sections and
    cutoffs [Hz] of the acceleration and torque channels, and velocity from differenced angles."""

    delay_periods: int = 0
    acceleration_sections: int = 0
    acceleration_cutoff_hz: float = 100.0
    torque_sections: int = 0
    torque_cutoff_hz: float = 200.0
    differenced_velocity: bool = False
    matched_filter: bool = False  # the torque also passes the acceleration's sections

    @classmethod
    def of(cls, settings: SensorSettings) -> LoopSensors:
        """The linear parts of a measurement chain's settings."""
        lowpass = settings.acceleration == "lowpass"
        if "observer" in (settings.velocity, settings.acceleration):
            raise ValueError("the linearised loop does not model the α-β-γ observer")
        return cls(delay_periods=settings.delay_periods,
                   acceleration_sections=settings.acceleration_order if lowpass else 0,
                   acceleration_cutoff_hz=settings.acceleration_cutoff_hz, torque_sections=settings.torque_order,
                   torque_cutoff_hz=settings.torque_cutoff_hz, differenced_velocity=settings.velocity == "difference",
                   matched_filter=settings.matched_filter and lowpass)


def afc_loop_map(h: np.ndarray, gains: AFCGains, period_s: float, sensors: LoopSensors) -> np.ndarray:
    """The map of the linearised AFC loop with sensors, at inertia h (N, N), over one control period.

    State (deviations from the frozen pose, each an N-vector): x, ẋ, u_{k−1}, x_{k−1}, the measured
    velocity of the last instant, the acceleration and torque filters' sections, and the d
    delayed measurements (angle, velocity, acceleration, torque).
    """
    na, nt, d = sensors.acceleration_sections, sensors.torque_sections, sensors.delay_periods
    nm = na if sensors.matched_filter else 0
    blocks = 5 + na + nt + nm + 4 * d
    inertia = gains.c * np.diag(np.diag(h))
    h_inv = np.linalg.inv(h)
    alpha_a = -math.expm1(-2 * math.pi * sensors.acceleration_cutoff_hz * period_s)
    alpha_t = -math.expm1(-2 * math.pi * sensors.torque_cutoff_hz * period_s)
    t = period_s
    n = len(h)

    def step(z: np.ndarray) -> np.ndarray:
        part = z.reshape(blocks, n)
        x, v, u_prev, x_prev, vm_prev = part[:5]
        fa, ft = part[5:5 + na], part[5 + na:5 + na + nt]
        fm, delayed = part[5 + na + nt:5 + na + nt + nm], part[5 + na + nt + nm:].reshape(d, 4, n)
        vm = (x - x_prev) / t if sensors.differenced_velocity else v
        a = (vm - vm_prev) / t if sensors.differenced_velocity else h_inv @ u_prev
        fa_next, ft_next, fm_next = fa.copy(), ft.copy(), fm.copy()
        for i in range(na):
            fa_next[i] = fa_next[i] + alpha_a * (a - fa_next[i])
            a = fa_next[i]
        torque = u_prev
        for i in range(nt):
            ft_next[i] = ft_next[i] + alpha_t * (torque - ft_next[i])
            torque = ft_next[i]
        for i in range(nm):
            fm_next[i] = fm_next[i] + alpha_a * (torque - fm_next[i])
            torque = fm_next[i]
        now = np.stack([x, vm, a, torque])
        used = delayed[d - 1] if d else now
        u = -gains.kp * inertia @ used[0] - gains.kd * inertia @ used[1] + gains.kc * (used[3] - inertia @ used[2])
        shifted = np.concatenate([now[None], delayed[:-1]]) if d else delayed
        nxt = [x + t * v + t * t / 2 * h_inv @ u, v + t * h_inv @ u, u, x, vm]
        return np.concatenate([np.concatenate(nxt), fa_next.ravel(), ft_next.ravel(), fm_next.ravel(), shifted.ravel()])

    size = n * blocks
    return np.column_stack([step(unit) for unit in np.eye(size)])


def spectral_radius(h: np.ndarray, gains: AFCGains, timestep_s: float, sensors: LoopSensors | None = None) -> float:
    """Largest |eigenvalue| of the loop map at inertia h: below 1 means stable at that pose."""
    loop = afc_loop_matrix(h, gains, timestep_s) if sensors is None else afc_loop_map(h, gains, timestep_s, sensors)
    return float(np.max(np.abs(np.linalg.eigvals(loop))))


CRITICAL_C_SEARCHED = 4.0  # the largest c critical_c tries [-]


def critical_c(inertias: np.ndarray, gains: AFCGains, timestep_s: float, *, tolerance: float = 1e-4,
               sensors: LoopSensors | None = None) -> float:
    """Smallest c [-] at which the loop is unstable at some pose of inertias (S, N, N), by bisection.

    Searches c in (0, CRITICAL_C_SEARCHED]; returns CRITICAL_C_SEARCHED if the loop is stable at every pose up
    to there, and at most tolerance if it is unstable down to there (no c > 0 is). timestep_s is the control
    period; sensors, if given, the linear parts of the measurement chain.
    """
    def unstable(c: float) -> bool:
        trial = AFCGains(kp=gains.kp, kd=gains.kd, c=c, kc=gains.kc)
        return any(spectral_radius(h, trial, timestep_s, sensors) > 1.0 for h in inertias)

    low, high = 0.0, CRITICAL_C_SEARCHED
    if not unstable(high):
        return high
    while high - low > tolerance:
        middle = (low + high) / 2
        low, high = (low, middle) if unstable(middle) else (middle, high)
    return high
