"""The user's own parts (controllers and disturbances given as `file.py:Class` or `module:Class`) loaded in
this process, and loading the same ones in another: a sweep's worker, the recording process. Their
parameters are pickled by reference to the class, so the other process must load them before it unpickles."""

from __future__ import annotations

from afc_mujoco.controllers import CONTROLLERS
from afc_mujoco.disturbances import DISTURBANCES

LoadedParts = tuple[tuple[str, ...], tuple[str, ...]]  # controllers', disturbances' references


def loaded_parts() -> LoadedParts:
    """References of the user's controllers and disturbances loaded in this process, in load order."""
    return CONTROLLERS.loaded_references(), DISTURBANCES.loaded_references()


def load_parts(parts: LoadedParts) -> None:
    """Load these references here (`Registry.load`; PartError if one cannot be)."""
    controllers, disturbances = parts
    for reference in controllers:
        CONTROLLERS.load(reference)
    for reference in disturbances:
        DISTURBANCES.load(reference)
