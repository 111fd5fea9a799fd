"""Small helpers shared by the studies and the command lines (no JAX import here).

* :func:`atomic_json` / :func:`cached_json`: the resumable parts of every study — a part's
  result is written to ``folder/name.json`` atomically (temporary file + ``os.replace``), under
  a hash of the settings it was computed with, so an interrupted run loses only the part in
  progress and a rerun with other settings recomputes.
* ``positive_int`` / ``positive_float``: ``argparse`` types with one-line error messages.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import pathlib
import platform
import tempfile

import numpy as np


def json_default(x):
    """``json.dump`` fallback for numpy scalars and arrays (anything else: ``str``)."""
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def atomic_write(path, write) -> pathlib.Path:
    """Calls ``write(fh)`` on a binary temporary file beside ``path``, syncs it and renames
    it over ``path``: a reader (or a run interrupted at any point) sees the old file or the
    new one, never a truncated one. The temporary file is removed on any failure; the
    folder must exist."""
    path = pathlib.Path(path)
    parent = path.parent if str(path.parent) else pathlib.Path(".")
    fd, tmp = tempfile.mkstemp(dir=parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        pathlib.Path(tmp).unlink(missing_ok=True)
        raise
    try:  # make the rename durable too (POSIX; best effort elsewhere)
        dfd = os.open(parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass
    return path


def atomic_json(path, obj) -> None:
    """Writes ``obj`` as JSON to ``path`` atomically (:func:`atomic_write`); creates the
    parent folders; numpy values are converted (:func:`json_default`)."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(obj, indent=1, default=json_default).encode("utf-8")
    atomic_write(path, lambda fh: fh.write(text))


def settings_key(settings: dict) -> str:
    """SHA-256 of the settings' canonical JSON (sorted keys)."""
    text = json.dumps(settings, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def cached_json(folder, name: str, settings: dict, compute):
    """``compute()`` cached in ``folder/name.json`` under a hash of ``settings``.

    A file with another key (other settings), a truncated or a foreign file is recomputed
    and replaced; the result must be JSON-serialisable (numpy values are converted).
    """
    key = settings_key(settings)
    path = pathlib.Path(folder) / f"{name}.json"
    if path.exists():
        try:
            old = json.loads(path.read_text())
            if isinstance(old, dict) and old.get("_key") == key:
                return old["result"]
        except (json.JSONDecodeError, KeyError, UnicodeDecodeError):
            pass  # truncated or foreign: recompute
    result = compute()
    atomic_json(path, {"_key": key, "settings": settings, "result": result})
    # what a rerun would read back (numpy values as plain JSON)
    return json.loads(json.dumps(result, default=json_default))


def positive_int(text: str) -> int:
    """``argparse`` type: an integer >= 1."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def positive_float(text: str) -> float:
    """``argparse`` type: a finite number > 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return v


def standalone_main(argv, prog: str, description: str, add_parsers, handle, dest: str) -> int:
    """The standalone entry of a subcommand module: builds a parser whose subcommands
    ``add_parsers(subparsers)`` adds, parses ``argv`` (``sys.argv[1:]`` when None) and
    returns ``handle(args)``. A missing file, a bad value or an OS error ends with one line
    ``PROG: error: ...`` on stderr and exit status 2 (no traceback)."""
    import sys

    p = argparse.ArgumentParser(prog=prog, description=description)
    sub = p.add_subparsers(dest=dest, metavar="COMMAND", required=True)
    add_parsers(sub)
    args = p.parse_args(sys.argv[1:] if argv is None else list(argv))
    try:
        return handle(args)
    except FileNotFoundError as e:
        msg = f"{e.filename}: no such file" if e.filename else str(e)
    except (ValueError, OSError) as e:
        msg = str(e)
    print(f"{prog}: error: {' '.join(msg.split())}", file=sys.stderr)
    raise SystemExit(2)


def cpu_model() -> str:
    """CPU model name (``/proc/cpuinfo`` on Linux; ``platform.processor()`` elsewhere)."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def usable_cpus() -> int:
    """Cores this process may run on (its affinity mask; ``os.cpu_count()`` elsewhere)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return os.cpu_count() or 1
