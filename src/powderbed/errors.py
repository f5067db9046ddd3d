"""One formatter for every error a user sees: invalid config and study files, run directories, paths.

:func:`format_validation_error` turns a pydantic ``ValidationError`` of any powderbed model
(scenario config, study file, analysis options) into one message that names each key, what
is allowed, what was given and, for a misspelt key, the nearest allowed one.
:func:`describe` and :func:`exit_code` give the message and the exit status of any exception
a command stops on; ``powderbed.cli`` prints them as ``Error: ...``.

Exit codes: 2 for a bad input (config, study, particle file, run directory, output path),
1 for a run that failed (unstable simulation, full disk, failed study layers),
130 for Ctrl-C (SIGINT) and 143 for SIGTERM, the conventional 128 + signal number.
"""

from __future__ import annotations

import difflib
import errno
import math
import os
import signal
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from pydantic import BaseModel, ValidationError

#: exit status of a command stopped by a bad input, and of a failed run
EXIT_BAD_INPUT = 2
EXIT_FAILED = 1


def interrupt_exit_code(signum: int) -> int:
    """128 + the signal number: 130 for SIGINT (Ctrl-C), 143 for SIGTERM (batch schedulers)."""
    return 128 + int(signum)


def _submodel(model: type[BaseModel] | None, loc: tuple) -> type[BaseModel] | None:
    """The model of the section at ``loc`` below ``model`` (None where ``loc`` leaves the models)."""
    for part in loc:
        if model is None:
            return None
        field = model.model_fields.get(str(part))
        annotation = field.annotation if field is not None else None
        if not (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
            return None
        model = annotation
    return model


def _field(model: type[BaseModel] | None, loc: tuple):
    section = _submodel(model, loc[:-1]) if loc else None
    return section.model_fields.get(str(loc[-1])) if section is not None else None


def _value_text(value: Any) -> str:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)  # nan, inf: as TOML writes them
    return repr(value)


def format_validation_error(exc: ValidationError, header: str, model: type[BaseModel] | None = None,
                            prefix: str = "", cross_field_keys: tuple[str, ...] = (),
                            key_name: Callable[[str], str] | None = None) -> str:
    """One message for all problems of ``exc``, headed by ``header`` (``invalid config (run.toml)``, a file name).

    ``model``: the root model validated (for did-you-mean hints and field descriptions);
    ``prefix``: prepended to every key (e.g. ``"analysis."``); ``cross_field_keys``: dotted
    keys that messages of cross-field checks start with (those are shown as they are);
    ``key_name``: how a key is shown (default ``'section.key'``; a command shows its option, ``--key``).
    """
    show = key_name or (lambda key: f"'{key}'")
    problems = []
    for err in exc.errors():
        parts = tuple(p for p in err["loc"] if not str(p).startswith("function-"))
        loc = prefix + ".".join(str(p) for p in parts)
        if err["type"] == "extra_forbidden":
            section = _submodel(model, parts[:-1])
            allowed = list(section.model_fields) if section is not None else []
            hint = difflib.get_close_matches(str(parts[-1]), allowed, n=1)
            problems.append(f"unknown key {show(loc)}" + (f" (did you mean '{hint[0]}'?)" if hint else "")
                            + (f"; allowed keys here: {', '.join(allowed)}" if allowed else ""))
            continue
        message = err["msg"].removeprefix("Value error, ")
        if cross_field_keys and message.startswith(tuple(f"{k}:" for k in cross_field_keys)):
            problems.append(message)
            continue
        if err["type"] in ("finite_number",):
            message = "must be a finite number"
        field = _field(model, parts)
        description = field.description if field is not None and field.description else ""
        got = f" (got {_value_text(err['input'])})" if "input" in err and not isinstance(err["input"], dict) else ""
        where = show(loc) if loc else "file"
        meaning = f"; {loc.split('.')[-1]} is the {description}" if description else ""
        problems.append(f"{where}: {message}{got}{meaning}")
    if not problems:
        problems = [str(exc)]
    return f"{header}:" + ("\n  " + "\n  ".join(problems) if len(problems) > 1 else " " + problems[0])


def _os_message(exc: OSError) -> str:
    """'cannot write PATH: reason' for an OSError of an output path, naming the part that is wrong."""
    from powderbed.atomic import DiskFullError

    if isinstance(exc, DiskFullError):
        return str(exc)
    path = exc.filename
    reason = exc.strerror or str(exc)
    if path is None:
        return f"{reason}"
    if exc.errno == errno.ENOTDIR:
        parent = next((p for p in _parents(path) if os.path.exists(p) and not os.path.isdir(p)), None)
        if parent is not None:
            return f"cannot create {path}: {parent} is a file, not a directory; choose another output path"
    if exc.errno in (errno.EROFS, errno.EACCES, errno.EPERM, errno.ENOENT):
        return f"cannot write {path}: {reason.lower()}; choose a writable output directory"
    return f"cannot write {path}: {reason.lower()}"


def _parents(path: str) -> list[str]:
    out, current = [], os.path.abspath(path)
    while True:
        parent = os.path.dirname(current)
        if parent == current:
            return out
        out.append(parent)
        current = parent


def describe(exc: BaseException) -> str:
    """The one-line (or one-paragraph) message shown for ``exc``."""
    from powderbed.atomic import is_disk_full

    if isinstance(exc, OSError) and is_disk_full(exc):
        from powderbed.atomic import DiskFullError

        return str(exc if isinstance(exc, DiskFullError) else DiskFullError(exc.filename or "a file"))
    if isinstance(exc, OSError):
        return _os_message(exc)
    return str(exc)


def exit_code(exc: BaseException) -> int:
    """Exit status for ``exc`` (see the module docstring)."""
    from powderbed.atomic import is_disk_full

    signum = getattr(exc, "signum", None)
    if isinstance(exc, KeyboardInterrupt) or signum is not None:
        return interrupt_exit_code(signum if signum is not None else signal.SIGINT)
    if isinstance(exc, OSError) and is_disk_full(exc):
        return EXIT_FAILED
    bad_input = getattr(exc, "bad_input", None)
    if bad_input is not None:
        return EXIT_BAD_INPUT if bad_input else EXIT_FAILED
    if isinstance(exc, (ValueError, OSError)):
        return EXIT_BAD_INPUT
    return EXIT_FAILED


@contextmanager
def reported_errors(interrupted: Callable[[KeyboardInterrupt], str] | None = None) -> Iterator[None]:
    """Around a command's work: print ``Error: <describe(exc)>`` and exit with :func:`exit_code`.

    ``interrupted(exc)`` gives the message for Ctrl-C / SIGTERM (exit 130 / 143); without it an
    interrupt propagates.  Click's own usage errors pass through unchanged.
    """
    import click

    try:
        yield
    except KeyboardInterrupt as exc:
        if interrupted is None:
            raise
        click.echo(interrupted(exc), err=True)
        sys.exit(exit_code(exc))
    except (ValueError, OSError, RuntimeError) as exc:
        click.echo(f"Error: {describe(exc)}", err=True)
        sys.exit(exit_code(exc))
