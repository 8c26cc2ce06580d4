"""`afc-mujoco report`: the paper's figures and the Markdown table, drawn from results.json and the
recording of the same run, and clear one-line errors when they are missing or do not belong together."""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from afc_mujoco.cli.app import app, main
from afc_mujoco.controllers import AFCGains, PDGains
from afc_mujoco.paper.bench import bench_scenarios, paper_record, run_scenarios, table_rows
from afc_mujoco.recording import figures
from afc_mujoco.sim.scenario import SimulationSettings

pytest.importorskip("matplotlib", reason="the plot extra is not installed")
from matplotlib.image import imread  # noqa: E402

DISTURBANCES = ("none", "torque", "spring", "harmonic")
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def bench_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bench")
    result = CliRunner().invoke(app, ["bench", "--duration", "1.0", "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


@pytest.fixture(scope="module")
def report_dir(bench_dir: Path) -> Path:
    result = CliRunner().invoke(app, ["report", str(bench_dir)])
    assert result.exit_code == 0, result.output
    return bench_dir / "figures"


def _report(monkeypatch, capsys, *args: str) -> tuple[int, str]:
    monkeypatch.setattr(sys, "argv", ["afc-mujoco", "report", *args])
    with pytest.raises(SystemExit) as exit_info:
        main()
    return exit_info.value.code, capsys.readouterr().err


def test_report_writes_the_papers_figures_and_the_table(report_dir: Path) -> None:
    expected = {f"{kind}_{d}.png" for kind in ("path", "track_error") for d in DISTURBANCES}
    assert {p.name for p in report_dir.iterdir()} == expected | {"overview.png", "table.md"}
    for name in expected | {"overview.png"}:
        data = (report_dir / name).read_bytes()
        assert data.startswith(PNG)
        image = imread(report_dir / name)
        assert image.shape[0] > 300 and image.shape[1] > 500 and image.std() > 0.05  # drawn, not blank
    assert imread(report_dir / "overview.png").shape[1] > 1.8 * imread(report_dir / "overview.png").shape[0]


def test_table_is_the_printed_table_of_results_json(bench_dir: Path, report_dir: Path) -> None:
    lines = (report_dir / "table.md").read_text().splitlines()
    assert lines[0] == ("| controller | disturbance | mean (mm) | paper (mm) | ours/paper | rms (mm) | max (mm) "
                        "| peak current (A) | verdict |")
    assert lines[1] == "|---|---|---:|---:|---:|---:|---:|---:|---|"
    records = json.loads((bench_dir / "results.json").read_text())["cases"]
    assert len(lines) == 2 + len(records) + 2 and lines[-2:] == ["", "Every case: duration_s=1."]  # off the paper's
    for line, record in zip(lines[2:-2], records, strict=True):
        cells = [c.strip() for c in line.strip("|").split("|")]
        assert cells[:2] == [record["controller"], record["disturbance"]]
        assert cells[2] == f"{record['mean_error_m'] * 1e3:.4f}"
        assert cells[-1] == "stable"


def test_markdown_rows_equal_the_rows_bench_prints() -> None:
    settings = SimulationSettings(duration_s=0.05)
    report = run_scenarios(bench_scenarios(AFCGains(c=1.6), PDGains(), settings))  # c = 1.6: AFC diverges
    records = [paper_record(r) for r in report.results]  # as bench writes results.json
    assert any(not r["stable"] for r in records)
    rows = [dict(zip(table_rows(report)[0], cells, strict=True))
            for cells in (line.strip("|").split(" | ") for line in figures.markdown_table(records).splitlines()[2:])]
    assert [{k: v.strip() for k, v in row.items()} for row in rows] == table_rows(report)


def test_figures_are_drawn_from_the_recording_of_the_run(bench_dir: Path) -> None:
    cases = figures.load_cases(bench_dir)
    records = json.loads((bench_dir / "results.json").read_text())["cases"]
    assert [c.record for c in cases] == records
    for case in cases:
        assert case.error_mm[1:].mean() * 1e-3 == pytest.approx(case.record["mean_error_m"], rel=1e-12)
        assert case.time_s[0] == 0.0 and case.time_s[-1] == pytest.approx(1.0)
        assert np.abs(np.linalg.norm(case.desired_m - (0.25, 0.1), axis=1) - 0.1).max() < 1e-6


def test_report_is_deterministic(bench_dir: Path, report_dir: Path, tmp_path: Path) -> None:
    assert CliRunner().invoke(app, ["report", str(bench_dir), "--to", str(tmp_path)]).exit_code == 0
    for path in report_dir.iterdir():
        assert (tmp_path / path.name).read_bytes() == path.read_bytes(), path.name


def test_report_without_a_recording_is_a_one_line_error(bench_dir, tmp_path, monkeypatch, capsys) -> None:
    shutil.copy(bench_dir / "results.json", tmp_path / "results.json")
    code, err = _report(monkeypatch, capsys, str(tmp_path))
    assert code == 2 and err.count("\n") == 1
    assert err == f"afc-mujoco: error: no recording.rrd in '{tmp_path}' (run `afc-mujoco bench` or `run` without --no-record)\n"
    assert not (tmp_path / "figures").exists()


def test_report_refuses_a_recording_of_another_run(bench_dir, tmp_path, monkeypatch, capsys) -> None:
    shutil.copy(bench_dir / "recording.rrd", tmp_path / "recording.rrd")
    results = json.loads((bench_dir / "results.json").read_text())
    results["cases"][2]["parameters"]["gains"]["c"] = 0.6
    (tmp_path / "results.json").write_text(json.dumps(results))
    code, err = _report(monkeypatch, capsys, str(tmp_path))
    assert code == 2 and err.count("\n") == 1 and "does not hold the run of results.json" in err


@pytest.mark.parametrize("cut", [1000, -10])
def test_report_of_a_truncated_recording_is_a_one_line_error(bench_dir, tmp_path, monkeypatch, capsys, cut) -> None:
    shutil.copy(bench_dir / "results.json", tmp_path / "results.json")
    (tmp_path / "recording.rrd").write_bytes((bench_dir / "recording.rrd").read_bytes()[:cut])
    code, err = _report(monkeypatch, capsys, str(tmp_path))
    assert code == 2 and err.count("\n") == 1 and err.startswith("afc-mujoco: error: ")
    assert "cannot read recording" in err or "is incomplete" in err


def test_without_matplotlib_the_table_is_written_and_the_figures_are_said_to_need_it(
        bench_dir, report_dir, tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)  # import now raises ImportError
    monkeypatch.setattr(sys, "argv", ["afc-mujoco", "report", str(bench_dir), "--to", str(tmp_path / "figures")])
    with pytest.raises(SystemExit) as exit_info:
        main()
    out, err = capsys.readouterr()
    assert exit_info.value.code == 0 and err == ""
    assert "no figures: figures need matplotlib: pip install 'afc-mujoco[plot]'" in out
    assert [p.name for p in (tmp_path / "figures").iterdir()] == ["table.md"]
    assert (tmp_path / "figures" / "table.md").read_bytes() == (report_dir / "table.md").read_bytes()


def test_report_of_a_single_run_with_combined_disturbances(tmp_path: Path) -> None:
    args = ["run", "--controller", "afc", "--disturbance", "spring", "--disturbance", "harmonic",
            "--duration", "0.2", "--out", str(tmp_path)]
    assert CliRunner().invoke(app, args).exit_code == 0
    assert CliRunner().invoke(app, ["report", str(tmp_path)]).exit_code == 0
    names = {p.name for p in (tmp_path / "figures").iterdir()}
    assert names == {"path_harmonic_spring.png", "track_error_harmonic_spring.png", "overview.png", "table.md"}
    record = json.loads((tmp_path / "results.json").read_text())["cases"][0]
    assert figures.disturbance_title(record) == "F = 15 sin 5t N, spring k = 250 N/m"


def _circle_case(controller: str, parted_m: float, diverged_at_s: float | None = None) -> figures.Case:
    """A case on a circle of 0.1 m whose path parts from it by up to parted_m [m]."""
    angle = np.linspace(0.0, 2 * np.pi, 400)
    desired = 0.1 * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    actual = desired * (1.0 + parted_m / 0.1 * np.sin(angle / 2) ** 2)[:, None]
    record = {"controller": controller, "disturbance": "none", "diverged_at_s": diverged_at_s,
              "mean_error_m": None if diverged_at_s else parted_m / 2, "parameters": {"disturbances": {}}}
    return figures.Case(record=record, time_s=angle, error_mm=1e3 * np.abs(actual - desired)[:, 0],
                        desired_m=desired, actual_m=actual, plane_names=("x", "y"))


@pytest.mark.parametrize(("cases", "zoomed"), [
    ([("afc", 3e-4, None), ("pd", 4e-3, None)], True),     # millimetres: zoomed
    ([("afc", 3e-4, None), ("pd", 0.05, None)], False),    # a zoom as wide as the plot: none
    ([("afc", 3e-4, None), ("pd", 0.05, 0.2)], True),      # the one that diverged is not zoomed on
    ([("pd", 0.05, 0.2)], False),                          # nothing stable: no zoom
])
def test_the_zoom_magnifies_and_lies_inside_the_axes(cases, zoomed: bool) -> None:
    from matplotlib.figure import Figure

    ax = Figure().add_subplot()
    figures.draw_path(ax, [_circle_case(*c) for c in cases])
    assert len(ax.child_axes) == (1 if zoomed else 0)
    if zoomed:
        (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
        (a0, a1), (b0, b1) = ax.child_axes[0].get_xlim(), ax.child_axes[0].get_ylim()
        assert x0 < a0 < a1 < x1 and y0 < b0 < b1 < y1
        assert figures.INSET_SIDE * (x1 - x0) >= figures.MIN_ZOOM * (a1 - a0)


def test_the_track_error_axis_spans_the_run_when_a_case_diverged_early(tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = CliRunner().invoke(app, ["bench", "--duration", "0.3", "-p", "afc.c=1.3", "--disturbances", "none",
                                      "--out", str(out)])
    assert result.exit_code == 0, result.output
    cases = figures.load_cases(out)
    afc = next(c for c in cases if c.controller == "afc")
    assert afc.record["stable"] is False and afc.time_s[-1] < 0.1  # its series ends where it diverged
    from matplotlib.figure import Figure

    ax = Figure().add_subplot()
    figures.draw_error(ax, sorted(cases, key=lambda c: c.controller))  # the diverged case first
    assert ax.get_xlim() == (0.0, 0.3)


def test_a_report_says_the_settings_its_cases_share_away_from_the_papers() -> None:
    """(A lab arm's report looked like the paper's: nothing said which sensors and drive it had.)"""
    from afc_mujoco.paper.bench import field_scenarios

    records = [paper_record(r) for r in run_scenarios(field_scenarios("afc,pd", "none", [
        "sensors=lab", "duration_s=0.05"])).results]
    assert figures.held_settings(records) == (
        "duration_s=0.05, sensors.angle=encoder, sensors.velocity=difference, sensors.acceleration=lowpass, "
        "sensors.torque_noise_nm=0.02, sensors.torque_bias_nm=0.02, sensors.torque_order=1, sensors.delay_periods=1, "
        "actuator.current_limit_a=50, actuator.kt_error=-0.1, actuator.current_lag_s=0.000159155")
    (default,) = run_scenarios(field_scenarios("pd", "none", [])).results  # the paper's settings
    assert figures.held_settings([paper_record(default)]) == ""
