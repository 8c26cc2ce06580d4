"""Recordings read back with rerun's own reader: the documented tree, the run's time range, the
metrics of results.json, the physics of what only a simulation knows, the layout, safe writing,
and a viewer that never opens where it must not."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

import closed_form as cf
import numpy as np
import pytest
from helpers import small_tmpfs
from rerun.chunk import RrdReader
from typer.testing import CliRunner

from afc_mujoco.arms.model import ArmVariant, build_batch
from afc_mujoco.cli import entry
from afc_mujoco.cli.app import app, main
from afc_mujoco.controllers import AFCGains, PDGains
from afc_mujoco.controllers.dynamics import DynamicsModel
from afc_mujoco.paper.bench import bench_scenarios, run_scenarios
from afc_mujoco.recording import (
    RECORDING_FILE,
    REFERENCE_PATHS,
    SCALAR_ENTITIES,
    documented_paths,
    entities,
    layout,
    plane,
    process,
    read_recording,
    reader,
    stream,
    writer,
)
from afc_mujoco.results import OutputError
from afc_mujoco.sim.scenario import INTEGRATORS, Scenario, SimulationSettings
from afc_mujoco.sim.simulation import simulate

DURATION_S, STEP_S = 1.0, 0.001
N_STEPS = round(DURATION_S / STEP_S)
SETTINGS = SimulationSettings(duration_s=DURATION_S)
SCENARIOS = bench_scenarios(AFCGains(), PDGains(), SETTINGS)


@pytest.fixture(scope="module")
def bench_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`afc-mujoco bench` (1 s) as a user runs it; its --out folder."""
    out = tmp_path_factory.mktemp("bench")
    result = CliRunner().invoke(app, ["bench", "--duration", str(DURATION_S), "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture(scope="module")
def contents(bench_dir: Path) -> reader.RecordingContents:
    return read_recording(bench_dir / RECORDING_FILE)


@pytest.fixture(scope="module")
def cases(bench_dir: Path) -> dict[str, dict]:
    """results.json's cases by entity path."""
    records = json.loads((bench_dir / "results.json").read_text())["cases"]
    return {f"/{c['controller']}/{c['disturbance']}": c for c in records}


def _chunks(path: Path, *, blueprint: bool = False) -> list:
    reader = RrdReader(path)
    store = reader.blueprints()[0] if blueprint else None
    return list(reader.stream(store=store).collect().stream())


# --- the tree and the time range -------------------------------------------------------------------

def test_bench_writes_one_file_with_every_documented_entity(bench_dir: Path) -> None:
    assert sorted(p.name for p in bench_dir.iterdir()) == [RECORDING_FILE, "results.json", "timings.json"]
    paths = {chunk.entity_path for chunk in _chunks(bench_dir / RECORDING_FILE)}
    assert set(REFERENCE_PATHS) <= paths
    for scenario in SCENARIOS:
        assert set(documented_paths(scenario)) <= paths, scenario.disturbance_name
    afc_only = {name for name, (_, only) in SCALAR_ENTITIES.items() if only == "afc"}
    for disturbance in ("none", "torque", "spring", "harmonic"):
        for name in afc_only:
            assert f"/afc/{disturbance}/{name}" in paths
            assert f"/pd/{disturbance}/{name}" not in paths


def test_time_range_and_sampling_are_the_runs(bench_dir: Path) -> None:
    rows: dict[str, list[np.ndarray]] = defaultdict(list)
    for chunk in _chunks(bench_dir / RECORDING_FILE):
        if "sim_time" in chunk.timeline_names:
            rows[chunk.entity_path].append(chunk.to_record_batch().column("sim_time").cast("int64").to_numpy())
    state = np.arange(N_STEPS + 1) * 1_000_000  # [ns]
    for entity, parts in rows.items():
        ns = np.sort(np.concatenate(parts))
        name = entity.split("/", 3)[3]
        if name == "plane/arm":  # 50 Hz
            np.testing.assert_array_equal(ns, state[::20])
        elif name in ("track_error_mm", "joints/angle_rad", "joints/error_rad") or entity.startswith("/reference"):
            np.testing.assert_array_equal(ns, state)  # t_0 … t_n
        else:
            np.testing.assert_array_equal(ns, state[:-1])  # per-step inputs: t_0 … t_{n-1}
    assert min(r[0].min() for r in rows.values()) == 0
    assert max(np.concatenate(r).max() for r in rows.values()) == round(DURATION_S * 1e9)


def test_logged_track_error_reproduces_results_json(contents, cases) -> None:
    assert len(cases) == 8
    for root, case in cases.items():
        error_m = contents.series[f"{root}/track_error_mm"].values[:, 0] * 1e-3
        assert error_m[0] == 0.0  # the start, on the path: not a metric sample
        samples = error_m[1:]
        assert samples.mean() == pytest.approx(case["mean_error_m"], rel=1e-12)
        assert np.sqrt(np.mean(samples**2)) == pytest.approx(case["rms_error_m"], rel=1e-12)
        assert samples.max() == pytest.approx(case["max_error_m"], rel=1e-12)


def test_parameters_and_metrics_are_static_data(contents, cases) -> None:
    for root, case in cases.items():
        info = contents.info[root]
        assert json.loads(info["parameters_json"]) == case["parameters"]
        for key in ("controller", "disturbance", "stable", "mean_error_m", "rms_error_m", "max_error_m",
                    "paper_mean_error_m"):
            assert info[key] == case[key], key
    assert contents.has_blueprint


# --- what the recording shows matches independent physics ------------------------------------------

def test_paths_and_arm_follow_the_closed_form_kinematics(contents, bench_dir: Path) -> None:
    t = np.arange(N_STEPS + 1) * STEP_S
    np.testing.assert_allclose(contents.paths_m["/reference/plane/desired"], cf.circle(t)[0], atol=1e-7)
    q_desired = contents.series["/reference/joints/angle_rad"].values
    np.testing.assert_allclose(q_desired, cf.joint_reference(t)[0], rtol=0, atol=1e-12)
    for root in ("/afc/torque", "/pd/torque"):
        q = contents.series[f"{root}/joints/angle_rad"].values
        np.testing.assert_allclose(contents.paths_m[f"{root}/plane/actual"], cf.end_point(q), atol=1e-7)
        error = contents.series[f"{root}/joints/error_rad"].values
        np.testing.assert_allclose(error, q_desired - q, rtol=0, atol=1e-15)
    arm = [c for c in _chunks(bench_dir / RECORDING_FILE)
           if c.entity_path == "/pd/torque/plane/arm" and not c.is_static]
    batches = [c.to_record_batch() for c in arm]
    order = np.argsort(np.concatenate([b.column("sim_time").cast("int64").to_numpy() for b in batches]))
    strips = np.concatenate([np.asarray(b.column("LineStrips2D:strips").flatten().flatten().flatten())
                             for b in batches]).reshape(-1, 3, 2)[order]
    q = contents.series["/pd/torque/joints/angle_rad"].values[::20]
    np.testing.assert_allclose(strips[:, 0], 0.0, atol=1e-7)  # the base
    np.testing.assert_allclose(strips[:, 1], cf.L1 * np.stack([np.cos(q[:, 0]), np.sin(q[:, 0])], -1), atol=1e-7)
    np.testing.assert_allclose(strips[:, 2], cf.end_point(q), atol=1e-7)


def test_true_disturbance_is_the_applied_torque_plus_jt_f(contents) -> None:
    t = np.arange(N_STEPS) * STEP_S
    for controller in ("afc", "pd"):
        root = f"/{controller}"
        q = contents.series[f"{root}/harmonic/joints/angle_rad"].values[:-1]
        force = np.stack([15.0 * np.sin(5.0 * t), np.zeros_like(t)], -1)
        expected = np.einsum("kji,kj->ki", cf.jacobian(q), force)
        np.testing.assert_allclose(contents.series[f"{root}/harmonic/disturbance/true_nm"].values, expected,
                                   rtol=1e-9, atol=1e-12)
        q = contents.series[f"{root}/spring/joints/angle_rad"].values[:-1]
        force = -250.0 * (cf.end_point(q) - np.array(cf.CENTRE))
        expected = np.einsum("kji,kj->ki", cf.jacobian(q), force)
        np.testing.assert_allclose(contents.series[f"{root}/spring/disturbance/true_nm"].values, expected,
                                   rtol=1e-9, atol=1e-12)
        np.testing.assert_array_equal(contents.series[f"{root}/torque/disturbance/true_nm"].values, 10.0)
        np.testing.assert_array_equal(contents.series[f"{root}/none/disturbance/true_nm"].values, 0.0)


def test_afc_estimate_lies_on_the_true_disturbance(contents) -> None:
    """−Td* of step k estimates Td of step k−1, up to the unmodelled (H − IN) θ̈ + c: under 0.05 N m
    once the start-up transient (50 ms) is over, for disturbances of up to 10 N m."""
    for disturbance in ("none", "torque", "spring", "harmonic"):
        estimate = contents.series[f"/afc/{disturbance}/disturbance/estimate_nm"].values
        truth = contents.series[f"/afc/{disturbance}/disturbance/true_nm"].values
        assert np.abs(estimate[0]).max() == 0.0  # nothing measured yet
        assert np.abs(estimate[50:] - truth[49:-1]).max() < 0.05, disturbance
    torque = contents.series["/afc/torque/disturbance/estimate_nm"].values
    assert np.abs(torque[50:] - 10.0).max() < 0.05


def test_inertia_estimate_is_c_times_the_closed_form_diagonal(contents) -> None:
    for disturbance in ("none", "spring"):
        q = contents.series[f"/afc/{disturbance}/joints/angle_rad"].values[:-1]
        h = np.diagonal(cf.inertia_matrix(q[:, 1]), axis1=-2, axis2=-1)
        diag = contents.series[f"/afc/{disturbance}/inertia/diag_h_kgm2"].values
        np.testing.assert_allclose(diag, h, rtol=1e-9)
        estimate = contents.series[f"/afc/{disturbance}/inertia/estimate_kgm2"].values
        np.testing.assert_allclose(estimate, 0.8 * diag, rtol=1e-12)


@pytest.mark.parametrize("payload", [None, 0.0, 0.5])
def test_vectorised_diag_h_equals_mujoco_at_every_pose(payload) -> None:
    q = np.random.default_rng(3).uniform(-np.pi, np.pi, (64, 2))
    batch = build_batch([ArmVariant(payload_mass_kg=payload)], timestep_s=STEP_S,
                        integrator=INTEGRATORS["rk4"])
    dynamics = DynamicsModel(batch, slice(None))
    expected = np.array([dynamics.inertia_diagonal(q[i : i + 1])[0].copy() for i in range(len(q))])
    scenario = Scenario(payload_mass_kg=payload)
    np.testing.assert_allclose(entities.plant_inertia_diagonal(scenario, q), expected, rtol=1e-12, atol=1e-15)


# --- the layout -----------------------------------------------------------------------------------------

def _blueprint(path: Path) -> tuple[dict, dict, dict]:
    """Views (with their overrides, by entity) and containers of the stored blueprint by id, and
    the time panel's properties."""
    views: dict[str, dict] = defaultdict(dict)
    containers: dict[str, dict] = defaultdict(dict)
    panel: dict = {}
    for chunk in _chunks(path, blueprint=True):
        batch = chunk.to_record_batch()
        values = {n: batch.column(n).to_pylist()[-1] for n in batch.schema.names if ":" in n}
        parts = chunk.entity_path.strip("/").split("/")
        if parts[0] == "view" and "overrides" in parts:  # a view's override of one entity's style
            entity = "/" + "/".join(parts[parts.index("overrides") + 1: parts.index("visualizers")])
            views[parts[1]].update({f"{entity} {k}": v for k, v in values.items()})
        elif parts[0] == "view":
            views[parts[1]].update(values)
        elif parts[0] == "container":
            containers[parts[1]].update(values)
        elif parts[0] == "time_panel":
            panel.update(values)
    return views, containers, panel


def test_layout_opens_on_the_papers_figures_afc_vs_pd(bench_dir: Path) -> None:
    views, containers, panel = _blueprint(bench_dir / RECORDING_FILE)
    assert panel["TimePanelBlueprint:timeline"] == ["sim_time"]
    tabs = next(c for c in containers.values() if c.get("ContainerBlueprint:active_tab"))
    first = tabs["ContainerBlueprint:active_tab"][0]
    assert tabs["ContainerBlueprint:contents"][0] == first
    names = [containers[item.split("/")[1]]["ContainerBlueprint:display_name"][0]
             for item in tabs["ContainerBlueprint:contents"]]
    assert names == [tab.name for tab in layout.tabs(SCENARIOS)] == [
        "Paper: path and track error", "AFC: −Td* vs Td", "AFC: IN vs diag(H)", "Joints: none", "Joints: torque",
        "Joints: spring", "Joints: harmonic", "Parameters and metrics"]
    paper = containers[first.split("/")[1]]
    assert paper["ContainerBlueprint:row_shares"] == [2.0, 1.0, 1.0]  # the paths, AFC's and PD's track errors
    rows = [containers[item.split("/")[1]]["ContainerBlueprint:contents"] for item in paper["ContainerBlueprint:contents"]]
    shown = [[views[item.split("/")[1]] for item in row] for row in rows]
    order = ("none", "torque", "spring", "harmonic")
    for d, view in zip(order, shown[0], strict=True):  # top row: paths
        assert view["ViewBlueprint:class_identifier"] == ["2D"]
        assert view["ViewContents:query"] == ["/reference/plane/**", f"/afc/{d}/plane/**", f"/pd/{d}/plane/**"]
    for controller, row in zip(("afc", "pd"), shown[1:], strict=True):  # a row of track errors per controller
        for d, view in zip(order, row, strict=True):
            assert view["ViewBlueprint:class_identifier"] == ["TimeSeries"]
            assert view["ViewContents:query"] == [f"/{controller}/{d}/track_error_mm"]


def _time_series_views() -> list[layout.View]:
    return [v for tab in layout.tabs(SCENARIOS) for row in tab.rows for v in row if v.kind == "TimeSeries"]


def test_every_series_a_view_names_is_recorded_with_its_legend_and_colour(contents) -> None:
    for view in _time_series_views():
        for line in view.lines:
            series = contents.series[line.entity]
            assert line.column < series.values.shape[1], view.name
        assert any(line.shown for line in view.lines), view.name
    for tab in layout.tabs(SCENARIOS):
        for row in tab.rows:
            for view in row:
                assert set(view.contents) <= contents.entity_paths | {
                    c for c in view.contents if c.endswith("/**")}, view.name


def test_lines_that_may_lie_on_each_other_are_thinner_the_later_rerun_draws_them() -> None:
    """rerun draws a time-series view's entities in the order of their paths, and an entity's series
    in order, the last on top: each series is narrower than every one drawn before it, so that a
    line on top of another never hides it."""
    for view in _time_series_views():
        widths = [line.width for line in sorted(view.lines, key=lambda line: (line.entity, line.column))]
        assert all(a > b for a, b in zip(widths[:-1], widths[1:])), view.name
        assert view.legend == (sum(line.shown for line in view.lines) > 1)


def test_fixed_value_axes_hold_every_recorded_sample(contents) -> None:
    """The axes the layout fixes (estimates, joint angles) come from the desired motion: every sample
    of every series they show, the estimate's start included, lies inside, off the frame."""
    fixed = [v for v in _time_series_views() if v.y_range is not None]
    assert {v.name.split(" [")[0].split(" ", 1)[1] for v in fixed} == {"−Td* vs Td", "IN vs diag(H)", "joint angles"}
    for view in fixed:
        low, high = view.y_range
        margin = 0.01 * (high - low)
        for line in (line for line in view.lines if line.shown):
            values = contents.series[line.entity].values[:, line.column]
            assert low + margin < values.min() and values.max() < high - margin, (view.name, line.legend)


def test_the_plane_shows_the_arms_whole_reach_and_nests_lines_that_lie_on_each_other(bench_dir, contents) -> None:
    bounds = plane.file_bounds(SCENARIOS)
    (x0, x1), (y0, y1) = bounds.x_m, bounds.y_m
    arm = np.concatenate([np.asarray(c.to_record_batch().column("LineStrips2D:strips").flatten().flatten().flatten())
                          for c in _chunks(bench_dir / RECORDING_FILE)
                          if c.entity_path.endswith("/plane/arm") and not c.is_static]).reshape(-1, 2)
    for points in (arm, *contents.paths_m.values()):
        assert (x0 < points[:, 0]).all() and (points[:, 0] < x1).all()
        assert (y0 < points[:, 1]).all() and (points[:, 1] < y1).all()
    assert x0 < -0.02 and y0 < -0.23 and y1 > 0.23  # the base, the elbow's lowest, the path's top
    styles: dict[str, tuple[float, float]] = {}
    for chunk in _chunks(bench_dir / RECORDING_FILE):
        batch = chunk.to_record_batch()
        if chunk.is_static and "LineStrips2D:draw_order" in batch.schema.names:
            styles[chunk.entity_path] = (batch.column("LineStrips2D:draw_order").to_pylist()[0][0],
                                         abs(batch.column("LineStrips2D:radii").to_pylist()[0][0]))  # ui points: < 0
    for kind in ("actual", "arm"):  # AFC (the first controller) on top, thinner
        afc, pd = styles[f"/afc/torque/plane/{kind}"], styles[f"/pd/torque/plane/{kind}"]
        assert afc[0] > pd[0] and afc[1] < pd[1]
    desired = styles["/reference/plane/desired"]
    assert desired[0] < min(v[0] for v in styles.values() if v is not desired)
    assert desired[1] > max(v[1] for k, v in styles.items() if k.endswith("/actual"))


def test_run_records_its_single_case_with_combined_disturbances(tmp_path: Path) -> None:
    args = ["run", "--controller", "pd", "--disturbance", "torque", "--disturbance", "spring",
            "--duration", "0.1", "--out", str(tmp_path)]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    contents = read_recording(tmp_path / RECORDING_FILE)
    assert {p.split("/")[2] for p in contents.entity_paths if p.startswith("/pd/")} == {"spring_torque"}
    assert not any(p.startswith("/afc") for p in contents.entity_paths)
    assert contents.time_range_s == (0.0, pytest.approx(0.1, abs=1e-12))
    case = json.loads((tmp_path / "results.json").read_text())["cases"][0]
    error = contents.series["/pd/spring_torque/track_error_mm"].values[1:, 0] * 1e-3
    assert error.mean() == pytest.approx(case["mean_error_m"], rel=1e-12)


def test_no_record_writes_no_recording_and_never_imports_rerun(tmp_path: Path) -> None:
    command = [sys.executable, "-X", "importtime", "-m", "afc_mujoco", "bench", "--no-record",
               "--duration", "0.01", "--out", str(tmp_path)]
    done = subprocess.run(command, capture_output=True, text=True, check=True)
    assert not (tmp_path / RECORDING_FILE).exists()
    imported = [line.rsplit("|", 1)[-1].strip() for line in done.stderr.splitlines() if "|" in line]
    assert "rerun" not in imported and "afc_mujoco.cli.app" in imported


# --- safe writing ---------------------------------------------------------------------------------

def _short_results() -> list:
    return run_scenarios(SCENARIOS[:1] + SCENARIOS[4:5], keep_traces=True).results


def test_unwritable_recording_is_a_one_line_error_and_leaves_nothing(tmp_path, monkeypatch, capsys) -> None:
    (tmp_path / RECORDING_FILE).mkdir()  # something that is not a file holds the final name
    monkeypatch.setattr(sys, "argv", ["afc-mujoco", "bench", "--duration", "0.01", "--out", str(tmp_path)])
    with pytest.raises(SystemExit) as exit_info:
        main()
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err == f"afc-mujoco: error: '{tmp_path / RECORDING_FILE}' is in the way: a run writes a file there; " \
                  "move it away or choose another --out\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == [RECORDING_FILE]  # no results.json, no .partial
    assert not any((tmp_path / RECORDING_FILE).iterdir())


def test_recording_into_a_missing_folder_raises_output_error(tmp_path: Path) -> None:
    with pytest.raises(OutputError, match="cannot write recording"):
        writer.write_recording(tmp_path / "missing" / RECORDING_FILE, _short_results(), command="test")
    assert list(tmp_path.iterdir()) == []


def test_interrupted_write_leaves_no_file_that_looks_complete(tmp_path, monkeypatch) -> None:
    final = tmp_path / RECORDING_FILE
    final.write_bytes(b"RRF2 the previous run")
    seen: list[list[str]] = []
    log_case = writer._log_case

    def interrupted(*args, **kwargs):
        seen.append(sorted(p.name for p in tmp_path.iterdir()))
        log_case(*args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(writer, "_log_case", interrupted)
    with pytest.raises(KeyboardInterrupt):
        writer.write_recording(final, _short_results(), command="test")
    partial = [n for n in seen[0] if n != RECORDING_FILE]
    assert len(partial) == 1 and partial[0].startswith(f".{RECORDING_FILE}.") and partial[0].endswith(".partial")
    assert sorted(p.name for p in tmp_path.iterdir()) == [RECORDING_FILE]
    assert final.read_bytes() == b"RRF2 the previous run"  # the old file, untouched


def test_written_recording_is_readable_by_others(tmp_path: Path) -> None:
    path = writer.write_recording(tmp_path / RECORDING_FILE, _short_results(), command="test")
    assert path.stat().st_mode & 0o044  # not a private temporary file


@pytest.fixture
def small_disk(tmp_path: Path):
    """A 256 kB tmpfs (root only): it fills while a recording of a few MB is written."""
    with small_tmpfs(tmp_path, "256k") as disk:
        yield disk


@pytest.mark.parametrize("streamed", [False, True])
def test_a_disk_that_fills_while_recording_is_an_error_not_a_hang(small_disk: Path, streamed: bool) -> None:
    """rerun's file writer ends on the failed write, and its flush and disconnect would then wait
    forever: the writers give up on them and say the file is incomplete, leaving nothing."""
    scenarios = bench_scenarios(AFCGains(), PDGains(), SimulationSettings(duration_s=0.5))
    path = small_disk / RECORDING_FILE
    with pytest.raises(OutputError) as error:
        if streamed:
            with stream.StreamedRecording(path, scenarios, command="test", keep_process=False) as recording:
                recording.finish(simulate(scenarios, on_block=recording.add, block_steps=50))
        else:
            writer.write_recording(path, simulate(scenarios, keep_traces=True), command="test")
    assert str(error.value) == f"cannot write recording '{path}': {writer.INCOMPLETE}"
    assert list(small_disk.iterdir()) == []


def test_a_call_that_waits_for_a_dead_file_writer_is_given_up(monkeypatch) -> None:
    threads = ["python", writer.FileWriterWatch.WRITER_THREAD]
    monkeypatch.setattr(writer.FileWriterWatch, "_threads", staticmethod(lambda: list(threads)))
    monkeypatch.setattr(writer.FileWriterWatch, "WRITER_GRACE_S", 0.2)
    watch = writer.FileWriterWatch()
    watch.start()
    forever = threading.Event()
    assert watch.call(lambda: None)
    with pytest.raises(ZeroDivisionError):  # what the call raises, the caller gets
        watch.call(lambda: 1 / 0)
    threading.Timer(0.3, threads.pop).start()  # the writer ends while the call waits for it
    started = time.monotonic()
    assert not watch.call(forever.wait)
    assert 0.3 <= time.monotonic() - started < 2.0
    assert not watch.alive() and not watch.call(lambda: None)  # ended: no call is made
    unseen = writer.FileWriterWatch()  # a process that does not show the writer: calls are made as they are
    unseen.start()
    assert not unseen.watching and unseen.alive() and unseen.call(lambda: None)


# --- the viewer -----------------------------------------------------------------------------------

@pytest.mark.parametrize(("env", "platform", "reason"), [
    ({"CI": "true", "DISPLAY": ":0"}, "linux", "CI is set"),
    ({"CI": "1"}, "darwin", "CI is set"),
    ({}, "linux", "no display"),
    ({"DISPLAY": ""}, "linux", "no display"),
    ({"DISPLAY": ":0"}, "linux", None),
    ({"WAYLAND_DISPLAY": "wayland-0"}, "linux", None),
    ({"CI": "false", "DISPLAY": ":0"}, "linux", None),
    ({}, "darwin", None),
    ({}, "win32", None),
])
def test_headless_detection(env, platform, reason) -> None:
    found = reader.headless_reason(env, platform)
    assert (found is None) if reason is None else found.startswith(reason)


def _view(monkeypatch, capsys, *args: str) -> tuple[int, str, str, list]:
    calls: list = []
    monkeypatch.setattr(subprocess, "call", lambda command: calls.append(command) or 0)
    monkeypatch.setattr(sys, "argv", ["afc-mujoco", "view", *args])
    with pytest.raises(SystemExit) as exit_info:
        main()
    out, err = capsys.readouterr()
    return exit_info.value.code, out, err, calls


def test_view_opens_the_folders_recording_with_the_rerun_next_to_python(bench_dir, monkeypatch, capsys) -> None:
    monkeypatch.delenv("CI", raising=False)
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(sys, "platform", "linux")
    code, _, _, calls = _view(monkeypatch, capsys, str(bench_dir))
    assert code == 0
    # --new: a viewer of its own, never a stream into someone else's on rerun's default port 9876
    assert calls == [[str(Path(sys.executable).parent / "rerun"), "--new", str(bench_dir / RECORDING_FILE)]]


@pytest.mark.parametrize("env", [{"CI": "true", "DISPLAY": ":0"}, {}])
def test_view_refuses_headless_with_one_line(bench_dir, monkeypatch, capsys, env) -> None:
    for name in ("CI", "DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(name, raising=False)
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    monkeypatch.setattr(sys, "platform", "linux")
    code, _, err, calls = _view(monkeypatch, capsys, str(bench_dir / RECORDING_FILE))
    assert code == 2 and calls == []
    assert err.startswith("afc-mujoco: error: not opening a viewer") and err.count("\n") == 1
    assert f"rerun {bench_dir / RECORDING_FILE}" in err


@pytest.mark.parametrize("target", ["missing.rrd", "results.json"])
def test_view_refuses_what_is_not_a_recording(bench_dir, monkeypatch, capsys, target) -> None:
    monkeypatch.setenv("DISPLAY", ":0")
    code, _, err, calls = _view(monkeypatch, capsys, str(bench_dir / target))
    assert code == 2 and calls == [] and err.count("\n") == 1
    assert "no recording at" in err or "is not a rerun recording" in err


def test_a_diverged_case_is_logged_up_to_its_divergence_not_frozen(tmp_path: Path) -> None:
    settings = SimulationSettings(duration_s=0.2)
    results = run_scenarios(bench_scenarios(AFCGains(c=1.6), PDGains(), settings), keep_traces=True).results
    assert not results[1].stable and results[5].stable  # AFC (torque) diverges, PD does not
    contents = read_recording(writer.write_recording(tmp_path / RECORDING_FILE, results, command="test"))
    diverged = results[1].diverged_at_s
    error = contents.series["/afc/torque/track_error_mm"]
    assert error.time_s[-1] == pytest.approx(diverged - STEP_S) and error.time_s[-1] < diverged
    assert np.isfinite(error.values).all() and error.values[-1, 0] > 0.0  # not the frozen arm's zero
    assert contents.series["/afc/torque/joints/current_a"].time_s[-1] == pytest.approx(diverged - 2 * STEP_S)
    info = contents.info["/afc/torque"]
    assert info["diverged_at_s"] == diverged and "mean_error_m" not in info
    assert contents.series["/pd/torque/track_error_mm"].time_s[-1] == pytest.approx(0.2)
    assert contents.time_range_s == (0.0, pytest.approx(0.2))


# --- written while the simulation runs --------------------------------------------------------------

def _streamed(path: Path, scenarios: list[Scenario], *, block_steps: int, keep_process: bool = False) -> list:
    with stream.StreamedRecording(path, scenarios, command="test", keep_process=keep_process) as streamed:
        results = simulate(scenarios, on_block=streamed.add, block_steps=block_steps)
        streamed.finish(results)
    return results


def _components(path: Path) -> dict[tuple[str, bool], set[str]]:
    """The component columns of every entity of a file, static and not (styles included)."""
    found: dict[tuple[str, bool], set[str]] = defaultdict(set)
    for chunk in _chunks(path):
        found[chunk.entity_path, chunk.is_static] |= {n for n in chunk.to_record_batch().schema.names if ":" in n}
    return found


@pytest.mark.parametrize(("duration_s", "c", "block_steps"), [(DURATION_S, 0.8, 97), (0.2, 1.6, 7)])
def test_streamed_recording_equals_the_one_written_after_the_run(tmp_path, duration_s, c, block_steps) -> None:
    """Blocks of rows logged as they come (and joined when they queue up), with a divergence in the
    middle of a block at c = 1.6, give the file that the whole traces give after the run."""
    scenarios = bench_scenarios(AFCGains(c=c), PDGains(), SimulationSettings(duration_s=duration_s))
    results = simulate(scenarios, keep_traces=True)
    assert all(r.stable for r in results) == (c < 1.0)
    after = writer.write_recording(tmp_path / "after.rrd", results, command="test")
    streamed = tmp_path / "streamed.rrd"
    streamed_results = _streamed(streamed, scenarios, block_steps=block_steps)
    assert [r.metrics for r in streamed_results] == [r.metrics for r in results]
    a, b = read_recording(after), read_recording(streamed)
    assert a.entity_paths == b.entity_paths and a.info == b.info and a.time_range_s == b.time_range_s
    assert a.has_blueprint and b.has_blueprint
    assert a.paths_m.keys() == b.paths_m.keys() and a.series.keys() == b.series.keys()
    for entity, strip in a.paths_m.items():
        np.testing.assert_array_equal(b.paths_m[entity], strip, err_msg=entity)
    for entity, series in a.series.items():
        np.testing.assert_array_equal(b.series[entity].time_s, series.time_s, err_msg=entity)
        np.testing.assert_array_equal(b.series[entity].values, series.values, err_msg=entity)
    assert _components(after) == _components(streamed)
    views_a, _, panel_a = _blueprint(after)
    views_b, _, panel_b = _blueprint(streamed)
    assert panel_a == panel_b
    def stable(view: dict) -> str:  # without the ids each blueprint draws anew
        return repr(sorted((k, v) for k, v in view.items() if not k.endswith("instruction_ids")))

    assert sorted(stable(v) for v in views_a.values()) == sorted(stable(v) for v in views_b.values())


def test_interrupted_streamed_recording_leaves_no_file_and_no_process(tmp_path) -> None:
    final = tmp_path / RECORDING_FILE
    final.write_bytes(b"RRF2 the previous run")
    seen: list[list[str]] = []

    def interrupted(block) -> None:
        seen.append(sorted(p.name for p in tmp_path.iterdir()))
        streamed.add(block)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        with stream.StreamedRecording(final, SCENARIOS, command="test") as streamed:
            popen = streamed._process.popen
            simulate(SCENARIOS, on_block=interrupted, block_steps=100)
    partial = [n for n in seen[0] if n != RECORDING_FILE]
    assert len(partial) == 1 and partial[0].startswith(f".{RECORDING_FILE}.") and partial[0].endswith(".partial")
    assert sorted(p.name for p in tmp_path.iterdir()) == [RECORDING_FILE]
    assert final.read_bytes() == b"RRF2 the previous run"  # the old file, untouched
    assert popen.poll() is not None  # stopped and reaped, not kept for another recording
    assert all(p.popen is not popen for p in process.RecordingProcess.idle)


def test_a_recording_process_that_dies_is_a_one_line_error(tmp_path) -> None:
    scenarios = SCENARIOS[:1]
    with stream.StreamedRecording(tmp_path / RECORDING_FILE, scenarios, command="test") as streamed:
        streamed._process.popen.kill()
        results = simulate(scenarios, on_block=streamed.add)
        with pytest.raises(OutputError) as error:
            streamed.finish(results)
    message = str(error.value)
    assert message.startswith(f"cannot write recording '{tmp_path / RECORDING_FILE}': the recording process ended")
    assert "\n" not in message
    assert list(tmp_path.iterdir()) == []



def test_a_users_part_the_recording_process_cannot_load_is_a_one_line_error(tmp_path) -> None:
    """The recording process loads the user's parts before the scenarios that name them; one it cannot load
    (its file gone since this process loaded it) is the recording's error, said in one line, not an exit."""
    import dataclasses
    import shutil

    from afc_mujoco.controllers import CONTROLLERS

    file = tmp_path / "critical_pd.py"
    shutil.copy(Path(__file__).resolve().parent.parent / "benchmarks" / "examples" / "critical_pd.py", file)
    controller = CONTROLLERS.load(f"{file}:CriticalPD")
    scenarios = [dataclasses.replace(SCENARIOS[0], controller=controller.parameters())]
    file.unlink()
    out = tmp_path / "out"
    out.mkdir()
    with stream.StreamedRecording(out / RECORDING_FILE, scenarios, command="test") as streamed:
        results = simulate(scenarios, on_block=streamed.add)
        with pytest.raises(OutputError) as error:
            streamed.finish(results)
    message = str(error.value)
    assert message.startswith(f"cannot write recording '{out / RECORDING_FILE}': it cannot read the scenarios: ")
    assert "critical_pd.py' does not exist" in message and "\n" not in message
    assert list(out.iterdir()) == []

def test_a_recording_process_whose_parent_is_gone_removes_its_file_and_exits(tmp_path) -> None:
    scenarios = SCENARIOS[:1]
    streamed = stream.StreamedRecording(tmp_path / RECORDING_FILE, scenarios, command="test",
                                           keep_process=False)
    temporary, popen = streamed.temporary, streamed._process.popen
    try:
        simulate(scenarios, on_block=streamed.add)  # rows, and no end
        streamed._outbox.put(None)
        streamed._sender.join()
        popen.stdin.close()  # what the process sees when this one dies
        assert popen.wait(timeout=60) == 0
        assert not temporary.exists()
    finally:
        streamed.close()
    assert list(tmp_path.iterdir()) == []


def test_a_finished_recording_leaves_its_process_to_the_next(tmp_path) -> None:
    scenarios = SCENARIOS[:1]
    pids = []
    for name in ("a.rrd", "b.rrd"):
        with stream.StreamedRecording(tmp_path / name, scenarios, command="test") as streamed:
            pids.append(streamed._process.popen.pid)
            streamed.finish(simulate(scenarios, on_block=streamed.add))
    assert pids[0] == pids[1]
    (idle,) = process.RecordingProcess.idle
    process.stop_idle_processes()  # what happens when this process exits
    assert idle.popen.poll() == 0 and process.RecordingProcess.idle == []
    for name in ("a.rrd", "b.rrd"):
        assert read_recording(tmp_path / name).time_range_s == (0.0, pytest.approx(DURATION_S))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.rrd", "b.rrd"]


def test_a_process_started_early_is_the_first_recordings_and_one_never_used_is_killed_at_exit(tmp_path) -> None:
    scenarios = SCENARIOS[:1]
    process.RecordingProcess.start_early()
    (early,) = process.RecordingProcess.idle
    with stream.StreamedRecording(tmp_path / RECORDING_FILE, scenarios, command="test", keep_process=False) as streamed:
        assert streamed._process is early and process.RecordingProcess.idle == []
        streamed.finish(simulate(scenarios, on_block=streamed.add))
    # told to exit after its recording, it is not waited for, and ends on its own once its file is complete
    assert early in process.RecordingProcess.exiting or early.popen.poll() == 0
    assert early.popen.wait(timeout=10) == 0
    process.RecordingProcess.reap_released()
    assert early not in process.RecordingProcess.exiting
    assert read_recording(tmp_path / RECORDING_FILE).time_range_s == (0.0, pytest.approx(DURATION_S))
    process.RecordingProcess.start_early()
    (unused,) = process.RecordingProcess.idle
    started = time.monotonic()
    process.stop_idle_processes()  # what happens when the command fails before it records
    assert unused.popen.poll() == -signal.SIGKILL and time.monotonic() - started < 1.0  # not waited for


@pytest.mark.parametrize(("argv", "records"), [
    (["bench"], True), (["--engine", "numpy", "run", "--duration", "1"], True), (["--engine=compiled", "bench"], True),
    (["bench", "--no-record"], False), (["run", "--help"], False), (["report", "bench"], False),
    (["--engine", "bench"], False), (["--version"], False), ([], False)])
def test_the_command_line_starts_a_recording_process_for_bench_and_run_when_they_record(argv, records) -> None:
    assert entry.records(argv) == records


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_ctrl_c_to_a_recording_command_is_exit_130_and_leaves_no_process_and_no_file(tmp_path) -> None:
    for delay in (0.1, 0.5, 1.5):  # the command line loading, the recording process importing, the run (3 s)
        out = tmp_path / f"out-{delay}"
        command = [sys.executable, "-m", "afc_mujoco", "--engine", "numpy", "run", "--duration", "60", "--out", str(out)]
        run = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
        time.sleep(delay)
        os.killpg(run.pid, signal.SIGINT)  # as a terminal's Ctrl-C: to the command and its recording process
        _, err = run.communicate(timeout=60)
        assert run.returncode == 130 and err == "afc-mujoco: aborted\n", (delay, err)
        assert not out.exists() or list(out.iterdir()) == []
        left = [p for p in Path("/proc").iterdir() if p.name.isdigit() and _session(p) == str(run.pid)]
        assert left == [], delay


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_commands_leave_no_recording_process_behind(bench_dir: Path) -> None:
    me = str(os.getpid())
    children = [p for p in Path("/proc").iterdir() if p.name.isdigit() and (p / "stat").exists()
                and _parent_pid(p) == me]
    assert not [p for p in children if b"_serve" in _cmdline(p)]
    assert process.RecordingProcess.idle == []


def _parent_pid(proc: Path) -> str:
    try:
        return (proc / "stat").read_text().rsplit(")", 1)[1].split()[1]
    except OSError:
        return ""


def _session(proc: Path) -> str:
    try:
        return (proc / "stat").read_text().rsplit(")", 1)[1].split()[4]
    except OSError:
        return ""


def _cmdline(proc: Path) -> bytes:
    try:
        return (proc / "cmdline").read_bytes()
    except OSError:
        return b""


def test_recording_imports_rerun_only_in_the_recording_process(tmp_path: Path) -> None:
    at_exit = ("import atexit, json, runpy, sys; atexit.register(lambda: print(json.dumps(list(sys.modules)), "
               "file=sys.stderr)); "
               "sys.argv[0] = 'afc-mujoco'; runpy.run_module('afc_mujoco', run_name='__main__')")
    command = [sys.executable, "-c", at_exit, "bench", "--duration", "0.01", "--out", str(tmp_path)]
    done = subprocess.run(command, capture_output=True, text=True, check=True)
    assert read_recording(tmp_path / RECORDING_FILE).time_range_s == (0.0, pytest.approx(0.01))
    imported = json.loads(done.stderr.splitlines()[-1])  # the modules of the command's process when it ends
    assert "rerun" not in imported and "afc_mujoco.recording.stream" in imported


# A process that has not loaded rerun and runs no other thread forks its recording process (this one has
# rerun loaded: the script runs in a new interpreter). It records as a new interpreter does, and dies as one.
_FORK_SCRIPT = """
import sys
from pathlib import Path
from afc_mujoco.controllers import AFCGains, PDGains
from afc_mujoco.paper.bench import bench_scenarios
from afc_mujoco.recording import StreamedRecording, process, stream
from afc_mujoco.results import OutputError
from afc_mujoco.sim.scenario import SimulationSettings
from afc_mujoco.sim.simulation import simulate

out, forks = Path(sys.argv[1]), sys.argv[2] == "fork"
process.RecordingProcess.FORKS = forks
scenarios = bench_scenarios(AFCGains(), PDGains(), SimulationSettings(duration_s=0.5))[:2]
with StreamedRecording(out / "recording.rrd", scenarios, command="test", keep_process=False) as recording:
    assert isinstance(recording._process.popen, process.ForkedServe) == forks
    recording.finish(simulate(scenarios, on_block=recording.add, block_steps=100))
assert "rerun" not in sys.modules  # imported in the recording process only
with StreamedRecording(out / "killed.rrd", scenarios, command="test", keep_process=False) as recording:
    recording._process.popen.kill()
    try:
        recording.finish(simulate(scenarios, on_block=recording.add, block_steps=100))
    except OutputError as error:
        print(error)
recording = StreamedRecording(out / "orphan.rrd", scenarios, command="test", keep_process=False)
simulate(scenarios, on_block=recording.add, block_steps=100)  # rows, and no end
recording._outbox.put(None)
recording._sender.join()
popen = recording._process.popen
popen.stdin.close()  # what the process sees when this one dies
print("orphan exit", popen.wait(timeout=60), "file left", recording.temporary.exists())
recording.close()
"""


@pytest.mark.skipif(not process.RecordingProcess.FORKS, reason="forks on Linux only")
def test_a_forked_recording_process_records_and_fails_as_a_new_interpreter_does(tmp_path) -> None:
    contents, outputs = {}, {}
    for how in ("fork", "spawn"):
        out = tmp_path / how
        out.mkdir()
        done = subprocess.run([sys.executable, "-c", _FORK_SCRIPT, str(out), how], capture_output=True, text=True,
                              timeout=300)
        assert done.returncode == 0, done.stderr
        outputs[how] = done.stdout.replace(str(out), "OUT")
        contents[how] = read_recording(out / RECORDING_FILE)
        assert sorted(p.name for p in out.iterdir()) == [RECORDING_FILE]  # nothing of the killed or orphaned ones
    assert outputs["fork"] == outputs["spawn"]
    (message, orphan) = outputs["fork"].splitlines()
    assert message.startswith("cannot write recording 'OUT/killed.rrd': the recording process ended with exit code -9")
    assert orphan == "orphan exit 0 file left False"
    fork, spawn = contents["fork"], contents["spawn"]
    assert fork.entity_paths == spawn.entity_paths and fork.time_range_s == spawn.time_range_s == (0.0, 0.5)
    assert fork.series.keys() == spawn.series.keys()
    for entity, series in fork.series.items():
        np.testing.assert_array_equal(series.values, spawn.series[entity].values, err_msg=entity)
    assert fork.has_blueprint and spawn.has_blueprint
