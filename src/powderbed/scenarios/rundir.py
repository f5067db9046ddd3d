"""The run directory: which files a run made, and whether a directory holds a new, unfinished or finished run.

Every engine writes the same layout (``config.toml``, ``log.csv``, ``final.h5``,
``final.vtu``, ``summary.json``, optional ``snapshots/``; the native engine's checkpoint
``checkpoint.h5``, LAMMPS's ``lammps/`` folder with its restart files) and records each
file in ``manifest.json`` *before* writing it.  The manifest is what makes ``--force`` safe:
it removes exactly the files (and the folders) the run made, never a user's own file in the
same directory, and a file of a name the run would write that the manifest does not list
stops the run instead of being overwritten.

States of a directory:

* *new*: no manifest (it may hold unrelated files);
* *unfinished*: a manifest but no ``summary.json``: continue with ``resume`` (``--resume``);
* *finished*: ``summary.json`` written (last, atomically) by the run.

A directory written by powderbed before the manifest existed counts as a run when it holds
``config.toml`` beside ``summary.json`` (finished) or beside the engine's checkpoint (unfinished).
"""

from __future__ import annotations

import csv
import fnmatch
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from powderbed.atomic import disk_errors, remove_stale_temporaries, write_json, write_text
from powderbed.provenance import provenance

if TYPE_CHECKING:
    from powderbed.config import ScenarioConfig

MANIFEST = "manifest.json"
CONFIG = "config.toml"
LOG = "log.csv"
FINAL = "final.h5"
FINAL_VTK = "final.vtu"
SUMMARY = "summary.json"
SNAPSHOTS = "snapshots"
#: files an interrupted run of each engine resumes from (relative to the run directory)
CHECKPOINTS: dict[str, tuple[str, ...]] = {
    "native": ("checkpoint.h5",),
    "lammps": ("lammps/restart.a", "lammps/restart.b"),
}
#: files every run writes, whatever its engine
RUN_FILES = (CONFIG, LOG, FINAL, FINAL_VTK, SUMMARY)
#: the manifest's format name
FORMAT = "powderbed.run"


class RunDirError(RuntimeError):
    """The run directory's state forbids the requested action (finished run, missing checkpoint, foreign file)."""

    bad_input = True


def checkpoint_files(engine: str) -> tuple[str, ...]:
    """Files (relative to the run directory) an interrupted run of ``engine`` resumes from."""
    if engine not in CHECKPOINTS:
        raise ValueError(f"unknown engine {engine!r}: one of {', '.join(CHECKPOINTS)}")
    return CHECKPOINTS[engine]


@dataclass
class Manifest:
    """What a run made: files (relative paths), glob patterns of files its engine names itself, and
    the folders it created."""

    engine: str
    files: list[str] = field(default_factory=list)
    patterns: list[str] = field(default_factory=list)
    directories: list[str] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"format": FORMAT, "version": 1, "engine": self.engine, "files": sorted(self.files),
                "patterns": sorted(self.patterns), "directories": sorted(self.directories)}

    @classmethod
    def from_dict(cls, data: dict) -> "Manifest":
        return cls(engine=str(data.get("engine", "native")), files=list(data.get("files", [])),
                   patterns=list(data.get("patterns", [])), directories=list(data.get("directories", [])))

    def owns(self, relative: str) -> bool:
        return relative in self.files or any(fnmatch.fnmatchcase(relative, p) for p in self.patterns)


class RunDir:
    """One run directory and its manifest.

    ``RunDir(path, engine)``; :meth:`prepare` decides new / resume / finished (and clears a
    forced one), :meth:`start` writes the config of a new run, :meth:`record` lists a file
    before it is written, :meth:`write_summary` marks the run finished.
    """

    def __init__(self, path: str | os.PathLike, engine: str = "native"):
        self.path = Path(path)
        self.engine = engine
        checkpoint_files(engine)  # a known engine
        self._manifest: Manifest | None = None

    # ---- paths -----------------------------------------------------------
    def __truediv__(self, name: str) -> Path:
        return self.path / name

    @property
    def manifest_path(self) -> Path:
        return self.path / MANIFEST

    @property
    def checkpoints(self) -> list[Path]:
        """This engine's checkpoint files (they may not exist)."""
        return [self.path / name for name in checkpoint_files(self.engine)]

    # ---- state -----------------------------------------------------------
    def manifest(self) -> Manifest | None:
        """The stored manifest, None when the directory holds none."""
        if self._manifest is None and self.manifest_path.is_file():
            try:
                data = json.loads(self.manifest_path.read_text())
            except (OSError, ValueError) as exc:
                raise RunDirError(f"{self.manifest_path} is unreadable ({exc}); it lists the files of the run "
                                  "in this directory: restore it or choose another directory") from None
            if not isinstance(data, dict) or data.get("format") != FORMAT:
                raise RunDirError(f"{self.manifest_path} is not a powderbed run manifest; choose another directory")
            self._manifest = Manifest.from_dict(data)
        return self._manifest

    def _legacy(self) -> bool:
        """A run written before manifests existed: its config beside its summary or its checkpoint."""
        if self.manifest() is not None or not (self.path / CONFIG).is_file():
            return False
        return (self.path / SUMMARY).is_file() or any(path.is_file() for path in self.checkpoints)

    def is_finished(self) -> bool:
        return (self.path / SUMMARY).is_file() and (self.manifest() is not None or self._legacy())

    def is_started(self) -> bool:
        return self.manifest() is not None or self._legacy()

    def prepare(self, resume: bool, force: bool) -> str:
        """What to do: ``"new"``, ``"resume"`` or ``"finished"`` (resume of a finished run).

        A new run over a run (finished or not) needs ``force``, which removes that run's
        files first; an unfinished run is continued with ``resume``.  Stale temporary files
        of killed writers are removed when resuming.

        Raises RunDirError when the state forbids the action, or when a file the run would
        write exists but was not made by a run.
        """
        if resume:
            if self.is_finished():
                return "finished"
            if not self.is_started():
                raise RunDirError(f"{self.path} holds no run to resume (no {MANIFEST}); start one with -o")
            self.remove_stale_temporaries()
            return "resume"
        if self.is_started() and not force:
            if self.is_finished():
                raise RunDirError(f"{self.path} holds a finished run; overwrite it with --force")
            raise RunDirError(f"{self.path} holds an unfinished run; continue it with --resume or overwrite it "
                              "with --force")
        if self.is_started():
            self.clear()
        self._refuse_foreign_files()
        return "new"

    def _refuse_foreign_files(self) -> None:
        """A new run must not overwrite a file it did not make."""
        names = [*RUN_FILES, MANIFEST, *checkpoint_files(self.engine)]
        foreign = [name for name in names if (self.path / name).exists()]
        if foreign:
            raise RunDirError(f"{self.path / foreign[0]} exists but no powderbed run in {self.path} made it "
                              f"(no {MANIFEST} lists it); a run never overwrites such files, even with --force: "
                              "move it away or choose another output directory")

    # ---- recording and writing --------------------------------------------
    def _save_manifest(self) -> None:
        write_json(self.manifest_path, self._manifest.to_dict())

    def start(self, cfg: ScenarioConfig) -> None:
        """Create the directory of a new run, its manifest and its ``config.toml``."""
        self.path.mkdir(parents=True, exist_ok=True)
        self._manifest = self.manifest() or self._new_manifest()  # kept when restarting from t = 0
        self.record(CONFIG)
        write_text(self.path / CONFIG, cfg.to_toml())

    def _new_manifest(self) -> Manifest:
        """A manifest for a directory that has none: empty, or listing what a run from before manifests made."""
        manifest = Manifest(engine=self.engine)
        if self._legacy():
            manifest.files = [p.relative_to(self.path).as_posix() for p in self.owned_files()]
        return manifest

    def record_folder(self, name: str) -> Path:
        """Create the folder ``name`` (relative) and the folders above it, recording those that are new."""
        self.record(f"{name}/")
        return self.path / name

    def record(self, *names: str, patterns: tuple[str, ...] = ()) -> None:
        """List files (relative paths, or glob patterns of files the engine names) before writing them.

        Folders on their way that do not exist yet are created and recorded too; a name
        ending in ``/`` is such a folder alone.  Raises RunDirError for an existing file that
        the run did not make: it is never overwritten.
        """
        manifest = self.manifest()
        if manifest is None:  # a run prepared elsewhere, or by an older powderbed
            self.path.mkdir(parents=True, exist_ok=True)
            manifest = self._manifest = self._new_manifest()
        for name in names:
            if not name.endswith("/") and (self.path / name).exists() and not manifest.owns(name):
                raise RunDirError(f"{self.path / name} exists but the run in {self.path} did not make it (its "
                                  f"{MANIFEST} does not list it); a run never overwrites such files: move it away "
                                  "or choose another output directory")
        changed = False
        for name in [*names, *patterns]:
            parent = Path(name) if name.endswith("/") else Path(name).parent
            for folder in reversed([parent, *parent.parents]):
                folder_name = folder.as_posix()
                if folder_name in ("", ".") or (self.path / folder).is_dir():
                    continue
                (self.path / folder).mkdir()
                manifest.directories.append(folder_name)
                changed = True
        for name in names:
            if name not in manifest.files and not name.endswith("/"):
                manifest.files.append(name)
                changed = True
        for pattern in patterns:
            if pattern not in manifest.patterns:
                manifest.patterns.append(pattern)
                changed = True
        if changed or not self.manifest_path.exists():
            self._save_manifest()

    def write_summary(self, summary: dict[str, Any]) -> dict[str, Any]:
        """Write ``summary.json`` (last, atomically: it marks the run finished) and drop the checkpoints."""
        self.record(SUMMARY)
        write_json(self.path / SUMMARY, summary)
        for path in self.checkpoints:
            path.unlink(missing_ok=True)
        return summary

    def summary(self) -> dict[str, Any]:
        """The stored summary of a finished run."""
        return json.loads((self.path / SUMMARY).read_text())

    def config_for_run(self, cfg: ScenarioConfig | None, action: str, runner: str) -> ScenarioConfig:
        """The config a run uses: the stored one when resuming (``cfg`` must then be None or equal)."""
        from powderbed.config import ConfigError, load_config

        if action == "resume":
            stored = load_config(self.path / CONFIG)
            if cfg is not None and cfg != stored:
                raise ConfigError(f"the config differs from the one stored in {self.path / CONFIG}; "
                                  f"resume with that config (or none) or start afresh with --force")
            cfg = stored
        if cfg is None:
            raise ConfigError(f"{runner} needs a config unless it resumes a run")
        return cfg

    # ---- removal -----------------------------------------------------------
    def owned_files(self) -> list[Path]:
        """Existing files this run made (by its manifest; a legacy run: the files of the common layout)."""
        manifest = self.manifest()
        if manifest is None:
            if not self._legacy():
                return []
            manifest = Manifest(engine=self.engine, files=[*RUN_FILES, *checkpoint_files(self.engine)],
                                patterns=[f"{SNAPSHOTS}/snapshot_*.h5", f"{SNAPSHOTS}/particles_*.vtu",
                                          f"{SNAPSHOTS}/particles.pvd"])
        found = [self.path / name for name in manifest.files if (self.path / name).is_file()]
        for pattern in manifest.patterns:
            found += [p for p in self.path.glob(pattern) if p.is_file() and p not in found]
        return found

    def clear(self) -> None:
        """Remove what the run made: its files, its stale temporary files, then its folders if empty."""
        manifest = self.manifest()
        folders = sorted({self.path / d for d in (manifest.directories if manifest else [])} | {self.path},
                         key=lambda p: -len(p.parts))
        for path in self.owned_files():
            path.unlink()
        for folder in folders:
            remove_stale_temporaries(folder)
        self.manifest_path.unlink(missing_ok=True)
        for folder in folders:
            if folder != self.path and folder.is_dir() and not any(folder.iterdir()):
                folder.rmdir()
        self._manifest = None

    def remove_stale_temporaries(self) -> list[Path]:
        """Temporary files left by a killed writer in the run's folders (removed); returns them."""
        manifest = self.manifest()
        folders = [self.path] + [self.path / d for d in (manifest.directories if manifest else [])]
        if (self.path / SNAPSHOTS).is_dir() and self.path / SNAPSHOTS not in folders:
            folders.append(self.path / SNAPSHOTS)
        return [p for folder in folders for p in remove_stale_temporaries(folder)]



def _provenance_entries(metadata: dict) -> dict[str, Any]:
    """``provenance``: the software and machine the run started with (None for a run started before
    powderbed recorded it); ``provenance_at_finish`` as well when a resumed run finished with another
    commit, a changed checkout, other library versions or on another machine or CPU target (which can
    round differently). The threading layer is not compared: it changes the speed, not the result."""
    started = metadata.get("provenance")
    now = provenance()
    entries: dict[str, Any] = {"provenance": started}
    if _without_layer(started) != _without_layer(now):
        entries["provenance_at_finish"] = now
    return entries


def _without_layer(origin: dict | None) -> dict | None:
    return None if origin is None else {k: v for k, v in origin.items() if k != "threading_layer"}


def run_summary(cfg: ScenarioConfig, metadata: dict, *, n_particles: int, removed: int, steps: int, dt: float,
                wall_s: float, particle_steps: float, blade_x_m: float, threads: int,
                files: dict[str, str] | None = None, **extra: Any) -> dict[str, Any]:
    """The ``summary.json`` of a finished run: the same keys whatever the engine, plus the engine's ``extra``.

    ``metadata``: the run's provenance (``run_metadata``: seed, Bo, d_ref, version, PSD sample);
    ``particle_steps``: particles x steps summed over the run (for the throughput);
    ``blade_x_m``: the blade's front face at the end; ``threads``: the most threads (native engine,
    at the initial particle count) or MPI ranks (LAMMPS) the run used; ``files``: more files than the
    common ones.
    """
    material = cfg.material.to_material()
    r_min = 0.5e-6 * metadata["psd_sample"]["d_min_um"]  # the smallest particle generated, which set dt
    return {
        "n_particles_initial": metadata["psd_sample"]["count"],
        "n_particles": n_particles,
        "removed_count": removed,
        "steps": steps,
        "simulated_time_s": steps * dt,
        "wall_time_s": wall_s,
        "particle_steps_per_s": particle_steps / wall_s if wall_s > 0 else math.nan,
        "dt_s": dt,
        "dt_over_rayleigh_time": dt / material.rayleigh_time(r_min),
        "dt_over_hertz_contact_time": dt / material.hertz_contact_time(
            r_min, r_min, cfg.phases.blade_velocity_mm_s * 1e-3),
        "blade_x_final_mm": blade_x_m * 1e3,
        "threads": threads,
        **{k: metadata[k] for k in ("seed", "bond_number", "bond_reference_diameter_um", "bond_reference",
                                    "powderbed_version", "psd_sample")},
        **_provenance_entries(metadata),
        **extra,
        "files": {"config": CONFIG, "final": FINAL, "log": LOG,
                  **({"final_vtk": FINAL_VTK} if cfg.output.vtk else {}), **(files or {})},
    }


class RunLog:
    """A run's log.csv with the given ``columns``: one row per log interval. On resume from
    the checkpoint of step ``resume_step`` (-1: a new run) the rows past it are dropped, so
    the resumed run's rows follow on exactly."""

    def __init__(self, path: Path, resume_step: int, columns: tuple[str, ...] | list[str]):
        self.path, self.columns = path, list(columns)
        rows = []
        if resume_step >= 0 and path.exists():
            with path.open(newline="") as f:
                rows = [r for r in csv.DictReader(f) if int(r["step"]) <= resume_step]
        with disk_errors(path), path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.columns)
            writer.writeheader()
            writer.writerows(rows)

    def append(self, row: dict) -> None:
        with disk_errors(self.path), self.path.open("a", newline="") as f:
            csv.DictWriter(f, fieldnames=self.columns).writerow(row)
