"""Crash-safe result files for scripts (``sims/``, ``training/``, notebooks).

Each writer goes through a temporary file beside the target that is synced and renamed over
it, so a run killed at any point leaves the old file or the new one, never half of one::

    from ds_jax import io
    io.atomic_json(out / "result.json", doc)     # numpy values converted
    io.atomic_text(out / "table.md", text)
    io.atomic_savefig(fig, out / "curve.png", dpi=120)
"""

from ._util import atomic_json, atomic_savefig, atomic_text

__all__ = ["atomic_json", "atomic_savefig", "atomic_text"]
