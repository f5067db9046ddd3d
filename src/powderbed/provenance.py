"""Software and machine an output was made with, stored beside its parameters and seed.

``provenance()`` gives powderbed's version and, when powderbed runs from a git checkout (an
editable install, as the README sets up), the commit and whether the checkout had uncommitted
changes; the versions of Python and of the libraries that compute results (NumPy, SciPy, numba,
h5py); and the host's platform, CPU model, core count and the CPU target numba compiles for
(LLVM's name, e.g. ``znver4``): the same code and seed give the same layer to the bit on one target,
while two targets can round differently and then diverge as two seeds do
(bench/results/reference_full_d901c38/bit_identity_2threads.md).
"""

from __future__ import annotations

import functools
import os
import platform
import subprocess
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

from powderbed import __version__

#: libraries whose version can change a number in a result
LIBRARIES = ("numpy", "scipy", "numba", "llvmlite", "h5py")
#: seconds a git query may take before the commit is recorded as unknown
GIT_TIMEOUT_S = 5.0


def _git(*args: str) -> str | None:
    """Output of ``git args`` run in powderbed's source folder, or None outside a checkout / without git."""
    try:
        done = subprocess.run(["git", *args], cwd=Path(__file__).resolve().parent, capture_output=True, text=True,
                              timeout=GIT_TIMEOUT_S, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() if done.returncode == 0 else None


def source_commit() -> dict:
    """``{"commit": sha or None, "dirty": bool or None}`` of the checkout powderbed is imported from."""
    commit = _git("rev-parse", "HEAD")
    if commit is None:
        return {"commit": None, "dirty": None}
    status = _git("status", "--porcelain", "--untracked-files=no")
    return {"commit": commit, "dirty": None if status is None else bool(status)}


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _cpu_target() -> str | None:
    """The CPU target numba compiles the kernels for: ``NUMBA_CPU_NAME`` if set, else LLVM's host CPU."""
    try:
        import llvmlite.binding as llvm
        import numba

        return numba.config.CPU_NAME or llvm.get_host_cpu_name()
    except Exception:  # noqa: BLE001 - a missing or unusual llvmlite must not stop a run
        return None


@functools.lru_cache(maxsize=1)
def _static() -> dict:
    libraries = {}
    for name in LIBRARIES:
        try:
            libraries[name] = version(name)
        except PackageNotFoundError:
            libraries[name] = None
    return {"python": platform.python_version(), "libraries": libraries, "platform": platform.platform(),
            "cpu": _cpu_model(), "cpu_target": _cpu_target(), "cpu_count": os.cpu_count()}


def provenance() -> dict:
    """Version, source commit (with a dirty flag), library versions and machine of this process, and
    numba's threading layer (``threading_layer``; it sets the speed, never a result)."""
    from powderbed.threading_layer import active_layer

    return {"powderbed_version": __version__, **source_commit(), **_static(), "threading_layer": active_layer()}


#: the code that computes a spreading layer and its analysis on the native engine, as git pathspecs
#: relative to powderbed's package folder: two commits that agree on these give the same layer for the
#: same config and seed (the study, report, I/O and CLI code only move results; the repose test is
#: another scenario)
LAYER_CODE = ("engine", "scenarios", "analysis", "materials.py", "psd.py", "config.py",
              ":(exclude)scenarios/repose.py", ":(exclude)scenarios/repose_sweep.py")
#: what a layer of the LAMMPS backend depends on besides: the deck
LAMMPS_CODE = ("lammps",)


def layer_code_changes(first: str, other: str, engine: str = "native") -> list[str] | None:
    """Files of :data:`LAYER_CODE` (with ``engine="lammps"`` also :data:`LAMMPS_CODE`) that differ between
    the commits ``first`` and ``other`` (empty: the same layer code), or None when this checkout cannot
    tell (no git, or a commit it does not hold)."""
    if first == other:
        return []
    paths = LAYER_CODE + (LAMMPS_CODE if engine == "lammps" else ())
    changed = _git("diff", "--name-only", first, other, "--", *paths)
    return None if changed is None else [line for line in changed.splitlines() if line]
