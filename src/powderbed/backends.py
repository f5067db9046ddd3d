"""The choice of DEM engine: one dispatch used by ``powderbed simulate`` and by the study runner.

``run_scenario(cfg, run_dir, engine="native" | "lammps", ranks=...)`` runs the spreading
scenario on powderbed's own engine (:func:`powderbed.scenarios.spreading.run_spreading`) or on
LAMMPS (:func:`powderbed.lammps.run_spreading_lammps`) into the same run-directory layout
(:mod:`powderbed.scenarios.rundir`).  Before anything is written it checks what only this
machine can tell: the numba threads a config asks for, and whether LAMMPS is installed.
SIGTERM (what SLURM and PBS send before a kill) is handled like Ctrl-C on both engines: a
checkpoint is written and :class:`~powderbed.scenarios.spreading.RunInterrupted` raised with
its ``signum``.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from powderbed.config import ConfigError, ScenarioConfig, load_config
from powderbed.scenarios.rundir import CONFIG

#: engines a scenario can run on
ENGINES = ("native", "lammps")


class EngineUnavailable(RuntimeError):
    """The requested engine is not installed here; the message says how to get it."""

    bad_input = True


def check_engine(engine: str, ranks: int = 1) -> None:
    """Raise ValueError for an unknown engine or ranks without LAMMPS, EngineUnavailable when LAMMPS is missing."""
    if engine not in ENGINES:
        raise ValueError(f"unknown engine {engine!r}: choose one of {', '.join(ENGINES)}")
    if ranks < 1:
        raise ValueError(f"ranks must be a positive number of MPI ranks, got {ranks}")
    if engine == "native" and ranks > 1:
        raise ValueError("--ranks needs --engine lammps (the native engine uses threads: numerics.threads)")
    if engine == "lammps":
        try:
            from powderbed.lammps import LammpsNotAvailable, find_runtime
        except ImportError as exc:
            raise EngineUnavailable(f"the LAMMPS engine is not available ({exc}); install it with "
                                    "`pip install powderbed[lammps]` or use --engine native") from None
        try:
            find_runtime()
        except LammpsNotAvailable as exc:
            raise EngineUnavailable(f"{exc} (or use --engine native)") from None


def available_threads() -> int:
    """Threads numba may use in this process (NUMBA_NUM_THREADS, by default the cores)."""
    import numba

    return int(numba.config.NUMBA_NUM_THREADS)


def check_machine(cfg: ScenarioConfig, engine: str = "native", stored_in: Path | None = None) -> None:
    """Refuse, as a ConfigError naming the key, a config this machine cannot run (numerics.threads)."""
    threads = cfg.numerics.threads
    if engine == "native" and threads is not None and threads > (limit := available_threads()):
        where = (f"the run in {stored_in} was started with numerics.threads = {threads}: resume it where "
                 f"{threads} threads are available, or start it afresh with --force --set numerics.threads={limit}"
                 if stored_in is not None else
                 f"lower it (e.g. --set numerics.threads={limit}) or leave it unset to use one thread per "
                 "500 particles up to that limit")
        raise ConfigError(f"numerics.threads = {threads} is more than the {limit} thread(s) numba may use on "
                          f"this machine (its cores, or NUMBA_NUM_THREADS): {where}")


@contextmanager
def _sigterm_as_interrupt() -> Iterator[list[int]]:
    """While LAMMPS runs, SIGTERM raises KeyboardInterrupt as Ctrl-C does; yields [signum of the last one]."""
    received = [signal.SIGINT]
    if threading.current_thread() is not threading.main_thread():
        yield received
        return

    def handle(signum, frame):
        received[0] = signum
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handle)
    try:
        yield received
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_scenario(cfg: ScenarioConfig | None, run_dir: str | os.PathLike, *, engine: str = "native", ranks: int = 1,
                 resume: bool = False, force: bool = False,
                 progress: Callable[[dict], None] | None = None) -> dict:
    """Run the spreading scenario ``cfg`` into ``run_dir`` on ``engine``; return the summary.

    ``resume``: continue the run stored in ``run_dir`` (``cfg`` None or equal to the stored
    one); ``force``: overwrite the run there (only the files it made); ``ranks``: MPI ranks
    of the LAMMPS engine; ``progress(dict)``: live status (see ``run_spreading``).
    """
    check_engine(engine, ranks)
    run_dir = Path(run_dir)
    stored = run_dir / CONFIG
    if cfg is not None:
        check_machine(cfg, engine)
    elif resume and stored.is_file():
        check_machine(load_config(stored), engine, stored_in=run_dir)
    if engine == "lammps":
        from powderbed.lammps import run_spreading_lammps
        from powderbed.scenarios.spreading import RunInterrupted

        with _sigterm_as_interrupt() as received:
            try:
                return run_spreading_lammps(cfg, run_dir, ranks=ranks, resume=resume, force=force, progress=progress)
            except RunInterrupted as exc:
                exc.signum = received[0]
                raise
            except KeyboardInterrupt as exc:
                exc.signum = received[0]
                raise
    from powderbed.scenarios.spreading import run_spreading

    return run_spreading(cfg, run_dir, resume=resume, force=force, progress=progress)
