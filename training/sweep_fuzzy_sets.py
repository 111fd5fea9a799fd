"""Sweep a thesis fuzzy controller's membership-function widths over an input grid.

Each parameter set scales the MF vertices of two input variables (default: the
controller's first two) by ``(s_a, s_b)`` from a ``--grid × --grid`` grid in
``[--scale-min, --scale-max]``; vertices that sit on the universe's ends stay there (the
shoulder terms keep covering the universe) and scaled vertices are clipped to the range.
Every set is evaluated on the full input grid (``--input-points`` per input), and the
summary is the mean |output - output at scale (1, 1)| per output, drawn as heatmaps.

The batch axis (parameter sets) is sharded over every device with
:func:`ds_jax.parallel.batch_map`; chunks, checkpoints and resume come from there, and
``--processes N`` runs the same sweep in N local processes joined by
``jax.distributed`` (one CPU device each unless ``--cpu-devices``). See docs/scaling.md.

Examples::

    python training/sweep_fuzzy_sets.py --quick --out /tmp/sweep.npz   # 3 × 3 scales, smoke
    python training/sweep_fuzzy_sets.py --out runs/sweep.npz
    python training/sweep_fuzzy_sets.py --cpu-devices 4 --devices 4 --chunk 8 \\
        --checkpoint-dir runs/ck --resume --out runs/sweep.npz
    python training/sweep_fuzzy_sets.py --processes 2 --chunk 8 --out runs/sweep.npz
    # on each of several hosts (process 0's host at 10.0.0.1), i = 0, 1, ...:
    DS_JAX_COORDINATOR=10.0.0.1:12345 DS_JAX_NUM_PROCESSES=2 DS_JAX_PROCESS_ID=i \
        python training/sweep_fuzzy_sets.py --chunk 64 --out runs/sweep.npz

Outputs: ``--out`` (.npz: scales_a, scales_b, inputs, outputs (n_a, n_b, n_x, n_out),
baseline (n_x, n_out), summary (n_a, n_b, n_out), nan_fraction, meta) and a PNG heatmap
next to it (``--png`` to choose the path).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import re
import sys
import time


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """Shows defaults, except the None/False of optional flags."""

    def _get_help_string(self, action):
        if action.default in (None, False) or action.help is None:
            return action.help
        return super()._get_help_string(action)


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=_Help)
    p.add_argument("--controller", default="leader_position",
                   help="thesis controller (ds_jax.fuzzy.thesis.names())")
    p.add_argument("--inference", default="product", choices=("product", "mamdani"),
                   help="ch.4 §III product/centre-average or §II Mamdani inference")
    p.add_argument("--scale-inputs", nargs=2, default=None, metavar=("A", "B"),
                   help="the two input variables whose MFs are scaled [the first two]")
    p.add_argument("--grid", type=int, default=9, help="scales per swept input")
    p.add_argument("--scale-min", type=float, default=0.5, help="smallest MF scale")
    p.add_argument("--scale-max", type=float, default=1.5, help="largest MF scale")
    p.add_argument("--input-points", type=int, default=12,
                   help="grid points per controller input (n_x = points ** n_inputs)")
    p.add_argument("--devices", type=int, default=None,
                   help="devices of the mesh [all visible]")
    p.add_argument("--cpu-devices", type=int, default=None,
                   help="force this many host CPU devices (XLA_FLAGS, set before jax starts)")
    p.add_argument("--chunk", type=int, default=None,
                   help="parameter sets per device per chunk [all in one chunk]")
    p.add_argument("--checkpoint-dir", default=None, help="per-chunk checkpoints here")
    p.add_argument("--resume", action="store_true",
                   help="continue the checkpoint in --checkpoint-dir (else it must be new)")
    p.add_argument("--processes", type=int, default=1,
                   help="run in N local processes joined by jax.distributed")
    p.add_argument("--distributed", action="store_true",
                   help="join a multi-host run: $DS_JAX_COORDINATOR, $DS_JAX_NUM_PROCESSES, "
                        "$DS_JAX_PROCESS_ID, or SLURM / Open MPI auto-detection")
    p.add_argument("--timeout", type=float, default=3600,
                   help="seconds allowed to a --processes run")
    p.add_argument("--float32", action="store_true", help="compute in float32")
    p.add_argument("--out", default="runs/sweep_fuzzy_sets.npz", help="result .npz")
    p.add_argument("--png", default=None, help="heatmap path [--out with .png]")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--quick", action="store_true",
                   help="smoke size: a 3 × 3 grid of scales, 4 points per input (explicit "
                        "--grid / --input-points still win)")
    a = p.parse_args(argv)
    if a.quick:
        given = {t.split("=")[0] for t in (sys.argv[1:] if argv is None else argv)}
        if "--grid" not in given:
            a.grid = 3
        if "--input-points" not in given:
            a.input_points = 4
    for name in ("grid", "input_points", "processes"):
        if getattr(a, name) < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    for name in ("devices", "cpu_devices", "chunk"):
        v = getattr(a, name)
        if v is not None and v < 1:
            p.error(f"--{name.replace('_', '-')} must be >= 1")
    if not a.scale_min < a.scale_max or a.scale_min <= 0:
        p.error("need 0 < --scale-min < --scale-max")
    if a.resume and a.checkpoint_dir is None:
        p.error("--resume needs --checkpoint-dir")
    return a


def scaled_outputs(s, params, xs, *, infer, which, keep_ends):
    """One parameter set: MF vertices of inputs ``which`` times ``s`` (len(which),),
    outputs for every input row ``xs`` (n_x, n_in) -> (n_x, n_out)."""
    import jax
    import jax.numpy as jnp

    inputs = list(params.inputs)
    for j, i in enumerate(which):
        v = inputs[i]
        lo, hi = v.range[0], v.range[1]
        terms = []
        for t in v.terms:
            vert = t[:4]
            new = jnp.clip(vert * s[j], lo, hi)
            if keep_ends:  # shoulders stay on the universe's ends
                new = jnp.where((vert == lo) | (vert == hi), vert, new)
            terms.append(t.at[:4].set(new))
        inputs[i] = v._replace(terms=tuple(terms))
    p = params._replace(inputs=tuple(inputs))
    return jax.vmap(infer, in_axes=(None, 0))(p, xs)


def run_sweep(a: argparse.Namespace) -> dict:
    import jax
    import numpy as np

    from ds_jax import parallel
    from ds_jax.fuzzy import cast_params, make_inference, thesis

    eng = thesis.load(a.controller, a.inference)
    if any(t.kind != "Trapezoid" for v in eng.structure.inputs for t in v.terms):
        raise SystemExit(f"{a.controller}: this example scales Trapezoid input terms only")
    names = a.scale_inputs or list(eng.input_names[:2])
    if len(eng.input_names) < 2 and a.scale_inputs is None:
        raise SystemExit(f"{a.controller} has fewer than two inputs")
    which = tuple(eng.input_index(n) for n in names)
    dtype = np.float32 if a.float32 else np.float64
    params = cast_params(eng.params, dtype)

    scales = np.linspace(a.scale_min, a.scale_max, a.grid)
    sa, sb = np.meshgrid(scales, scales, indexing="ij")
    sets = np.stack([sa.ravel(), sb.ravel()], axis=1)
    sets = np.concatenate([sets, np.ones((1, 2))]).astype(dtype)  # last row: baseline
    axes = [np.linspace(*np.asarray(v.range, float), a.input_points) for v in params.inputs]
    xs = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)
    xs = xs.astype(dtype)

    t0 = time.perf_counter()
    out = parallel.batch_map(
        scaled_outputs, sets, params, xs, in_axes=(0, None, None),
        static={"infer": make_inference(eng), "which": which, "keep_ends": True},
        devices=a.devices, chunk_size=a.chunk, checkpoint_dir=a.checkpoint_dir,
        resume=a.resume, config={"example": "sweep_fuzzy_parameters", "version": 1},
        progress=not a.no_progress)
    seconds = time.perf_counter() - t0
    info = parallel.process_info()
    base = out[-1]
    full = out[:-1].reshape(a.grid, a.grid, *out.shape[1:])
    diff = np.abs(full - base[None, None])
    with np.errstate(invalid="ignore"):
        summary = np.nanmean(diff, axis=2) if np.isfinite(diff).any() else diff.mean(2)
    meta = {"controller": a.controller, "inference": a.inference, "scaled_inputs": names,
            "outputs": list(eng.output_names), "inputs": list(eng.input_names),
            "n_sets": len(sets), "n_x": len(xs), "seconds": seconds,
            "devices": info.global_devices, "processes": info.num_processes,
            "platform": jax.devices()[0].platform, "chunk": a.chunk, "dtype": str(dtype),
            "inferences_per_s": len(sets) * len(xs) / seconds}
    return {"scales_a": scales, "scales_b": scales, "inputs": xs, "outputs": full,
            "baseline": base, "summary": summary,
            "nan_fraction": np.mean(~np.isfinite(full), axis=(2, 3)), "meta": meta}


def write_outputs(res: dict, out: str, png: str | None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    out = pathlib.Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    arrays = {k: v for k, v in res.items() if k != "meta"}
    arrays["meta"] = np.frombuffer(json.dumps(res["meta"]).encode(), np.uint8)
    tmp = out.with_name(f".{out.name}.tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    os.replace(tmp, out)

    m = res["meta"]
    n_out = len(m["outputs"])
    fig, axs = plt.subplots(1, n_out, figsize=(4.2 * n_out, 3.8), squeeze=False)
    sa, sb = res["scales_a"], res["scales_b"]
    da = (sa[-1] - sa[0]) / max(len(sa) - 1, 1) / 2  # cells centred on the scales
    db = (sb[-1] - sb[0]) / max(len(sb) - 1, 1) / 2
    ext = [sb[0] - db, sb[-1] + db, sa[0] - da, sa[-1] + da]
    for o, ax in enumerate(axs[0]):
        im = ax.imshow(res["summary"][:, :, o], origin="lower", extent=ext, aspect="auto",
                       cmap="viridis")
        ax.plot([1.0], [1.0], "w+", ms=10)
        ax.set_xlabel(f"scale of {m['scaled_inputs'][1]} MF vertices")
        ax.set_ylabel(f"scale of {m['scaled_inputs'][0]} MF vertices")
        ax.set_title(f"mean |Δ{m['outputs'][o]}|")
        fig.colorbar(im, ax=ax)
    fig.suptitle(f"{m['controller']} ({m['inference']}): {m['n_sets'] - 1} MF scalings × "
                 f"{m['n_x']} inputs, {m['devices']} device(s), {m['processes']} process(es)")
    fig.tight_layout()
    png = pathlib.Path(png) if png else out.with_suffix(".png")
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)
    return out, png


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    a = parse_args(argv)
    child = "DS_JAX_PROCESS_ID" in os.environ or a.distributed
    if a.processes > 1 and not child:
        # the launcher: the same script in N processes, process 0's output shown live
        from ds_jax.parallel import run_local_processes

        run_local_processes(pathlib.Path(__file__).resolve(), n=a.processes, args=argv,
                            devices_per_process=a.cpu_devices or 1, timeout_s=a.timeout,
                            echo=0)
        return
    if a.cpu_devices is not None and not child:
        flags = re.sub(r"--xla_force_host_platform_device_count=\S*", "",
                       os.environ.get("XLA_FLAGS", ""))
        os.environ["XLA_FLAGS"] = (f"{flags} --xla_force_host_platform_device_count="
                                   f"{a.cpu_devices}").strip()
    import jax

    if child:
        from ds_jax import parallel

        parallel.initialize()
    if not a.float32:
        jax.config.update("jax_enable_x64", True)
    if child and a.devices is not None:
        a.devices = None  # a multi-process mesh spans every process's devices
    try:
        res = run_sweep(a)
    except ValueError as e:  # bad devices / chunk / a stale or existing checkpoint
        raise SystemExit(f"error: {e}") from None
    if jax.process_index() == 0:
        out, png = write_outputs(res, a.out, a.png)
        m = res["meta"]
        print(f"{m['n_sets']} parameter sets × {m['n_x']} inputs on {m['devices']} "
              f"{m['platform']} device(s) in {m['processes']} process(es): "
              f"{m['seconds']:.2f} s ({m['inferences_per_s']:.3g} inferences/s, compile "
              f"included); NaN fraction {float(res['nan_fraction'].max()):.3g}")
        print(f"wrote {out} and {png}")


if __name__ == "__main__":
    main()
