"""layers.csv's provenance columns and the report's software table, from constructed summary.json files."""

from __future__ import annotations

import json
from pathlib import Path

from powderbed.study.report import _software_html
from powderbed.study.tables import LayerResult, StudyResults, layer_rows

CPU = "Test CPU @ 1 GHz"


def _origin(commit: str | None, dirty: bool | None) -> dict:
    return {"powderbed_version": "0.1.0", "commit": commit, "dirty": dirty, "python": "3.11.9",
            "libraries": {"numpy": "2.1.0", "numba": "0.60.0"}, "platform": "Linux", "cpu": CPU, "cpu_count": 2}


def _layer(tmp_path: Path, name: str, summary: dict | None) -> LayerResult:
    run = tmp_path / name
    (run / "analysis").mkdir(parents=True)
    if summary is not None:
        (run / "summary.json").write_text(json.dumps(summary))
    return LayerResult(name=name, gamma_mJ_m2=0.0, bond_number=0.0, seed=int(name[-1]), record={},
                       global_metrics={"phi_mean": 0.5}, strips=[], directory=run / "analysis", swept={})


def _results(tmp_path: Path) -> StudyResults:
    a, b = "a" * 40, "b" * 40
    layers = [
        _layer(tmp_path, "g0_s1", {"threads": 1, "particle_steps_per_s": 2.5e6, "provenance": _origin(a, False)}),
        _layer(tmp_path, "g0_s2", {"threads": 2, "provenance": _origin(a, False),
                                   "provenance_at_finish": _origin(b, True)}),
        _layer(tmp_path, "g0_s3", {"threads": 1, "provenance": _origin(b, True)}),
        _layer(tmp_path, "g0_s4", {"threads": 1}),  # a run from before powderbed recorded provenance
        _layer(tmp_path, "g0_s5", None),
    ]
    return StudyResults(study_dir=tmp_path, study={"reference_diameter_um": 39.0, "layers": []}, layers=layers)


def test_layer_rows_carry_the_commit_dirty_flag_threads_and_cpu(tmp_path):
    rows = {row["layer"]: row for row in layer_rows(_results(tmp_path))}
    first = rows["g0_s1"]
    assert first["commit"] == "a" * 12 and first["dirty"] is False and first["cpu"] == CPU
    assert first["threads"] == 1 and first["particle_steps_per_s"] == 2.5e6
    assert first["software_changed_on_resume"] is False
    assert rows["g0_s2"]["commit"] == "a" * 12 and rows["g0_s2"]["software_changed_on_resume"] is True
    assert rows["g0_s3"]["dirty"] is True
    assert rows["g0_s4"]["commit"] == "" and rows["g0_s4"]["dirty"] == "" and rows["g0_s4"]["threads"] == 1
    assert rows["g0_s5"]["commit"] == "" and rows["g0_s5"]["threads"] != rows["g0_s5"]["threads"]  # NaN


def test_report_groups_layers_by_software_and_names_the_exceptions(tmp_path):
    page = _software_html(_results(tmp_path))
    assert page.count("<tr>") == 1 + 2  # header + one row per (commit, dirty, versions, CPU)
    assert "<td>g0_s1, g0_s2</td>" in page and "<td>g0_s3</td>" in page
    assert "numba 0.60.0, numpy 2.1.0" in page and f"{CPU} (2 cores)" in page
    assert "Resumed with other software than they started with" in page and "g0_s2." in page
    assert "Not recorded" in page and "g0_s4, g0_s5" in page


def test_layer_code_note_says_whether_the_commits_share_the_layer_code(tmp_path, monkeypatch):
    from powderbed import provenance
    from powderbed.study.report import layer_code_note

    results = _results(tmp_path)
    monkeypatch.setattr(provenance, "layer_code_changes", lambda first, other, engine: [])
    assert "2 commits made these layers" in layer_code_note(results) and "is the same in all of them" in layer_code_note(results)
    monkeypatch.setattr(provenance, "layer_code_changes", lambda first, other, engine: ["src/powderbed/engine/laws.py"])
    assert f"differs from {'a' * 12} in: {'b' * 12} (src/powderbed/engine/laws.py)" in layer_code_note(results)
    monkeypatch.setattr(provenance, "layer_code_changes", lambda first, other, engine: None)
    assert f"cannot compare {'b' * 12}" in layer_code_note(results)
    one = StudyResults(study_dir=tmp_path, study={}, layers=results.layers[:1])
    assert layer_code_note(one) == ""


def test_report_names_the_cpu_target_where_it_was_recorded(tmp_path):
    origin = {**_origin("c" * 40, False), "cpu_target": "znver4"}
    layers = [_layer(tmp_path, "g0_s1", {"threads": 2, "provenance": origin})]
    page = _software_html(StudyResults(study_dir=tmp_path, study={"reference_diameter_um": 39.0, "layers": []},
                                       layers=layers))
    assert f"{CPU} (2 cores, target znver4)" in page
