"""bench/run_phases.py: a run's wall time per phase from its log, checked on logs with known rates."""

import csv
import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
import run_phases  # noqa: E402

COLUMNS = ("step", "time_s", "phase", "n_particles", "wall_s")
DT = 0.05 / 500 * (1 - 1e-4)  # s per step: 500 steps per row, the log times drifting below 0.05 k as in a run


def _write_log(run: Path, rates: dict[str, float], counts: dict[str, int], summary_wall=None) -> Path:
    """A log with rows every 0.05 s: deposition to 0.2 s, spreading to 0.4 s, relaxation to 0.5 s,
    each phase at a constant particle count and particle-steps/s (``counts``, ``rates``)."""
    run.mkdir(parents=True)
    rows, wall, step = [], 0.0, 0
    phases = [("deposition", 4), ("spreading", 4), ("relaxation", 2)]
    rows.append({"step": 0, "time_s": 0.0, "phase": "deposition", "n_particles": counts["deposition"], "wall_s": 0.0})
    for name, n_rows in phases:
        for _ in range(n_rows):
            step += 500
            wall += 500 * counts[name] / rates[name]
            rows.append({"step": step, "time_s": step * DT, "phase": name, "n_particles": counts[name],
                         "wall_s": wall})
    with (run / "log.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    if summary_wall is not None:
        (run / "summary.json").write_text(json.dumps({"wall_time_s": summary_wall}))
    return run


def test_each_phase_gets_its_own_rate_and_the_whole_run_adds_up(tmp_path):
    # constant counts within each phase, so the trapezoid is exact (the change of count falls in
    # the first interval of a phase, whose later row sets both its phase and, here, its count)
    counts = {"deposition": 1000, "spreading": 1000, "relaxation": 1000}
    rates = {"deposition": 2e6, "spreading": 1e6, "relaxation": 4e6}
    run = _write_log(tmp_path / "a", rates, counts, summary_wall=123.0)
    records = run_phases.profile(run)
    by_phase = {r["phase"]: r for r in records}
    assert [r["phase"] for r in records] == ["deposition", "spreading", "relaxation", "whole run"]
    for name, rate in rates.items():
        assert by_phase[name]["particle_steps_per_s"] == pytest.approx(rate, rel=1e-12)
    assert by_phase["deposition"]["t_start_s"] == 0.0 and by_phase["deposition"]["t_end_s"] == pytest.approx(0.2, rel=1e-3)
    assert by_phase["spreading"]["steps"] == 2000
    assert by_phase["relaxation"]["wall_s"] == pytest.approx(2 * 500 * 1000 / 4e6)
    whole = by_phase["whole run"]
    assert whole["wall_s"] == pytest.approx(sum(by_phase[n]["wall_s"] for n in rates))
    assert whole["particle_steps"] == pytest.approx(5000 * 1000)
    assert whole["summary_wall_time_s"] == 123.0


def test_bins_cut_the_phases_and_a_second_run_gives_the_ratio(tmp_path):
    counts = {"deposition": 800, "spreading": 800, "relaxation": 800}
    fast = _write_log(tmp_path / "fast", {"deposition": 4e6, "spreading": 2e6, "relaxation": 8e6}, counts)
    slow = _write_log(tmp_path / "slow", {"deposition": 2e6, "spreading": 1e6, "relaxation": 2e6}, counts)
    records = run_phases.profile(fast, bin_s=0.1, against=slow)
    # the bins cut at the log rows nearest the bin edges, never leaving an empty segment
    assert [r["phase"] for r in records[:-1]] == ["deposition", "deposition", "spreading", "spreading", "relaxation"]
    assert [r["t_start_s"] for r in records[:-1]] == pytest.approx([0, 0.1, 0.2, 0.3, 0.4], abs=1e-3)
    assert [r["t_end_s"] for r in records[:-1]] == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5], abs=1e-3)
    assert all(r["steps"] == 1000 for r in records[:-1])
    ratios = [r["wall_ratio_against_over_this"] for r in records[:-1]]
    assert ratios == pytest.approx([2, 2, 2, 2, 4], rel=1e-12)
    whole = records[-1]
    assert whole["wall_ratio_against_over_this"] == pytest.approx(whole["against_wall_s"] / whole["wall_s"])


def test_a_run_still_going_is_compared_with_the_same_part_of_the_other(tmp_path):
    counts = {"deposition": 500, "spreading": 500, "relaxation": 500}
    done = _write_log(tmp_path / "done", {"deposition": 1e6, "spreading": 1e6, "relaxation": 1e6}, counts)
    going = _write_log(tmp_path / "going", {"deposition": 2e6, "spreading": 2e6, "relaxation": 2e6}, counts)
    lines = (going / "log.csv").read_text().splitlines()
    (going / "log.csv").write_text("\n".join(lines[:5]) + "\n")  # the header and the rows to t = 0.15 s
    whole = run_phases.profile(going, against=done)[-1]
    assert whole["t_end_s"] == pytest.approx(0.15, rel=1e-3)
    assert whole["wall_ratio_against_over_this"] == pytest.approx(2.0, rel=1e-12)


def test_the_markdown_table_and_the_figure_are_written(tmp_path, capsys):
    counts = {"deposition": 300, "spreading": 200, "relaxation": 100}
    run = _write_log(tmp_path / "r", {"deposition": 1e6, "spreading": 1e6, "relaxation": 1e6}, counts)
    out = tmp_path / "p.jsonl"
    fig = tmp_path / "rate.png"
    run_phases.main([str(run), "--markdown", "-o", str(out), "--figure", str(fig)])
    table = capsys.readouterr().out
    assert "| spreading | 0.2-0.4 |" in table and "| whole run |" in table
    assert "{" not in table  # the JSON lines go to the file only
    assert len(out.read_text().splitlines()) == 4
    assert fig.stat().st_size > 1000


def test_bad_inputs_name_the_problem(tmp_path, capsys):
    with pytest.raises(SystemExit, match="no log.csv"):
        run_phases.profile(tmp_path)
    (tmp_path / "log.csv").write_text("step,time_s\n0,0\n")
    with pytest.raises(SystemExit, match="phase, n_particles, wall_s are missing"):
        run_phases.profile(tmp_path)
    (tmp_path / "log.csv").write_text("step,time_s,phase,n_particles,wall_s\n0,0,deposition,5,0\n")
    with pytest.raises(SystemExit, match="1 log row"):
        run_phases.profile(tmp_path)
    with pytest.raises(SystemExit):
        run_phases.main([str(tmp_path), "--bin", "0"])
    assert "--bin 0.0 must be a positive time" in capsys.readouterr().err
