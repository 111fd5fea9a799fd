"""``ds-jax distil`` and ``ds-jax export``: argument parsing over :mod:`ds_jax.distil`
(the library: data set, training, ONNX export, figures)."""

from __future__ import annotations

import argparse
import pathlib
import sys

from ._util import positive_float, positive_int
from .distil import QUICK_DATASET, QUICK_TRAIN, DatasetConfig, distil, export_models

def _int_list(text: str) -> tuple:
    try:
        v = tuple(int(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated widths like 6 or 16,16, "
                                         f"got {text!r}") from None
    if not v or min(v) < 1:
        raise argparse.ArgumentTypeError(f"expected positive widths, got {text!r}")
    return v


def _float_list(text: str) -> tuple:
    try:
        v = tuple(float(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got "
                                         f"{text!r}") from None
    if not v:
        raise argparse.ArgumentTypeError("expected at least one number")
    return v


def add_parsers(subparsers) -> None:
    """Adds the ``distil`` and ``export`` parsers to an argparse ``subparsers`` object.

    Each sets ``distil_handler`` in the namespace: ``args.distil_handler(args)`` runs it
    and returns the exit status (errors raise ValueError / FileNotFoundError, which
    ``ds_jax.cli.main`` turns into ``ds-jax: error: ...`` and status 2).
    """
    d = subparsers.add_parser(
        "distil", help="distil the tank confidence FIS into the thesis's net (ch.3 §4.6)",
        description="Build the 40-experiment data set from the confidence FIS (cached in "
                    "DIR/dataset.npz), train the 4-6-1 tanh net with optax (early stopping, "
                    "checkpoints in DIR/checkpoint.npz), and write DIR/metrics.json "
                    "(train_mse, val_mse, test_mse, ...), DIR/confidence_mlp.npz, "
                    "DIR/confidence_mlp.onnx (x: (N, 4) float32 in the FIS input order "
                    "share, neighbourhood, distance, radius -> y: (N, 1)) and the Fig. 15-16 "
                    "equivalents as PNG.")
    d.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    d.add_argument("--seed", type=int, default=0, metavar="S",
                   help="data-set, split and first init seed (default: %(default)s)")
    d.add_argument("--quick", action="store_true",
                   help="small data set (6 and 10 m tanks, 0.4 m voxels) and 8 epochs, for CI")
    d.add_argument("--seeds", type=positive_int, default=1, metavar="K",
                   help="train K init seeds at once (vmap) and keep the best on validation "
                        "(default: %(default)s)")
    d.add_argument("--hidden", type=_int_list, default=None, metavar="W[,W...]",
                   help="hidden widths (default: 6, the thesis's Fig. 14; e.g. 16,16)")
    d.add_argument("--activation", default=None, choices=("tanh", "relu", "sigmoid"),
                   help="hidden activation (default: tanh = the thesis's tansig)")
    d.add_argument("--epochs", type=positive_int, default=None, metavar="N",
                   help="maximum epochs (default: 60, --quick 8)")
    d.add_argument("--batch-size", type=positive_int, default=None, metavar="B",
                   help="rows per Adam step (default: 256, --quick 128)")
    d.add_argument("--lr", type=positive_float, default=None, metavar="LR",
                   help="initial learning rate (default: 1e-2, cosine decay to 1e-4)")
    d.add_argument("--patience", type=positive_int, default=None, metavar="N",
                   help="early-stopping patience in epochs (default: 10)")
    d.add_argument("--checkpoint-every", type=positive_int, default=None, metavar="N",
                   help="epochs between checkpoints (default: 5, --quick 4)")
    d.add_argument("--float64", action="store_true", help="train in float64 (default float32)")
    d.add_argument("--resume", action="store_true",
                   help="continue DIR/checkpoint.npz (same options as the interrupted run)")
    d.add_argument("--stop-after", type=positive_int, default=None, metavar="N",
                   help="stop after N epochs, keeping the checkpoint (to test --resume)")
    d.add_argument("--dataset", default=None, metavar="FILE",
                   help="data-set cache file (default: DIR/dataset.npz)")
    d.add_argument("--neighbourhoods", type=_float_list, default=None, metavar="R[,R...]",
                   help="neighbourhood radii in m, one set of experiments each (default: 1)")
    d.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    d.set_defaults(distil_handler=_cmd_distil)

    e = subparsers.add_parser(
        "export", help="export the fuzzy engines (and a trained net) to ONNX",
        description="Write DIR/fuzzy_<name>.onnx for every thesis controller, "
                    "DIR/tank_confidence.onnx, DIR/tank_relevance.onnx and, with --params, "
                    "DIR/confidence_mlp.onnx, each with a manifest, plus DIR/index.json.")
    e.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    e.add_argument("--params", default=None, metavar="FILE",
                   help="trained net (DIR/confidence_mlp.npz of ds-jax distil)")
    e.add_argument("--inference", default="product", choices=("product", "mamdani"),
                   help="inference of the thesis controllers (default: %(default)s)")
    e.add_argument("--only", default=None, metavar="NAMES",
                   help="comma-separated model names to export (default: all)")
    e.add_argument("--fp16", action="store_true",
                   help="also write NAME_fp16.onnx (float16 inside, float32 in/out) of each "
                        "model whose error stays within 4e-3 of its output range (needs "
                        "onnxconverter-common); index.json records each copy or refusal")
    e.add_argument("--yolo", default=None, metavar="DETECTOR.onnx",
                   help="with --fp16: also a float16 copy of this YOLO detector")
    e.set_defaults(distil_handler=_cmd_export)


def _cmd_distil(args) -> int:
    from .nets import TrainConfig

    base = QUICK_TRAIN if args.quick else {}
    kw = dict(base)
    for flag, field in (("hidden", "hidden"), ("activation", "activation"),
                        ("epochs", "epochs"), ("batch_size", "batch_size"),
                        ("lr", "learning_rate"), ("patience", "patience"),
                        ("checkpoint_every", "checkpoint_every")):
        v = getattr(args, flag)
        if v is not None:
            kw[field] = v
    if args.float64:
        kw["dtype"] = "float64"
    if "learning_rate" in kw:
        kw.setdefault("final_learning_rate", min(1e-4, kw["learning_rate"]))
    tcfg = TrainConfig(**kw)
    dkw = dict(QUICK_DATASET if args.quick else {})
    if args.neighbourhoods is not None:
        dkw["neighbourhoods"] = args.neighbourhoods
    dcfg = DatasetConfig(**dkw)
    out = pathlib.Path(args.out)
    if args.resume and not (out / "checkpoint.npz").exists():
        raise FileNotFoundError(2, "no checkpoint to resume", str(out / "checkpoint.npz"))

    def log(msg):
        print(msg, flush=True)

    m = distil(out, seed=args.seed, quick=args.quick, seeds=args.seeds, train_config=tcfg,
               dataset_config=dcfg, dataset_path=args.dataset, resume=args.resume,
               stop_after=args.stop_after, figures=not args.no_figures, log=log)
    if not m.get("interrupted"):
        print(out / "metrics.json")
    return 0


def _cmd_export(args) -> int:
    params = meta = None
    if args.params is not None:
        from .nets import load_params

        params, meta = load_params(args.params)
    only = None if args.only is None else [t.strip() for t in args.only.split(",") if t.strip()]
    if args.yolo is not None and not args.fp16:
        raise ValueError("--yolo: only with --fp16 (the float32 detector is the input)")
    if args.yolo is not None and not pathlib.Path(args.yolo).is_file():
        raise FileNotFoundError(2, "no such ONNX model", args.yolo)
    index = export_models(args.out, params=params, params_meta=meta, inference=args.inference,
                          only=only, log=print)
    if args.fp16:
        from . import edge

        index = edge.export_fp16(args.out, yolo=args.yolo, log=print)
    print(pathlib.Path(args.out) / "index.json", f"({len(index['models'])} models)")
    return 0


def main(argv=None, prog: str = "ds-jax") -> int:
    """Standalone entry point: ``main(["distil", "--out", "runs/d"])`` (or ``export``)."""
    p = argparse.ArgumentParser(prog=prog, description="Confidence-net distillation and "
                                                       "ONNX export (thesis ch.3 §4.6).")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)
    add_parsers(sub)
    args = p.parse_args(argv)
    try:
        return args.distil_handler(args)
    except FileNotFoundError as e:
        print(f"{prog}: error: {e.filename}: {e.strerror or 'no such file'}"
              if e.filename else f"{prog}: error: {e}", file=sys.stderr)
    except (ValueError, TypeError, OSError) as e:
        print(f"{prog}: error: {' '.join(str(e).split())}", file=sys.stderr)
    return 2
