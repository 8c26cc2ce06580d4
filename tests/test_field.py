"""Every registered part, as the registry lists it, reaches results, recordings and figures.

New controllers and disturbances are tested here without a new test: the parametrisation is the
registry itself (as Gymnasium's environment tests are).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from afc_mujoco.controllers import CONTROLLERS
from afc_mujoco.disturbances import DISTURBANCES
from afc_mujoco.recording import RECORDING_FILE, documented_paths, read_recording
from afc_mujoco.sim.scenario import Scenario, SimulationSettings
from afc_mujoco.sweep.parameters import parameters

FIELD = ",".join(CONTROLLERS.names())
CASES = ",".join(("none", *DISTURBANCES.names()))


@pytest.fixture(scope="module")
def field_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """bench over every registered controller and disturbance, 0.3 s, with its recording."""
    from typer.testing import CliRunner

    from afc_mujoco.cli.app import app

    out = tmp_path_factory.mktemp("field")
    result = CliRunner().invoke(app, ["bench", "--controllers", FIELD, "--disturbances", CASES, "--duration", "0.3",
                                      "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out


def test_every_part_is_in_the_results(field_run: Path) -> None:
    cases = json.loads((field_run / "results.json").read_text())["cases"]
    assert {c["controller"] for c in cases} == set(CONTROLLERS.names())
    assert {c["disturbance"] for c in cases} == {"none", *DISTURBANCES.names()}
    for case in cases:
        cls = CONTROLLERS.get(case["controller"])
        assert set(case["parameters"]["gains"]) == {p.name for p in _fields(cls.parameters)}
        for kind, values in case["parameters"]["disturbances"].items():
            assert set(values) == {p.name for p in _fields(DISTURBANCES.get(kind))}


def test_every_part_is_in_the_recording_with_its_documented_entities(field_run: Path) -> None:
    contents = read_recording(field_run / RECORDING_FILE)
    settings = SimulationSettings(duration_s=0.3)
    for name in CONTROLLERS.names():
        for kind in ("none", *DISTURBANCES.names()):
            disturbances = () if kind == "none" else (DISTURBANCES.get(kind)(),)
            scenario = Scenario(controller=CONTROLLERS.get(name).parameters(), disturbances=disturbances,
                                simulation=settings)
            for path in documented_paths(scenario):
                assert path in contents.entity_paths, path


def test_controllers_have_distinct_colours_and_labels() -> None:
    classes = list(CONTROLLERS)
    assert len({c.color for c in classes}) == len(classes)
    assert len({c.label for c in classes}) == len(classes)


def test_every_part_parameter_is_a_sweep_parameter() -> None:
    table = parameters()
    for cls in CONTROLLERS:
        for field in _fields(cls.parameters):
            assert f"{cls.name}.{field.name}" in table
    for kind in DISTURBANCES:
        for field in _fields(kind):
            assert f"{kind.name}.{field.name}" in table


def test_report_draws_every_controller(field_run: Path) -> None:
    pytest.importorskip("matplotlib")
    from afc_mujoco.recording.figures import write_report

    report = write_report(field_run, field_run / "figures")
    names = {p.name for p in report.written}
    for kind in ("none", *DISTURBANCES.names()):
        assert f"path_{kind}.png" in names and f"track_error_{kind}.png" in names
    table = (field_run / "figures" / "table.md").read_text()
    for name in CONTROLLERS.names():
        assert f"| {name} |" in table


def _fields(cls: type) -> list:
    import dataclasses

    return list(dataclasses.fields(cls))
