"""One live terminal view of a whole study: every layer's state, simulated time and ETA.

Layer names carry their seed (``g<gamma>_s<seed>``), so the table has no seed column.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from rich import box
from rich.table import Table
from rich.text import Text

_STYLES = {"waiting": "dim", "simulating": "cyan", "analysing": "magenta", "done": "green",
           "skipped": "green", "failed": "bold red", "interrupted": "yellow"}


def format_duration(seconds: float | None) -> str:
    """'1h02m', '3m05s', '42s' or '-' for an unknown duration."""
    if seconds is None or seconds != seconds or seconds < 0:
        return "-"
    seconds = int(round(seconds))
    if seconds >= 3600:
        return f"{seconds // 3600}h{seconds % 3600 // 60:02d}m"
    if seconds >= 60:
        return f"{seconds // 60}m{seconds % 60:02d}s"
    return f"{seconds}s"


@dataclass
class LayerProgress:
    """What the view knows about one layer."""

    name: str
    gamma_mJ_m2: float
    bond_number: float
    seed: int
    state: str = "waiting"
    phase: str = ""
    time_s: float = 0.0
    end_time_s: float = 0.0
    eta_s: float | None = None
    started_at: float | None = None
    wall_s: float | None = None
    note: str = ""


@dataclass
class StudyProgress:
    """State of every layer of a study; ``__rich__`` renders it as one table for ``rich.live.Live``."""

    title: str
    workers: int
    threads: int
    layers: dict[str, LayerProgress] = field(default_factory=dict)
    started_at: float = field(default_factory=time.monotonic)

    def add(self, name: str, gamma_mJ_m2: float, bond_number: float, seed: int, state: str = "waiting") -> None:
        self.layers[name] = LayerProgress(name, gamma_mJ_m2, bond_number, seed, state=state)

    def start(self, name: str, state: str) -> None:
        layer = self.layers[name]
        layer.state, layer.started_at = state, time.monotonic()

    def update(self, name: str, message: dict) -> None:
        """Apply a progress dict of ``run_spreading`` (phase, time_s, end_time_s, eta_s) or a state change."""
        layer = self.layers[name]
        layer.state = message.get("state", layer.state)
        layer.phase = message.get("phase", layer.phase)
        layer.time_s = message.get("time_s", layer.time_s)
        layer.end_time_s = message.get("end_time_s", layer.end_time_s)
        layer.eta_s = message.get("eta_s", layer.eta_s)

    def finish(self, name: str, state: str, wall_s: float | None = None, note: str = "") -> None:
        layer = self.layers[name]
        layer.state, layer.note, layer.eta_s = state, note, None
        if state == "done" and layer.end_time_s:
            layer.time_s = layer.end_time_s
        layer.wall_s = wall_s if wall_s is not None else (
            time.monotonic() - layer.started_at if layer.started_at is not None else None)

    def counts(self) -> dict[str, int]:
        """Number of layers done (incl. skipped), running, waiting and failed."""
        states = [layer.state for layer in self.layers.values()]
        return {
            "done": sum(s in ("done", "skipped") for s in states),
            "running": sum(s in ("simulating", "analysing") for s in states),
            "waiting": sum(s == "waiting" for s in states),
            "failed": sum(s == "failed" for s in states),
            "interrupted": sum(s == "interrupted" for s in states),
        }

    def study_eta_s(self) -> float | None:
        """Remaining wall time: running layers' ETAs plus waiting layers at the mean layer duration, spread over the workers (s)."""
        running = [layer for layer in self.layers.values() if layer.state in ("simulating", "analysing")]
        waiting = sum(layer.state == "waiting" for layer in self.layers.values())
        if not running and not waiting:
            return 0.0
        durations = [layer.wall_s for layer in self.layers.values() if layer.state == "done" and layer.wall_s]
        now = time.monotonic()
        durations += [now - layer.started_at + layer.eta_s for layer in running
                      if layer.eta_s is not None and layer.started_at is not None]
        if any(layer.eta_s is None for layer in running) or (waiting and not durations):
            return None
        mean = sum(durations) / len(durations) if durations else 0.0
        longest_running = max((layer.eta_s for layer in running), default=0.0)
        return longest_running + waiting * mean / max(self.workers, 1)

    def status_line(self) -> str:
        """The view in one line, for a log file (no terminal): the counts, each running layer's phase,
        simulated time and ETA, the study's ETA, and the local clock time."""
        counts = self.counts()
        running = [layer for layer in self.layers.values() if layer.state in ("simulating", "analysing")]
        layers = "; ".join(
            f"{layer.name} {layer.phase or layer.state} t = {layer.time_s:.3f}/{layer.end_time_s:.3g} s"
            f" ETA {format_duration(layer.eta_s)}" for layer in running)
        return (f"{time.strftime('%H:%M:%S')} {counts['done']} done, {counts['running']} running, "
                f"{counts['waiting']} waiting" + "".join(f", {counts[k]} {k}" for k in ("failed", "interrupted") if counts[k])
                + (f" | {layers}" if layers else "") + f" | study ETA {format_duration(self.study_eta_s())}")

    def __rich__(self) -> Table:
        counts = self.counts()
        elapsed = time.monotonic() - self.started_at
        caption = (f"{counts['done']} done, {counts['running']} running, {counts['waiting']} waiting"
                   + "".join(f", {counts[k]} {k}" for k in ("failed", "interrupted") if counts[k])
                   + f" | {self.workers} worker(s) x {self.threads} thread(s) | elapsed {format_duration(elapsed)}"
                   + f" | study ETA {format_duration(self.study_eta_s())}")
        table = Table(title=self.title, caption=caption, expand=False, box=box.SIMPLE_HEAD, pad_edge=False,
                      collapse_padding=True)
        for column, justify in (("layer", "left"), ("γ mJ/m²", "right"), ("Bo", "right"),
                                ("state", "left"), ("phase", "left"), ("t_sim (s)", "right"),
                                ("ETA", "right"), ("wall", "right")):
            table.add_column(column, justify=justify, no_wrap=True)
        now = time.monotonic()
        for layer in self.layers.values():
            running = layer.state in ("simulating", "analysing")
            sim = f"{layer.time_s:.3f}/{layer.end_time_s:.3g}" if layer.end_time_s else "-"
            wall = layer.wall_s if not running else (now - layer.started_at if layer.started_at else None)
            table.add_row(layer.name, f"{layer.gamma_mJ_m2:.4g}", f"{layer.bond_number:.4g}",
                          Text(layer.state + (f" ({layer.note})" if layer.note else ""),
                               style=_STYLES.get(layer.state, "")),
                          layer.phase if running else "", sim,
                          format_duration(layer.eta_s) if running else "", format_duration(wall))
        return table
