"""Rerun recordings of a run (entity tree: `entities`; the plane of the 2D views and the arm in it:
`plane`; writing: `writer`, `stream`, the recording process: `process`; layout; reading) and the
paper's figures drawn from them (`figures`).

The names below are imported when first used, so that `process` loads without numpy, MuJoCo or rerun.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from afc_mujoco.recording.entities import (
        RECORDING_FILE,
        REFERENCE,
        REFERENCE_PATHS,
        SCALAR_ENTITIES,
        documented_paths,
    )
    from afc_mujoco.recording.reader import RecordingContents, ViewerError, read_recording, viewer_command
    from afc_mujoco.recording.stream import StreamedRecording
    from afc_mujoco.recording.writer import write_recording

_EXPORTS = {
    "RECORDING_FILE": "entities", "REFERENCE": "entities", "REFERENCE_PATHS": "entities",
    "SCALAR_ENTITIES": "entities", "documented_paths": "entities",
    "RecordingContents": "reader", "ViewerError": "reader", "read_recording": "reader", "viewer_command": "reader",
    "StreamedRecording": "stream", "write_recording": "writer",
}
__all__ = ["RECORDING_FILE", "REFERENCE", "REFERENCE_PATHS", "SCALAR_ENTITIES", "RecordingContents", "StreamedRecording",
           "ViewerError", "documented_paths", "read_recording", "viewer_command", "write_recording"]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(import_module(f"afc_mujoco.recording.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'afc_mujoco.recording' has no attribute '{name}'")
