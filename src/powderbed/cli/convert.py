"""`powderbed convert`: translate a particle file between formats (always through SI units)."""

from __future__ import annotations

from pathlib import Path

import click

_AXES = "xyz"


def _periodic_flags(text: str) -> list[bool]:
    """'y' -> [False, True, False]; 'none' -> all False; 'xy' -> [True, True, False]."""
    key = text.strip().lower()
    if key == "none":
        return [False, False, False]
    if not key or any(c not in _AXES for c in key):
        raise click.BadParameter(f"{text!r}: give the periodic axes, e.g. y, xy, xyz, or none", param_hint="--periodic")
    return [axis in key for axis in _AXES]


@click.command("convert")
@click.argument("input_path", metavar="IN", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.argument("output_path", metavar="OUT", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--from", "source_format", default=None,
              help="Input format: hdf5, lammps, mercurydpm, yade, xyz, table, vtk (default: detected).")
@click.option("--to", "target_format", default=None,
              help="Output format: hdf5, lammps, mercurydpm, yade, xyz, table, vtk (default: from OUT's extension).")
@click.option("--units", default=None,
              help="Length unit of IN: m, mm, um, ... or metres per unit (default: as the file declares, else m).")
@click.option("--box", nargs=6, type=float, default=None, metavar="X0 Y0 Z0 X1 Y1 Z1",
              help="Box corners in IN's length unit (--units); replaces the file's box or supplies a missing one.")
@click.option("--periodic", default=None, metavar="AXES",
              help="Periodic axes of the box, e.g. y, xy, none (default: the file's; with --box: y).")
@click.option("--timestep", type=int, default=None,
              help="Frame of a multi-frame IN: LAMMPS TIMESTEP value, else 0-based index (default: last).")
@click.option("--columns", default=None, metavar="NAMES",
              help="Table columns in order, comma separated, '-' to skip: e.g. id,x,y,z,r,- (tables only).")
def convert(input_path, output_path, source_format, target_format, units, box, periodic, timestep, columns) -> None:
    """Convert the particle file IN to OUT (lengths converted to SI metres).

    \b
    Examples:
      powderbed convert layer.dump layer.h5
      powderbed convert yade_export.txt layer.vtu --from yade --units mm --box 0 0 0 10 1 1
      powderbed convert spheres.csv layer.dump --columns x,y,z,r --units um
    """
    from powderbed.errors import reported_errors
    from powderbed.io import Box, read_frame, write_frame
    from powderbed.io.units import length_scale

    flags = _periodic_flags(periodic) if periodic is not None else None
    options = {} if columns is None else {"columns": columns}
    with reported_errors():
        box_si = None
        if box is not None:
            scale = length_scale(units)
            box_si = Box([v * scale for v in box[:3]], [v * scale for v in box[3:]],
                         flags if flags is not None else [False, True, False])
        frame = read_frame(input_path, format=source_format, units=units, box=box_si, timestep=timestep, **options)
        if flags is not None and box_si is None:
            frame.box = Box(frame.box.lo, frame.box.hi, flags)
            frame.validate()  # an axis made open must still hold every centre
        written = write_frame(frame, output_path, format=target_format)
    # a powderbed file records its provenance as a string ("source" of a simulate run), a reader as a dict
    source = frame.metadata.get("source")
    source = source if isinstance(source, dict) else {}
    lo, hi = frame.box.lo * 1e3, frame.box.hi * 1e3
    periodic_axes = "".join(a for a, p in zip(_AXES, frame.box.periodic) if p) or "none"
    click.echo(f"read {len(frame)} particles from {input_path} ({source.get('format', 'hdf5')}"
               + (f", frame {source['frames_in_file']} of {source['frames_in_file']}" if timestep is None and source.get("frames_in_file", 1) > 1 else "")
               + ")")
    click.echo(f"  box [{lo[0]:.6g}, {hi[0]:.6g}] x [{lo[1]:.6g}, {hi[1]:.6g}] x [{lo[2]:.6g}, {hi[2]:.6g}] mm, "
               f"periodic: {periodic_axes}" + (" (bounding box of the spheres: pass --box to set it)" if "box_from" in frame.metadata and box_si is None else ""))
    if units is None and source.get("format") not in (None, "hdf5") and len(frame) and frame.radii.max() > 1e-2:
        click.echo(f"warning: radii up to {frame.radii.max():.3g} m; if {input_path.name} is not in metres, "
                   "pass --units (e.g. --units um)", err=True)
    click.echo(f"wrote {written}")
