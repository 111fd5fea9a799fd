"""evo-style figure of a trajectory error: the path coloured by error, and error over time.

matplotlib is imported lazily and used through its object-oriented API on the Agg canvas
(no pyplot state, no GUI backend), as ``ds_jax.fuzzy._plot`` does.
"""

from __future__ import annotations

import pathlib

import numpy as np

from ._trajectory import TrajectoryError

PLANES = ("auto", "xy", "xz", "yz")
_AXES = {"x": 0, "y": 1, "z": 2}


def _plane_axes(positions: np.ndarray, plane: str) -> tuple[int, int]:
    if plane == "auto":  # the two axes along which the reference spreads most
        a, b = sorted(np.argsort(np.ptp(positions, axis=0))[-2:].tolist())
        return a, b
    return _AXES[plane[0]], _AXES[plane[1]]


def plot_trajectory_error(result: TrajectoryError, path, plane: str = "auto",
                          title: str | None = None) -> pathlib.Path:
    """Writes a PNG with two panels, as evo's ``--plot`` shows them.

    Left: the reference path (dashed grey) and the aligned estimate, whose poses carry
    their error as colour (ATE: every pose; RPE: the second pose of each pair). Right: the
    error against seconds from the first associated pose (RPE: the pair's first pose),
    with its rmse, mean and median as lines and mean ± std shaded.

    Args:
        result: from :func:`ate` or :func:`rpe` (it carries the associated trajectories).
        path: the PNG to write (parent folders are made; written atomically).
        plane: ``"auto"`` (the two axes of widest reference extent), ``"xy"``, ``"xz"`` or
            ``"yz"``.
        title: figure title (default: metric, pose relation and unit).

    Returns:
        the path written.
    """
    if not isinstance(result, TrajectoryError) or result.reference is None \
            or result.estimate is None:
        raise TypeError("result: expected the TrajectoryError of ate() or rpe() (with its "
                        "reference and estimate)")
    if plane not in PLANES:
        raise ValueError(f"plane: expected one of {PLANES}, got {plane!r}")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .._util import atomic_savefig

    ref = result.reference.poses[:, :3, 3]
    est = result.estimate.poses[:, :3, 3]
    e = result.errors
    is_rpe = result.pairs is not None
    at = est[result.pairs[:, 1]] if is_rpe else est
    unit = f" [{result.unit}]" if result.unit else ""
    label = f"{'RPE' if is_rpe else 'ATE'} {result.pose_relation}{unit}"
    a, b = _plane_axes(ref, plane)

    fig = Figure(figsize=(12, 5), dpi=100)
    FigureCanvasAgg(fig)
    ax, ax_t = fig.subplots(1, 2, gridspec_kw={"width_ratios": [1.0, 1.3]})
    ax.plot(ref[:, a], ref[:, b], "--", color="0.5", lw=1, label="reference")
    ax.plot(est[:, a], est[:, b], "-", color="0.75", lw=0.8, label="estimate")
    order = np.argsort(e, kind="stable")  # largest errors drawn last, on top
    sc = ax.scatter(at[order, a], at[order, b], c=e[order], s=6, cmap="jet", zorder=3)
    fig.colorbar(sc, ax=ax, label=label)
    ax.set_xlabel(f"{'xyz'[a]} [m]")
    ax.set_ylabel(f"{'xyz'[b]} [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize=8)

    t = result.timestamps - result.estimate.timestamps[0]
    ax_t.plot(t, e, "-", color="0.3", lw=0.8)
    st = result.stats
    ax_t.axhspan(st.mean - st.std, st.mean + st.std, color="0.85", label="mean ± std")
    for v, name, c in ((st.rmse, "rmse", "tab:blue"), (st.mean, "mean", "tab:green"),
                       (st.median, "median", "tab:red")):
        ax_t.axhline(v, color=c, lw=1, label=f"{name} {v:.4g}")
    ax_t.set_xlabel("t [s] from the first associated pose")
    ax_t.set_ylabel(label)
    ax_t.legend(loc="upper right", fontsize=8)
    fig.suptitle(title if title is not None else f"{label}, {len(e)} "
                 f"{'pairs' if is_rpe else 'poses'}")
    fig.tight_layout()
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_savefig(fig, path, format="png", dpi=100)
