"""README.md as a new user reads it (issue 21 item 5).

* every ```python block runs verbatim, in a fresh interpreter, from an empty temporary
  folder (nothing of the repository's files beside it); the fuzzy snippet's engine gives
  the hand-calculated output (at 31 °C only ``hot`` fires, 0.55: the clipped ``fast``
  triangle is symmetric about its apex, so the centroid is 0.75);
* every number in the status column of "What is here" is one the documentation reports
  (docs/*.md), and no status says something is not measured yet;
* the documentation list names every page of docs/ and notebooks/README.md, and
  docs/README.md's index does too;
* the scripts the README names exist, and every script of sims/ and training/ is named.
"""

from __future__ import annotations

import json
import pathlib
import re
import subprocess
import sys

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text(encoding="utf-8")
NUMBER = re.compile(r"(?<![\w.])\d{1,3}(?:,\d{3})+(?:\.\d+)?|(?<![\w.])\d+(?:\.\d+)?(?:e[-+]?\d+)?")


def _blocks(text: str, lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", text, flags=re.S | re.M)


def _values(text: str) -> list[float]:
    return [float(m.replace(",", "")) for m in NUMBER.findall(text)]


DRIVER = """\
import json, runpy, sys
import numpy as np
ns = runpy.run_path(sys.argv[1], run_name="__main__")
y = ns.get("y")
print(json.dumps(None if y is None else np.asarray(y).tolist()))
"""


def test_there_are_python_snippets():
    assert len(_blocks(README, "python")) >= 1


@pytest.mark.parametrize("k", range(len(_blocks(README, "python"))))
def test_python_snippet_runs_verbatim_in_an_empty_folder(k, tmp_path):
    code = _blocks(README, "python")[k]
    (tmp_path / "snippet.py").write_text(code, encoding="utf-8")
    (tmp_path / "driver.py").write_text(DRIVER, encoding="utf-8")
    r = subprocess.run([sys.executable, "driver.py", "snippet.py"], cwd=tmp_path,
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    if "load_fll(FAN)" in code:
        y = json.loads(r.stdout.strip().splitlines()[-1])
        assert len(y) == 2 and len(y[0]) == 1
        assert y[1][0] == pytest.approx(0.75, abs=1e-12)
        assert 0.25 < y[0][0] < 0.5  # cold (0.4) and warm (0.2) fire: between slow and medium


def _status_cells() -> list[str]:
    section = README.split("## What is here", 1)[1].split("\n## ", 1)[0]
    rows = [ln for ln in section.splitlines() if ln.startswith("|")][2:]
    return [ln.split("|")[2].strip() for ln in rows]


def test_status_column_is_current():
    docs = " ".join(p.read_text(encoding="utf-8") for p in (REPO / "docs").glob("*.md"))
    known = _values(docs)
    cells = _status_cells()
    assert len(cells) >= 5
    for cell in cells:
        assert not re.search(r"not (yet )?measured|not yet", cell), cell
        assert re.match(r"(done|landed|partial|open)\b", cell), cell
        for v in _values(cell):
            if v < 10 and float(v).is_integer():  # counts like "6 of 8", "1e8" targets
                continue
            assert any(abs(v - d) <= 1e-3 * abs(d) for d in known), (
                f"{v:g} (status {cell[:60]!r}...) is in no docs page")


def test_documentation_lists_are_complete():
    pages = sorted(p.name for p in (REPO / "docs").glob("*.md"))
    docs_section = README.split("## Documentation", 1)[1].split("\n## ", 1)[0]
    for name in pages:
        assert f"](docs/{name})" in docs_section, name
    assert "](notebooks/README.md)" in docs_section
    index = (REPO / "docs" / "README.md").read_text(encoding="utf-8")
    for name in pages:
        if name != "README.md":
            assert f"]({name})" in index, f"docs/README.md does not list {name}"
    assert "](../notebooks/README.md)" in index


def test_named_scripts_exist_and_every_script_is_named():
    named = set(re.findall(r"(?:sims|training)/\w+\.py", README))
    for folder in ("sims", "training"):  # the Layout table's row of the folder
        row = [ln for ln in README.splitlines() if ln.startswith(f"| `{folder}/` |")]
        assert len(row) == 1, folder
        named |= {f"{folder}/{n}" for n in re.findall(r"`(\w+\.py)`", row[0])}
    for path in named:
        assert (REPO / path).is_file(), path
    for folder in ("sims", "training"):
        for p in (REPO / folder).glob("*.py"):
            assert f"{folder}/{p.name}" in named, f"README does not name {folder}/{p.name}"


def test_reproduce_output_is_not_tracked():
    ignore = (REPO / ".gitignore").read_text(encoding="utf-8").split()
    assert "reproduce-out/" in ignore or "/reproduce-out/" in ignore
