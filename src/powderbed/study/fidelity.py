"""How faithful a preset's layer is to the reference-scale layer: the measured comparison (issue 18).

``powderbed/presets/fidelity.json`` holds, per preset, the window statistics of the preset's
layers next to those of reference-scale layers (SPEC.md 3 with a reduced width), as written
by ``bench/compare_layers.py``, with the commands that made both. A study whose base scenario
is such a preset (same geometry, powder and phases) shows that comparison, and the statistics
that diverge, in its report: a user of the quick preset sees what it does and does not
reproduce (docs/validation.md).
"""

from __future__ import annotations

import html
import json
import math
import tomllib
from functools import lru_cache
from importlib import resources

#: packaged comparison of each preset with the reference-scale layer
FIDELITY_FILE = "fidelity.json"
#: the scenario sections a preset's fidelity depends on (the sweep changes gamma and seed only)
COMPARED_SECTIONS = ("geometry", "powder", "phases")
#: a statistic is "within the scatter" when |preset - reference| <= this many reference scatters
WITHIN = 1.0


@lru_cache(maxsize=1)
def _fidelity() -> dict:
    path = resources.files("powderbed").joinpath("presets", FIDELITY_FILE)
    return json.loads(path.read_text()) if path.is_file() else {"presets": {}}


def preset_fidelity(name: str) -> dict | None:
    """The packaged comparison of preset ``name`` with the reference-scale layer, or None."""
    return _fidelity().get("presets", {}).get(name)


def matching_preset(base_scenario_toml: str) -> str | None:
    """The preset with a fidelity entry whose geometry, powder and phases the scenario has, or None."""
    from powderbed.config import preset

    data = tomllib.loads(base_scenario_toml)
    for name in _fidelity().get("presets", {}):
        ref = preset(name).to_dict()
        if all(data.get(section) == ref.get(section) for section in COMPARED_SECTIONS):
            return name
    return None


def diverging(entry: dict) -> list[dict]:
    """The records of ``entry`` whose preset value lies more than WITHIN scatters from the reference."""
    return [r for r in entry["records"] if not (math.isfinite(r.get("z", math.nan)) and abs(r["z"]) <= WITHIN)]


def fidelity_html(base_scenario_toml: str) -> str:
    """The report's section on the preset's fidelity ("" when the base scenario is no measured preset)."""
    name = matching_preset(base_scenario_toml)
    if name is None:
        return ""
    entry = preset_fidelity(name)
    rows = []
    for r in entry["records"]:
        z = r.get("z", math.nan)
        mark = "" if math.isfinite(z) and abs(z) <= WITHIN else ' class="broken"'
        rows.append(f"<tr><td>{r['gamma_mJ_m2']:g}</td><td>{html.escape(r['statistic'])}</td>"
                    f"<td>{r['reference_mean']:.4g}</td><td>{r['scatter']:.2g} ({html.escape(r['scatter_kind'])})</td>"
                    f"<td{mark}>{r['preset']:.4g}</td><td{mark}>{z:+.1f}</td></tr>")
    bad = diverging(entry)
    far = [r for r in bad if not (math.isfinite(r.get("z", math.nan)) and abs(r["z"]) <= 2 * WITHIN)]
    verdict = (f'<p class="broken">Caveat: {len(bad)} of {len(entry["records"])} statistics of the '
               f"{html.escape(name)} preset lie outside the reference-scale scatter (|z| > {WITHIN:g}), "
               f"{len(far)} of them by more than {2 * WITHIN:g} scatters: "
               + html.escape(", ".join(f"{r['statistic']} at γ = {r['gamma_mJ_m2']:g} (z = {r['z']:+.1f})"
                                       for r in bad))
               + ". Where a trend rests on these, it is the preset's, not the reference-scale layer's.</p>"
               ) if bad else (
        f"<p>Every compared statistic of the {html.escape(name)} preset lies within the reference-scale "
        "scatter.</p>")
    return (f"<h2>Fidelity of the {html.escape(name)} preset</h2>\n"
            f"<p>{html.escape(entry['summary'])}</p>\n{verdict}\n"
            "<table><tr><th>γ (mJ/m²)</th><th>statistic</th><th>reference</th><th>scatter</th>"
            f"<th>{html.escape(name)}</th><th>z</th></tr>" + "".join(rows) + "</table>\n"
            f"<p>Made with: {html.escape(entry['made_with'])}. Reproduce: "
            + "; ".join(f"<code>{html.escape(c)}</code>" for c in entry["commands"]) + " (docs/validation.md).</p>")
