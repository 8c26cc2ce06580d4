"""MuJoCo alone, stepped from compiled code: the ceilings the closed loop is measured against.

`bare_steps` is `mj_step` n times; `mujoco_share` makes every MuJoCo call the compiled closed loop makes
(`mj_step`, or for AFC the split step: `mj_step1`, `mj_forwardSkip` from the velocity stage,
`mj_checkAcc`, `mj_RungeKutta`; for arms without the closed form, `mj_kinematics` for the tip) with
nothing in between. Imported only where numba is (a bare-stepping process must not pay its start).
"""

from __future__ import annotations

import mujoco
import numba

from afc_mujoco.kernel.law import register_laws
from afc_mujoco.kernel.mujoco_c import mj_checkAcc, mj_forwardSkip, mj_kinematics, mj_RungeKutta, mj_step, mj_step1

register_laws()  # numba learns MuJoCo's C functions
STAGE_VEL = int(mujoco.mjtStage.mjSTAGE_VEL)


@numba.njit(cache=True)
def bare_steps(model: int, data: int, n_steps: int) -> None:
    """n_steps of mj_step on the MjModel/MjData at these addresses."""
    for _ in range(n_steps):
        mj_step(model, data)


@numba.njit(cache=True)
def mujoco_share(model: int, data: int, split: bool, tip: bool, n_steps: int) -> None:
    """n_steps of the closed loop's MuJoCo calls alone (split: the RK4 split step; tip: mj_kinematics after)."""
    for _ in range(n_steps):
        if split:  # RK4, as the benchmarks' scenarios
            mj_step1(model, data)
            mj_forwardSkip(model, data, STAGE_VEL, 0)
            mj_checkAcc(model, data)
            mj_RungeKutta(model, data, 4)
        else:
            mj_step(model, data)
        if tip:
            mj_kinematics(model, data)
