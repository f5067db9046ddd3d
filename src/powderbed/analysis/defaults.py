"""Analysis options for a layer: what follows from the spreading run that made it, else SPEC 4's defaults.

A study and ``powderbed analyze`` analyse a run the same way: the window (0, 0.7 L) and strips
of L / 10 for the run's slice length L (SPEC 3's 0-7 mm window and SPEC 4's 1 mm strips of the
10 mm reference slice, scaled), and the run's tool gap (phi_gap).  For a file that records no
spreading run the SPEC defaults apply (0-7 mm, 1 mm strips, gap 100 um).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pydantic import ValidationError

from powderbed.analysis.layer import AnalysisOptions

if TYPE_CHECKING:
    from powderbed.config import ScenarioConfig
    from powderbed.io.frame import ParticleFrame

#: analysis window (0, WINDOW_FRACTION L) and strips of STRIP_FRACTION L of a slice of length L
WINDOW_FRACTION = 0.7
STRIP_FRACTION = 0.1


def scenario_defaults(scenario: ScenarioConfig) -> dict[str, Any]:
    """Options that follow from a scenario (mm, um): gap_um = H, window_x_mm = (0, 0.7 L), strip_length_mm = L / 10.

    For the reference slice (L = 10 mm) these are the SPEC defaults.
    """
    length = scenario.geometry.length_mm
    return {"gap_um": scenario.geometry.gap_um, "window_x_mm": (0.0, round(WINDOW_FRACTION * length, 9)),
            "strip_length_mm": round(STRIP_FRACTION * length, 9)}


def recorded_scenario(metadata: dict) -> ScenarioConfig | None:
    """The spreading scenario an output records in its metadata (``run_metadata``), None if none validates."""
    from powderbed.config import ScenarioConfig

    config = metadata.get("config")
    if metadata.get("scenario") != "spreading" or not isinstance(config, dict):
        return None
    try:
        return ScenarioConfig.model_validate(config)
    except ValidationError:
        return None


def options_for(frame: ParticleFrame, **given: Any) -> tuple[AnalysisOptions, str]:
    """(options, where the defaults came from) to analyse ``frame``; ``given`` options (None: unset) win.

    Defaults come from the spreading run recorded in the frame's metadata, else from the
    gap_um it records, else from SPEC 4.  Raises pydantic's ValidationError for a bad option.
    """
    chosen = {key: value for key, value in given.items() if value is not None}
    scenario = recorded_scenario(frame.metadata)
    if scenario is not None:
        defaults, source = scenario_defaults(scenario), "the spreading run recorded in the file"
    else:
        recorded_gap = frame.metadata.get("gap_um")
        valid_gap = isinstance(recorded_gap, (int, float)) and not isinstance(recorded_gap, bool) and recorded_gap > 0
        defaults = {"gap_um": float(recorded_gap)} if valid_gap else {}
        source = "SPEC defaults" + (" and the gap recorded in the file" if valid_gap else "")
    return AnalysisOptions(**{**defaults, **chosen}), source
