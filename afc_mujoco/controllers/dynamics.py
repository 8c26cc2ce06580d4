"""The controller's dynamics, computed by MuJoCo on an MjData the controller owns.

The controller evaluates H(q), the bias C(q, q̇)q̇ (+ gravity) and inverse dynamics at the
*measured* state, never at the simulated arm's (but see below for H). Its model is the simulated arm
itself ("plant", the paper's assumption) or a nominal arm that may differ from it ("nominal").
Passive forces (springs, damping) and friction are not part of the rigid-body model it sees.

H is the one quantity the plant's own step already holds: where the compiled loop splits each
control instant's `mj_step` around the controls (`kernel/loop.py`), MuJoCo has computed the
plant's `d.M` at the plant's state before the controllers run, and a law asked for H at exactly
those angles (bit for bit: ideal sensors, model "plant") reads it there instead of computing it
again on its own MjData. The numbers are the same bits either way (tests/test_kernel.py).
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from afc_mujoco.arms.model import BatchModel
from afc_mujoco.kernel.law import law
from afc_mujoco.kernel.mujoco_c import mj_comPos, mj_comVel, mj_crb, mj_kinematics, mj_rne
from afc_mujoco.kernel.steps import same_values, take


class DynamicsModel:
    """Rigid-body dynamics of the arms `arms` of a batch model, as MuJoCo computes them.

    Every method takes (n, joints) arrays of the n arms of `arms` and returns (n, joints) or
    (n, joints, joints) arrays; returned arrays are buffers refilled by the next call. `handle`
    holds what the laws below need (addresses and views of the controller's MjData), for
    controllers whose laws compute dynamics themselves.
    """

    def __init__(self, batch: BatchModel, arms: slice, plant: mujoco.MjData | None = None) -> None:
        """plant: the simulated arms' MjData when batch is the plant's model (H may then be read from it)."""
        self.batch = batch
        self.arms = arms
        self.plant = plant
        self.data = mujoco.MjData(batch.model)
        model = batch.model
        nj = batch.n_joints
        # In each CSR row of the lower triangle d.M the diagonal element comes last.
        diagonal_adr = model.M_rowadr + model.M_rownnz - 1  # (nv,)
        if not np.array_equal(model.M_colind[diagonal_adr], np.arange(model.nv)):
            raise RuntimeError("unexpected layout of MuJoCo's sparse inertia matrix")
        forces = np.zeros(model.nv)
        start, stop, _ = arms.indices(batch.n_arms)
        armature = model.dof_armature.copy()  # rotor inertia [kg m^2]: in d.M, not in mj_rne's forces
        shared = plant if plant is not None else self.data
        self.handle = Dynamics(
            model=model._address, data=self.data._address,
            q=batch.reshape(self.data.qpos)[arms], qd=batch.reshape(self.data.qvel)[arms],
            qdd=batch.reshape(self.data.qacc)[arms], acceleration=self.data.qacc, mass=self.data.M,
            diagonal_adr=diagonal_adr, diagonal=np.zeros((batch.n_arms, nj)),
            block_adr=_block_addresses(model, batch.n_arms, nj), blocks=np.zeros((batch.n_arms, nj, nj)),
            forces=forces, forces_address=forces.ctypes.data, armature=armature,
            has_armature=bool(armature.any()), start=start, stop=stop,
            plant_q=batch.reshape(shared.qpos)[arms], plant_mass=shared.M, plant_fresh=np.zeros(1, dtype=bool))

    def read_plant_inertia(self, fresh: bool) -> None:
        """Whether the loop keeps the plant's d.M computed at the plant's state at every control instant
        (only a DynamicsModel given the plant's MjData can: see the module docstring)."""
        if fresh and self.plant is None:
            raise ValueError("this DynamicsModel was not given the plant's MjData")
        self.handle.plant_fresh[0] = fresh

    def inertia_diagonal(self, q: np.ndarray) -> np.ndarray:
        """diag(H(q)) (n, joints) [kg m^2, or kg for slides] (see `inertia_diagonal`)."""
        return inertia_diagonal(self.handle, q)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """H(q) (n, joints, joints), symmetric, from `d.M` (tested equal to `mj_fullM`)."""
        return mass_matrix(self.handle, q)

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """τ = H(q) q̈ + C(q, q̇) q̇ + g(q) (n, joints) [N m] (see `inverse_dynamics`)."""
        return inverse_dynamics(self.handle, q, qd, qdd)

    def bias(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """C(q, q̇) q̇ + g(q) (n, joints) [N m]: `qfrc_bias` at the measured state."""
        return bias(self.handle, q, qd)


class Dynamics(NamedTuple):
    """What the dynamics laws work on: a controller's MjData (addresses, and views of its arms), buffers."""

    model: int  # MjModel address
    data: int  # MjData address
    q: np.ndarray  # (n, joints) views of the arms' qpos, qvel, qacc in the controller's MjData
    qd: np.ndarray
    qdd: np.ndarray
    acceleration: np.ndarray  # d.qacc (nv,)
    mass: np.ndarray  # d.M, MuJoCo's sparse lower triangle of H
    diagonal_adr: np.ndarray  # (nv,) where each diagonal element sits in d.M (last in its CSR row)
    diagonal: np.ndarray  # (N, joints) buffer
    block_adr: np.ndarray  # (N, joints, joints) addresses in d.M of each arm's block of H
    blocks: np.ndarray  # (N, joints, joints) buffer
    forces: np.ndarray  # (nv,) mj_rne's result
    forces_address: int
    armature: np.ndarray  # (nv,) [kg m^2]
    has_armature: bool
    start: int  # the arms start … stop − 1 of the batch
    stop: int
    plant_q: np.ndarray  # (n, joints) the plant's qpos of these arms (the controller's own, without a plant)
    plant_mass: np.ndarray  # the plant's d.M
    plant_fresh: np.ndarray  # (1,) bool: the loop keeps plant_mass at the plant's state at control instants


@law
def _positions(dyn: Dynamics, q: np.ndarray) -> None:
    dyn.q[:, :] = q
    mj_kinematics(dyn.model, dyn.data)
    mj_comPos(dyn.model, dyn.data)


@law
def _inertia(dyn: Dynamics, q: np.ndarray) -> np.ndarray:
    """MuJoCo's sparse H(q) (`d.M` after `mj_crb`): the plant's, where the loop keeps it fresh and q is the
    plant's state bit for bit; else computed on the controller's MjData."""
    if dyn.plant_fresh[0] and same_values(q, dyn.plant_q):
        return dyn.plant_mass
    _positions(dyn, q)
    mj_crb(dyn.model, dyn.data)
    return dyn.mass


@law
def inertia_diagonal(dyn: Dynamics, q: np.ndarray) -> np.ndarray:
    """diag(H(q)) (n, joints) read from MuJoCo's sparse inertia `d.M` after `mj_crb`.

    The same numbers `mj_fullM` copies into its dense matrix, without the copy (whose cost grows
    as the square of the batch).
    """
    take(_inertia(dyn, q), dyn.diagonal_adr, dyn.diagonal)
    return dyn.diagonal[dyn.start:dyn.stop]


@law
def mass_matrix(dyn: Dynamics, q: np.ndarray) -> np.ndarray:
    """H(q) (n, joints, joints) from `d.M`, both triangles."""
    take(_inertia(dyn, q), dyn.block_adr.reshape(-1), dyn.blocks)
    return dyn.blocks[dyn.start:dyn.stop]


@law
def inverse_dynamics(dyn: Dynamics, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """τ = H(q) q̈ + C(q, q̇) q̇ + g(q) (n, joints) [N m], by MuJoCo's recursive Newton-Euler (`mj_rne`)
    plus the joints' armature times q̈ (as `mj_inverse` adds it: H holds it, the link recursion does not)."""
    _positions(dyn, q)
    dyn.qd[:, :] = qd
    dyn.qdd[:, :] = qdd
    mj_comVel(dyn.model, dyn.data)
    mj_rne(dyn.model, dyn.data, 1, dyn.forces_address)
    if dyn.has_armature:
        forces = dyn.forces
        np.add(forces, dyn.armature * dyn.acceleration, forces)
    return dyn.forces.reshape(dyn.diagonal.shape)[dyn.start:dyn.stop]


@law
def bias(dyn: Dynamics, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """C(q, q̇) q̇ + g(q) (n, joints) [N m]: `mj_rne` without acceleration."""
    _positions(dyn, q)
    dyn.qd[:, :] = qd
    mj_comVel(dyn.model, dyn.data)
    mj_rne(dyn.model, dyn.data, 0, dyn.forces_address)
    return dyn.forces.reshape(dyn.diagonal.shape)[dyn.start:dyn.stop]


def _block_addresses(model: mujoco.MjModel, n_arms: int, nj: int) -> np.ndarray:
    """(N, joints, joints) addresses in the sparse d.M of each arm's block of H (both triangles)."""
    adr = np.full((n_arms, nj, nj), -1)
    for arm in range(n_arms):
        for i in range(nj):
            row = arm * nj + i
            start, count = model.M_rowadr[row], model.M_rownnz[row]
            for k in range(start, start + count):
                col = model.M_colind[k] - arm * nj
                if 0 <= col < nj:
                    adr[arm, i, col] = adr[arm, col, i] = k
    if (adr < 0).any():
        raise RuntimeError("an arm's joints are not one serial chain: its inertia block is not dense")
    return adr
