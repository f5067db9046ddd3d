"""Terminal progress of a spreading run: a live rich panel, or plain lines when not on a terminal."""

from __future__ import annotations

import math
import time

from rich.console import Console
from rich.live import Live
from rich.progress_bar import ProgressBar
from rich.table import Table


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "--:--"
    seconds = int(round(seconds))
    hours, rest = divmod(seconds, 3600)
    return f"{hours:d}:{rest // 60:02d}:{rest % 60:02d}" if hours else f"{rest // 60:02d}:{rest % 60:02d}"


#: what ``blade_x_m`` of a progress dict is, unless the dict names it (``wall_label``)
WALL_LABEL = "blade front x"


def describe(status: dict) -> str:
    """One line with the figures of a progress dict (see run_spreading)."""
    label = status.get("wall_label", WALL_LABEL).replace(" front", "")
    return (f"t = {status['time_s']:.4f} / {status['end_time_s']:.4f} s  {status['phase']:<10}  "
            f"{label} = {status['blade_x_m'] * 1e3:6.3f} mm  {status['n_particles']} particles "
            f"({status['removed']} removed)  E_kin = {status['kinetic_energy_J']:.3e} J  "
            f"{_rate(status['steps_per_s'])} steps/s  ETA {_duration(status['eta_s'])}")


def _rate(steps_per_s: float) -> str:
    return f"{steps_per_s:.0f}" if math.isfinite(steps_per_s) else "--"


class RunProgress:
    """Callable progress sink for ``run_spreading``; use as a context manager.

    On a terminal it shows a live panel refreshed a few times a second; otherwise it prints
    one line every ``plain_interval_s`` wall seconds.
    """

    def __init__(self, title: str, console: Console | None = None, plain_interval_s: float = 30.0):
        self.console = console or Console(stderr=True)
        self.title = title
        self.plain_interval_s = plain_interval_s
        self._live: Live | None = None
        self._last_plain = -math.inf

    def __enter__(self) -> "RunProgress":
        if self.console.is_terminal:
            self._live = Live(console=self.console, refresh_per_second=4, transient=False)
            self._live.__enter__()
        return self

    def __exit__(self, *exc) -> None:
        if self._live is not None:
            self._live.__exit__(*exc)
            self._live = None

    def __call__(self, status: dict) -> None:
        if self._live is not None:
            self._live.update(self._panel(status))
            return
        now = time.monotonic()
        if now - self._last_plain >= self.plain_interval_s or status["step"] >= status["end_step"]:
            self._last_plain = now
            self.console.print(describe(status), highlight=False, soft_wrap=True)

    def _panel(self, status: dict) -> Table:
        table = Table.grid(padding=(0, 2))
        table.add_column(style="bold")
        table.add_column()
        fraction = status["time_s"] / status["end_time_s"] if status["end_time_s"] > 0 else 1.0
        table.add_row(self.title, ProgressBar(total=1.0, completed=min(1.0, fraction), width=40))
        table.add_row("simulated time", f"{status['time_s']:.4f} / {status['end_time_s']:.4f} s")
        table.add_row("phase", status["phase"])
        table.add_row(status.get("wall_label", WALL_LABEL), f"{status['blade_x_m'] * 1e3:.3f} mm")
        table.add_row("particles", f"{status['n_particles']} in the domain, {status['removed']} removed")
        table.add_row("kinetic energy", f"{status['kinetic_energy_J']:.3e} J")
        table.add_row("speed", f"{_rate(status['steps_per_s'])} steps/s")
        table.add_row("ETA", _duration(status["eta_s"]))
        return table
