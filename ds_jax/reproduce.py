"""``ds-jax reproduce``: regenerates the thesis's results into a Markdown report
(``report.md``) and its self-contained HTML twin (``report.html``, figures embedded).

This module only orchestrates (select, run, cache, write). Each study lives in the package
of the code it measures: :mod:`ds_jax.fuzzy.study`, :mod:`ds_jax.tank.study`,
:mod:`ds_jax.distil.study`, :mod:`ds_jax.fleet.study` and :mod:`ds_jax.spatial.study`, each
with a function ``(outdir, quick=, progress=)``.

The report is a sequence of *studies*. A study is a function ``(outdir, quick) -> str``
(or ``-> (str, rows)``) that writes its files under ``outdir`` (normally in
``outdir/<study name>/``) and returns a Markdown section whose links are relative to
``outdir``; ``rows`` are ``(quantity, thesis, ds_jax, note)`` tuples collected into the
report's first table (``quantity | thesis | ds_jax | note``). Studies run in the order of
:data:`STUDIES`; one that raises is reported in the report (with its traceback) and the
others still run; :func:`run` then returns a non-zero status. A study that produced part
of its output before failing raises :class:`StudyFailed` carrying that partial section.

Every headline row must carry a value computed by the study (:func:`check_rows`: a row
with an empty ds_jax cell marks the study FAILED). The studies cache their finished parts
under ``outdir`` (JSON keyed by their settings), so rerunning ``run`` on the same folder
resumes an interrupted run and recomputes nothing that finished.

Add a study by writing its function in its package's ``study.py`` and appending a
:class:`Study` to :data:`STUDIES`.
"""

from __future__ import annotations

import dataclasses
import datetime
import importlib
import pathlib
import platform
import time
import traceback
from collections.abc import Callable, Sequence

import numpy as np

from ._util import atomic_text, output_lock

REPORT = "report.md"

#: Whether the running studies show their own progress (set by :func:`run`).
_PROGRESS = [True]


class StudyFailed(Exception):
    """Raised by a study that wrote part of its section before something failed.

    Attributes:
        section: the Markdown written so far (failures described in it).
    """

    def __init__(self, message: str, section: str):
        super().__init__(message)
        self.section = section


@dataclasses.dataclass(frozen=True)
class Study:
    """A named step of the report: ``func(outdir, quick) -> markdown section``."""

    name: str
    title: str
    func: Callable[[pathlib.Path, bool], str]


def _study(module: str, func: str) -> Callable[[pathlib.Path, bool], object]:
    """``(outdir, quick) -> module.func(outdir, quick=quick, progress=...)``; the module is
    imported when the study runs (``ds-jax reproduce --help`` imports no JAX)."""

    def call(outdir: pathlib.Path, quick: bool):
        mod = importlib.import_module(module, __package__)
        return getattr(mod, func)(outdir, quick=quick, progress=_PROGRESS[0])

    call.__name__ = call.__qualname__ = func
    call.__doc__ = f"``ds_jax{module}.{func}`` (see there)."
    return call


#: The studies of the report, in order.
STUDIES: list[Study] = [
    Study("fuzzy_controllers", "Fuzzy controllers of ch.4 (Tables 1-3, Figs. 4, 5, 8, 13)",
          _study(".fuzzy.study", "fuzzy_study")),
    Study("fuzzy_fit", "Learning from data: ANFIS on Mackey-Glass (Jang 1993, fuzzy.fit)",
          _study(".fuzzy.study", "fit_study")),
    Study("tank", "Tank inspection of ch.3 (sphere fit, layout, grid, confidence, Table 3)",
          _study(".tank.study", "tank_study")),
    Study("distil", "Distillation of the confidence FIS into the 4-6-1 net (ch.3 §4.6)",
          _study(".distil.study", "distil_study")),
    Study("fleet", "Quadral-fuzzy fleet of ch.4 (Fig. 14-15 course, collisions, distance "
          "deviation, random-course batch)", _study(".fleet.study", "fleet_study")),
    Study("spatial", "DeepSpatial of ch.5-6 (tokens, tracking, prediction, Table II)",
          _study(".spatial.study", "spatial_study")),
]


# =========================================================================== runner

#: Cells of the ds_jax column that mean "no value" (a study must never leave one).
EMPTY_CELLS = ("", "-", "–", "—", "nan", "none", "n/a")

#: Relative difference from the thesis's number beyond which a headline row must say why
#: in its note (thesis 0: any difference; a bound "≤ x": exceeding it).
#: ``tests/test_report_notes.py`` checks every study's rows against it.
TOLERANCE = 0.05


def check_rows(name: str, rows) -> list[tuple[str, str, str, str]]:
    """The headline rows of study ``name`` as 4-tuples of strings.

    Raises:
        TypeError: ``rows`` is not a sequence of ``(quantity, thesis, ds_jax, note)``.
        ValueError: a row's quantity or ds_jax cell is empty (``EMPTY_CELLS``), naming it.
    """
    if isinstance(rows, (str, bytes)) or not hasattr(rows, "__iter__"):
        raise TypeError(f"rows of study {name!r}: expected a sequence of (quantity, thesis, "
                        f"ds_jax, note) tuples, got {type(rows).__name__}")
    out, empty = [], []
    for i, r in enumerate(rows):
        if isinstance(r, (str, bytes)) or not hasattr(r, "__len__") or len(r) != 4:
            raise TypeError(f"rows of study {name!r}: row {i} is {r!r}; expected a "
                            "(quantity, thesis, ds_jax, note) tuple")
        q, th, ours, note = ("" if c is None else str(c) for c in r)
        if q.strip() == "" or ours.strip().lower() in EMPTY_CELLS:
            empty.append(q or f"row {i}")
        out.append((q, th, ours, note))
    if empty:
        raise ValueError(f"rows of study {name!r}: empty ds_jax cell in {empty}")
    return out


def _cell(c) -> str:
    return str(c).replace("|", "\\|").replace("\n", " ")


def _headline(rows) -> str:
    """The report's first table: every thesis number beside ds_jax's."""
    lines = ["## Thesis numbers and ds_jax\n", "| quantity | thesis | ds_jax | note |",
             "|---|---|---|---|"]
    for q, th, ours, note in rows:
        lines.append("| " + " | ".join(_cell(c) for c in (q, th, ours, note)) + " |")
    if not rows:
        lines.append("| (no study has produced numbers yet) | | | |")
    return "\n".join(lines) + "\n"


def _header(quick: bool, results) -> str:
    import jax

    from . import __version__

    lines = [
        "# ds_jax reproduction report\n",
        "Teixeira (UTFPR 2021), reproduced with ds_jax.\n",
        f"- generated: {datetime.datetime.now().isoformat(timespec='seconds')}",
        (f"- mode: {'quick (the default: small sizes)' if quick else 'full (--full)'}; "
         "see README.md for what `--full` changes"),
        (f"- ds_jax {__version__}, jax {jax.__version__} ({jax.default_backend()}, "
         f"x64 {'on' if jax.config.jax_enable_x64 else 'off'}), numpy {np.__version__}, "
         f"Python {platform.python_version()}"),
        ("- times inside the sections (compilation, training, per-voxel and per-frame "
         "times) are those of the run that computed each part; a rerun that reuses the "
         "cached parts repeats them, and the table's time is this run's\n"),
        "| study | status | time |",
        "|---|---|---|",
    ]
    for st, status, secs in results:
        lines.append(f"| [{st.title}](#{st.name}) | {status} | "
                     f"{'' if secs is None else f'{secs:.1f} s'} |")
    return "\n".join(lines) + "\n"


def names() -> list[str]:
    """The names of :data:`STUDIES`, in report order."""
    return [st.name for st in STUDIES]


def select(only: str | Sequence[str] | None) -> list[Study]:
    """The studies named in ``only`` (comma-separated or a list; None = all), in report
    order, each once.

    Raises:
        ValueError: an unknown or empty name, listing the known ones.
    """
    if only is None:
        return list(STUDIES)
    if not isinstance(only, str) and not (isinstance(only, Sequence)
                                          and all(isinstance(n, str) for n in only)):
        raise TypeError(f"only: expected a comma-separated string or a list of study "
                        f"names, got {type(only).__name__}")
    parts = only.split(",") if isinstance(only, str) else list(only)
    wanted = [n.strip() for n in parts]
    known = names()
    bad = [n for n in wanted if n not in known]
    if bad or not wanted:
        what = ", ".join(repr(n) for n in bad) if bad else "(nothing)"
        raise ValueError(f"only: unknown study {what}; expected comma-separated names from: "
                         f"{', '.join(known)}")
    return [st for st in STUDIES if st.name in wanted]


def run(outdir="reproduce-out", quick: bool = False,
        studies: Sequence[Study] | None = None, progress: bool = True) -> int:
    """Runs the studies and writes ``outdir/report.md`` and its self-contained HTML twin
    ``outdir/report.html`` (both rewritten after every study, so a crash keeps what was
    done). The studies cache their parts under ``outdir``: a rerun reuses them.

    The folder holds ``.ds_jax.lock`` while the studies run (:func:`ds_jax._util.output_lock`):
    a second run on it is refused. Both reports are written atomically.

    Returns:
        0 when every study succeeded, 1 otherwise.

    Raises:
        ds_jax._util.OutputLockedError: another live run holds ``outdir``.
    """
    from tqdm.auto import tqdm

    outdir = pathlib.Path(outdir)
    with output_lock(outdir):  # one run per folder: two would mix their parts
        studies = list(STUDIES if studies is None else studies)
        results = [(st, "pending", None) for st in studies]
        sections: list[str] = []
        headline: list[tuple] = []

        def write():
            text = (_header(quick, results) + "\n" + _headline(headline) + "\n"
                    + "\n".join(sections))
            atomic_text(outdir / REPORT, text)
            atomic_text(outdir / HTML_REPORT, markdown_to_html(text, outdir))

        write()
        ok = True
        _PROGRESS[0] = bool(progress)
        bar = tqdm(studies, desc="reproduce", unit="study", disable=not progress)
        for k, st in enumerate(bar):
            bar.set_postfix_str(st.name)
            t0 = time.perf_counter()
            anchor = f'<a id="{st.name}"></a>\n\n'
            try:
                md = st.func(outdir, quick)
                status = "ok"
                if isinstance(md, tuple):
                    md, rows = md
                    try:
                        headline.extend(check_rows(st.name, rows))
                    except (TypeError, ValueError) as e:
                        headline.extend(tuple(r) for r in rows if len(r) == 4)
                        md = f"{md}\n\n**Study `{st.name}` FAILED**: {e}\n"
                        status = "**FAILED**"
            except StudyFailed as e:
                md = (f"{e.section}\n\n**Study `{st.name}` FAILED**: {e}\n")
                status = "**FAILED**"
            except Exception:  # noqa: BLE001 - reported in the report, the others still run
                md = (f"## {st.title}\n\n**Study `{st.name}` FAILED**:\n\n```\n"
                      f"{traceback.format_exc().rstrip()}\n```\n")
                status = "**FAILED**"
            ok &= status == "ok"
            results[k] = (st, status, time.perf_counter() - t0)
            sections.append(anchor + md)
            write()
        bar.close()
        return 0 if ok else 1


# =========================================================================== HTML

HTML_REPORT = "report.html"

_MIME = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg",
         ".gif": "image/gif", ".svg": "image/svg+xml"}

_CSS = """\
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1200px;
margin:2em auto;padding:0 1em;line-height:1.45;color:#222}
table{border-collapse:collapse;margin:1em 0;font-size:.92em}
th,td{border:1px solid #bbb;padding:.25em .5em;vertical-align:top}
th{background:#eee}tr:nth-child(even) td{background:#f8f8f8}
code{background:#f2f2f2;padding:0 .2em;border-radius:3px}
pre{background:#f2f2f2;padding:.6em;overflow-x:auto}pre code{background:none;padding:0}
img{max-width:100%;height:auto}"""

#: A line holding only a section anchor, as :func:`run` writes them.
_ANCHOR_LINE = r'^<a id="([A-Za-z0-9_\-]+)"></a>[ \t]*$'


def _data_uri(src: str, base: pathlib.Path | None) -> str:
    """``src`` as a ``data:`` URI when it names an image file under ``base``, else itself."""
    import base64
    import urllib.parse

    if base is None or "://" in src or src.startswith(("data:", "#", "/")):
        return src
    path = base / urllib.parse.unquote(src)
    mime = _MIME.get(path.suffix.lower())
    if mime is None or not path.is_file():
        return src
    return f"data:{mime};base64,{base64.b64encode(path.read_bytes()).decode('ascii')}"


def _renderer(base: pathlib.Path | None):
    """CommonMark with GFM pipe tables (markdown-it-py), raw HTML escaped, images under
    ``base`` embedded."""
    from markdown_it import MarkdownIt

    md = MarkdownIt("commonmark", {"html": False}).enable("table")

    def image(self, tokens, idx, options, env):
        tok = tokens[idx]
        tok.attrSet("src", _data_uri(str(tok.attrGet("src") or ""), base))
        return self.image(tokens, idx, options, env)

    md.add_render_rule("image", image)
    return md


def markdown_to_html(text: str, base=None, title: str = "ds_jax reproduction report") -> str:
    """A self-contained HTML page of Markdown ``text`` (CommonMark plus pipe tables, through
    markdown-it-py; raw HTML is shown as text, except the ``<a id="..."></a>`` lines the
    runner puts before each section, which stay anchors).

    Images whose path (relative to the folder ``base``) names a PNG/JPEG/GIF/SVG file
    are embedded as base64 ``data:`` URIs, so the page needs no other file; with
    ``base=None`` image paths are kept as they are.

    Raises:
        TypeError: ``text`` is not a str.
    """
    import html
    import re

    if not isinstance(text, str):
        raise TypeError(f"text: expected the Markdown as str, got {type(text).__name__}")
    md = _renderer(None if base is None else pathlib.Path(base))
    parts = re.split(_ANCHOR_LINE, text, flags=re.MULTILINE)
    body = [md.render(parts[0])]
    for anchor, chunk in zip(parts[1::2], parts[2::2]):
        body += [f'<a id="{anchor}"></a>\n', md.render(chunk)]
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n<style>\n{_CSS}\n</style>\n</head>\n"
            "<body>\n" + "".join(body) + "</body>\n</html>\n")
