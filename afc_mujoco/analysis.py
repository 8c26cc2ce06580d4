"""Why AFC breaks at large c: the one-step-delayed disturbance estimate as a discrete loop.

With the measured torque and acceleration one step old, the motor torque obeys, at a frozen pose,
    Tq_k = (I − IN·H⁻¹) Tq_{k−1} + (terms that do not depend on Tq),
since Td*_k = Tq_{k−1} − IN·θ̈_{k−1} and θ̈_{k−1} = H⁻¹ (Tq_{k−1} − Td − h). With IN = c·diag(H)
the loop is stable while the spectral radius of I − c·diag(H)·H⁻¹ is below 1, that is while
c < 2 / λmax(diag(H)·H⁻¹) (the eigenvalues are real and positive: H is symmetric positive
definite). The bound depends on the pose through H's coupling term and on the payload.
"""

from __future__ import annotations

import numpy as np

from afc_mujoco.inertia import MujocoInertiaDiagonal
from afc_mujoco.kinematics import TwoLinkKinematics
from afc_mujoco.model import ArmVariant, build_batch
from afc_mujoco.path import CirclePath, joint_reference
from afc_mujoco.scenario import INTEGRATORS


def coupling_eigenvalues(h: np.ndarray) -> np.ndarray:
    """Eigenvalues (..., 2) of diag(H)·H⁻¹ for inertia matrices h (..., 2, 2), ascending."""
    d = np.diagonal(h, axis1=-2, axis2=-1)[..., :, None] * np.linalg.inv(h)
    return np.sort(np.linalg.eigvals(d).real, axis=-1)


def c_bound_along_path(path: CirclePath, *, payload_mass_kg: float | None = None,
                       samples: int = 720) -> np.ndarray:
    """2 / λmax(diag(H)·H⁻¹) at `samples` points over one revolution of the path: (samples,)."""
    batch = build_batch([ArmVariant(payload_mass_kg=payload_mass_kg)], timestep_s=0.001,
                        integrator=INTEGRATORS["rk4"])
    kinematics = TwoLinkKinematics.from_model(batch.model, "arm0/")
    period = 2 * np.pi / path.angular_rate_rad_s
    ref = joint_reference(path, kinematics, np.linspace(0.0, period, samples, endpoint=False))
    inertia = MujocoInertiaDiagonal(batch)
    h = np.stack([inertia.matrix(q[None])[0] for q in ref.q])
    return 2.0 / coupling_eigenvalues(h)[:, -1]
