"""MuJoCo's warnings in the commands: kept off stderr and out of the working directory.

An arm that diverges makes MuJoCo warn: a NaN, infinite or huge velocity or acceleration while
stepping (by default printed, and appended to `MUJOCO_LOG.TXT` in the working directory), or a
near-singular inertia when the model of an absurd payload is compiled (a Python UserWarning).
The simulation's stability rule (`sim.metrics`) detects the same divergence and reports the arm
unstable, so the commands (`cli.app.main`, a sweep's worker processes) silence both. The Python
API leaves MuJoCo's own behaviour alone.
"""

from __future__ import annotations

import warnings

import mujoco

_COMPILING_MODULE = r"afc_mujoco\.arms\.model"  # where the arm's batch model is compiled


def _ignore(message: str) -> None:
    """A warning MuJoCo raised while stepping: the stability rule reports what it means."""


def silence_mujoco_warnings() -> None:
    """Route MuJoCo's warnings of this process to nowhere (idempotent)."""
    mujoco.set_mju_user_warning(_ignore)
    warnings.filterwarnings("ignore", category=UserWarning, module=_COMPILING_MODULE)
