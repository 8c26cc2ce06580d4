"""Hostile input: every bad value, file, folder or address is one line on stderr and exit code 2 (Ctrl-C:
130), never a traceback, and nothing half-written. Generated values (hypothesis) at bench's and run's
options and at the TOML parser; then the cases found by hand: huge integers, a full disk, Ctrl-C while
the command line loads, MuJoCo's warnings on a diverging arm, bad Dask addresses."""

from __future__ import annotations

import contextlib
import errno
import io
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco
import pytest
from helpers import small_tmpfs
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

from afc_mujoco import limits
from afc_mujoco.cli.app import main
from afc_mujoco.controllers import CONTROLLERS
from afc_mujoco.disturbances import DISTURBANCES
from afc_mujoco.errors import AfcMujocoError
from afc_mujoco.sweep.parameters import ALIASES, parameters
from afc_mujoco.sweep.spec import SweepSpec, load_spec_file

ERROR = "afc-mujoco: error: "
FEW = settings(max_examples=40, deadline=None, database=None,
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


def _cli(args: list[str], cwd: Path) -> tuple[int, str, str]:
    """Run the entry point in-process in cwd: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    old_argv, old_cwd = sys.argv, os.getcwd()
    sys.argv = ["afc-mujoco", *args]
    os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), pytest.raises(SystemExit) as stop:
            main()
    finally:
        sys.argv = old_argv
        os.chdir(old_cwd)
    code = stop.value.code
    return (code if isinstance(code, int) else 1), out.getvalue(), err.getvalue()


def _assert_contract(code: int, out: str, err: str, folder: Path, cwd: Path) -> None:
    """Exit 0 with results and a quiet stderr, or exit 2 with one error line and no results; never more."""
    assert "Traceback" not in out + err
    leftovers = [p.name for p in folder.glob(".*.partial")] if folder.is_dir() else []
    assert leftovers == []
    assert not (cwd / "MUJOCO_LOG.TXT").exists()
    event(f"exit code {code}")
    if code == 0:
        assert err == "" and (folder / "results.json").is_file()
    else:
        assert code == 2, (code, err)
        assert err.startswith(ERROR) and err.count("\n") == 1, err
        assert not (folder / "results.json").exists()


# --- generated values at the command line ---------------------------------------------------------

_hostile_numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(10**400), max_value=10**400).map(str),
    st.sampled_from(["1e400", "-1e400", "5e-324", "1e-320", "0", "-0", "nan", "-inf", "0x10", "1_000", "", " ",
                     "1;2", "abc", "9" * 5000, "true", "2:1:3", "0.1:0.2:1e9", "1e308"]),
)
def _mostly(valid: st.SearchStrategy[str], hostile: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    """Valid seven times in eight, so that a good share of runs gets past every check and runs."""
    return st.integers(0, 7).flatmap(lambda i: hostile if i == 7 else valid)


_durations = _mostly(st.floats(min_value=0.005, max_value=0.03).map(repr), _hostile_numbers)
_timesteps = _mostly(st.sampled_from(["0.001", "0.002", "0.005"]), _hostile_numbers)


def _value_of(name: str) -> st.SearchStrategy[str]:
    parameter = parameters()[name]
    if parameter.kind in ("float", "int"):
        default = 0.1 if parameter.default is None else parameter.default  # None: the arm's (payload: 0.1 kg)
        near = st.floats(0.5, 1.5).map(lambda f: repr(type(default)(default * f)))
        return _mostly(near, _hostile_numbers)
    if parameter.kind == "vector":
        return _mostly(st.just(";".join(repr(v) for v in parameter.default)),
                       st.lists(_hostile_numbers, max_size=3).map(";".join))
    if parameter.kind == "bool":
        return _mostly(st.sampled_from(["true", "false"]), st.sampled_from(["no", "2", "", "TRUE"]))
    return _mostly(st.sampled_from(parameter.choices or (str(parameter.default),)), st.text(max_size=6))


_SHARED = sorted(n for n, p in parameters().items() if p.scope == "all" and n not in (
    "timestep_s", "duration_s", "controller", "disturbance"))  # settings every scenario has: sensors.*, actuator.*, …
_param = st.sampled_from(_SHARED).flatmap(lambda name: _value_of(name).map(lambda value: f"{name}={value}"))
_params = st.lists(
    _mostly(_param, st.one_of(
        st.sampled_from(sorted(set(parameters()) - set(_SHARED))).flatmap(  # a part's, often one the run lacks
            lambda name: _value_of(name).map(lambda value: f"{name}={value}")),
        st.text(max_size=12),  # no '=', unknown names, anything
    )),
    max_size=2,
)
_controllers = _mostly(st.sampled_from(CONTROLLERS.names()),
                       st.sampled_from(["lqr", "", " ", "math:pi", "json:JSONDecoder", "nowhere.py:Controller",
                                        "afc_mujoco.controllers.afc:AFC"]))
_disturbances = _mostly(st.sampled_from(["none", *DISTURBANCES.names(), "torque+spring"]),
                        st.sampled_from(["", "wind", "torque+torque", "none+torque", "+"]))


def _bounded(duration: str, timestep: str) -> bool:
    """False for a valid run long enough to be slow here (and small enough to be accepted somewhere)."""
    try:
        d, h = float(duration), float(timestep)
    except ValueError:
        return True
    if not (math.isfinite(d) and math.isfinite(h) and d > 0 and h > 0):
        return True
    ratio = d / h
    return not (50 < ratio < 1e12)


@FEW
@given(controllers=st.lists(_controllers, min_size=1, max_size=2), disturbances=st.lists(_disturbances, min_size=1,
       max_size=2), params=_params, duration=_durations, timestep=_timesteps,
       integrator=_mostly(st.sampled_from(["rk4", "euler", "implicitfast"]), st.sampled_from(["leapfrog", ""])))
def test_bench_options_meet_the_contract(controllers, disturbances, params, duration, timestep, integrator):
    """bench: exit 0 with results, or one error line and exit 2, whatever the options."""
    assume(_bounded(duration, timestep))
    with tempfile.TemporaryDirectory() as work:
        cwd = Path(work)
        args = ["bench", "--no-record", "--controllers", ",".join(controllers), "--disturbances",
                ",".join(disturbances), "--duration", duration, "--timestep", timestep, "--integrator", integrator,
                "--out", str(cwd / "out")]
        for p in params:
            args += ["-p", p]
        _assert_contract(*_cli(args, cwd), cwd / "out", cwd)


@FEW
@given(controller=_controllers, disturbances=st.lists(_disturbances, max_size=2), params=_params,
       duration=_durations, timestep=_timesteps)
def test_run_options_meet_the_contract(controller, disturbances, params, duration, timestep):
    """run: exit 0 with results, or one error line and exit 2, whatever the options."""
    assume(_bounded(duration, timestep))
    with tempfile.TemporaryDirectory() as work:
        cwd = Path(work)
        args = ["run", "--no-record", "--controller", controller, "--duration", duration, "--timestep", timestep,
                "--out", str(cwd / "out")]
        for d in disturbances:
            args += ["--disturbance", d]
        for p in params:
            args += ["-p", p]
        _assert_contract(*_cli(args, cwd), cwd / "out", cwd)


# --- generated TOML -------------------------------------------------------------------------------

def _toml(value: object) -> str:
    """value written as TOML (strings JSON-escaped, which TOML reads the same)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf") if math.isinf(value) else repr(value)
    if isinstance(value, int | Raw):
        return str(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    assert isinstance(value, dict)
    return "{" + ", ".join(f"{json.dumps(k)} = {_toml(v)}" for k, v in value.items()) + "}"


class Raw(str):
    """TOML text written as it is: a date, a 5000-digit integer."""


_scalars = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(min_value=-(10**400), max_value=10**400),
    st.booleans(), st.text(max_size=8),
    st.sampled_from(["0.1:1:3", "0.2:1.6:1e9", "1:2:3:log", "0:1:2:log", "none", "torque+spring", "afc", "pd",
                     "rk4", "1;2", "plant", "0.1,0.5"]),
    st.sampled_from([Raw("1979-05-27"), Raw("9" * 5000), Raw("07:32:00")]),
)
_ranges = st.fixed_dictionaries(
    {"start": st.one_of(st.floats(-2, 2), _scalars), "stop": st.one_of(st.floats(-2, 2), _scalars),
     "count": st.one_of(st.integers(-2, 4), st.sampled_from([10**6, 2**63, 10**400, 2.5]))},
    optional={"spacing": st.sampled_from(["linear", "log", "cubic", 3])})
_values = st.recursive(st.one_of(_scalars, _ranges), lambda inner: st.lists(inner, max_size=3), max_leaves=6)
_keys = st.one_of(st.sampled_from(sorted([*parameters(), *ALIASES])), st.text(min_size=1, max_size=8),
                  st.sampled_from(["afc", "figures", "grid", "pd.kd.x"]))
_tables = st.dictionaries(_keys, _values, max_size=4)
_figures = st.dictionaries(st.sampled_from(["heatmap", "line", "bar"]), _values, max_size=2)


@st.composite
def _documents(draw: st.DrawFn) -> str:
    lines = []
    form = draw(st.sampled_from(["table", "tables", "inline", "nothing"]))
    grids = draw(st.lists(_tables, min_size=1, max_size=2))
    if form == "table":
        lines += ["[grid]", *(f"{json.dumps(k)} = {_toml(v)}" for k, v in grids[0].items())]
    elif form == "tables":
        for grid in grids:
            lines += ["[[grid]]", *(f"{json.dumps(k)} = {_toml(v)}" for k, v in grid.items())]
    elif form == "inline":
        lines.append(f"grid = {_toml(draw(_values))}")
    if draw(st.booleans()):
        figures = draw(st.one_of(_figures, _values))
        if isinstance(figures, dict) and draw(st.booleans()):
            lines += ["[figures]", *(f"{json.dumps(k)} = {_toml(v)}" for k, v in figures.items())]
        else:
            lines.insert(0, f"figures = {_toml(figures)}")
    if draw(st.booleans()):
        lines.insert(0, f"{json.dumps(draw(st.text(max_size=5)))} = {_toml(draw(_scalars))}")
    return "\n".join(lines) + "\n"


@settings(max_examples=150, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(text=st.one_of(_documents(), st.text(max_size=60)))
def test_the_toml_parser_gives_a_spec_or_one_line_error(text):
    with tempfile.TemporaryDirectory() as work:
        path = Path(work) / "sweep.toml"
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
        try:
            spec = load_spec_file(path)
            assert isinstance(spec, SweepSpec)
            assert all(isinstance(point, dict) for point in spec.points())
        except AfcMujocoError as error:
            assert "\n" not in str(error) and str(error)


# --- by hand --------------------------------------------------------------------------------------

@pytest.mark.parametrize(("text", "message"), [
    (f'[grid]\n"afc.c" = {10**400}\n', "parameter 'afc.c': an integer of 401 digits is not a finite number"),
    (f'[grid]\n"torque.torque_nm" = [{10**400}, 1]\ndisturbance = "torque"\n', "an integer of 401 digits"),
    (f'[grid]\n"afc.c" = {{ start = 0.1, stop = {10**400}, count = 3 }}\n', "an integer of 401 digits"),
    ('[grid]\n"afc.c" = ' + "9" * 5000 + "\n", "not valid TOML"),
    ('[grid]\n"afc.c" = ' + "[" * 3000 + "]" * 3000 + "\n", "not valid TOML"),
    ('[grid]\n"afc.c" = 0.5\n[figures]\nheatmap = 3\n', "heatmap must be a pair of parameter names or a list"),
    ('[grid]\n"afc.c" = 0.5\n[figures]\nheatmap = true\n', "heatmap must be a pair of parameter names or a list"),
    ('[grid]\n"afc.c" = 0.5\n[figures]\nheatmap = "afc.c"\n', "heatmap must be a pair of parameter names or a list"),
    ('[grid]\n"afc.c" = 0.5\n[figures]\nline = 3\n', "line must be a parameter name or a list of names"),
    ('figures = 3\n[grid]\n"afc.c" = 0.5\n', "[figures] must be a table"),
    ('"\\n" = 0.0\n[grid]\n', "unknown table or key '\\n' (known: grid, figures)"),  # found by hypothesis
])
def test_toml_found_by_hand(run_cli, tmp_path, text, message):
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    code, _, err = run_cli("sweep", str(path), "--out", str(tmp_path / "out"))
    assert code == 2 and err.startswith(ERROR) and err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("source", ["/dev/zero", "folder"])
def test_a_sweep_file_that_is_no_file_is_refused_without_reading_it(run_cli, tmp_path, source):
    path = tmp_path if source == "folder" else Path(source)
    code, _, err = run_cli("sweep", str(path), "--out", str(tmp_path / "out"))
    assert code == 2 and err == f"{ERROR}sweep file '{path}': cannot read it: not a file\n"


BROKEN_CONTROLLERS = """
from dataclasses import dataclass

import numpy as np

from afc_mujoco.controllers.base import Controller
from afc_mujoco.parameters import Parameters, param


class NoParameters(Controller):
    name, label, color = "no_parameters", "No parameters", (0, 0, 0)

    def currents(self, m, ref):
        return np.zeros((1, 2))


@dataclass(frozen=True, kw_only=True)
class WrongShapeGains(Parameters):
    part = "wrong_shape"
    kp: float = param(1.0, unit="N m/rad", help="a gain")


class WrongShape(Controller):
    name, label, color, parameters = "wrong_shape", "Wrong shape", (0, 0, 0), WrongShapeGains

    def currents(self, m, ref):
        return np.zeros(7)


@dataclass(frozen=True, kw_only=True)
class RaisesGains(Parameters):
    part = "raises"
    kp: float = param(1.0, unit="N m/rad", help="a gain")


class Raises(Controller):
    name, label, color, parameters = "raises", "Raises", (0, 0, 0), RaisesGains

    def currents(self, m, ref):
        return _gain() @ np.ones(3)


def _gain():
    return np.ones(2)
"""


@pytest.mark.parametrize(("cls", "message"), [
    ("NoParameters", "controller NoParameters ({file}:NoParameters) does not set 'parameters'"),
    ("WrongShape", "the controller 'wrong_shape' gave currents of shape (7,) where (1, 2) (arms, joints) [A] were "
                   "expected"),
    ("Raises", "the controller 'raises' failed at {file}:{line}: ValueError: matmul: "),
])
@pytest.mark.parametrize("command", ["run", "sweep"])
def test_a_broken_user_controller_is_one_line_naming_it(run_cli, tmp_path, cls, message, command):
    """A user's controller that lacks an attribute, returns the wrong shape or raises: one line that says which
    and where (the line of its own code for an exception raised there), in `run` and in a sweep's workers."""
    file = tmp_path / "broken.py"
    file.write_text(BROKEN_CONTROLLERS)
    if command == "run":
        args = ["run", "--controller", f"{file}:{cls}", "--duration", "0.05", "--no-record"]
    else:
        args = ["sweep", "-p", f"controller={file}:{cls}", "-p", "duration_s=0.05,0.06", "--workers", "2",
                "--no-figures"]
    code, _, err = run_cli(*args, "--out", str(tmp_path / "out"))
    errors = [text for text in err.splitlines() if text.startswith(ERROR)]  # a sweep says first what it runs
    assert code == 2 and len(errors) == 1 and err.endswith(errors[0] + "\n") and "Traceback" not in err, err
    line = BROKEN_CONTROLLERS.splitlines().index("        return _gain() @ np.ones(3)") + 1
    assert message.format(file=file, line=line) in err, err


def test_a_failing_part_is_named_among_the_parts_its_file_defines(tmp_path):
    """Two controllers of one file registered: the one whose method raised is the one named."""
    from afc_mujoco.user_parts import part_failure

    file = tmp_path / "broken.py"
    file.write_text(BROKEN_CONTROLLERS)
    raises = CONTROLLERS.load(f"{file}:Raises")
    CONTROLLERS.load(f"{file}:WrongShape")  # registered last
    with pytest.raises(ValueError) as error:
        object.__new__(raises).currents(None, None)
    assert part_failure(error.value).startswith(f"the controller 'raises' failed at {file}:")

@pytest.mark.parametrize("address", ["foo", "tcp://[::1", "tcp://127.0.0.1:notaport", "nonsense://x:1"])
def test_bad_dask_addresses_are_one_line(run_cli, tmp_path, address):
    pytest.importorskip("distributed")
    code, _, err = run_cli("sweep", "-p", "afc.c=0.5", "--scheduler", address, "--out", str(tmp_path / "out"))
    assert code == 2 and err.startswith(f"{ERROR}cannot reach the Dask scheduler '{address}': ") and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("options", "message"), [
    (["--executor", "local", "--scheduler", "tcp://127.0.0.1:1"],
     "--scheduler is the address of a Dask scheduler: it goes with --executor dask, not local"),
    (["--resume", "--batch-size", "3"], "--batch-size cuts a new sweep into batches: a resumed sweep keeps its plan's"),
    (["--list-parameters"], "--list-parameters prints the parameters and runs no sweep: give it without a sweep file, -p"),
])
def test_sweep_options_that_contradict_each_other_are_one_line(run_cli, tmp_path, options, message):
    """(An explicit --executor local with --scheduler said the dask extra was missing; --batch-size on a resume
    and -p with --list-parameters were ignored without a word.)"""
    code, _, err = run_cli("sweep", "-p", "afc.c=0.5", *options, "--out", str(tmp_path / "out"))
    assert code == 2 and err.startswith(ERROR + message) and err.count("\n") == 1, err
    assert not (tmp_path / "out").exists()


def test_a_full_disk_while_writing_results_is_one_line_and_leaves_nothing(run_cli, tmp_path, monkeypatch):
    import afc_mujoco.results as results

    class FullDisk(io.StringIO):
        def write(self, text: str) -> int:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    real_open = open
    monkeypatch.setattr(results, "open", lambda path, mode, **kw: FullDisk() if "w" in mode else real_open(path, mode),
                        raising=False)
    out = tmp_path / "out"
    code, _, err = run_cli("bench", "--duration", "0.02", "--no-record", "--out", str(out))
    assert code == 2 and err == f"{ERROR}cannot write '{out / 'results.json'}': No space left on device\n"
    assert list(out.iterdir()) == []


@pytest.fixture
def full_disk(tmp_path):
    """A 1 MB tmpfs (root only): smaller than any recording."""
    with small_tmpfs(tmp_path, "1m") as disk:
        yield disk


def test_a_recording_that_fills_the_disk_is_one_line_and_leaves_nothing(run_cli, full_disk, monkeypatch):
    monkeypatch.setattr(limits, "RECORDING_FILE_BYTES", 0)  # let the estimate pass: the disk itself is the test
    out = full_disk / "out"
    code, _, err = run_cli("bench", "--duration", "0.01", "--out", str(out))
    assert code == 2 and err == (f"{ERROR}cannot write recording '{out / 'recording.rrd'}': rerun wrote an "
                                 "incomplete file (no footer): is the disk full?\n")
    assert list(out.iterdir()) == []


def test_ctrl_c_while_the_command_line_loads_is_exit_130_and_one_line(tmp_path):
    script = Path(sys.executable).parent / "afc-mujoco"
    command = [str(script)] if script.exists() else [sys.executable, "-m", "afc_mujoco"]
    for delay in (0.1, 0.25, 0.4):  # loading the command line takes about 0.45 s here, the run another second
        out = tmp_path / f"out-{delay}"
        process = subprocess.Popen([*command, "run", "--duration", "30", "--no-record", "--out", str(out)],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=60)
        assert process.returncode == 130 and err == "afc-mujoco: aborted\n", (delay, err)
        assert not (out / "results.json").exists() and not list(out.glob(".*.partial"))


_SWALLOWED_INTERRUPT = """
import sys, time, weakref
import afc_mujoco.cli.app as app

class Lock:  # as importlib's module locks: a weakref callback runs when one is freed
    pass

def run():
    lock = Lock()
    ref = weakref.ref(lock, lambda r: (_ for _ in ()).throw(KeyboardInterrupt))  # Ctrl-C lands in it
    del lock
    for _ in range(200):
        time.sleep(0.01)
    print("the run went on")

app.main = run
sys.argv = ["afc-mujoco"]
from afc_mujoco.cli.entry import main
main()
"""


def test_ctrl_c_inside_a_callback_python_only_reports_still_aborts_the_run():
    """Seen once in the test above: Ctrl-C while an import's lock was freed was "Exception ignored in
    <function _get_module_lock.<locals>.cb>" on stderr, and the run finished with exit 0."""
    done = subprocess.run([sys.executable, "-c", _SWALLOWED_INTERRUPT], capture_output=True, text=True, timeout=60)
    assert (done.returncode, done.stdout, done.stderr) == (130, "", "afc-mujoco: aborted\n")


def test_mujoco_warnings_of_a_diverging_arm_stay_off_stderr_and_out_of_the_working_directory(tmp_path, capfd):
    args = ["run", "-p", "payload_mass_kg=1e200", "--duration", "0.05", "--no-record", "--out", str(tmp_path / "out")]
    code, out, err = _cli(args, tmp_path)  # the compiler warns of a singular inertia
    assert code == 0 and err == "" and "UNSTABLE" in out
    (case,) = json.loads((tmp_path / "out" / "results.json").read_text())["cases"]
    assert case["stable"] is False
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><joint/><geom size='.1'/></body></worldbody>"
                                           "</mujoco>")
    data = mujoco.MjData(model)
    data.qvel[0] = 1e300
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        mujoco.mj_step(model, data)  # "Nan, Inf or huge value in QVEL": silenced since main() ran
    finally:
        os.chdir(cwd)
    assert data.warning[mujoco.mjtWarning.mjWARN_BADQVEL].number == 1
    assert capfd.readouterr() == ("", "")
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()


@pytest.fixture(scope="module")
def small_sweep(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sweep")
    assert _cli(["sweep", "-p", "afc.c=0.5,0.8", "-p", "duration_s=0.05", "--workers", "1", "--no-figures",
                 "--out", str(out)], out)[0] == 0
    return out


@pytest.mark.parametrize(("plan", "message"), [
    ("[]", "it is not a afc-mujoco sweep plan v1 file"),
    ('{"format": "afc-mujoco sweep plan v1"}', "its scenarios are not a list of parameter tables"),
    ('{"format": "afc-mujoco sweep plan v1", "scenarios": [{}], "batches": [[0, 5]]}',
     "its batches do not cut its scenarios into parts"),
    ('{"format": "afc-mujoco sweep plan v1", "scenarios": [{}], "batches": [[0]], "figures": {"line": 3}}',
     "its figures are not heat maps"),
    ("{", "cannot read"),
])
def test_a_plan_json_of_the_wrong_shape_is_one_line(small_sweep, tmp_path, plan, message):
    out = tmp_path / "out"
    shutil.copytree(small_sweep, out)
    (out / "plan.json").write_text(plan)
    code, _, err = _cli(["sweep", "--resume", "--out", str(out)], tmp_path)
    assert code == 2 and err.startswith(ERROR) and err.count("\n") == 1 and message in err, err


@pytest.mark.parametrize("batch", ["[]", '{"fingerprint": 3}', "{", '{"results": [{"index": 0}]}'])
def test_a_batch_file_of_the_wrong_shape_is_run_again(small_sweep, tmp_path, batch):
    out = tmp_path / "out"
    shutil.copytree(small_sweep, out)
    (out / "results.json").unlink()
    (out / "batches" / "batch-00000.json").write_text(batch)
    code, out_text, err = _cli(["sweep", "--resume", "--out", str(out)], tmp_path)
    assert code == 0, err
    assert "ran 1 of 1 batches" in out_text
    assert (out / "results.json").read_bytes() == (small_sweep / "results.json").read_bytes()
