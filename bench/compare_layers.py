"""Compare the window statistics of studies against a reference-scale study (issue 18).

    python bench/compare_layers.py --reference REF_DIR [REF_DIR ...] \
        --candidate NAME=STUDY_DIR [NAME=STUDY_DIR ...] [--markdown] [-o comparison.jsonl]

Each directory is the output of ``powderbed study`` (its layers.csv and strips.csv), or one
analysed layer of a study (``STUDY/layers/g0.5_s1``). Several
reference directories are pooled (e.g. one per seed). For every gamma present in the reference
and for every statistic of :data:`STATISTICS` the script prints the reference mean over its
layers (seeds), the reference scatter, each candidate's mean, and the candidate's difference
in units of that scatter (|z| <= 1: within the scatter).

The scatter is the sample standard deviation between the reference layers (seeds) when there
are at least 2 of them (``scatter_kind`` = "seeds"); with a single reference layer it is the
strip-to-strip standard deviation of that layer (``scatter_kind`` = "strips", a proxy for the
seed-to-seed scatter of a whole window, which it over-estimates by about sqrt(number of strips)
for independent strips; the output says which was used). ``--scatter-from-candidate`` takes the
sd between the single candidate's seeds instead (``scatter_kind`` = "candidate seeds"): for a
reference with one seed per gamma, e.g. the W = 0.5 mm slice against the medium preset's two seeds.
``--scatter-from-fidelity PRESET`` takes the scatter stored in ``powderbed/presets/fidelity.json`` for that
preset, statistic by statistic (there the sd between the preset's own seeds; ``scatter_kind`` = "fidelity
PRESET"): a seed scale for comparing two single layers, e.g. two variants of one slice with one seed each.
``--pooled`` compares two variants of one slice that both have 2 or more seeds: the scatter is the
standard error of the difference of the two means, s_p sqrt(1/n_ref + 1/n_cand), with s_p the sd pooled
over both variants' seeds (``scatter_kind`` = "pooled seeds", ``dof`` = n_ref + n_cand - 2), so z is
Student's two-sample t.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import statistics
from pathlib import Path

#: the fidelity store in the source tree (``--write-fidelity`` writes it, ``--scatter-from-fidelity`` reads it)
FIDELITY_PATH = Path(__file__).resolve().parents[1] / "src" / "powderbed" / "presets" / "fidelity.json"
#: the window statistics a miniature must reproduce (layers.csv / strips.csv columns)
STATISTICS = ("phi_mean", "phi_gap", "exposed_fraction", "window_fill", "Sa", "Sq", "Ssk", "Sku", "Qk_std",
              "Qk_skew", "Qpk_std", "Qpk_skew", "Lambda_mean")


def _rows(path: Path) -> list[dict]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


def _value(row: dict, key: str) -> float:
    try:
        return float(row[key])
    except (KeyError, ValueError, TypeError):  # missing, empty or null (a non-finite value)
        return math.nan


def load_study(study_dir: Path) -> tuple[list[dict], list[dict]]:
    """(layer rows, strip rows) of a study directory (layers.csv, strips.csv) or of one analysed
    layer of a study (``layers/<name>``: layer.json and analysis/metrics.json, for a study whose
    other layers are still running); a clear error if it is neither."""
    layers, strips = study_dir / "layers.csv", study_dir / "strips.csv"
    if layers.exists():
        layer_rows, strip_rows = _rows(layers), _rows(strips) if strips.exists() else []
        if strip_rows and "gamma_mJ_m2" not in strip_rows[0]:
            # one layer's strips.csv (analysis/) copied next to a study's layers.csv: it has no
            # gamma column, which is unambiguous only while the layers are of one gamma
            gammas = {row.get("gamma_mJ_m2") for row in layer_rows}
            if len(gammas) != 1 or None in gammas:
                raise SystemExit(f"{strips} has no gamma_mJ_m2 column and {layers} holds "
                                 f"{len(gammas)} surface energies: give the study's own strips.csv")
            gamma = gammas.pop()
            strip_rows = [{"gamma_mJ_m2": gamma, **row} for row in strip_rows]
        return layer_rows, strip_rows
    record, metrics = study_dir / "layer.json", study_dir / "analysis" / "metrics.json"
    if record.exists() and metrics.exists():
        gamma = json.loads(record.read_text())["gamma_mJ_m2"]
        data = json.loads(metrics.read_text())
        return ([{"gamma_mJ_m2": gamma, **data["global"]}],
                [{"gamma_mJ_m2": gamma, **strip} for strip in data["strips"]])
    raise SystemExit(f"{study_dir} has no layers.csv and is no analysed study layer: give a finished "
                     "`powderbed study` output directory or one of its analysed layers/<name>")


def fidelity_scatter(preset: str, path: Path | None = None) -> dict[tuple[float, str], float]:
    """{(gamma, statistic): scatter} of ``preset``'s records in fidelity.json (default: the packaged one)."""
    path = path or FIDELITY_PATH
    presets = json.loads(path.read_text())["presets"]
    if preset not in presets:
        raise SystemExit(f"--scatter-from-fidelity {preset!r}: {path} holds no record of that preset "
                         f"(it has {', '.join(sorted(presets))})")
    return {(float(r["gamma_mJ_m2"]), r["statistic"]): float(r["scatter"]) for r in presets[preset]["records"]}


def pooled_standard_error(a: list[float], b: list[float]) -> tuple[float, int]:
    """(s_p sqrt(1/n_a + 1/n_b), degrees of freedom) of two samples of at least 2 values each: the
    standard error of mean(b) - mean(a) with one sd s_p pooled over both samples."""
    dof = len(a) + len(b) - 2
    pooled_var = ((len(a) - 1) * statistics.variance(a) + (len(b) - 1) * statistics.variance(b)) / dof
    return math.sqrt(pooled_var * (1.0 / len(a) + 1.0 / len(b))), dof


def compare(reference: list[Path], candidates: dict[str, list[Path]], scatter_from_candidate: bool = False,
            scatter_table: dict[tuple[float, str], float] | None = None, scatter_name: str = "",
            pooled: bool = False) -> list[dict]:
    """One record per gamma and statistic (see the module docstring). ``scatter_from_candidate``: the
    scatter is the sample sd between the single candidate's layers (seeds) where it has 2 or more
    (``scatter_kind`` "candidate seeds"), for a reference with one layer per gamma, e.g. a wider
    slice with one seed against a preset with two. ``scatter_table``: {(gamma, statistic): scatter}
    (:func:`fidelity_scatter`), used where it has the pair (``scatter_kind`` "fidelity <scatter_name>").
    ``pooled``: the scatter is :func:`pooled_standard_error` of the reference's and the single candidate's
    layers (``scatter_kind`` "pooled seeds", with ``dof``), so z is the two-sample t."""
    if sum((scatter_from_candidate, scatter_table is not None, pooled)) > 1:
        raise SystemExit("give one source of the scatter: the candidate's seeds, fidelity.json or the pooled seeds")
    if (scatter_from_candidate or pooled) and len(candidates) != 1:
        raise SystemExit("the scatter can come from a candidate only when there is exactly one")
    ref_layers, ref_strips = [], []
    for path in reference:
        layers, strips = load_study(path)
        ref_layers += layers
        ref_strips += strips
    cand = {name: [row for path in paths for row in load_study(path)[0]] for name, paths in candidates.items()}
    out = []
    for gamma in sorted({float(r["gamma_mJ_m2"]) for r in ref_layers}):
        ref = [r for r in ref_layers if float(r["gamma_mJ_m2"]) == gamma]
        for key in STATISTICS:
            values = [v for v in (_value(r, key) for r in ref) if math.isfinite(v)]
            if not values:
                continue
            mean = statistics.fmean(values)
            cand_values = {name: [v for v in (_value(r, key) for r in rows if float(r["gamma_mJ_m2"]) == gamma)
                                  if math.isfinite(v)] for name, rows in cand.items()}
            own = next(iter(cand_values.values())) if scatter_from_candidate or pooled else []
            dof = None
            if pooled:
                if len(values) < 2 or len(own) < 2:
                    raise SystemExit(f"--pooled needs 2 or more layers of each variant at gamma = {gamma:g} "
                                     f"({key}: {len(values)} in the reference, {len(own)} in the candidate)")
                (scatter, dof), kind = pooled_standard_error(values, own), "pooled seeds"
            elif scatter_table is not None and (gamma, key) in scatter_table:
                scatter, kind = scatter_table[(gamma, key)], f"fidelity {scatter_name}".rstrip()
            elif len(own) >= 2:
                scatter, kind = statistics.stdev(own), "candidate seeds"
            elif len(values) >= 2:
                scatter, kind = statistics.stdev(values), "seeds"
            else:
                strip_values = [v for v in (_value(s, key) for s in ref_strips if float(s["gamma_mJ_m2"]) == gamma)
                                if math.isfinite(v)]
                scatter = statistics.stdev(strip_values) if len(strip_values) >= 2 else math.nan
                kind = "strips"
            record = {"gamma_mJ_m2": gamma, "statistic": key, "reference_mean": mean, "reference_values": values,
                      "scatter": scatter, "scatter_kind": kind}
            if dof is not None:
                record["dof"] = dof
                record["candidate_values"] = own
            for name, cvals in cand_values.items():
                cmean = statistics.fmean(cvals) if cvals else math.nan
                record[name] = cmean
                if scatter and math.isfinite(scatter):
                    z = (cmean - mean) / scatter
                else:  # no scatter (e.g. window_fill = 1 in every layer): within it only when equal
                    z = 0.0 if cmean == mean else math.nan
                record[f"{name}_z"] = z
            out.append(record)
    return out


def markdown(records: list[dict], names: list[str]) -> str:
    head = "| gamma (mJ/m^2) | statistic | reference | scatter | " + " | ".join(f"{n} (z)" for n in names) + " |"
    lines = [head, "|" + "---|" * (4 + len(names))]
    for r in records:
        cells = [f"{r[n]:.4g} ({r[n + '_z']:+.1f})" if math.isfinite(r[n]) else "-" for n in names]
        kind = r["scatter_kind"] + (f", {r['dof']} dof" if "dof" in r else "")
        lines.append(f"| {r['gamma_mJ_m2']:g} | {r['statistic']} | {r['reference_mean']:.4g} | "
                     f"{r['scatter']:.2g} ({kind}) | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reference", type=Path, nargs="+", required=True, help="reference-scale study directories")
    ap.add_argument("--candidate", nargs="*", default=[], metavar="NAME=DIR[,DIR...]",
                    help="studies to compare (several directories of one candidate separated by commas)")
    ap.add_argument("--markdown", action="store_true", help="print a markdown table instead of JSON lines")
    ap.add_argument("--scatter-from-candidate", action="store_true",
                    help="take the scatter from the single candidate's seeds (a reference with one seed per gamma)")
    ap.add_argument("--scatter-from-fidelity", metavar="PRESET",
                    help="take the scatter of each statistic from fidelity.json's record of PRESET (its seed sd)")
    ap.add_argument("--pooled", action="store_true",
                    help="z is the two-sample t of the single candidate against the reference, both with 2 or more "
                         "seeds: the difference of the means over its standard error with one pooled seed sd")
    ap.add_argument("-o", "--output", type=Path, help="also write the JSON lines to this file")
    ap.add_argument("--write-fidelity", metavar="PRESET",
                    help="store the comparison of the single candidate, which is the preset PRESET, in "
                         "src/powderbed/presets/fidelity.json (shown by the reports of studies of that preset)")
    ap.add_argument("--summary", default="", help="with --write-fidelity: one sentence on what was compared")
    ap.add_argument("--command", action="append", default=[],
                    help="with --write-fidelity: a command that made the data (repeatable)")
    args = ap.parse_args(argv)
    candidates = {}
    for item in args.candidate:
        if "=" not in item:
            ap.error(f"--candidate {item!r}: write NAME=STUDY_DIR")
        name, dirs = item.split("=", 1)
        candidates[name] = [Path(d) for d in dirs.split(",")]
    table = fidelity_scatter(args.scatter_from_fidelity) if args.scatter_from_fidelity else None
    records = compare(args.reference, candidates, args.scatter_from_candidate, table, args.scatter_from_fidelity or "",
                      args.pooled)
    text = "\n".join(json.dumps(r) for r in records)
    if args.output:
        args.output.write_text(text + "\n")
    print(markdown(records, list(candidates)) if args.markdown else text)
    if args.write_fidelity:
        if len(candidates) != 1:
            ap.error("--write-fidelity needs exactly one --candidate (the preset's study)")
        write_fidelity(args.write_fidelity, records, next(iter(candidates)), args.summary, args.command)
    return records


def fidelity_records(records: list[dict], name: str) -> list[dict]:
    """The records of candidate ``name`` as fidelity.json stores them, at the gammas it has layers at
    (a reference may have more, e.g. a whole sweep)."""
    keep = ("gamma_mJ_m2", "statistic", "reference_mean", "reference_values", "scatter", "scatter_kind")
    compared = {r["gamma_mJ_m2"] for r in records if math.isfinite(r[name])}
    return [{**{k: r[k] for k in keep}, "preset": r[name], "z": r[f"{name}_z"]} for r in records
            if r["gamma_mJ_m2"] in compared]


def write_fidelity(preset: str, records: list[dict], name: str, summary: str, commands: list[str]) -> Path:
    """Store the comparison of preset ``preset`` (candidate ``name``) in the packaged fidelity.json."""
    import subprocess

    import powderbed
    from powderbed import atomic

    path = FIDELITY_PATH
    data = json.loads(path.read_text()) if path.exists() else {"presets": {}}
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                            cwd=path.parent).stdout.strip()
    data["presets"][preset] = {
        "summary": summary, "commands": commands,
        "made_with": f"powderbed {powderbed.__version__}, commit {commit or 'unknown'}",
        "records": fidelity_records(records, name),
    }
    atomic.write_text(path, json.dumps(data, indent=1, allow_nan=True) + "\n")
    print(f"written: {path}")
    return path


if __name__ == "__main__":
    main()
