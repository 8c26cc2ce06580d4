"""What a sweep tells its user: progress counted alike on a resume, figures that show every swept
controller (or say, in the figure and on the terminal, what they leave out)."""

from __future__ import annotations

import io

import pytest
from rich.console import Console

from afc_mujoco.sweep.executors import run_batch
from afc_mujoco.sweep.figures import _axis_label, _held, default_figures, left_out
from afc_mujoco.sweep.progress import PlainProgress, RichProgress
from afc_mujoco.sweep.run import SweepInterrupted, run_sweep
from afc_mujoco.sweep.spec import FigureSpec, build_spec

GRID = ["afc.c=0.5,0.8,1.5", "disturbance=none,torque", "payload_mass_kg=0.1,0.4", "duration_s=0.3"]


class Reporting:
    """A local executor that reports each batch's arm-steps, and stops (Ctrl-C) before batch `stop`."""

    name, workers = "local", 1

    def __init__(self, stop: int | None = None) -> None:
        self.stop = stop

    def run(self, batches, on_result, progress=None):
        for k, batch in enumerate(batches):
            if k == self.stop:
                raise KeyboardInterrupt
            results = run_batch(batch)
            progress(batch.arm_steps)
            on_result(batch, results)


def test_a_resumed_sweep_counts_batches_scenarios_and_arm_steps_of_the_whole_sweep(tmp_path):
    spec = build_spec(params=GRID)  # 12 scenarios of 300 steps in 4 batches of 3
    with pytest.raises(SweepInterrupted):
        run_sweep(spec, tmp_path, executor=Reporting(stop=2), batch_size=3, draw=False)
    log = io.StringIO()
    run_sweep(None, tmp_path, executor=Reporting(), resume=True, draw=False, progress=PlainProgress(log))
    lines = log.getvalue().splitlines()
    assert lines[0] == ("sweep: 6 of 12 scenarios to run, in 2 of 4 batches, 1,800 of 3,600 arm-steps, local executor, "
                        "1 worker")
    assert lines[1].startswith("sweep: 3/4 batches, 9/12 scenarios, 75 %, ")
    assert lines[2].startswith("sweep: 4/4 batches, 12/12 scenarios, 100 %, ")


def test_the_progress_bar_of_a_resumed_sweep_starts_where_it_stopped(tmp_path):
    bar = RichProgress(Console(file=io.StringIO()))
    bar.start(arm_steps=3600, arm_steps_done=1800, scenarios=12, scenarios_done=6, batches=4, batches_done=2,
              executor="local", workers=1)
    (task,) = bar.progress.tasks
    assert (task.completed, task.total, task.fields["scenarios"], task.fields["percent"]) == (1800, 3600, "6/12", 50)
    bar.advance(1790)
    assert task.fields["percent"] == 99  # rounded down: 100 % is the end
    bar.advance(10)
    assert task.fields["percent"] == 100
    bar.close()


ROWS = [{"controller": c, "afc.c": a, "tdc.c": t, "timestep_s": h, "stable": True, "mean_error_m": 1e-3}
        for c, a, t in (("afc", 0.5, None), ("afc", 0.8, None), ("tdc", None, 0.5), ("pd", None, None))
        for h in (0.001, 0.002)]


def test_default_figures_show_every_swept_controller():
    figures = default_figures(ROWS, ["controller", "timestep_s", "afc.c", "tdc.c"])
    assert figures == FigureSpec(heatmaps=(("timestep_s", "afc.c"), ("timestep_s", "tdc.c")), lines=("timestep_s",))


def test_default_figures_pair_only_parameters_that_apply_together():
    """(Two grids, AFC over afc.c and PD over pd.kp, drew no default figure but the note "no heatmap_afc.c_pd.kp.png:
    heat map: no scenario has both 'afc.c' and 'pd.kp'", which nobody had asked for.)"""
    rows = [*({"controller": "afc", "afc.c": c, "pd.kp": None} for c in (0.5, 0.8)),
            *({"controller": "pd", "afc.c": None, "pd.kp": k} for k in (500, 750))]
    assert default_figures(rows, ["controller", "afc.c", "pd.kp"]) == FigureSpec(lines=("afc.c", "pd.kp"))
    rows = [{**row, "payload_mass_kg": m} for row in rows for m in (0.1, 0.4)]
    assert default_figures(rows, ["controller", "payload_mass_kg", "afc.c", "pd.kp"]) == FigureSpec(
        heatmaps=(("payload_mass_kg", "afc.c"), ("payload_mass_kg", "pd.kp")))


def test_what_a_figure_leaves_out_is_said_with_the_figure_that_would_show_it():
    assert left_out(ROWS, ("afc.c", "timestep_s")) == ("2 scenarios of tdc (afc.c does not apply to them; see tdc.c); "
                                                       "2 scenarios of pd (afc.c does not apply to them)")
    assert left_out(ROWS, ("timestep_s",)) is None


def test_the_sweep_command_says_what_its_figures_leave_out(run_cli, tmp_path):
    pytest.importorskip("matplotlib")
    code, out, _ = run_cli("sweep", "-p", "controller=afc,pd", "-p", "afc.c=0.5,0.8", "-p", "timestep_s=0.001,0.002",
                           "-p", "duration_s=0.05", "--workers", "1", "--out", str(tmp_path))
    assert code == 0
    assert "wrote " + str(tmp_path / "figures" / "heatmap_timestep_s_afc.c.png") in out
    assert "wrote " + str(tmp_path / "figures" / "line_timestep_s.png") in out  # where PD is shown
    assert "heatmap_timestep_s_afc.c.png leaves out 2 scenarios of pd (afc.c does not apply to them)" in out


def test_a_sweep_with_no_stable_scenario_still_draws_its_line_plot(run_cli, tmp_path):
    pytest.importorskip("matplotlib")
    code, out, err = run_cli("sweep", "-p", "afc.c=1.3,1.5", "-p", "duration_s=0.3", "--workers", "1",
                             "--out", str(tmp_path))
    assert code == 0 and "0 stable, 2 unstable" in out and "Traceback" not in err
    assert (tmp_path / "figures" / "line_afc.c.png").is_file() and (tmp_path / "timings.json").is_file()


@pytest.mark.parametrize(("args", "message"), [
    (["-p", "controller=afc,pd", "-p", "afc.c=0.5,0.8", "-p", "pd.kp=1,2", "--heatmap", "afc.c,pd.kp"],
     "heat map: no scenario has both 'afc.c' and 'pd.kp'"),
    (["-p", "afc.c=0.5,0.8", "--heatmap", "afc.c,pd.kp"], "heat map: 'pd.kp' is not swept (swept: afc.c)"),
    (["-p", "afc.c=0.5,0.8", "--line", "payload_mass_kg"], "line plot: 'payload_mass_kg' is not swept"),
])
def test_a_figure_the_sweep_cannot_draw_is_refused_before_it_runs(run_cli, tmp_path, args, message):
    out = tmp_path / "sweep"
    code, _, err = run_cli("sweep", *args, "-p", "duration_s=0.05", "--workers", "1", "--out", str(out))
    assert code == 2 and err.startswith(f"afc-mujoco: error: the figure asked for cannot be drawn: {message}")
    assert len(err.splitlines()) == 1 and not out.exists()
    code, _, err = run_cli("sweep", *args, "-p", "duration_s=0.05", "--workers", "1", "--out", str(out),
                           "--no-figures")
    assert code == 0 and (out / "results.json").is_file()  # without figures, nothing to refuse


def test_figures_over_a_swept_vector_parameter_are_drawn_and_checked(tmp_path):
    """A vector parameter (lists in results.json and plan.json) is a line's or a panel's value, or a heat map's
    axis: drawn, and checked before a resumed sweep runs (it was a traceback after the whole sweep had run)."""
    pytest.importorskip("matplotlib")
    params = ["disturbance=torque", "torque.torque_nm=5;2,3;4", "afc.c=0.5,0.7", "duration_s=0.2"]
    outcome = run_sweep(build_spec(params=params), tmp_path, executor=Reporting())
    assert [p.name for p in outcome.figures] == ["line_afc.c.png"] and outcome.figure_notes == ()
    pair = FigureSpec(heatmaps=(("afc.c", "torque.torque_nm"),))
    outcome = run_sweep(None, tmp_path, executor=Reporting(), resume=True, figures=pair)
    assert [p.name for p in outcome.figures] == ["heatmap_afc.c_torque.torque_nm.png"] and outcome.figure_notes == ()


def test_the_eta_and_the_rate_leave_out_what_came_before_the_first_steps(monkeypatch):
    """Workers' start and the loop's compiling come before the first steps: the ETA and the rate count from those
    (a sweep that compiled for a minute said 'ETA 119 s' a second before it ended); small rates are not zero."""
    import types

    from afc_mujoco.sweep import progress as progress_module
    from afc_mujoco.sweep.progress import rate_text

    clock = [0.0]
    monkeypatch.setattr(progress_module, "time", types.SimpleNamespace(perf_counter=lambda: clock[0]))
    log = io.StringIO()
    plain = PlainProgress(log, every_s=1e9)
    plain.start(arm_steps=4000, arm_steps_done=0, scenarios=4, scenarios_done=0, batches=4, batches_done=0,
                executor="local", workers=1)
    for now in (60.0, 61.0):  # the first steps come back after a minute of compiling, the next a second later
        clock[0] = now
        plain.advance(1000)
        plain.batch_done(1)
    assert log.getvalue().splitlines()[1:] == ["sweep: 1/4 batches, 1/4 scenarios, 25 %, 60 s elapsed",
                                               "sweep: 2/4 batches, 2/4 scenarios, 50 %, 61 s elapsed, ETA 2 s"]
    assert (rate_text(1.234e6), rate_text(4.1e3), rate_text(950.0)) == (
        "1.23 M arm-steps/s", "4.1 k arm-steps/s", "950 arm-steps/s")


def test_plain_progress_says_100_percent_only_at_the_end():
    """(A batch still running at 99.6 % of the arm-steps showed '7/8 batches, ..., 100 %'.)"""
    log = io.StringIO()
    plain = PlainProgress(log, every_s=1e9)
    plain.start(arm_steps=1000, arm_steps_done=0, scenarios=8, scenarios_done=0, batches=8, batches_done=0,
                executor="local", workers=2)
    plain.advance(996)
    plain.batch_done(7)
    plain.advance(4)
    plain.batch_done(1)
    lines = log.getvalue().splitlines()[1:]
    assert lines[0].startswith("sweep: 1/8 batches, 7/8 scenarios, 99 %, ") and ", 100 %, " in lines[1], lines


def test_sweep_figures_say_what_their_scenarios_share_and_the_axes_units():
    """(A heat map over timestep_s and afc.c said nothing of its torque disturbance or duration; pd.kp's axis had
    no unit.) The title names the controller, the disturbance and any other setting held away from its default."""
    rows = [{**point, "stable": True, "mean_error_m": 1e-3}
            for point in build_spec(params=["afc.c=0.5,0.8", "timestep_s=0.001,0.002", "disturbance=torque",
                                            "duration_s=2"]).points()]
    assert _held(rows, ["afc.c", "timestep_s"]) == "controller=afc, disturbance=torque, duration_s=2"
    assert (_axis_label("pd.kp"), _axis_label("afc.c"), _axis_label("timestep_s")) == ("pd.kp [N m/rad]", "afc.c",
                                                                                        "timestep_s")
