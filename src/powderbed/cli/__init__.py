"""The `powderbed` command line. Each subcommand lives in its own module and registers here."""

from __future__ import annotations

import importlib

import click

from powderbed import __version__

# (module, attribute): each module defines one click command or group.
_SUBCOMMANDS = [
    ("powderbed.cli.demo", "demo"),
    ("powderbed.cli.simulate", "simulate"),
    ("powderbed.cli.config", "config"),
    ("powderbed.cli.analyze", "analyze"),
    ("powderbed.cli.convert", "convert"),
    ("powderbed.cli.study", "study"),
    ("powderbed.cli.report", "report"),
    ("powderbed.cli.repose", "repose"),
]


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="powderbed")
def main() -> None:
    """powderbed: simulate cohesive powder spreading (DEM) and characterise the deposited layer."""


for _module, _attr in _SUBCOMMANDS:
    main.add_command(getattr(importlib.import_module(_module), _attr))
