"""Shared helpers for the benchmark scripts: timing, tables, markdown sections, machine info.

Only the standard library and numpy are imported here, so the helpers can be used by processes
that must not import JAX (the peer measurements) as well as by the JAX workers.
"""

from __future__ import annotations

import datetime as _dt
import math
import platform
import re
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path

_ROOT = str(Path(__file__).resolve().parent.parent)
if _ROOT not in sys.path:  # the repository's ds_jax, also when it is not installed
    sys.path.insert(0, _ROOT)

from ds_jax._util import cpu_model, usable_cpus

__all__ = [
    "Timing",
    "cpu_model",
    "fmt_count",
    "fmt_num",
    "fmt_rate",
    "fmt_seconds",
    "machine_summary",
    "markdown_table",
    "package_version",
    "plain_table",
    "time_repeated",
    "utc_now",
    "write_markdown_section",
]


# --------------------------------------------------------------------------------------------
# timing
# --------------------------------------------------------------------------------------------


@dataclass
class Timing:
    """Wall-clock timings of one measured configuration.

    Attributes:
        first_s: duration of the first call (for JAX: tracing + compilation + one run).
        times_s: durations of the following steady-state calls.
    """

    first_s: float
    times_s: list[float] = field(default_factory=list)

    @property
    def median_s(self) -> float:
        return statistics.median(self.times_s) if self.times_s else float("nan")

    @property
    def min_s(self) -> float:
        return min(self.times_s) if self.times_s else float("nan")

    @property
    def spread(self) -> float:
        """(max - min) / median of the steady-state calls: a rough noise indicator."""
        if len(self.times_s) < 2:
            return float("nan")
        return (max(self.times_s) - min(self.times_s)) / self.median_s


def time_repeated(call: Callable[[int], object], repeats: int = 5) -> Timing:
    """Time ``call(0)`` once (first call) and then ``call(1) .. call(repeats)``.

    ``call`` receives the call index so that a caller can feed different data to each call (for
    peers that cache results of repeated inputs). ``call`` must block until its work is done
    (for JAX: ``.block_until_ready()``).
    """
    if repeats < 1:
        raise ValueError("repeats must be >= 1")
    t0 = time.perf_counter()
    call(0)
    first = time.perf_counter() - t0
    times = []
    for i in range(1, repeats + 1):
        t0 = time.perf_counter()
        call(i)
        times.append(time.perf_counter() - t0)
    return Timing(first_s=first, times_s=times)


# --------------------------------------------------------------------------------------------
# number formatting
# --------------------------------------------------------------------------------------------


def _finite(x: float | None) -> bool:
    return x is not None and math.isfinite(x)


def fmt_seconds(s: float | None) -> str:
    if not _finite(s):
        return "-"
    if s >= 100:
        return f"{s:.0f} s"
    if s >= 1:
        return f"{s:.2f} s"
    if s >= 1e-3:
        return f"{s * 1e3:.2f} ms"
    return f"{s * 1e6:.1f} us"


def fmt_rate(r: float | None) -> str:
    """Inferences per second in engineering-ish notation: 1.23e+06."""
    if not _finite(r):
        return "-"
    return f"{r:.3g}" if r < 1e4 else f"{r:.3e}"


def fmt_count(n: int) -> str:
    """1000 -> '1e3', 20000 -> '2e4', 2500 -> '2500', 200 -> '200'."""
    n = int(n)
    if n >= 1000:
        k = len(str(n)) - 1
        if n % 10**k == 0:
            return f"{n // 10**k}e{k}"
    return str(n)


def fmt_num(x: float | None, digits: int = 3) -> str:
    if x is None:
        return "-"
    if math.isnan(x):
        return "nan"
    if x == 0:
        return "0"
    if abs(x) >= 1e4 or abs(x) < 1e-3:
        return f"{x:.{digits - 1}e}"
    return f"{x:.{digits}g}"


# --------------------------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------------------------


def plain_table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A fixed-width text table (columns left-aligned, separated by two spaces)."""
    cells = [[str(h) for h in headers]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = []
    for k, r in enumerate(cells):
        lines.append("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _md_cell(c: object) -> str:
    return str(c).replace("|", "\\|").replace("\n", " ")


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    out = ["| " + " | ".join(_md_cell(h) for h in headers) + " |"]
    out.append("|" + "|".join(" --- " for _ in headers) + "|")
    for r in rows:
        out.append("| " + " | ".join(_md_cell(c) for c in r) + " |")
    return "\n".join(out)


# --------------------------------------------------------------------------------------------
# markdown sections
# --------------------------------------------------------------------------------------------


def write_markdown_section(path: Path, key: str, body: str, header: str = "# Benchmarks") -> None:
    """Write ``body`` between ``<!-- {key} start -->`` and ``<!-- {key} end -->`` in ``path``.

    An existing section with the same key is replaced in place; other content is kept. The file
    is created with ``header`` when missing; a new section is appended at the end.
    """
    start = f"<!-- {key} start -->"
    end = f"<!-- {key} end -->"
    block = f"{start}\n{body.rstrip()}\n{end}"
    path = Path(path)
    text = path.read_text() if path.exists() else f"{header}\n"
    pattern = re.compile(re.escape(start) + r".*?" + re.escape(end), re.DOTALL)
    if pattern.search(text):
        text = pattern.sub(lambda _m: block, text, count=1)
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    if not text.endswith("\n"):
        text += "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


# --------------------------------------------------------------------------------------------
# machine / software description
# --------------------------------------------------------------------------------------------


def machine_summary() -> str:
    mem = ""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemTotal:"):
                    mem = f", {int(line.split()[1]) / 2**20:.0f} GiB RAM"
                    break
    except OSError:
        pass
    gpu = ""
    if "jax" in sys.modules:  # name the accelerator card (jax.devices() says only "cuda:0")
        kinds = sorted({d.device_kind for d in sys.modules["jax"].devices()
                        if d.platform != "cpu"})
        gpu = f"; accelerator: {', '.join(kinds)}" if kinds else ""
    return (
        f"{cpu_model()}, {usable_cpus()} usable cores{mem}; "
        f"{platform.system()} {platform.release()}; Python {platform.python_version()}{gpu}"
    )


def package_version(dist: str) -> str | None:
    """Installed version of a distribution, or None when it is not installed."""
    try:
        return metadata.version(dist)
    except metadata.PackageNotFoundError:
        return None


def utc_now() -> str:
    return _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC")
