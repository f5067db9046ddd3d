"""`powderbed config show` and `powderbed simulate`: round trip and clean failures (exit code 2, no traceback)."""

import pytest
from click.testing import CliRunner

from powderbed.cli import main
from powderbed.config import load_config, preset


@pytest.mark.parametrize("name", ["quick", "medium", "half_width", "reference"])
def test_config_show_prints_a_config_that_loads_back_equal(name, tmp_path):
    result = CliRunner().invoke(main, ["config", "show", "--preset", name])
    assert result.exit_code == 0
    path = tmp_path / "run.toml"
    path.write_text(result.output)
    assert load_config(path) == preset(name)
    assert "# " in result.output.splitlines()[0]


def test_config_check_reports_the_run(tmp_path):
    result = CliRunner().invoke(main, ["config", "check", "reference"])
    assert result.exit_code == 0 and "t = 1.2 s" in result.output


def _simulate(*args):
    return CliRunner().invoke(main, ["simulate", *args])


def test_invalid_config_names_the_key_and_nothing_runs(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[geometry]\ngap_um = -100.0\n")
    run_dir = tmp_path / "run"
    result = _simulate(str(bad), "-o", str(run_dir))
    assert result.exit_code == 2
    assert "geometry.gap_um" in result.output and "greater than 0" in result.output
    assert "Traceback" not in result.output
    assert not run_dir.exists()


def test_bad_override_names_the_key(tmp_path):
    result = _simulate("--preset", "quick", "-o", str(tmp_path / "run"), "--set", "geometry.lenght_mm=3")
    assert result.exit_code == 2
    assert "geometry.lenght_mm" in result.output and "did you mean 'length_mm'" in result.output


def test_finished_run_directory_is_refused_without_force(tmp_path):
    from powderbed.scenarios.rundir import RunDir

    run_dir = tmp_path / "done"
    run = RunDir(run_dir)
    run.start(preset("quick"))
    run.write_summary({})
    result = _simulate("--preset", "quick", "-o", str(run_dir))
    assert result.exit_code == 2 and "finished run" in result.output and "--force" in result.output
    assert (run_dir / "summary.json").read_text() == "{}\n"


def test_resume_without_a_run_and_conflicting_arguments_are_refused(tmp_path):
    result = _simulate("--resume", str(tmp_path / "nothing"))
    assert result.exit_code == 2 and "no run to resume" in result.output
    result = _simulate("--resume", str(tmp_path), "--preset", "quick")
    assert result.exit_code == 2
    result = _simulate("--preset", "quick", "-o", str(tmp_path / "r"), "--ranks", "2")
    assert result.exit_code == 2 and "--engine lammps" in result.output


def test_progress_shows_every_figure_live_and_as_plain_lines():
    import io

    from rich.console import Console

    from powderbed.scenarios.progress import RunProgress

    status = {"phase": "spreading", "step": 10, "end_step": 100, "time_s": 0.25, "end_time_s": 1.5,
              "blade_x_m": 0.5e-3, "n_particles": 1234, "removed": 5, "kinetic_energy_J": 1.5e-12,
              "steps_per_s": 2500.0, "eta_s": 125.0}
    for terminal in (True, False):
        out = io.StringIO()
        with RunProgress("run", console=Console(file=out, force_terminal=terminal, width=200)) as progress:
            progress(status)
        text = out.getvalue()
        for figure in ("0.2500", "1.5000", "spreading", "0.500 mm", "1234", "5 removed", "1.500e-12", "2500",
                       "02:05"):
            assert figure in text, (terminal, figure)
