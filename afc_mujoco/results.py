"""Result files: JSON with no NaN or Infinity, written atomically (a temporary file renamed into place)."""

from __future__ import annotations

import json
import os
import secrets
import tempfile
from pathlib import Path
from typing import Any

import mujoco

from afc_mujoco import __version__
from afc_mujoco.errors import AfcMujocoError
from afc_mujoco.sim.simulation import ScenarioResult


class OutputError(AfcMujocoError, OSError):
    """An output folder or file cannot be written."""


def prepare_output_dir(path: Path) -> Path:
    """Create the output folder if needed and check that it can be written; raise OutputError if not."""
    if path.exists() and not path.is_dir():
        raise OutputError(f"output folder '{path}' is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path, prefix=".write-check-"):
            pass
    except OSError as error:
        raise OutputError(f"cannot write to output folder '{path}': {error.strerror or error}") from None
    return path


def create_temporary(path: Path, what: str = "file") -> Path:
    """A new empty file beside path, hidden and marked `.partial`, with the permissions umask allows.

    what names the file in the OutputError raised when the folder cannot be written.
    """
    for _ in range(100):
        temporary = path.parent / f".{path.name}.{secrets.token_hex(4)}.partial"
        try:
            os.close(os.open(temporary, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))
            return temporary
        except FileExistsError:
            continue
        except OSError as error:
            raise OutputError(f"cannot write {what} '{path}': {error.strerror or error}") from None
    raise OutputError(f"cannot write {what} '{path}': no free temporary name")


def write_atomic(path: Path, write: Any, *, binary: bool = False) -> None:
    """Call write(file) on a temporary file beside path, then rename it to path.

    A failure or interruption leaves no file under the final name; an OSError (a full disk) is
    raised as OutputError.
    """
    temporary = create_temporary(path)
    try:
        with open(temporary, "wb" if binary else "w", encoding=None if binary else "utf-8") as file:
            write(file)
        os.replace(temporary, path)
    except BaseException as error:
        temporary.unlink(missing_ok=True)
        if isinstance(error, OSError):  # a full disk, a folder in the way, ...
            raise OutputError(f"cannot write '{path}': {error.strerror or error}") from None
        raise


def arm_steps_per_s(arm_steps: int, wall_time_s: float, compile_s: float | None) -> float | None:
    """Arm-steps per second of wall time [s], what of it compiled the loop left out (None: no time left)."""
    simulating_s = wall_time_s - (compile_s or 0.0)
    return arm_steps / simulating_s if simulating_s > 0 else None


def write_json(path: Path, payload: dict[str, Any], *, item_per_line: bool = False) -> None:
    """Write payload as indented JSON; NaN or Infinity anywhere is an error, not output.

    item_per_line: each item of the payload's lists on one line (a sweep's thousands of scenarios: one
    line per scenario, and written by json's C encoder, which does not indent: about 3x faster).
    """
    text = json_text(payload, item_per_line=item_per_line)
    write_atomic(path, lambda file: file.write(text))


def json_text(payload: dict[str, Any], *, item_per_line: bool = False) -> str:
    """payload as `write_json` writes it."""
    if not item_per_line:
        return json.dumps(payload, indent=2, allow_nan=False) + "\n"
    fields = []
    for key, value in payload.items():
        if isinstance(value, list) and value:
            text = "[\n    " + ",\n    ".join(json.dumps(item, allow_nan=False) for item in value) + "\n  ]"
        else:
            text = json.dumps(value, indent=2, allow_nan=False).replace("\n", "\n  ")
        fields.append(f"  {json.dumps(key)}: {text}")
    return "{\n" + ",\n".join(fields) + "\n}\n"


def versions() -> dict[str, str]:
    """Versions that determine the numbers."""
    return {"afc_mujoco": __version__, "mujoco": mujoco.__version__}


def case_record(result: ScenarioResult, *, paper_mean_error_m: float | None = None) -> dict[str, Any]:
    """One scenario's JSON record: identity, all parameters, verdict, metrics, and the published value
    it is compared with (given by the caller: `paper.table.paper_mean_error_m`; None: none)."""
    scenario = result.scenario
    return {
        "controller": scenario.controller_name,
        "disturbance": scenario.disturbance_name,
        "parameters": scenario.parameters(),
        **outcome(result),
        "paper_mean_error_m": paper_mean_error_m,
    }


def outcome(result: ScenarioResult) -> dict[str, Any]:
    """What a run measured: verdict, divergence time [s], track-error metrics [m], peak current [A]."""
    metrics = result.metrics
    return {
        "stable": result.stable,
        "diverged_at_s": result.diverged_at_s,
        "mean_error_m": metrics.mean_error_m if metrics else None,
        "rms_error_m": metrics.rms_error_m if metrics else None,
        "max_error_m": metrics.max_error_m if metrics else None,
        "peak_current_a": result.peak_current_a,
    }


def record_rows(records: list[dict[str, Any]]) -> list[dict[str, str]]:
    """Printable rows of case records as results.json stores them: errors in mm, the published mean
    and ours over it, the verdict."""
    rows = []
    for rec in records:
        paper, mean = rec["paper_mean_error_m"], rec["mean_error_m"]
        stable = mean is not None
        rows.append({
            "controller": rec["controller"],
            "disturbance": rec["disturbance"],
            "mean (mm)": f"{mean * 1e3:.4f}" if stable else "-",
            "paper (mm)": f"{paper * 1e3:.4f}" if paper is not None else "-",
            "ours/paper": f"{mean / paper:.2f}" if stable and paper else "-",
            "rms (mm)": f"{rec['rms_error_m'] * 1e3:.4f}" if stable else "-",
            "max (mm)": f"{rec['max_error_m'] * 1e3:.4f}" if stable else "-",
            "peak current (A)": f"{rec['peak_current_a']:.2f}" if stable and rec.get("peak_current_a") is not None else "-",
            "verdict": "stable" if stable else f"UNSTABLE at {rec['diverged_at_s']:.3f} s",
        })
    if all(rec["paper_mean_error_m"] is None for rec in records):  # no case is the paper's: no columns for it
        for row in rows:
            del row["paper (mm)"], row["ours/paper"]
    return rows
