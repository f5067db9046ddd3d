"""Locating the LAMMPS executable and the MPI runtime of the `lammps` and `mpich` wheels.

The PyPI `lammps` wheel ships an `lmp` executable linked against `libmpi.so.12`, which
the `mpich` wheel installs into the virtual environment's `lib` folder, a folder the
dynamic loader does not search. Instead of asking the user to set LD_LIBRARY_PATH,
powderbed runs LAMMPS in a subprocess (`mpiexec -n N lmp -in deck`) whose environment
has that folder prepended.
"""

from __future__ import annotations

import math
import os
import re
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import metadata, util
from pathlib import Path

INSTALL_HINT = "install the optional extra: pip install 'powderbed[lammps]' (the lammps and mpich wheels)"

_LOOP_TIME = re.compile(r"^Loop time of (\S+) on (\d+) procs for (\d+) steps with (\d+) atoms")
_VERSION = re.compile(r"^LAMMPS \((.+)\)")
_TOTAL_WALL = re.compile(r"^Total wall time: (\d+):(\d+):(\d+)")


class LammpsNotAvailable(RuntimeError):
    """The LAMMPS or MPI wheel is missing; the message names the install command."""


class LammpsRunError(RuntimeError):
    """LAMMPS stopped with an error; the message quotes the LAMMPS error line and the log file."""


@dataclass(frozen=True)
class LammpsRuntime:
    """Where the LAMMPS executable and the MPI launcher live.

    Attributes:
        executable: the `lmp` binary of the lammps wheel.
        mpiexec: the `mpiexec` launcher of the mpich wheel.
        mpi_lib_dir: folder holding libmpi.so.12 (prepended to LD_LIBRARY_PATH).
    """

    executable: Path
    mpiexec: Path
    mpi_lib_dir: Path

    def environment(self, threads: int = 1) -> dict[str, str]:
        """A copy of os.environ with the MPI library folder on LD_LIBRARY_PATH and OpenMP pinned."""
        env = dict(os.environ)
        current = env.get("LD_LIBRARY_PATH", "")
        env["LD_LIBRARY_PATH"] = str(self.mpi_lib_dir) + (os.pathsep + current if current else "")
        env["OMP_NUM_THREADS"] = str(threads)
        return env

    def command(self, input_file: str | Path, ranks: int, log_file: str | Path) -> list[str]:
        """The command line running `input_file` on `ranks` MPI ranks, logging to `log_file`."""
        if ranks < 1:
            raise ValueError(f"ranks must be >= 1, got {ranks}")
        return [str(self.mpiexec), "-n", str(ranks), str(self.executable),
                "-in", str(input_file), "-log", str(log_file), "-nocite"]


def _wheel_file(distribution: str, suffix: str) -> Path | None:
    try:
        files = metadata.files(distribution) or []
    except metadata.PackageNotFoundError:
        return None
    for entry in files:
        if str(entry).replace("\\", "/").endswith(suffix):
            path = Path(entry.locate()).resolve()
            if path.exists():
                return path
    return None


@lru_cache(maxsize=1)
def find_runtime() -> LammpsRuntime:
    """Locate the lammps and mpich wheels; raise LammpsNotAvailable naming the fix if either is missing."""
    spec = util.find_spec("lammps")
    if spec is None or spec.origin is None:
        raise LammpsNotAvailable(f"the LAMMPS engine needs the Python package 'lammps': {INSTALL_HINT}")
    executable = Path(spec.origin).parent / ("lmp.exe" if sys.platform == "win32" else "lmp")
    if not executable.exists():
        raise LammpsNotAvailable(f"the lammps package at {executable.parent} has no lmp executable: {INSTALL_HINT}")
    library = _wheel_file("mpich", "/libmpi.so.12")
    launcher = _wheel_file("mpich", "bin/mpiexec")
    if library is None or launcher is None:
        raise LammpsNotAvailable(f"the LAMMPS engine needs the MPI runtime of the 'mpich' package: {INSTALL_HINT}")
    return LammpsRuntime(executable=executable, mpiexec=launcher, mpi_lib_dir=library.parent)


@lru_cache(maxsize=4)
def installed_packages(runtime: LammpsRuntime) -> frozenset[str]:
    """The packages of the LAMMPS executable (its `-h` "Installed packages" list)."""
    completed = subprocess.run([str(runtime.executable), "-h"], capture_output=True, text=True,
                               env=runtime.environment(), check=False)
    lines = completed.stdout.splitlines()
    try:
        start = lines.index("Installed packages:") + 1
    except ValueError:
        return frozenset()
    names: set[str] = set()
    for line in lines[start + 1:]:
        if not line.strip():
            break
        names.update(line.split())
    return frozenset(names)


def require_packages(packages, runtime: LammpsRuntime | None = None) -> None:
    """Raise LammpsNotAvailable naming each of `packages` the LAMMPS executable lacks."""
    runtime = runtime or find_runtime()
    missing = sorted(set(packages) - installed_packages(runtime))
    if missing:
        raise LammpsNotAvailable(f"the LAMMPS executable {runtime.executable} lacks the package(s) "
                                 f"{', '.join(missing)} the deck needs: build LAMMPS with "
                                 f"{' '.join(f'-D PKG_{name}=on' for name in missing)}, or {INSTALL_HINT}")


@dataclass
class LammpsResult:
    """What a LAMMPS run reported on its screen or in its log.

    Attributes:
        version: the LAMMPS version string, e.g. "22 Jul 2025 - Update 4".
        loop_times_s: wall time of each `run` command's loop (setup excluded) (s).
        loop_steps: steps of each `run` command.
        ranks: MPI ranks of the last run loop (0 before any loop finished).
        total_wall_s: LAMMPS's "Total wall time" (s), NaN until it is printed.
        errors: ERROR lines.
        log_file: the LAMMPS log.
    """

    log_file: Path
    version: str = ""
    loop_times_s: list[float] = field(default_factory=list)
    loop_steps: list[int] = field(default_factory=list)
    ranks: int = 0
    total_wall_s: float = math.nan
    errors: list[str] = field(default_factory=list)

    def scan(self, line: str) -> None:
        """Take note of the version, loop time, total wall time and ERROR lines in one output line."""
        if not self.version and (match := _VERSION.match(line)):
            self.version = match.group(1)
        elif match := _LOOP_TIME.match(line):
            self.loop_times_s.append(float(match.group(1)))
            self.ranks = int(match.group(2))
            self.loop_steps.append(int(match.group(3)))
        elif match := _TOTAL_WALL.match(line):
            hours, minutes, seconds = (int(v) for v in match.groups())
            self.total_wall_s = 3600.0 * hours + 60.0 * minutes + seconds
        elif line.startswith("ERROR"):
            self.errors.append(line)


def run_lammps(
    input_file: str | Path,
    ranks: int = 1,
    cwd: str | Path | None = None,
    log_file: str | Path = "log.lammps",
    on_line: Callable[[str], None] | None = None,
    runtime: LammpsRuntime | None = None,
) -> LammpsResult:
    """Run a LAMMPS input deck on `ranks` MPI ranks and wait for it.

    Every line LAMMPS prints goes to `on_line` as it appears (thermo output for progress).
    Raises LammpsRunError quoting the first ERROR line if LAMMPS fails.
    """
    runtime = runtime or find_runtime()
    cwd = Path(cwd) if cwd is not None else Path.cwd()
    log_path = cwd / log_file
    command = runtime.command(input_file, ranks, log_file)
    result = LammpsResult(log_file=log_path)
    tail: list[str] = []
    with subprocess.Popen(command, cwd=cwd, env=runtime.environment(), stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True, bufsize=1) as process:
        assert process.stdout is not None
        try:
            for raw in process.stdout:
                line = raw.rstrip("\n")
                tail = (tail + [line])[-20:]
                result.scan(line)
                if on_line is not None:
                    on_line(line)
        except BaseException:  # Ctrl-C or a failing callback: stop the ranks, keep the restart files
            process.terminate()
            process.wait()
            raise
        returncode = process.wait()
    if returncode != 0 or result.errors:
        reason = result.errors[0] if result.errors else "\n".join(tail)
        raise LammpsRunError(f"LAMMPS failed (exit code {returncode}) running {input_file} in {cwd}: {reason}\n"
                             f"full log: {log_path}")
    return result
