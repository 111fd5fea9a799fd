"""``load`` and ``save``: an engine file of any supported format, chosen by its suffix."""

from __future__ import annotations

import importlib
import inspect
import os
import pathlib

# suffix -> (module of this package, reader, writer), imported when first used: FLL,
# MATLAB Fuzzy Logic Toolbox, IEC 61131-7 Fuzzy Control Language
FORMATS = {".fll": ("_api", "load_fll", "write_fll"), ".fis": ("_fis", "load_fis", "write_fis"),
           ".fcl": ("_fcl", "load_fcl", "write_fcl")}


def _suffix(path, what: str) -> str:
    if not isinstance(path, str | os.PathLike):
        raise TypeError(f"{what} must be a str or os.PathLike path, got "
                        f"{type(path).__name__}")
    suffix = pathlib.Path(os.fspath(path)).suffix.lower()
    if suffix not in FORMATS:
        raise ValueError(f"{what} {os.fspath(path)!r}: unknown engine format "
                         f"{suffix or '(no suffix)'!r}; expected one of {list(FORMATS)}")
    return suffix


def _function(suffix: str, which: int):
    module, *names = FORMATS[suffix]
    return getattr(importlib.import_module(f".{module}", __package__), names[which])


def load(path, **kwargs):
    """Loads the engine file ``path``, its format chosen by the suffix (case ignored):
    ``.fll`` (:func:`load_fll`), ``.fis`` (:func:`load_fis`), ``.fcl`` (:func:`load_fcl`).

    ``kwargs`` go to that reader (``semantics=`` is common to all three;
    ``default_resolution=`` and ``duplicate_terms=`` to each as it defines them).

    Raises:
        ValueError: an unknown suffix (the known ones listed); the reader's errors
            (``FllError``, a ValueError, naming the file, line and token).
        TypeError: ``path`` is not a str or os.PathLike, or a keyword the reader lacks.
    """
    suffix = _suffix(path, "path")
    loader = _function(suffix, 0)
    known = inspect.signature(loader).parameters
    for k in kwargs:
        if k not in known or k == "path_or_text":
            raise TypeError(f"{loader.__name__} ({suffix} files) takes no keyword {k!r}")
    return loader(pathlib.Path(os.fspath(path)), **kwargs)


def save(engine, path, params=None) -> str:
    """Writes ``engine`` to ``path`` in the format of its suffix (``.fll``, ``.fis``,
    ``.fcl``), atomically; returns the text. A ValueError names what the format cannot
    hold (nothing is written then)."""
    from .._util import atomic_text

    writer = _function(_suffix(path, "path"), 1)
    text = writer(engine) if params is None else writer(engine, params)
    atomic_text(path, text)
    return text
