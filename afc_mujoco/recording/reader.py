"""Reading a recording back (tests, figures) and opening it in rerun's viewer."""

from __future__ import annotations

import math
import os
import shutil
import sys
import warnings
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from afc_mujoco.errors import AfcMujocoError, one_line
from afc_mujoco.recording.entities import RECORDING_FILE, REFERENCE, TIMELINE
from afc_mujoco.results import OutputError

# --- reading ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Series:
    """A scalar entity read back: time (k,) [s] and values (k, m)."""

    time_s: np.ndarray
    values: np.ndarray


@dataclass(frozen=True)
class RecordingContents:
    """What `read_recording` gives: scalar series, static info per case, the arm, entity paths, the time range."""

    series: dict[str, Series]
    paths_m: dict[str, np.ndarray]  # static line strip entity -> its first strip (k, 2) [m] in the plane
    info: dict[str, dict[str, Any]]  # case path -> AnyValues of its `info`
    arm: dict[str, list[Any]]  # AnyValues of `/reference/arm`: name, joints, plane_u, plane_v, plane_names
    entity_paths: set[str]
    time_range_s: tuple[float, float]
    has_blueprint: bool


def read_recording(path: Path) -> RecordingContents:
    """Read a recording written by `write_recording` (rerun.chunk.RrdReader)."""
    from rerun.chunk import RrdReader

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            reader = RrdReader(path)
            store = reader.stream().collect()
        except Exception as error:  # the bindings raise RuntimeError, ValueError, OSError
            raise OutputError(f"cannot read recording '{path}': {one_line(error)}") from None
    if any("no footer" in str(w.message) for w in caught):  # every file written here ends with one
        raise OutputError(f"recording '{path}' is incomplete (no footer): its run was interrupted?")
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = defaultdict(list)
    info: dict[str, dict[str, Any]] = {}
    arm: dict[str, list[Any]] = {}
    strips: dict[str, np.ndarray] = {}
    paths: set[str] = set()
    start, end = math.inf, -math.inf
    for chunk in store.stream():
        entity = chunk.entity_path.replace("\\", "")
        paths.add(entity)
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if TIMELINE in names:
            ns = batch.column(TIMELINE).cast("int64").to_numpy()
            start, end = min(start, ns.min() * 1e-9), max(end, ns.max() * 1e-9)
            if "Scalars:scalars" in names:
                column = batch.column("Scalars:scalars")
                values = column.flatten().to_numpy().reshape(len(ns), -1)
                parts[entity].append((ns * 1e-9, values))
        if chunk.is_static and "LineStrips2D:strips" in names:
            strip = batch.column("LineStrips2D:strips")[0][0]  # first row, first strip
            strips[entity] = np.asarray(strip.values.flatten(), dtype=float).reshape(-1, 2)
        if entity.endswith("/info") and chunk.is_static:
            for name in names:
                if name.startswith(("rerun.", "TextDocument:")):
                    continue
                cell = batch.column(name).to_pylist()[0]
                info.setdefault(entity.rsplit("/", 1)[0], {})[name] = cell[0] if len(cell) == 1 else cell
        if entity == f"{REFERENCE}/arm" and chunk.is_static:
            arm.update({name: batch.column(name).to_pylist()[0] for name in names if not name.startswith("rerun.")})
    series = {}
    for entity, pieces in parts.items():
        t = np.concatenate([p[0] for p in pieces])
        v = np.concatenate([p[1] for p in pieces])
        order = np.argsort(t, kind="stable")
        series[entity] = Series(time_s=t[order], values=v[order])
    return RecordingContents(series=series, paths_m=strips, info=info, arm=arm, entity_paths=paths,
                             time_range_s=(start, end), has_blueprint=bool(reader.blueprints()))


# --- opening ---------------------------------------------------------------------------------------

class ViewerError(AfcMujocoError, RuntimeError):
    """The viewer cannot or must not be opened (no display, CI, no rerun command, not a recording)."""


def recording_file(path: Path) -> Path:
    """The .rrd a `view` argument names: the file itself, or RECORDING_FILE inside a folder."""
    file = path / RECORDING_FILE if path.is_dir() else path
    if not file.is_file():
        raise ViewerError(f"no recording at '{file}'")
    with open(file, "rb") as handle:
        if handle.read(3) != b"RRF":
            raise ViewerError(f"'{file}' is not a rerun recording (.rrd)")
    return file


def headless_reason(environ: dict[str, str] | None = None, platform: str | None = None) -> str | None:
    """Why no viewer may be opened here (CI, or Linux without a display), or None when one may."""
    env = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if env.get("CI", "").strip().lower() not in ("", "0", "false", "no"):
        return "CI is set"
    if platform.startswith("linux") and not (env.get("DISPLAY") or env.get("WAYLAND_DISPLAY")):
        return "no display (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    return None


def viewer_command(path: Path) -> list[str]:
    """The command that opens a recording in rerun's viewer; ViewerError where none may be opened."""
    file = recording_file(path)
    reason = headless_reason()
    if reason is not None:
        raise ViewerError(f"not opening a viewer: {reason}; on a machine with a display run `rerun {file}`")
    beside = shutil.which("rerun", path=str(Path(sys.executable).parent))
    executable = beside or shutil.which("rerun")
    if executable is None:
        raise ViewerError("the `rerun` command is not installed (it comes with the rerun-sdk package)")
    # --new: always a viewer of its own, never a stream into one someone else runs on rerun's default port
    return [executable, "--new", str(file)]

