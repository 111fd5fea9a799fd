"""``ds_jax.reproduce``: the report's headline table against the studies' own outputs,
the self-contained ``report.html``, ``--only`` validation, and resuming a run.

Oracles: the rows each study returns when called on its own (after the report's run, from
its caches), the PNG files on disk encoded with the standard library's base64, and the
standard library's ``html.parser`` reading the HTML back. The studies run at tiny sizes
(monkeypatched setups, a few seconds of simulated time); the fleet is the kinematic loop.
"""

from __future__ import annotations

import base64
import html.parser
import json
import pathlib
import re

import numpy as np
import pytest

from ds_jax import reproduce
from ds_jax.reproduce import Study
from tests.conftest import tiny_spatial_settings

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


# ------------------------------------------------------------------ helpers (independent)


def _md_tables(text: str) -> list[list[list[str]]]:
    """Every pipe table of ``text`` as rows of raw cells (header first, rule dropped)."""
    lines = text.splitlines()
    tables, i = [], 0
    rule = re.compile(r"^\|(\s*:?-{3,}:?\s*\|)+$")
    while i < len(lines):
        if lines[i].startswith("|") and i + 1 < len(lines) and rule.match(lines[i + 1]):
            rows = [lines[i]]
            j = i + 2
            while j < len(lines) and lines[j].startswith("|"):
                rows.append(lines[j])
                j += 1
            tables.append([[c.strip().replace("\\|", "|")
                            for c in re.split(r"(?<!\\)\|", r.strip()[1:-1])] for r in rows])
            i = j
        else:
            i += 1
    return tables


def _headline_table(text: str) -> list[tuple[str, ...]]:
    """The first table whose header is ``quantity | thesis | ds_jax | note`` (data rows)."""
    for t in _md_tables(text):
        if t[0] == ["quantity", "thesis", "ds_jax", "note"]:
            return [tuple(r) for r in t[1:]]
    raise AssertionError("no `quantity | thesis | ds_jax | note` table in the report")


def _plain(cell: str) -> str:
    """A Markdown cell as the text a browser shows (markup removed, spaces collapsed)."""
    cell = re.sub(r"!\[([^\]]*)\]\([^)]*\)", "", cell)
    cell = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", cell)
    cell = cell.replace("`", "").replace("**", "")
    return " ".join(cell.split())


class _Html(html.parser.HTMLParser):
    """Table rows (cell texts), image sources and every tag of a page."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.rows, self.images, self.tags = [], [], []
        self._row = self._cell = None

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        if tag == "tr":
            self._row = []
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []
        elif tag == "img":
            self.images.append(dict(attrs).get("src", ""))

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append(" ".join("".join(self._cell).split()))
            self._cell = None
        elif tag == "tr" and self._row is not None:
            self.rows.append(self._row)
            self._row = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def _parse_html(path: pathlib.Path) -> _Html:
    p = _Html()
    p.feed(path.read_text(encoding="utf-8"))
    p.close()
    return p


def _check_html_against_md(outdir: pathlib.Path):
    """report.html embeds every image report.md references and shows every table row."""
    md = (outdir / "report.md").read_text(encoding="utf-8")
    page = _parse_html(outdir / "report.html")
    links = re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", md)
    for link in links:
        data = (outdir / link).read_bytes()
        uri = "data:image/png;base64," + base64.b64encode(data).decode("ascii")
        assert uri in page.images, f"{link} not embedded"
    assert len(page.images) == len(links)
    assert not [s for s in page.images if not s.startswith("data:")]
    md_rows = [[_plain(c) for c in r] for t in _md_tables(md) for r in t]
    assert page.rows == md_rows
    return md, page


def _json_stamps(folder: pathlib.Path) -> dict:
    return {p.name: p.stat().st_mtime_ns for p in folder.glob("*.json")}


# ------------------------------------------------------------------ select / check_rows


def test_select_order_and_errors():
    assert [s.name for s in reproduce.select(None)] == reproduce.names()
    assert "fleet" in reproduce.names()
    picked = reproduce.select(" spatial,tank ")
    assert [s.name for s in picked] == ["tank", "spatial"]  # report order
    assert [s.name for s in reproduce.select(["fleet"])] == ["fleet"]
    for bad in ("tank,nonsense", "", "tank,"):
        with pytest.raises(ValueError, match="only") as e:
            reproduce.select(bad)
        assert ", ".join(reproduce.names()) in str(e.value)
    with pytest.raises(ValueError, match="'nonsense'"):
        reproduce.select("nonsense")
    with pytest.raises(TypeError, match="only"):
        reproduce.select(3)


def test_check_rows():
    good = [("a [m]", "1.0", "1.25", "n"), ("b", "2", 3, None)]
    assert reproduce.check_rows("s", good) == [("a [m]", "1.0", "1.25", "n"),
                                               ("b", "2", "3", "")]
    for empty in ("", "  ", "—", "nan", None):
        with pytest.raises(ValueError, match=r"'s'.*\['q'\]"):
            reproduce.check_rows("s", [("q", "1", empty, "")])
    with pytest.raises(TypeError, match="row 0"):
        reproduce.check_rows("s", [("q", "1", "2")])
    with pytest.raises(TypeError, match="sequence"):
        reproduce.check_rows("s", "q|1|2|3")


def test_cli_only_lists_fleet_and_rejects_unknown(capsys):
    from ds_jax.cli import main

    with pytest.raises(SystemExit) as e:
        main(["reproduce", "--only", "tank,fleeet"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "'fleeet'" in err and "fleet, spatial" in err


# ------------------------------------------------------------------ markdown -> HTML


def test_markdown_to_html(tmp_path):
    """markdown-it-py renders the page; ds_jax's part is embedding the images found under
    ``base``, keeping the runner's section anchors and escaping any other raw HTML."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (tmp_path / "sub").mkdir()
    fig, ax = plt.subplots(figsize=(1, 1))
    ax.plot([0, 1], [1, 0])
    fig.savefig(tmp_path / "sub" / "a b.png")
    plt.close(fig)
    lines = [
        "# Title & <things>", "", '<a id="sec"></a>', "", "## Section", "",
        "A paragraph with `x < y`, **bold**, _italic_ and [a link](#sec).",
        "Second line of it. <script>alert(1)</script>", "", "* one", "* two `t`", "",
        "| q | v \\| w |", "|---|---|", "| `k\\|j` | 1 < 2 |", "| ![fig](sub/a%20b.png) | x |",
        "", "```", "code <b>not bold</b>", "```", "",
        "![missing](nope.png)",
    ]
    page_text = reproduce.markdown_to_html("\n".join(lines), tmp_path)
    p = _Html()
    p.feed(page_text)
    p.close()
    assert p.rows == [["q", "v | w"], ["k|j", "1 < 2"], ["", "x"]]
    png = (tmp_path / "sub" / "a b.png").read_bytes()
    assert png.startswith(PNG_MAGIC)
    assert p.images == ["data:image/png;base64," + base64.b64encode(png).decode(),
                        "nope.png"]  # a missing file keeps its link
    body = page_text.split("<body>")[1]
    assert '<a id="sec"></a>' in body and '<a href="#sec">a link</a>' in body
    assert "Title &amp; &lt;things&gt;" in body and "<script" not in body
    assert "<code>x &lt; y</code>" in body and "&lt;b&gt;not bold" in body
    assert {"h1", "h2", "strong", "em", "ul", "li", "pre", "table"} <= set(p.tags)
    assert p.tags.count("li") == 2 and "http" not in body
    with pytest.raises(TypeError, match="text"):
        reproduce.markdown_to_html(b"# x")


# ------------------------------------------------------------------ runner with a fake study


def test_runner_copies_rows_and_reports_failures(tmp_path):
    """The headline table is exactly the rows the studies return (in order); an empty
    ds_jax cell or an exception marks that study FAILED while the others are reported."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(7)
    values = rng.normal(size=3)

    def good(outdir, quick):
        sub = outdir / "good"
        sub.mkdir(exist_ok=True)
        fig, ax = plt.subplots(figsize=(2, 2))
        ax.plot(values)
        fig.savefig(sub / "plot.png")
        plt.close(fig)
        rows = [(f"value {i} [m]", "0.5", f"{v:.6f}", f"quick={quick} | piped")
                for i, v in enumerate(values)]
        return "## Good\n\n![plot](good/plot.png)\n\n| a | b |\n|---|---|\n| 1 | 2 |\n", rows

    def empty(outdir, quick):
        return "## Empty\n", [("blank", "1", "", "")]

    def broken(outdir, quick):
        raise RuntimeError("boom")

    studies = [Study("good", "Good", good), Study("empty", "Empty", empty),
               Study("broken", "Broken", broken)]
    rc = reproduce.run(tmp_path, quick=True, studies=studies, progress=False)
    assert rc == 1
    md, _ = _check_html_against_md(tmp_path)
    table = _headline_table(md)
    assert table[:3] == [(f"value {i} [m]", "0.5", f"{v:.6f}", "quick=True | piped")
                         for i, v in enumerate(values)]
    assert table[3] == ("blank", "1", "", "")
    assert "**Study `empty` FAILED**: rows of study 'empty': empty ds_jax cell" in md
    assert "**Study `broken` FAILED**" in md and "RuntimeError: boom" in md
    status = {r[0]: r[1] for r in _md_tables(md)[0][1:]}
    assert status == {"[Good](#good)": "ok", "[Empty](#empty)": "**FAILED**",
                      "[Broken](#broken)": "**FAILED**"}


# ------------------------------------------------------------------ the real studies, tiny


def _tiny_fleet(monkeypatch):
    from ds_jax.fleet import study
    from ds_jax.fleet._sim import FlightSetup

    tiny = FlightSetup(mode="kinematic", dt=0.01, substeps=5, horizon_s=2.0, n_face=1,
                       sensing="omniscient")
    monkeypatch.setattr(study, "thesis_setup",
                        lambda sp_memory=0: tiny._replace(sp_memory=sp_memory))
    monkeypatch.setattr(study, "batch_setup",
                        lambda quick, gpu, variant="design", sp_memory=None:
                        tiny._replace(log_positions=False))
    orig = study.batch
    monkeypatch.setattr(study, "batch", lambda folder, quick, variant="design", progress=True:
                        orig(folder, quick, variant, False, n_courses=2, chunk=2))

    def forbid(m):
        from ds_jax.fleet import _sim

        class NoFlying:
            def batch(self, *a, **k):
                pytest.fail("recomputed a cached batch chunk")

        m.setattr(study, "fly_once", lambda *a, **k: pytest.fail("recomputed a flight"))
        m.setattr(_sim, "cached_flight", lambda setup: NoFlying())

    return (lambda out: study.fleet_study(out, quick=True, progress=False)), forbid


def _tiny_spatial(monkeypatch):
    from ds_jax.spatial import study

    tiny_spatial_settings(monkeypatch)

    def forbid(m):
        m.setattr(study, "score", lambda *a, **k: pytest.fail("recomputed a scene"))

    return (lambda out: study.spatial_study(out, quick=True, progress=False)), forbid


def _tank(monkeypatch):
    from ds_jax.tank import study

    def forbid(m):
        for part in ("virtual_tank", "observation_search", "real_room", "classic", "timing",
                     "batch"):
            m.setattr(study, part, lambda *a, _p=part, **k: pytest.fail(f"recomputed {_p}"))

    return (lambda out: study.tank_study(out, quick=True, progress=False)), forbid


def _tiny_distil(monkeypatch):
    from ds_jax import distil
    from ds_jax.distil import study

    monkeypatch.setattr(distil, "QUICK_DATASET", {
        "diameters": (6.0,), "voxel_size": 0.4, "shares": (0.2, 0.6), "modes": ("grouped",)})
    monkeypatch.setattr(distil, "QUICK_TRAIN", {"epochs": 3, "batch_size": 32,
                                                "checkpoint_every": 3, "patience": 3})

    def forbid(m):
        m.setattr(distil, "distil", lambda *a, **k: pytest.fail("retrained"))

    return (lambda out: study.distil_study(out, quick=True, progress=False)), forbid


def _tiny_fit(monkeypatch):
    from ds_jax.fuzzy import study

    # the fit itself is tested in tests/fuzzy/test_fit.py (and measured by
    # benchmarks/fit_bench.py); compiling it here would cost ~20 s for the plumbing
    monkeypatch.setattr(study, "_mackey_glass_fit", lambda steps, lr: {
        "train_ndei": 0.0123, "test_ndei": 0.0234, "params": 104, "rules": 16,
        "steps": steps, "seconds": 1.5})

    def forbid(m):
        m.setattr(study, "_mackey_glass_fit", lambda *a, **k: pytest.fail("refitted"))

    return (lambda out: study.fit_study(out, quick=True, progress=False)), forbid


#: Each study with headline rows -> (monkeypatch -> (call the study alone, forbid
#: recomputation)). Adding a study to STUDIES without an entry here fails
#: test_every_study_with_rows_is_checked.
TINY = {"tank": _tank, "distil": _tiny_distil, "fleet": _tiny_fleet,
        "spatial": _tiny_spatial, "fuzzy_fit": _tiny_fit}

#: Quantities whose ds_jax value may legitimately equal the thesis's text: event counts the
#: thesis reports as 0 (a collision-free flight prints "0" as well).
COUNTS = re.compile(r"collisions$")


def test_every_study_with_rows_is_checked():
    assert set(TINY) == set(reproduce.names()) - {"fuzzy_controllers"}


@pytest.mark.parametrize("name", sorted(TINY))
def test_headline_table_matches_the_study(name, tiny_run, monkeypatch):
    """``ds-jax reproduce --only NAME`` puts exactly the study's own rows in the report's
    table, none empty or a copy of the thesis cell; report.html matches report.md; a rerun
    on the same folder recomputes nothing and writes the same table."""
    rc, out = tiny_run(name)
    md = (out / "report.md").read_text(encoding="utf-8")
    assert rc == 0, md[-3000:]
    table = _headline_table(md)

    # the oracle: the study called on its own (from its caches, as a rerun does)
    alone, forbid = TINY[name](monkeypatch)
    stamps = _json_stamps(out / name)
    assert stamps, "the study cached nothing"
    _, rows = alone(out)
    expected = [tuple(" ".join(str(c).split()) for c in r) for r in rows]
    assert [tuple(" ".join(c.split()) for c in r) for r in table] == expected
    assert len(table) >= 2
    for q, thesis, ours, _note in table:
        assert ours.strip() and ours.strip() not in reproduce.EMPTY_CELLS, q
        assert re.search(r"\d", ours), (q, ours)
        if not COUNTS.search(q):
            assert ours != thesis, f"{q}: ds_jax cell equals the thesis cell {thesis!r}"
    _check_html_against_md(out)

    # resume: finished parts are reused (recomputing them fails the test)
    forbid(monkeypatch)
    rc2 = reproduce.run(out, quick=True, studies=reproduce.select(name), progress=False)
    md2 = (out / "report.md").read_text(encoding="utf-8")
    assert rc2 == 0, md2[-3000:]
    assert _headline_table(md2) == table
    assert _json_stamps(out / name) == stamps


def test_fleet_rows_are_the_flights_metrics(tiny_run):
    """The fleet's headline cells are the cached flights' metrics (thesis: 0 collisions,
    deviation <= 0.20 m beside the flown values)."""
    rc, out = tiny_run("fleet")
    assert rc == 0
    table = _headline_table((out / "report.md").read_text(encoding="utf-8"))
    for variant, label in (("design", "as designed"), ("tuned", "tuned")):
        m = json.loads((out / "fleet" / f"thesis_{variant}.json").read_text())[
            "result"]["metrics"]
        col = [r for r in table if r[0].endswith("collisions") and f"({label}," in r[0]]
        dev = [r for r in table if "distance deviation" in r[0] and f"({label})" in r[0]]
        assert len(col) == 1 and len(dev) == 1, (variant, table)
        assert col[0][1].split()[0] == "0" and int(col[0][2]) == m["collisions"]
        assert dev[0][1] == "≤ 0.20"
        assert float(dev[0][2]) == pytest.approx(m["max_distance_deviation_m"], abs=5e-4)
    # the jittered-starts rows (tuned, learned): median and worst of the cached per-start
    # records
    for variant in ("tuned", "learned"):
        starts = json.loads((out / "fleet" / f"thesis_starts_{variant}.json").read_text())[
            "result"]
        sd = [r["max_distance_deviation_m"] for r in starts["records"]]
        assert len(sd) == starts["n"] == 8 and len(set(sd)) > 1  # the starts differ
        row = [r for r in table if "jittered starts" in r[0] and f"({variant})" in r[0]]
        assert len(row) == 1, (variant, [r[0] for r in table])
        med, worst = (float(x) for x in re.findall(r"\d+\.\d+", row[0][2]))
        assert med == pytest.approx(float(np.median(sd)), abs=5e-4)
        assert worst == pytest.approx(max(sd), abs=5e-4)
        assert row[0][3].startswith(f"{sum(x <= 0.2 for x in sd)} of 8 flights")
