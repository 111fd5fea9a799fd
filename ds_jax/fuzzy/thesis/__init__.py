"""The fuzzy controllers of the thesis's chapter 4, shipped as fuzzylite-6 ``.fll`` files.

Each file states the thesis's membership functions (ch.4 Tables 1-3, corrected where the
printed tables are inconsistent; docs/thesis-map.md lists every correction) and a rule
base derived from the published surfaces (Figs. 4, 5, 8, 13) and the example rules of
§III-B.

Two inference variants (ch.4 says both):
- ``"product"`` (default; §III "product inference engine with center average
  defuzzifier"): AlgebraicProduct conjunction and implication, CenterAverage
  defuzzifier (Wang 1997) — a ds_jax extension to fuzzylite.
- ``"mamdani"`` (§II, fuzzylite defaults per [32]): Minimum/Maximum/Minimum/Maximum,
  Centroid — exactly what the ``.fll`` files say, readable by fuzzylite itself.

Example:
    >>> from ds_jax.fuzzy import thesis
    >>> sorted(thesis.names())[:2]
    ['deviation', 'leader_position']
    >>> eng = thesis.load("leader_position")
"""

from __future__ import annotations

import pathlib

from .._api import Engine, load_fll

_DIR = pathlib.Path(__file__).resolve().parent
INFERENCES = ("product", "mamdani")


def names() -> list[str]:
    """Names of the shipped controllers (file stems)."""
    return sorted(p.stem for p in _DIR.glob("*.fll"))


def path(name: str) -> pathlib.Path:
    """Path of the ``.fll`` file of controller ``name``."""
    p = _DIR / f"{name}.fll"
    if not p.exists():
        raise ValueError(f"unknown thesis controller {name!r}; expected one of {names()}")
    return p


def load(name: str, inference: str = "product") -> Engine:
    """Loads controller ``name`` with the §III (``"product"``) or §II (``"mamdani"``)
    inference. See the module docstring."""
    if inference not in INFERENCES:
        raise ValueError(f"inference must be one of {INFERENCES}, got {inference!r}")
    eng = load_fll(path(name))
    if inference == "mamdani":
        return eng
    return eng.with_operators(conjunction="AlgebraicProduct",
                              implication="AlgebraicProduct").with_defuzzifier("CenterAverage")
