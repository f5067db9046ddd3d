"""A miniature study run end to end with the real simulation and analysis.

One study (three tiny layers, gamma = 0, 0.25, 0.5 mJ/m2) is shared by every test of this module.
It is killed (SIGKILL) right after its first layer finishes, rerun and
interrupted (SIGINT) during the second layer, then rerun to the end: only the
missing layers run, the interrupted one from its checkpoint. The tests then
check the tables, the figures, the report (also in headless chromium), the
`report` command and the refusal of a changed configuration.
"""

from __future__ import annotations

import base64
import csv
import json
import os
import re
import shutil
import signal
import subprocess
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import matplotlib.image
import numpy as np
import pytest
from click.testing import CliRunner

from powderbed import __version__
from powderbed.cli import main
from powderbed.materials import GRAVITY
from powderbed.provenance import source_commit
from powderbed.study.config import load_study
from powderbed.study.figures import FIGURES
from powderbed.study.runner import StudyError, run_study

from miniature_study import STUDY_COMMAND, miniature_study

GAMMAS = (0.0, 0.25, 0.5)
MINI_STUDY = miniature_study("miniature study", GAMMAS)
N_STRIPS = 4


def _chromium() -> str | None:
    for candidate in ("chromium", "chromium-browser", "/usr/bin/chromium"):
        path = shutil.which(candidate)
        if path:
            return path
    return None


def _wait_for(condition, process: subprocess.Popen, what: str, timeout: float = 600) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert process.poll() is None, f"the study ended before {what}:\n" + process.stdout.read().decode()
        assert time.monotonic() < deadline, f"timed out waiting until {what}"
        time.sleep(0.05)


def _log_rows(layer_dir: Path) -> int:
    log = layer_dir / "log.csv"
    return len(log.read_text().splitlines()) - 1 if log.is_file() else 0


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """The miniature study, run three times.

    1. killed by SIGKILL as soon as its first layer is done;
    2. rerun, and interrupted (SIGINT, as Ctrl-C) while the second layer simulates;
    3. rerun to the end.
    """
    root = tmp_path_factory.mktemp("study")
    study_file = root / "mini.toml"
    study_file.write_text(MINI_STUDY)
    out = root / "out"
    layers = out / "layers"
    first_layer = layers / "g0.5_s1" / "layer.json"  # layers start by decreasing gamma

    killed = subprocess.Popen([*STUDY_COMMAND, str(study_file), "-o", str(out), "--workers", "1"],
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    _wait_for(lambda: first_layer.is_file() and json.loads(first_layer.read_text())["status"] == "done",
              killed, "its first layer was done")
    killed.send_signal(signal.SIGKILL)
    killed.wait(30)
    killed.stdout.close()
    done_after_kill = {path.parent.name for path in layers.glob("*/layer.json")
                       if json.loads(path.read_text())["status"] == "done"}
    first_record = json.loads(first_layer.read_text())
    first_final_mtime = (first_layer.parent / "final.h5").stat().st_mtime_ns

    # SIGINT as a terminal's Ctrl-C delivers it (a shell may have started pytest with it ignored)
    interrupted = subprocess.Popen([*STUDY_COMMAND, str(study_file), "-o", str(out), "--workers", "1"],
                                   stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                   preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    _wait_for(lambda: _log_rows(layers / "g0.25_s1") >= 3, interrupted, "the second layer simulated")
    interrupted.send_signal(signal.SIGINT)
    interrupted_output = interrupted.communicate(timeout=120)[0].decode()
    checkpointed = (layers / "g0.25_s1" / "checkpoint.h5").is_file()

    rerun = subprocess.run([*STUDY_COMMAND, str(study_file), "-o", str(out), "--status-every", "1"],
                           capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    return {"file": study_file, "out": out, "rerun": rerun.stdout, "done_after_kill": done_after_kill,
            "first_record": first_record, "first_final_mtime": first_final_mtime,
            "interrupted_rc": interrupted.returncode, "interrupted_output": interrupted_output,
            "checkpointed": checkpointed}


def test_rerun_after_a_kill_completes_only_the_missing_layers(study):
    out = study["out"]
    assert study["done_after_kill"] == {"g0.5_s1"}
    assert "2 layer(s) run, 1 already done" in study["rerun"]
    # the finished layer was neither simulated nor analysed again
    first = out / "layers" / "g0.5_s1"
    assert json.loads((first / "layer.json").read_text()) == study["first_record"]
    assert (first / "final.h5").stat().st_mtime_ns == study["first_final_mtime"]
    for name in ("g0.25_s1", "g0_s1"):
        record = json.loads((out / "layers" / name / "layer.json").read_text())
        assert record["status"] == "done"
        assert not (out / "layers" / name / "checkpoint.h5").exists()
    # the study ends by printing where its report is
    assert study["rerun"].strip().splitlines()[-1] == f"report: {out / 'report.html'}"


def test_a_study_logging_to_a_file_reports_its_progress_in_lines(study):
    # the output is a pipe, not a terminal: a status line every --status-every seconds
    lines = re.findall(r"^\d\d:\d\d:\d\d \d+ done, \d+ running, \d+ waiting.*study ETA \S+$", study["rerun"], re.M)
    assert lines, study["rerun"]
    assert any(re.search(r"g0(\.25)?_s1 (deposition|spreading|relaxation|simulating|analysing) t = ", line)
               for line in lines), lines


def test_ctrl_c_checkpoints_the_running_layer_and_the_rerun_resumes_it(study):
    assert study["interrupted_rc"] == 130
    assert "rerun the same command to resume" in " ".join(study["interrupted_output"].split())
    assert study["checkpointed"]
    assert "layer g0.25_s1: simulation resumed from its checkpoint" in study["rerun"]
    assert "layer g0_s1: simulation started" in study["rerun"]


def test_layers_table_has_a_row_per_layer_with_bond_numbers_and_metrics(study):
    with (study["out"] / "layers.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [float(row["gamma_mJ_m2"]) for row in rows] == list(GAMMAS)
    plan = load_study(study["file"])
    rho, d_ref = plan.density_kg_m3, plan.reference_diameter_m
    for row, gamma in zip(rows, GAMMAS):
        # Bo = 36 gamma / (rho_p d_ref^2 g), d_ref the PSD's untruncated number-mean
        assert float(row["bond_number"]) == pytest.approx(36 * gamma * 1e-3 / (rho * d_ref**2 * GRAVITY), rel=1e-9)
        assert float(row["d_ref_um"]) == pytest.approx(d_ref * 1e6, rel=1e-9)
        assert int(row["seed"]) == 1
        assert int(row["n_particles_layer"]) > 0
        assert float(row["wall_s"]) > 0
        assert 0.0 < float(row["phi"]) < 0.75
        assert float(row["Sq"]) >= float(row["Sa"]) > 0.0  # Sq >= Sa for any surface (Jensen)
        assert row["commit"] == (source_commit()["commit"] or "")[:12] and row["cpu"]  # the software that made it
    for column in ("Ssk", "Sku", "Qk_std", "Qk_skew", "Qpk_std", "Qpk_skew", "E_Lambda", "lambda_ml",
                   "lambda_fit", "simulation_wall_s", "analysis_wall_s"):
        assert column in rows[0]


def test_strip_table_covers_the_window_for_every_layer(study):
    with (study["out"] / "strips.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == len(GAMMAS) * N_STRIPS
    for gamma in GAMMAS:
        strips = [row for row in rows if float(row["gamma_mJ_m2"]) == gamma]
        x0 = [float(row["x0_mm"]) for row in strips]
        x1 = [float(row["x1_mm"]) for row in strips]
        assert x0 == pytest.approx([0.1, 0.3, 0.5, 0.7]) and x1 == pytest.approx([0.3, 0.5, 0.7, 0.9])
        assert all("phi" in row and "Sa" in row for row in strips)


def test_every_figure_is_a_valid_png_and_svg(study):
    figures = study["out"] / "figures"
    for name, *_ in FIGURES:
        png = (figures / f"{name}.png").read_bytes()
        assert png[:8] == b"\x89PNG\r\n\x1a\n", name
        image = matplotlib.image.imread(figures / f"{name}.png")
        assert image.shape[0] > 200 and image.shape[1] > 300, name
        assert np.ptp(image[..., :3]) > 0.5, f"{name} is blank"
        root = ET.parse(figures / f"{name}.svg").getroot()
        assert root.tag.endswith("svg"), name


def test_report_embeds_every_figure_and_the_study_parameters(study):
    out = study["out"]
    page = (out / "report.html").read_text()
    for name, title, *_ in FIGURES:
        match = re.search(rf'<img data-figure="{name}" alt="[^"]*" src="data:image/png;base64,([^"]+)"', page)
        assert match, name
        assert base64.b64decode(match.group(1)) == (out / "figures" / f"{name}.png").read_bytes()
        assert f'href="figures/{name}.svg"' in page
    assert f"powderbed {__version__}" in page
    assert "[base.overrides]" in page and '"geometry.length_mm" = 1.0' in page  # the study file itself
    assert "d_ref = 39.08 µm" in page
    assert '<table id="software-table">' in page
    assert page.count("<tr>") >= 1 + len(GAMMAS)


def test_markdown_summary_holds_the_layer_scatter_trend_and_software_tables(study):
    page = (study["out"] / "summary.md").read_text()
    assert page.startswith("# miniature study\n") and "- 3 layers: gamma = 0, 0.25, 0.5 mJ/m^2" in page
    layers = page.split("## Layers")[1].split("##")[0]
    assert [line.split("|")[1].strip() for line in layers.splitlines() if line.startswith("| g")] == \
        ["g0_s1", "g0.25_s1", "g0.5_s1"]
    trends = page.split("## Trends with Bo")[1].split("##")[0]
    assert re.search(r"^\| phi_mean \| 3 \| 0 → 271 \|", trends, re.M), trends
    assert "No Bo of this study has 2 seeds." in page
    software = page.split("## Software and machine")[1]
    assert (source_commit()["commit"] or "not a git checkout")[:12] in software
    for name, *_ in FIGURES:
        assert f"(figures/{name}.png)" in page


def test_report_renders_its_figures_in_headless_chromium(study, tmp_path):
    browser = _chromium()
    if browser is None:
        pytest.skip("chromium is not installed (apt-get install chromium; .ci/run installs it)")
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp_path / 'profile'}", "--window-size=1280,1600"]
    url = (study["out"] / "report.html").resolve().as_uri()
    dom = subprocess.run([browser, *flags, "--dump-dom", url], capture_output=True, text=True, timeout=120).stdout
    body = re.search(r"<body([^>]*)>", dom)
    assert body, "chromium returned no page"
    attributes = dict(re.findall(r'(data-[a-z-]+)="([^"]*)"', body.group(1)))
    assert attributes.get("data-images-loaded") == str(len(FIGURES)), attributes
    assert attributes.get("data-images-broken") == "0", attributes
    assert int(attributes["data-page-height"]) > 300 * len(FIGURES)  # every figure took its room

    shot = tmp_path / "report.png"
    subprocess.run([browser, *flags, f"--screenshot={shot}", url], capture_output=True, timeout=120)
    image = matplotlib.image.imread(shot)
    assert image.shape[:2] == (1600, 1280)
    assert np.ptp(image[..., :3]) > 0.5  # not a blank page


def test_report_command_rerenders_from_stored_results_only(study, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(study["out"], copy)
    shutil.rmtree(copy / "figures")
    (copy / "report.html").unlink()
    (copy / "layers.csv").unlink()
    finals = {p: p.stat().st_mtime_ns for p in copy.glob("layers/*/final.h5")}
    result = CliRunner().invoke(main, ["report", str(copy)])
    assert result.exit_code == 0, result.output
    assert result.output.strip() == f"report: {copy / 'report.html'}"
    assert (copy / "report.html").is_file() and (copy / "layers.csv").is_file()
    assert sorted(p.stem for p in (copy / "figures").glob("*.png")) == sorted(name for name, *_ in FIGURES)
    assert {p: p.stat().st_mtime_ns for p in copy.glob("layers/*/final.h5")} == finals
    # the re-rendered figures are byte for byte the study's own (no date, fixed SVG ids): a committed
    # study re-rendered in place leaves its figures unchanged
    for name, *_ in FIGURES:
        for suffix in (".png", ".svg"):
            assert (copy / "figures" / f"{name}{suffix}").read_bytes() == \
                (study["out"] / "figures" / f"{name}{suffix}").read_bytes(), name + suffix
    assert not list((copy / "figures").glob(".*.tmp"))  # written atomically, no temporary left


def test_partial_report_of_a_running_study_covers_the_finished_layers_and_names_the_others(study, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(study["out"], copy)
    shutil.rmtree(copy / "layers" / "g0_s1" / "analysis")  # as while its simulation still runs
    refused = CliRunner().invoke(main, ["report", str(copy)])
    assert refused.exit_code == 2 and "g0_s1" in refused.output and "--partial" in refused.output
    result = CliRunner().invoke(main, ["report", str(copy), "--partial"])
    assert result.exit_code == 0, result.output
    page = (copy / "report.html").read_text()
    assert "Partial report: 2 of 3 layers have finished. Not yet in the tables, figures and trends: g0_s1." in page
    with (copy / "layers.csv").open() as handle:
        assert [row["layer"] for row in csv.DictReader(handle)] == ["g0.25_s1", "g0.5_s1"]
    assert sorted(p.stem for p in (copy / "figures").glob("*.png")) == sorted(name for name, *_ in FIGURES)
    both = CliRunner().invoke(main, ["report", str(copy), "--partial", "--export", str(tmp_path / "out")])
    assert both.exit_code == 2 and "--export copies a finished study" in both.output
    for layer in ("g0.25_s1", "g0.5_s1"):
        shutil.rmtree(copy / "layers" / layer / "analysis")
    nothing = CliRunner().invoke(main, ["report", str(copy), "--partial"])
    assert nothing.exit_code == 2 and "no layer has finished its analysis yet" in nothing.output


def test_exported_results_hold_no_particle_file_and_rerender_the_same_tables(study, tmp_path):
    example = tmp_path / "example"
    example.mkdir()
    (example / "README.md").write_text("kept\n")
    result = CliRunner().invoke(main, ["report", str(study["out"]), "--export", str(example)])
    assert result.exit_code == 0, result.output
    assert (example / "README.md").read_text() == "kept\n"
    files = [p for p in example.rglob("*") if p.is_file()]
    assert not [p for p in files if p.suffix in (".h5", ".vtu", ".pvd") or "snapshots" in p.parts]
    assert (example / "layers.csv").read_text() == (study["out"] / "layers.csv").read_text()
    assert (example / "strips.csv").read_text() == (study["out"] / "strips.csv").read_text()
    # re-rendered from the exported folder alone: the same tables, every figure, the report
    for name in ("layers.csv", "strips.csv", "report.html"):
        (example / name).unlink()
    shutil.rmtree(example / "figures")
    result = CliRunner().invoke(main, ["report", str(example)])
    assert result.exit_code == 0, result.output
    assert (example / "layers.csv").read_text() == (study["out"] / "layers.csv").read_text()
    assert sorted(p.stem for p in (example / "figures").glob("*.png")) == sorted(name for name, *_ in FIGURES)
    assert (example / "report.html").stat().st_size > 10_000


def test_exported_height_map_is_the_block_mean_of_the_full_one(tmp_path):
    from powderbed.study.export import reduced_height_map
    z = np.arange(7 * 5, dtype=np.float32).reshape(7, 5)
    z[0, 0] = np.nan  # an empty grid point
    np.savez(tmp_path / "full.npz", z_m=z, x0_m=0.0, y0_m=0.0, dx_m=1e-6, dy_m=1e-6)
    assert reduced_height_map(tmp_path / "full.npz", tmp_path / "small.npz", max_points=6) == 2
    with np.load(tmp_path / "small.npz") as data:
        assert data["z_m"].shape == (3, 2) and float(data["dx_m"]) == 2e-6 and int(data["reduced_by"]) == 2
        assert data["z_m"][0, 0] == pytest.approx(np.mean([1.0, 5.0, 6.0]))  # the NaN left out
        assert data["z_m"][2, 1] == pytest.approx(np.mean([22.0, 23.0, 27.0, 28.0]))
    assert reduced_height_map(tmp_path / "full.npz", tmp_path / "same.npz", max_points=35) == 1
    # a reduced map reduced again (an exported folder exported again) records the factor from the full grid
    assert reduced_height_map(tmp_path / "small.npz", tmp_path / "smaller.npz", max_points=1) == 2
    with np.load(tmp_path / "smaller.npz") as data:
        assert data["z_m"].shape == (1, 1) and float(data["dx_m"]) == 4e-6 and int(data["reduced_by"]) == 4
    assert reduced_height_map(tmp_path / "small.npz", tmp_path / "copy.npz", max_points=35) == 1
    with np.load(tmp_path / "copy.npz") as data:
        assert int(data["reduced_by"]) == 2 and data["z_m"].shape == (3, 2)


def test_an_exported_folder_exports_again(study, tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    assert CliRunner().invoke(main, ["report", str(study["out"]), "--export", str(first)]).exit_code == 0
    result = CliRunner().invoke(main, ["report", str(first), "--export", str(second)])
    assert result.exit_code == 0, result.output
    assert (second / "layers.csv").read_text() == (first / "layers.csv").read_text()


def test_export_onto_the_study_itself_is_refused(study):
    result = CliRunner().invoke(main, ["report", str(study["out"]), "--export", str(study["out"])])
    assert result.exit_code != 0 and "is the study folder itself" in result.output


def test_report_of_a_directory_without_a_study_is_one_clear_error(tmp_path):
    result = CliRunner().invoke(main, ["report", str(tmp_path)])
    assert result.exit_code == 2
    assert "is not a study directory" in result.output and "Traceback" not in result.output


def test_changed_config_is_refused_unless_forced(study, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(study["out"], copy)
    changed_sim = tmp_path / "sim.toml"
    changed_sim.write_text(MINI_STUDY.replace('"phases.end_time_s" = 0.03', '"phases.end_time_s" = 0.031'))
    records = {p: p.read_text() for p in copy.glob("layers/*/layer.json")}
    with pytest.raises(StudyError, match=r"g0_s1 \(scenario config changed\).*--force"):
        run_study(load_study(changed_sim), copy)
    assert {p: p.read_text() for p in copy.glob("layers/*/layer.json")} == records  # nothing ran

    changed_analysis = tmp_path / "analysis.toml"
    changed_analysis.write_text(MINI_STUDY.replace("grid_um = 2.0", "grid_um = 4.0"))
    result = CliRunner().invoke(main, ["study", str(changed_analysis), "-o", str(copy)])
    assert result.exit_code == 2 and "analysis options changed" in result.output

    # forced, an analysis change re-analyses the stored layers without simulating them again
    finals = {p: p.stat().st_mtime_ns for p in copy.glob("layers/*/final.h5")}
    outcome = run_study(load_study(changed_analysis), copy, force=True)
    assert sorted(outcome["ran"]) == ["g0.25_s1", "g0.5_s1", "g0_s1"]
    assert {p: p.stat().st_mtime_ns for p in copy.glob("layers/*/final.h5")} == finals
    metrics = json.loads((copy / "layers" / "g0_s1" / "analysis" / "metrics.json").read_text())
    assert metrics["options"]["grid_um"] == 4.0
    assert os.path.getsize(copy / "layers" / "g0_s1" / "analysis" / "height_map.npz") > 0
