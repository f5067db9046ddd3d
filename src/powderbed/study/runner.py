"""Run a study: every layer's spreading and analysis, in parallel worker processes, resumably.

The files of STUDY_DIR are named in :mod:`powderbed.study.layout`; each layer is one run
directory, simulated through :func:`powderbed.backends.run_scenario` on the study's engine.

A layer is *done* when its record says so and its hashes equal those of the
current study; done layers are skipped. A layer whose simulation finished but
whose analysis did not is only analysed; an interrupted simulation resumes from
its checkpoint. A layer whose stored hashes differ from the current config is
refused (nothing runs) unless ``force``; then it is recomputed from scratch (or
only re-analysed when just the analysis options changed).
"""

from __future__ import annotations

import os
import resource
import shutil
import signal
import sys
import time
import traceback
from collections import deque
from queue import Empty
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import multiprocessing as mp

from rich.console import Console
from rich.live import Live

from powderbed import __version__
from powderbed.provenance import provenance
from powderbed.atomic import write_text
from powderbed.errors import interrupt_exit_code
from powderbed.scenarios.rundir import checkpoint_files
from powderbed.study.config import LayerSpec, StudyPlan, options_dict, sweep_tag
from powderbed.study.layout import ANALYSIS_DIR, LAYER_RECORD, STUDY_RECORD, read_record  # noqa: F401
from powderbed.study.layout import layer_dir as _layer_dir
from powderbed.study.layout import write_record, write_study_json
from powderbed.study.progress import StudyProgress, format_duration

if TYPE_CHECKING:
    from powderbed.analysis.layer import AnalysisOptions

#: seconds between two progress messages of one layer
PROGRESS_INTERVAL_S = 0.5
#: seconds the running layers get to write their checkpoints after Ctrl-C
INTERRUPT_GRACE_S = 120.0
#: wall seconds between two one-line progress reports when the output is not a terminal (a log file)
PLAIN_STATUS_INTERVAL_S = 600.0


class StudyError(RuntimeError):
    """A study that cannot start or did not finish; the message says why and what to do.

    ``bad_input``: True when the study was refused before running (a conflict, a core
    allocation that does not fit), False when layers failed.
    """

    def __init__(self, message: str, bad_input: bool = True):
        super().__init__(message)
        self.bad_input = bad_input


class StudyInterrupted(StudyError):
    """Ctrl-C or SIGTERM interrupted the study; running layers were checkpointed.

    ``signum``: the signal (the command exits with 128 + signum: 130, 143).
    """

    def __init__(self, message: str, signum: int = signal.SIGINT):
        super().__init__(message, bad_input=False)
        self.signum = int(signum)

    @property
    def exit_code(self) -> int:
        return interrupt_exit_code(self.signum)


def available_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def allocate_workers(n_layers: int, cores: int, workers: int | None = None,
                     threads: int | None = None) -> tuple[int, int]:
    """(worker processes, numba threads per layer) so that workers x threads <= cores by default.

    Unset values are chosen: as many workers as layers and cores allow, then the
    cores shared evenly among them.
    """
    if workers is None:
        workers = max(1, min(n_layers, cores // (threads or 1)))
    workers = max(1, min(workers, n_layers))
    if threads is None:
        threads = max(1, cores // workers)
    return workers, threads


def layer_dir(study_dir: Path, spec: LayerSpec) -> Path:
    return _layer_dir(study_dir, spec.name)


@dataclass(frozen=True)
class LayerTask:
    """What one worker process does for one layer.

    Attributes:
        spec: the layer.
        directory: its run dir.
        action: "simulate" (fresh), "resume" (from checkpoint) or "analyse" (simulation finished).
        analysis_options: AnalysisOptions to apply.
        analysis_hash: hash of those options, stored in the record.
        reference_diameter_m: d_ref of the Bond number (m), stored in the record.
        threads: numba threads of this layer (a LAMMPS layer: of its analysis).
        ranks: MPI ranks of a LAMMPS layer (None for the native engine).
    """

    spec: LayerSpec
    directory: Path
    action: str
    analysis_options: AnalysisOptions
    analysis_hash: str
    reference_diameter_m: float
    threads: int
    ranks: int | None = None


def classify_layer(spec: LayerSpec, directory: Path, analysis_hash: str) -> str:
    """State of a layer's directory against the current config.

    Returns one of "new", "done", "analyse", "resume", "restart", "changed-simulation",
    "changed-analysis" or "foreign" (a directory this study did not create).
    """
    directory = Path(directory)
    record = read_record(directory)
    if record is None:
        return "foreign" if directory.exists() and any(directory.iterdir()) else "new"
    if record.get("simulation_hash") != spec.simulation_hash:
        return "changed-simulation"
    status = record.get("status")
    if status == "done":
        return "done" if record.get("analysis_hash") == analysis_hash else "changed-analysis"
    if status == "simulated":
        return "analyse"
    resumable = any((directory / name).is_file() for name in checkpoint_files(spec.engine))
    return "resume" if resumable else "restart"


def _die_with_parent() -> None:
    """Make this worker end when the study process ends, even by SIGKILL (Linux prctl)."""
    if sys.platform.startswith("linux"):
        import ctypes

        pr_set_pdeathsig = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)


def _layer_main(task: LayerTask, queue: Any, parent_pid: int) -> None:
    """Worker process: simulate (or resume) one layer, then analyse it; report through ``queue``."""
    _die_with_parent()
    if os.getppid() != parent_pid:  # the parent died before prctl took effect
        os._exit(1)
    # Own process group: a terminal Ctrl-C reaches only the study process, which
    # forwards one SIGINT per layer so that each writes its checkpoint exactly once.
    # A batch scheduler sends SIGTERM to every process of the job: it stops this layer as
    # Ctrl-C does (the simulation's own handler writes a checkpoint; an analysis just stops).
    os.setpgrp()
    signal.signal(signal.SIGTERM, _raise_interrupt)
    name = task.spec.name
    try:
        record = _run_layer(task, lambda message: queue.put(("progress", name, message)))
    except KeyboardInterrupt:
        queue.put(("interrupted", name, "checkpoint written; rerun to resume"))
    except BaseException as exc:  # reported to the study, which carries on with the other layers
        task.directory.mkdir(parents=True, exist_ok=True)
        write_text(task.directory / "error.txt", traceback.format_exc())
        queue.put(("failed", name, f"{type(exc).__name__}: {exc}"))
    else:
        queue.put(("done", name, record))


def _run_layer(task: LayerTask, send) -> dict:
    """Simulation then analysis of one layer in its run dir; returns the final layer record."""
    from powderbed.analysis.layer import analyze_layer, write_layer_analysis
    from powderbed.backends import run_scenario
    from powderbed.io import read_frame
    from powderbed.study.evolution import write_profiles

    spec, directory = task.spec, task.directory
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "error.txt").unlink(missing_ok=True)  # from an earlier failed try
    record = read_record(directory) or {}
    record.update({
        "name": spec.name, "gamma_mJ_m2": spec.gamma_mJ_m2, "bond_number": spec.bond_number,
        "reference_diameter_um": task.reference_diameter_m * 1e6, "seed": spec.seed,
        "simulation_hash": spec.simulation_hash, "powderbed_version": __version__, "engine": spec.engine,
    })
    if spec.swept:
        record["swept"] = spec.swept
    if task.action in ("simulate", "resume"):
        record.update(status="simulating", analysis_hash=None)
        write_record(directory, record)
        last_sent = [0.0]

        def progress(message: dict) -> None:
            now = time.monotonic()
            if now - last_sent[0] >= PROGRESS_INTERVAL_S:
                last_sent[0] = now
                send({key: message[key] for key in ("phase", "time_s", "end_time_s", "eta_s") if key in message})

        started = time.monotonic()
        resume, force = task.action == "resume", task.action == "simulate"
        if spec.engine == "lammps":
            record["ranks"] = task.ranks
        summary = run_scenario(spec.scenario, directory, engine=spec.engine, ranks=task.ranks or 1, resume=resume,
                               force=force, progress=progress)
        record.update(status="simulated",
                      simulation_wall_s=float(summary.get("wall_time_s", time.monotonic() - started)),
                      n_particles=int(summary.get("n_particles", -1)),
                      removed_count=int(summary.get("removed_count", -1)))
        write_record(directory, record)

    send({"state": "analysing", "phase": "analysis", "eta_s": None})
    started = time.monotonic()
    frame = read_frame(directory / "final.h5")
    result = analyze_layer(frame, task.analysis_options)
    analysis_dir = directory / ANALYSIS_DIR
    if analysis_dir.exists():
        shutil.rmtree(analysis_dir)
    write_layer_analysis(result, analysis_dir)
    write_profiles(directory, analysis_dir, task.analysis_options, spec.scenario.geometry.length_mm * 1e-3)
    record.update(status="done", analysis_hash=task.analysis_hash, analysis_wall_s=time.monotonic() - started,
                  n_particles=int(frame.radii.shape[0]), finished_at=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                  worker_cpu_s=_cpu_seconds())
    write_record(directory, record)
    return record


def _cpu_seconds() -> float:
    """CPU time (user + system, all threads) this worker process has used so far (s)."""
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def write_study_record(plan: StudyPlan, study_dir: Path, ranks: int | None = None) -> None:
    """Store the resolved study so that ``powderbed report`` needs nothing but STUDY_DIR.

    ``ranks``: MPI ranks per layer of a LAMMPS study (None for the native engine).
    """
    data = {
        "title": plan.study.title,
        "powderbed_version": __version__,
        "provenance": provenance(),
        "reference_diameter_um": plan.reference_diameter_m * 1e6,
        "density_kg_m3": plan.density_kg_m3,
        "analysis_options": options_dict(plan.analysis_options),
        "analysis_hash": plan.analysis_hash,
        "engine": plan.engine,
        "ranks_per_layer": ranks,
        "study_toml": plan.source_text,
        "base_scenario_toml": plan.base_scenario.to_toml(),
        "layers": [{"name": s.name, "gamma_mJ_m2": s.gamma_mJ_m2, "bond_number": s.bond_number, "seed": s.seed,
                    **({"swept": s.swept} if s.swept else {})}
                   for s in plan.layers],
    }
    if plan.swept_keys:  # a study without sweep.keys keeps the study.json of before; a list keeps the file's order
        data["swept_keys"] = [{"key": key, "tag": sweep_tag(key), "values": values}
                              for key, values in plan.swept_keys.items()]
    write_study_json(study_dir, data)


def prepare_tasks(plan: StudyPlan, study_dir: Path, force: bool, threads: int,
                  ranks: int | None = None) -> tuple[list[LayerTask], list[str]]:
    """Tasks for the layers still to run and the names of those already done.

    ``threads``: numba threads per layer; ``ranks``: MPI ranks per layer of a LAMMPS study.

    Raises StudyError, before anything runs, when stored layers disagree with the
    current config and ``force`` is not set.
    """
    tasks, done, conflicts = [], [], []
    for spec in plan.layers:
        directory = layer_dir(study_dir, spec)
        state = classify_layer(spec, directory, plan.analysis_hash)
        if state == "done":
            done.append(spec.name)
            continue
        if state in ("changed-simulation", "changed-analysis", "foreign"):
            if not force:
                conflicts.append(f"{spec.name} ({_CONFLICT_TEXT[state]})")
                continue
            if state == "changed-analysis":
                action = "analyse"
            else:
                _remove_layer_results(directory)
                action = "simulate"
        else:
            action = {"new": "simulate", "restart": "simulate", "resume": "resume", "analyse": "analyse"}[state]
        tasks.append(LayerTask(spec, directory, action, plan.analysis_options, plan.analysis_hash,
                               plan.reference_diameter_m, threads, ranks))
    if conflicts:
        raise StudyError(
            f"{study_dir} holds results made with a different configuration for: {', '.join(conflicts)}. "
            "Nothing was run. Rerun with --force to recompute those layers, or choose a new output directory.")
    return tasks, done


def _remove_layer_results(directory: Path) -> None:
    """What a study made in a layer directory: its run (by the run's manifest), record, analysis and error file.

    Anything else in the directory (a user's own file, a directory no study made) stays.
    """
    from powderbed.scenarios.rundir import RunDir

    record = read_record(directory) or {}
    run = RunDir(directory, record.get("engine", "native"))
    if run.is_started():
        run.clear()
    if record:
        shutil.rmtree(directory / ANALYSIS_DIR, ignore_errors=True)
        for name in (LAYER_RECORD, "error.txt"):
            (directory / name).unlink(missing_ok=True)


_CONFLICT_TEXT = {
    "changed-simulation": "scenario config changed",
    "changed-analysis": "analysis options changed",
    "foreign": "directory not created by a study",
}


def run_study(plan: StudyPlan, study_dir: str | os.PathLike, *, workers: int | None = None,
              threads: int | None = None, ranks: int | None = None, force: bool = False,
              console: Console | None = None, status_every_s: float = PLAIN_STATUS_INTERVAL_S) -> dict:
    """Run every layer not yet done, at most ``workers`` at once, with one live progress view.

    Args:
        plan: the resolved study (its engine: ``plan.engine``; another one: ``plan.with_engine``).
        study_dir: output directory (created).
        workers, threads, ranks: override the study's [execution] (None: study value, else automatic);
            threads for the native engine, MPI ranks per layer for lammps.
        force: recompute layers whose stored config differs from the current one.
        console: where the progress view goes (default: stdout).
        status_every_s: wall seconds between one-line progress reports when ``console`` is not a
            terminal (the live view is then not drawn until the end).

    Returns:
        {"ran": [...], "skipped": [...], "wall_s": float}.

    Raises:
        StudyError: a conflicting stored layer, or a LAMMPS study that does not fit the cores or
            lacks the LAMMPS wheel (nothing runs), or failed layers (the others finish).
        StudyInterrupted: Ctrl-C / SIGTERM; running layers are checkpointed, a rerun resumes.
    """
    study_dir = Path(study_dir)
    console = console or Console()
    execution = plan.study.execution
    cores = available_cores()
    workers = workers if workers is not None else execution.workers
    if plan.engine == "lammps":
        if threads is not None:
            raise StudyError("--threads sets the numba threads of the native engine; a LAMMPS layer runs on "
                             "MPI ranks: give --ranks instead")
        n_workers, n_ranks = _allocate_lammps(len(plan.layers), cores, workers,
                                              ranks if ranks is not None else execution.ranks)
        n_threads = n_ranks  # the layer's analysis uses the cores its ranks had
    else:
        if ranks is not None:
            raise StudyError('--ranks sets the MPI ranks of the LAMMPS engine: add --engine lammps (or '
                             'engine = "lammps" in [execution]), or give --threads for the native engine')
        if threads is None:
            threads = execution.threads_per_layer or plan.base_scenario.numerics.threads
        scenario_threads = plan.base_scenario.numerics.threads
        if scenario_threads is not None and threads != scenario_threads:
            raise StudyError(f"the base scenario sets numerics.threads = {scenario_threads} but the study asks "
                             f"for {threads} threads per layer: remove numerics.threads from the scenario (the "
                             "study then chooses) or ask for the same number")
        n_workers, n_threads = allocate_workers(len(plan.layers), cores, workers, threads)
        n_ranks = None
    study_dir.mkdir(parents=True, exist_ok=True)
    tasks, skipped = prepare_tasks(plan, study_dir, force, n_threads, n_ranks)
    write_study_record(plan, study_dir, n_ranks)

    view = StudyProgress(plan.study.title, n_workers, n_threads)
    for spec in plan.layers:
        view.add(spec.name, spec.gamma_mJ_m2, spec.bond_number, spec.seed,
                 state="skipped" if spec.name in skipped else "waiting")
    started = time.monotonic()
    if tasks:
        _execute(tasks, n_workers, view, console, status_every_s)
    return {"ran": [t.spec.name for t in tasks], "skipped": skipped, "wall_s": time.monotonic() - started}


def _allocate_lammps(n_layers: int, cores: int, workers: int | None, ranks: int | None) -> tuple[int, int]:
    """(worker processes, MPI ranks per layer) of a LAMMPS study; workers x ranks must fit the cores.

    MPI ranks wait for each other at every step, so one descheduled rank stalls its whole
    layer: unlike numba threads, oversubscribed ranks are refused rather than run slowly.
    Raises StudyError when the LAMMPS wheel is missing or the ranks do not fit.
    """
    from powderbed.lammps import LammpsNotAvailable, find_runtime

    try:
        find_runtime()
    except LammpsNotAvailable as exc:
        raise StudyError(f"{exc} (or run the study on the native engine: engine = \"native\")") from None
    n_workers, n_ranks = allocate_workers(n_layers, cores, workers, ranks)
    if n_workers * n_ranks > cores:
        raise StudyError(f"{n_workers} layer(s) at once x {n_ranks} MPI rank(s) each need {n_workers * n_ranks} "
                         f"cores, this machine gives {cores}: lower execution.workers / --workers or "
                         "execution.ranks / --ranks so that workers x ranks <= cores")
    return n_workers, n_ranks


def _execute(tasks: list[LayerTask], n_workers: int, view: StudyProgress, console: Console,
             plain_interval_s: float = PLAIN_STATUS_INTERVAL_S) -> None:
    """Start worker processes, follow their messages, and stop cleanly on interruption.

    On a terminal the view is live; otherwise (output to a file) a line says where the study stands
    every ``plain_interval_s`` wall seconds, beside the lines of layers starting and ending."""
    context = mp.get_context("spawn")
    queue = context.Queue()
    # cohesive layers take longest: starting them first shortens the whole study
    pending = deque(sorted(tasks, key=lambda task: -task.spec.gamma_mJ_m2))
    running: dict[str, mp.process.BaseProcess] = {}
    outcomes: dict[str, tuple[str, Any]] = {}
    received = [signal.SIGINT]

    def on_sigterm(signum: int, frame: Any) -> None:
        received[0] = signum
        raise KeyboardInterrupt

    previous_sigterm = signal.signal(signal.SIGTERM, on_sigterm)
    last_status = time.monotonic()

    def handle(kind: str, name: str, payload: Any) -> None:
        if kind == "progress":
            view.update(name, payload)
            return
        outcomes[name] = (kind, payload)
        if kind == "done":
            view.finish(name, "done")
            live.console.print(f"layer {name} done in {format_duration(view.layers[name].wall_s)} "
                               f"({payload.get('n_particles')} particles)")
        elif kind == "failed":
            view.finish(name, "failed", note="see error.txt")
            live.console.print(f"[bold red]layer {name} failed:[/] {payload}")
        else:
            view.finish(name, "interrupted")

    def drain(timeout: float) -> None:
        try:
            handle(*queue.get(timeout=timeout))
            while True:
                handle(*queue.get_nowait())
        except Empty:
            pass

    try:
        with Live(view, console=console, refresh_per_second=2, transient=False) as live:
            try:
                while pending or running:
                    while pending and len(running) < n_workers:
                        task = pending.popleft()
                        process = context.Process(target=_layer_main, args=(task, queue, os.getpid()),
                                                  name=f"powderbed-layer-{task.spec.name}", daemon=True)
                        _start_with_threads(process, task.threads)
                        running[task.spec.name] = process
                        view.start(task.spec.name, "analysing" if task.action == "analyse" else "simulating")
                        live.console.print(f"layer {task.spec.name}: {_ACTION_TEXT[task.action]}")
                    drain(0.25)
                    if not console.is_terminal and time.monotonic() - last_status >= plain_interval_s:
                        last_status = time.monotonic()
                        live.console.print(view.status_line(), highlight=False, soft_wrap=True)
                    for name, process in list(running.items()):
                        if name not in outcomes and not process.is_alive():
                            drain(0.5)
                            if name not in outcomes:
                                handle("failed", name, f"worker process ended with exit code {process.exitcode}")
                        if name in outcomes:
                            process.join()
                            del running[name]
            except KeyboardInterrupt:
                for process in running.values():
                    if process.is_alive():
                        os.kill(process.pid, signal.SIGINT)
                # keep reading the queue while the layers write their checkpoints: a worker
                # cannot exit while its queue buffer is unread
                deadline = time.monotonic() + INTERRUPT_GRACE_S
                while any(p.is_alive() for p in running.values()) and time.monotonic() < deadline:
                    drain(0.2)
                for process in running.values():
                    if process.is_alive():
                        process.terminate()
                    process.join()
                drain(0.2)
                for name in running:
                    if name not in outcomes:
                        view.finish(name, "interrupted")
                raise StudyInterrupted(
                    "study interrupted: running layers wrote a checkpoint; rerun the same command to resume",
                    received[0]) from None
    finally:
        console.print()
        signal.signal(signal.SIGTERM, previous_sigterm)
        queue.close()
    raise_for_unfinished(outcomes)


def raise_for_unfinished(outcomes: dict[str, tuple[str, Any]]) -> None:
    """Raise for the layers of ``outcomes`` (name -> (kind, message) from the workers) that did not
    finish: StudyError naming the failed ones (and any interrupted beside them), or StudyInterrupted
    when layers were only interrupted (a signal sent to their worker alone: they wrote a checkpoint)."""
    failed = {name: message for name, (kind, message) in outcomes.items() if kind == "failed"}
    stopped = sorted(name for name, (kind, _) in outcomes.items() if kind == "interrupted")
    resume = f"interrupted, with a checkpoint: {', '.join(stopped)}" if stopped else ""
    if failed:
        lines = "; ".join(f"{name}: {message}" for name, message in failed.items())
        raise StudyError(f"{len(failed)} layer(s) failed ({lines}). Tracebacks are in layers/<name>/error.txt. "
                         + (f"{len(stopped)} layer(s) {resume}. " if stopped else "")
                         + "Finished layers are kept; rerun to retry the others.", bad_input=False)
    if stopped:
        raise StudyInterrupted(f"study interrupted: {len(stopped)} layer(s) {resume}; rerun the same command "
                               "to resume")


_ACTION_TEXT = {"simulate": "simulation started", "resume": "simulation resumed from its checkpoint",
                "analyse": "analysis started (simulation already finished)"}


def _start_with_threads(process: mp.process.BaseProcess, threads: int) -> None:
    """Start a spawned worker whose numba uses ``threads`` threads.

    NUMBA_NUM_THREADS must be in the environment before the child imports numba
    (which it does while unpickling its task), so it is set around the spawn.
    """
    previous = os.environ.get("NUMBA_NUM_THREADS")
    os.environ["NUMBA_NUM_THREADS"] = str(threads)
    try:
        process.start()
    finally:
        if previous is None:
            del os.environ["NUMBA_NUM_THREADS"]
        else:
            os.environ["NUMBA_NUM_THREADS"] = previous


def _raise_interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt
