"""The `h2a` command line. Subcommands import their modules lazily so `h2a plan` never
loads Blender and `h2a score` never loads the generator's heavy parts."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = ["main"]


def _config_from_args(args):
    from .config import load_config

    return load_config(args.config or args.preset)


def _add_config_args(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--preset", default="mini", help="preset name (mini, paper) [mini]")
    g.add_argument("--config", help="path to a TOML config (overrides --preset)")


def cmd_plan(args) -> int:
    from .plan import plan_frames, summarize

    cfg = _config_from_args(args)
    import pyarrow.parquet as pq

    table = plan_frames(cfg, progress=args.verbose)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    pq.write_table(table, tmp)
    tmp.replace(out)
    print(f"preset {cfg.name}: wrote the plan to {out}")
    print(summarize(table))
    return 0


def cmd_generate(args) -> int:
    from .generate import generate

    cfg = _config_from_args(args)
    generate(cfg, Path(args.out), shard=args.shard, num_shards=args.num_shards, workers=args.workers,
             overwrite=args.overwrite, progress=not args.quiet, executor=args.executor,
             ray_address=args.address, retries=args.retries)
    return 0


def cmd_demo(args) -> int:
    """The README's main job: render the preset, validate it, train the baseline for a short
    budget, evaluate it on the test split and print Table 3 next to the paper's values."""
    from h2a_dataset.validate import validate_dataset

    from .generate import generate

    cfg = _config_from_args(args)
    out = Path(args.out)
    generate(cfg, out, progress=True, workers=args.workers)
    problems = validate_dataset(out)
    print(f"validate {out}: {'OK' if not problems else str(len(problems)) + ' problem(s)'}")
    for p in problems[:20]:
        print("  " + p)
    if problems:
        return 1
    if args.epochs == 0:
        return 0
    from h2a_dataset.train import evaluate_main, train_main

    run = Path(args.run_dir)
    code = train_main(["--data", str(out), "--config", "all", "--epochs", str(args.epochs),
                       "--input-size", str(cfg.camera.width), "--base-width", "32", "--out", str(run)]
                      + (["--resume"] if (run / "last.json").exists() else [])  # a rerun continues
                      + (["--no-progress"] if args.quiet else []))
    if code:
        return code
    best = run / "best" if (run / "best.json").exists() else run / "last"  # chosen on validation, not test
    return evaluate_main(["--checkpoint", str(best), "--data", str(out), "--config", "all",
                          "--split", "test", "--out", str(run / "eval-test")])


def cmd_validate(args) -> int:
    from h2a_dataset.validate import validate_dataset

    problems = validate_dataset(Path(args.dir), check_images=not args.no_images)
    if problems:
        print(f"{args.dir}: {len(problems)} problem(s)")
        for p in problems:
            print("  " + p)
        return 1
    print(f"{args.dir}: OK")
    return 0


def cmd_export(args) -> int:
    from h2a_dataset import export

    fn = {"speedplus": export.export_speedplus, "bop": export.export_bop}[args.format]
    out = fn(Path(args.dir), Path(args.out), config=args.config_name)
    print(f"wrote {args.format} export to {out}")
    return 0


def cmd_labels(args) -> int:
    """Write the scorer's labels file for one split of a dataset folder (default: test)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from h2a_dataset.scoring import write_labels

    root = Path(args.dir)
    manifest = json.loads((root / "manifest.json").read_text())
    parts = [pq.read_table(root / r["path"]).drop_columns(["image", "mask"])
             for r in manifest["shards"] if r["split"] == args.split]
    if not parts:
        print(f"h2a: error: {root} has no '{args.split}' shards", file=sys.stderr)
        return 2
    path = write_labels(pa.concat_tables(parts), Path(args.out))
    print(f"wrote {sum(p.num_rows for p in parts)} {args.split} labels to {path}")
    return 0


def cmd_release(args) -> int:
    from .release import release

    try:
        res = release(Path(args.dir), Path(args.out), Path(args.labels), tuple(args.split))
    except ValueError as exc:
        print(f"h2a: error: {exc}", file=sys.stderr)
        return 2
    print(f"public release in {res['out']}: {res['frames_withheld']} frames with labels withheld; "
          f"labels for the scorer in {res['labels']}")
    return 0


def _passthrough(module: str, func: str):
    def run(args) -> int:
        import importlib

        return importlib.import_module(module).__dict__[func](args.rest)

    return run


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="h2a", description="H-IIA upper-stage pose dataset: plan, render, score")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("plan", help="simulate a preset and write its frame table (no rendering)")
    _add_config_args(p)
    p.add_argument("--out", required=True, help="output .parquet")
    p.add_argument("-v", "--verbose", action="store_true")
    p.set_defaults(func=cmd_plan)

    for name, helptext in (("generate", "render a preset into a Hub-ready dataset folder"),
                           ("demo", "the README's main job: generate the preset, then validate it")):
        p = sub.add_parser(name, help=helptext)
        _add_config_args(p)
        p.add_argument("--out", default="h2a", help="dataset folder [./h2a]")
        if name == "generate":
            p.add_argument("--shard", type=int, help="render only this shard index (job arrays)")
            p.add_argument("--num-shards", type=int, help="with --shard: the total expected (checked)")
            p.add_argument("--workers", type=int, default=1, help="local render processes [1]")
            p.add_argument("--overwrite", action="store_true", help="replace a dataset made from another config")
            p.add_argument("--executor", choices=["local", "ray"], default="local",
                           help="local processes (default) or Ray tasks on a cluster (the 'ray' extra)")
            p.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray)")
            p.add_argument("--retries", type=int, default=2, help="re-render a failed shard up to N times [2]")
            p.add_argument("-q", "--quiet", action="store_true")
            p.set_defaults(func=cmd_generate)
        else:
            p.add_argument("--epochs", type=int, default=30, help="baseline training epochs; 0 = render only [30]")
            p.add_argument("--run-dir", default="runs/demo", help="training run folder [runs/demo]")
            p.add_argument("--workers", type=int, default=1, help="local render processes [1]")
            p.add_argument("-q", "--quiet", action="store_true")
            p.set_defaults(func=cmd_demo)

    p = sub.add_parser("validate", help="check a dataset folder: schema, checksums, counts, images, labels")
    p.add_argument("dir")
    p.add_argument("--no-images", action="store_true", help="skip decoding every image")
    p.set_defaults(func=cmd_validate)

    p = sub.add_parser("labels", help="write the held-out labels file of a split, for `h2a score`")
    p.add_argument("dir")
    p.add_argument("--split", default="test", choices=["train", "validation", "test"])
    p.add_argument("--out", required=True, help="labels .parquet")
    p.set_defaults(func=cmd_labels)

    p = sub.add_parser("release", help="public copy with the benchmark split's labels withheld (+ labels file)")
    p.add_argument("dir")
    p.add_argument("--out", required=True, help="public dataset folder (new)")
    p.add_argument("--labels", required=True, help="labels .parquet for the scorer (keep private)")
    p.add_argument("--split", nargs="+", default=["test"], choices=["validation", "test"])
    p.set_defaults(func=cmd_release)

    p = sub.add_parser("export", help="export a dataset folder to SPEED+ or BOP layout")
    p.add_argument("format", choices=["speedplus", "bop"])
    p.add_argument("dir")
    p.add_argument("--out", required=True)
    p.add_argument("--config-name", default=None, help="only this config (default: all)")
    p.set_defaults(func=cmd_export)

    for name, (module, func, helptext) in PASSTHROUGH.items():
        p = sub.add_parser(name, help=helptext, add_help=False)
        p.add_argument("rest", nargs=argparse.REMAINDER)
        p.set_defaults(func=_passthrough(module, func))
    return ap


#: Subcommands with their own argument parsers; argv after the name is handed over verbatim.
PASSTHROUGH = {
    name: (module, func, helptext) for name, module, func, helptext in (
        ("compare-histograms", "h2a_dataset.histograms", "compare_histograms_main", "Table 1: Bhattacharyya distances"),
        ("score", "h2a_dataset.scoring", "score_main", "score a submission against held-out labels"),
        ("leaderboard", "h2a_dataset.leaderboard", "leaderboard_main", "add to / render the leaderboard"),
        ("motion", "h2a_dataset.motion", "motion_main", "rate / sinusoid / Kalman fits under a downlink budget"),
        ("train", "h2a_dataset.train", "train_main", "train the baseline pose network"),
        ("evaluate", "h2a_dataset.train", "evaluate_main", "evaluate a checkpoint: predictions, Table 3, plots"),
        ("quantize", "h2a_dataset.quantize", "quantize_main", "INQ to 4 or 2 bits, packed model file"),
    )
}


def main(argv: list[str] | None = None) -> int:
    from .config import ConfigError

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in PASSTHROUGH:
        # argparse's REMAINDER drops leading options (`h2a score --help`); hand over directly.
        import argparse as _ap

        args = _ap.Namespace(command=argv[0], rest=argv[1:], func=_passthrough(*PASSTHROUGH[argv[0]][:2]))
    else:
        args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"h2a: error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        if exc.name == "bpy":
            print("h2a: error: rendering needs Blender's Python module: pip install 'h2a-dataset[render]' "
                  "(bpy==5.0.1, Python 3.11)", file=sys.stderr)
            return 2
        if exc.name and exc.name.startswith("h2a_dataset."):
            print(f"h2a: error: '{args.command}' is not available in this build ({exc.name} missing)", file=sys.stderr)
            return 2
        raise
    except KeyboardInterrupt:
        print("h2a: interrupted; complete shards are kept and a rerun resumes", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
