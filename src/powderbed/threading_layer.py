"""Which threading library runs numba's parallel loops, chosen when powderbed is imported.

numba runs ``prange`` loops on one of three threading layers. powderbed prefers them in this order:

1. ``tbb`` (Intel TBB, the ``tbb`` wheel that powderbed depends on, on Linux x86-64): on the
   2-core development machine it ran the reference layer's windows 1.17-1.22x faster than libgomp
   with the spin count below, and 1.28-1.37x faster with another program busy on one core
   (``bench/thread_schedule.py``; docs/engine.md, "The threading layer"). Its workers take whichever
   chunk is free, which does not change any result: every chunk of the engine's kernels writes its own
   buffer, and the buffers are summed in chunk order.
2. ``omp`` (libgomp), with ``GOMP_SPINCOUNT=10000`` unless ``OMP_WAIT_POLICY`` or ``GOMP_SPINCOUNT``
   is set: libgomp's default spin-wait lets a waiting thread burn the core its partner needs on a busy
   machine (a 2-thread run on a busy 2-core machine was 4x slower with its 300000 spins than with
   1000), while 1000 spins are too few on a quiet one (8.5e6 particle-steps/s against 1.04e7 with
   10000 and 1.10e7 with 100000).
3. ``workqueue``, numba's own, about 30 % slower than libgomp; a warning names the fix.

``NUMBA_THREADING_LAYER`` set by the user wins. The PyPI ``tbb`` wheel installs ``libtbb.so.12``
into the environment's ``lib/`` folder, which is not on the dynamic loader's search path, so the
library is loaded here by its full path (``RTLD_GLOBAL``) before numba looks for it.
"""

from __future__ import annotations

import ctypes
import logging
import os
import warnings
from importlib.metadata import PackageNotFoundError, files

import numba
import numpy as np

logger = logging.getLogger(__name__)

#: the TBB runtime numba's tbb layer links against
TBB_LIBRARY = "libtbb.so.12"


def load_tbb_runtime() -> str | None:
    """Load the ``tbb`` wheel's runtime library globally; its path, or None when not installed/loadable."""
    try:
        entries = files("tbb") or []
    except PackageNotFoundError:
        return None
    for entry in entries:
        if entry.name == TBB_LIBRARY:
            path = str(entry.locate())
            try:
                ctypes.CDLL(path, mode=ctypes.RTLD_GLOBAL)
            except OSError as err:
                logger.info("could not load %s (%s): numba will use libgomp", path, err)
                return None
            return path
    return None


def configure() -> list[str]:
    """Set numba's threading-layer priority (and libgomp's spin count) before numba loads a layer.

    Returns the priority set (empty when ``NUMBA_THREADING_LAYER`` chose the layer).
    """
    if "OMP_WAIT_POLICY" not in os.environ:
        os.environ.setdefault("GOMP_SPINCOUNT", "10000")
    chosen = os.environ.get("NUMBA_THREADING_LAYER", "").lower()
    tbb = load_tbb_runtime() if chosen in ("", "default", "tbb", "safe", "threadsafe") else None
    if chosen and chosen != "default":
        return []
    priority = ["tbb", "omp", "workqueue"] if tbb else ["omp", "tbb", "workqueue"]
    numba.config.THREADING_LAYER_PRIORITY = priority
    return priority


@numba.njit(cache=True, parallel=True)
def _first_parallel_loop(out):
    for i in numba.prange(out.shape[0]):
        out[i] = i


def active_layer() -> str:
    """The layer numba runs parallel loops on, loading it now if no parallel loop has run yet."""
    try:
        return numba.threading_layer()
    except ValueError:  # numba loads a layer at the first parallel loop
        _first_parallel_loop(np.zeros(1))
        return numba.threading_layer()


_checked = False


def check_layer() -> str:
    """The layer numba runs on (loading it if needed); logs it once and warns once on ``workqueue``."""
    global _checked
    layer = numba.threading_layer()
    if not _checked:
        _checked = True
        logger.info("numba threading layer: %s", layer)
        if layer == "workqueue":
            warnings.warn("numba uses the 'workqueue' threading layer (about 30 % slower than TBB or OpenMP); "
                          "install the tbb wheel (pip install tbb) or the system libgomp (apt-get install "
                          "libgomp1)", stacklevel=3)
    return layer


configure()
