"""powderbed: DEM simulation of cohesive powder spreading and analysis of the deposited layer."""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("powderbed")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

import powderbed.threading_layer  # noqa: E402,F401  (before numba loads a threading layer)
from powderbed.materials import Material  # noqa: E402

__all__ = ["Material", "__version__"]
