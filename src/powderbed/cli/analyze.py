"""`powderbed analyze`: every SPEC 4 layer metric of one particle configuration."""

from __future__ import annotations

from pathlib import Path

import click
from pydantic import ValidationError


def _options_error(exc: ValidationError) -> str:
    from powderbed.analysis.layer import AnalysisOptions
    from powderbed.errors import format_validation_error

    return format_validation_error(exc, "analysis options", AnalysisOptions,
                                   key_name=lambda key: "--" + key.replace("_", "-"))


@click.command("analyze")
@click.argument("input_path", metavar="INPUT", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("-o", "--output", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="Folder for metrics.json/csv, strips.csv, distributions.npz, height_map.npz, figures/.")
@click.option("--from", "--format", "file_format", default=None,
              help="Input format, the names `convert --from` takes (default: detected from the file).")
@click.option("--units", default=None,
              help="Length unit of the file: m, mm, um, ... or metres per unit "
                   "(default: as the file declares, else m).")
@click.option("--box", nargs=6, type=float, default=None, metavar="X0 Y0 Z0 X1 Y1 Z1",
              help="Box corners in the unit given by --units (metres without it), periodic in y; "
                   "replaces the file's box.")
@click.option("--window-x-mm", nargs=2, type=float, default=None,
              help="Analysis window along x (mm) [default: (0, 0.7 L) of the spreading run the file records "
                   "(slice length L), else 0 7].")
@click.option("--strip-length-mm", type=float, default=None,
              help="Strip length along x (mm) [default: L / 10 of the recorded spreading run, else 1].")
@click.option("--grid-um", type=float, default=1.0, show_default=True, help="Height-map grid spacing (um).")
@click.option("--h-ref", type=click.Choice(["mean", "gap", "max"]), default="mean", show_default=True,
              help="Top of the packing boxes of phi: each region's mean surface height (SPEC 4.1), the tool gap, "
                   "or the maximum surface height (phi_mean and phi_gap are always reported too).")
@click.option("--gap-um", type=float, default=None,
              help="Tool gap H (um) of phi_gap and --h-ref gap [default: the gap_um the file records, else 100].")
@click.option("--margin-um", type=float, default=200.0, show_default=True,
              help="Band outside the window in x whose particles are tessellated (um).")
@click.option("--substrate-z-um", type=float, default=0.0, show_default=True, help="Substrate height (um).")
@click.option("--extra-iso", is_flag=True, help="Also compute Sdq, Sdr, Sal, Str with surfalize.")
@click.option("--no-figures", is_flag=True, help="Skip the PNG figures.")
@click.option("--force", is_flag=True, help="Replace the results of an earlier analysis in the output folder.")
def analyze(input_path, out_dir, file_format, units, box, window_x_mm, strip_length_mm, grid_um, h_ref, gap_um,
            margin_um, substrate_z_um, extra_iso, no_figures, force) -> None:
    """Analyse the deposited layer in INPUT (SPEC.md 4): packing fraction, roughness, Q_k, Dirichlet energy.

    \b
    Example:
      powderbed analyze runs/quick/final.h5 -o runs/quick/analysis
      powderbed analyze layer.dump -o out --units um --box 0 0 0 10000 1000 2000 --window-x-mm 0.5 6.5

    For the output of `powderbed simulate` the window and strips default to what a study
    uses for that run: (0, 0.7 L) and L / 10 for its slice length L.
    """
    from powderbed.analysis.defaults import options_for
    from powderbed.analysis.layer import analyze_layer, write_layer_analysis
    from powderbed.analysis.profile import WINDOW_FILL_WARNING
    from powderbed.errors import reported_errors
    from powderbed.io import Box, read_frame
    from powderbed.io.units import length_scale

    if (out_dir / "metrics.json").exists() and not force:
        raise click.UsageError(f"{out_dir} already holds an analysis (metrics.json); replace it with --force "
                               "or choose another -o")
    try:
        box_si = None
        if box is not None:
            scale = length_scale(units)
            box_si = Box(lo=[v * scale for v in box[:3]], hi=[v * scale for v in box[3:]],
                         periodic=[False, True, False])
        frame = read_frame(input_path, format=file_format, units=units, box=box_si)
    except (ValueError, OSError) as exc:
        raise click.UsageError(f"cannot read {input_path}: {exc}") from None
    try:
        opts, source = options_for(frame, window_x_mm=window_x_mm, strip_length_mm=strip_length_mm, grid_um=grid_um,
                                   h_ref=h_ref, gap_um=gap_um, margin_um=margin_um, substrate_z_um=substrate_z_um,
                                   include_extra_iso=extra_iso)
    except ValidationError as exc:
        raise click.UsageError(_options_error(exc)) from None
    if window_x_mm is None:
        click.echo(f"window x = {opts.window_x_mm[0]:g}-{opts.window_x_mm[1]:g} mm (from {source}; "
                   "--window-x-mm to change)")
    with reported_errors():
        out_dir.mkdir(parents=True, exist_ok=True)  # a bad output path fails now, not after the analysis
    try:
        res = analyze_layer(frame, opts)
    except ValueError as exc:
        raise click.UsageError(f"{input_path}: {exc}") from None
    with reported_errors():
        written = write_layer_analysis(res, out_dir, figures=not no_figures)
    g = res.global_metrics
    click.echo(f"{input_path}: {g['n_particles']} particles, {g['n_triangles']} triangles in x = "
               f"{opts.window_x_mm[0]:g}-{opts.window_x_mm[1]:g} mm")
    click.echo(f"  phi = {g['phi']:.4f} (h_ref {opts.h_ref}, {g['h_ref_um']:.1f} um; phi_mean = {g['phi_mean']:.4f}, "
               f"phi_gap = {g['phi_gap']:.4f}), Sa = {g['Sa']:.2f} um, "
               f"Sq = {g['Sq']:.2f} um, Ssk = {g['Ssk']:.3f}, Sku = {g['Sku']:.3f}")
    if g["window_fill"] < WINDOW_FILL_WARNING:
        click.echo(f"  warning: the layer fills only {g['window_fill']:.0%} of the window (bins of "
                   f"{opts.fill_bin_um:g} um with under {opts.fill_min_coverage:.0%} covered substrate are bare): "
                   "the window statistics mix layer and bare substrate")
    click.echo(f"  Q_k std = {g['Qk_std']:.3f}, skew = {g['Qk_skew']:.3f}; E_Lambda = {g['E_Lambda']:.1f}, "
               f"lambda_ml = {g['lambda_ml']:.3f}")
    click.echo(f"results in {out_dir}/ ({', '.join(sorted(written))})")
