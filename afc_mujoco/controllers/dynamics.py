"""The controller's inertia matrix H(q), computed by MuJoCo from an arm model the controller owns.

The controller has its own MjData, so it evaluates H at the *measured* angles and never reads the
simulated arm's internal state. By default its model is the simulated arm itself (the paper's
assumption); it may be a nominal arm that differs from the simulated one.
"""

from __future__ import annotations

import mujoco
import numpy as np

from afc_mujoco.arms.model import BatchModel


class MujocoInertiaDiagonal:
    """diag(H(q)) [kg m^2] of each arm of a batch model, as `mj_fullM` gives it.

    Per call it reads the diagonal straight from MuJoCo's sparse inertia `d.M` (the same numbers
    `mj_fullM` copies into its dense (2N, 2N) matrix, without the copy, whose cost grows as N^2).
    """

    def __init__(self, batch: BatchModel) -> None:
        self.batch = batch
        self.data = mujoco.MjData(batch.model)
        self.full = np.zeros((batch.model.nv, batch.model.nv))  # (2N, 2N), for matrix()
        model = batch.model
        # In each CSR row of the lower triangle d.M the diagonal element comes last.
        self.diagonal_adr = model.M_rowadr + model.M_rownnz - 1  # (2N,)
        if not np.array_equal(model.M_colind[self.diagonal_adr], np.arange(model.nv)):
            raise RuntimeError("unexpected layout of MuJoCo's sparse inertia matrix")
        self.diagonal = np.zeros((batch.n_arms, 2))  # (N, 2), refilled by each call

    def __call__(self, q: np.ndarray, arms: np.ndarray) -> np.ndarray:
        """diag(H) (n, 2) of the given arms at joint angles q (n, 2) [rad]."""
        model, data = self.batch.model, self.data
        self.batch.reshape(data.qpos)[arms] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_crb(model, data)
        data.M.take(self.diagonal_adr, out=self.diagonal.reshape(-1))
        return self.diagonal[arms]

    def matrix(self, q: np.ndarray) -> np.ndarray:
        """Full 2x2 H (N, 2, 2) of every arm at q (N, 2) [rad]: for diagnostics and tests."""
        self.__call__(q, np.arange(self.batch.n_arms))
        mujoco.mj_fullM(self.batch.model, self.data, self.full)
        n = self.batch.n_arms
        blocks = self.full.reshape(n, 2, n, 2)
        return blocks[np.arange(n), :, np.arange(n), :]
