"""Small helpers shared by the studies and the command lines (no JAX import here).

* :func:`atomic_write` and its wrappers :func:`atomic_json`, :func:`atomic_text`,
  :func:`atomic_savez` and :func:`atomic_savefig`: every file ds_jax writes goes to a
  temporary file beside the target, is fsync'ed and renamed over it, so a reader (or a run
  killed at any moment, ``kill -9`` included) sees the old file or the new one, never a
  truncated one. Files get mode ``0o666 & ~umask`` (0644 under the usual umask 022), like
  any tool's output.
* :func:`cached_json`: the resumable parts of every study — a part's result is written to
  ``folder/name.json`` under a hash of the settings it was computed with, beside a sha256
  of the result and of every artefact (figure, ``.npz``) the part wrote. A rerun reuses the
  part only when all of them verify; a hand-edited result, or an artefact that is missing,
  empty or changed, is recomputed with one :class:`ArtefactWarning`.
* :func:`output_lock`: a context manager holding ``folder/.ds_jax.lock`` (pid and host of
  the holder) while a command writes its ``--out`` folder; a second run on the same folder
  is refused with :class:`OutputLockedError`, a lock left by a dead process is taken over
  with an :class:`ArtefactWarning`.
* ``positive_int`` / ``positive_float``: ``argparse`` types with one-line error messages.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import errno
import hashlib
import json
import math
import os
import pathlib
import platform
import socket
import sys
import tempfile
import threading
import warnings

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


class ArtefactWarning(UserWarning):
    """A cached part or an output lock was not what it claimed to be (hand-edited,
    missing, empty or left by a dead process); ds_jax recomputed or took it over."""


class OutputLockedError(BlockingIOError):
    """Another live process holds the output folder's lock (:func:`output_lock`).

    Attributes:
        holder: the lock file's content (``pid``, ``host``, ``since``, ``argv``).
    """

    def __init__(self, message: str, holder: dict | None = None):
        super().__init__(message)
        self.holder = dict(holder or {})


_UMASK_LOCK = threading.Lock()


def current_umask() -> int:
    """The process's umask (``/proc/self/status`` on Linux, else a set-and-restore of
    ``os.umask`` under a lock)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def atomic_write(path, write) -> pathlib.Path:
    """Calls ``write(fh)`` on a binary temporary file beside ``path``, syncs it and renames
    it over ``path``: a reader (or a run interrupted at any point) sees the old file or the
    new one, never a truncated one. The file gets mode ``0o666 & ~umask`` (what ``open``
    would give a new file; ``mkstemp``'s 0600 is not kept). The temporary file is removed
    on any failure; the folder must exist."""
    path = pathlib.Path(path)
    parent = path.parent if str(path.parent) else pathlib.Path(".")
    fd, tmp = tempfile.mkstemp(dir=parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o666 & ~current_umask())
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


def atomic_text(path, text: str, encoding: str = "utf-8") -> pathlib.Path:
    """Writes ``text`` to ``path`` atomically (:func:`atomic_write`)."""
    data = text.encode(encoding)
    return atomic_write(path, lambda fh: fh.write(data))


def atomic_savez(path, *, compressed: bool = False, **arrays) -> pathlib.Path:
    """``numpy.savez`` (or ``savez_compressed``) of ``arrays`` to ``path`` atomically, the
    name kept exactly as given (numpy would append ``.npz`` to a bare name)."""
    import numpy as np

    save = np.savez_compressed if compressed else np.savez
    return atomic_write(path, lambda fh: save(fh, **arrays))


def atomic_savefig(fig, path, **kwargs) -> pathlib.Path:
    """``fig.savefig(path, **kwargs)`` rendered into a temporary file beside ``path`` and
    renamed over it (a kill mid-render leaves the old figure or none, never a 0-byte one).
    The format comes from ``kwargs["format"]`` or the suffix of ``path`` (``png`` without
    one)."""
    path = pathlib.Path(path)
    fmt = kwargs.pop("format", None) or (path.suffix[1:].lower() or "png")
    return atomic_write(path, lambda fh: fig.savefig(fh, format=fmt, **kwargs))


def file_sha256(path) -> str:
    """sha256 hex digest of a file's bytes (read in 1 MiB blocks)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def settings_key(settings: dict) -> str:
    """SHA-256 of the settings' canonical JSON (sorted keys)."""
    text = json.dumps(settings, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _result_sha256(result) -> str:
    """sha256 of a JSON result's canonical text (sorted keys, numpy values converted)."""
    text = json.dumps(result, sort_keys=True, default=json_default)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _cache_problem(folder: pathlib.Path, old, key: str) -> str | None:
    """Why a cached part cannot be reused (None: it verifies)."""
    if not isinstance(old, dict) or "_key" not in old or "result" not in old:
        return "not a ds_jax cache file"
    if old.get("_key") != key:
        return ""  # other settings: recompute without a warning
    want = old.get("result_sha256")
    if not isinstance(want, str):
        return "it has no content hash (written by an older ds_jax)"
    if _result_sha256(old["result"]) != want:
        return "its result does not match its sha256 (edited by hand?)"
    arts = old.get("artefacts", {})
    if not isinstance(arts, dict):
        return "its artefact list is malformed"
    for name, sha in arts.items():
        p = folder / name
        if not p.is_file():
            return f"its artefact {name} is missing"
        if p.stat().st_size == 0:
            return f"its artefact {name} is empty"
        if file_sha256(p) != sha:
            return f"its artefact {name} does not match its sha256"
    return None


def cached_json(folder, name: str, settings: dict, compute, *, artefacts=()):
    """``compute()`` cached in ``folder/name.json`` under a hash of ``settings``.

    The file holds the settings' key, the result, a sha256 of the result and a sha256 of
    every artefact (a file ``compute`` wrote into ``folder``). A part is reused only when
    its key matches and every hash verifies; otherwise it is recomputed and replaced — with
    one :class:`ArtefactWarning` naming the reason when the settings matched (an edited
    result, an artefact missing, empty or changed, a file without hashes), silently when
    the settings changed. A truncated or foreign file is recomputed with a warning too.

    Args:
        folder: the part's folder (created).
        name: the part's name (``folder/name.json``).
        settings: JSON-serialisable settings the result depends on.
        compute: ``() -> result`` (JSON-serialisable; numpy values are converted).
        artefacts: names (relative to ``folder``) of the files ``compute`` writes, or a
            callable ``result -> names``; each must exist and be non-empty afterwards.

    Returns:
        The result as a rerun would read it back (numpy values as plain JSON).

    Raises:
        ValueError: an artefact is missing or empty right after ``compute``.
    """
    folder = pathlib.Path(folder)
    key = settings_key(settings)
    path = folder / f"{name}.json"
    if path.exists():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError, OSError):
            old = None
        why = _cache_problem(folder, old, key)
        if why is None:
            return old["result"]
        if why:
            warnings.warn(f"{path}: recomputing the cached part: {why}", ArtefactWarning,
                          stacklevel=2)
    result = compute()
    result = json.loads(json.dumps(result, default=json_default))
    names = artefacts(result) if callable(artefacts) else artefacts
    hashes = {}
    for a in names or ():
        p = folder / a
        if not p.is_file() or p.stat().st_size == 0:
            raise ValueError(f"{name}: the part's artefact {p} is missing or empty after "
                             f"computing it")
        hashes[str(a)] = file_sha256(p)
    atomic_json(path, {"_key": key, "settings": settings, "result": result,
                       "result_sha256": _result_sha256(result), "artefacts": hashes})
    return result


# ------------------------------------------------------------------------ output lock

LOCK_NAME = ".ds_jax.lock"
LOCK_FORMAT = "ds_jax.lock"
_HELD: dict = {}  # resolved lock path -> [depth, fd] of the locks this process holds
_HELD_LOCK = threading.Lock()


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    except OSError:
        return True
    return True


def _read_holder(fd) -> dict:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        raw = b""
        while chunk := os.read(fd, 65536):
            raw += chunk
            if len(raw) > 1 << 20:
                break
        obj = json.loads(raw.decode("utf-8")) if raw.strip() else {}
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return {}
    return obj if isinstance(obj, dict) else {}


def _describe_holder(h: dict) -> str:
    pid, host = h.get("pid", "?"), h.get("host", "?")
    since = f" since {h['since']}" if h.get("since") else ""
    return f"pid {pid} on {host}{since}"


def _try_flock(fd) -> tuple[bool, bool]:
    """``(locked, kernel_lock)``: whether ``fd`` is now locked, and whether that is an
    ``flock`` (False where there is none, e.g. Windows: the pid check alone decides)."""
    try:
        import fcntl
    except ImportError:
        return True, False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
        if e.errno in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
            return False, True
        raise
    return True, True


def _acquire(lock: pathlib.Path) -> int:
    """Opens and locks ``lock``; returns the fd (OutputLockedError when held)."""
    host = socket.gethostname()
    for _ in range(20):
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            locked, kernel = _try_flock(fd)
            holder = _read_holder(fd)
            if locked:
                try:  # the file we locked must still be the one at the path
                    same = os.path.samestat(os.fstat(fd), os.stat(lock))
                except FileNotFoundError:
                    same = False
                if not same:
                    os.close(fd)
                    continue
            pid = holder.get("pid")
            pid = pid if isinstance(pid, int) and not isinstance(pid, bool) else None
            here = holder.get("host") == host
            alive_elsewhere = pid is not None and pid != os.getpid() and (
                not here or _pid_alive(pid))
            # a free flock on this host means the holder has ended (its pid may since have
            # been reused); another host's pid cannot be checked from here
            if not locked or (alive_elsewhere and (not here or not kernel)):
                raise OutputLockedError(
                    f"{lock.parent}: the output folder is in use by {_describe_holder(holder)}"
                    f" (lock file {lock}; if that run is gone, delete the lock file)",
                    holder)
            if pid is not None and pid != os.getpid():
                warnings.warn(f"{lock}: taking over the stale lock of "
                              f"{_describe_holder(holder)} (that process has ended)",
                              ArtefactWarning, stacklevel=4)
            mine = {"format": LOCK_FORMAT, "pid": os.getpid(), "host": host,
                    "since": datetime.datetime.now().astimezone().isoformat(
                        timespec="seconds"),
                    "argv": list(sys.argv)}
            data = (json.dumps(mine) + "\n").encode("utf-8")
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
            os.write(fd, data)
            os.fsync(fd)
            return fd
        except BaseException:
            with contextlib.suppress(OSError):
                os.close(fd)
            raise
    raise OutputLockedError(f"{lock.parent}: could not take the lock file {lock} (it keeps "
                            "being replaced)")


@contextlib.contextmanager
def output_lock(folder):
    """Holds ``folder/.ds_jax.lock`` while the block writes into ``folder``.

    The lock is an ``flock`` on the file (released by the kernel when the process dies,
    ``kill -9`` included) and the file holds the holder's pid, host, start time and
    command line. A lock held by a live process raises :class:`OutputLockedError` naming
    its pid; a lock file left by a process that has ended (this host, pid gone) is taken
    over with an :class:`ArtefactWarning`. A lock from another host whose ``flock`` is
    free is refused too (its pid cannot be checked from here). The same process may nest
    ``output_lock`` on one folder (the inner one is a no-op). The file is removed when the
    outermost block ends.

    Args:
        folder: the output folder (created with its parents).

    Yields:
        The lock file's path.

    Raises:
        OutputLockedError: another live run holds the folder (an ``OSError``: the CLIs turn
            it into one ``error:`` line and exit status 2).

    Example:
        >>> with output_lock("runs/a"):                     # doctest: +SKIP
        ...     atomic_text("runs/a/result.txt", "done")
    """
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    lock = folder / LOCK_NAME
    key = str(lock.resolve())
    with _HELD_LOCK:
        held = _HELD.get(key)
        if held is not None:
            held[0] += 1
        else:
            _HELD[key] = [1, _acquire(lock)]
    try:
        yield lock
    finally:
        with _HELD_LOCK:
            held = _HELD[key]
            held[0] -= 1
            if held[0] == 0:
                del _HELD[key]
                with contextlib.suppress(OSError):
                    lock.unlink()  # while still locked: a waiter re-checks the inode
                with contextlib.suppress(OSError):
                    os.close(held[1])


def _int_at_least(text: str, lo: int, what: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if v < lo:
        raise argparse.ArgumentTypeError(f"expected {what}, got {v}")
    return v


def positive_int(text: str) -> int:
    """``argparse`` type: an integer >= 1."""
    return _int_at_least(text, 1, "a positive integer")


def nonneg_int(text: str) -> int:
    """``argparse`` type: an integer >= 0."""
    return _int_at_least(text, 0, "an integer >= 0")


def _float_at_least(text: str, strict: bool) -> float:
    what = "a finite number > 0" if strict else "a finite number >= 0"
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not (math.isfinite(v) and (v > 0 if strict else v >= 0)):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return v


def positive_float(text: str) -> float:
    """``argparse`` type: a finite number > 0."""
    return _float_at_least(text, True)


def nonneg_float(text: str) -> float:
    """``argparse`` type: a finite number >= 0."""
    return _float_at_least(text, False)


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
