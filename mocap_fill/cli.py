"""The ``mocap-fill`` command line: its parser, options and help, and the entry point."""

from __future__ import annotations

import argparse
import sys

from mocap_core.fillers.registry import METHODS
from mocap_fill.commands import cmd_demo, cmd_evaluate, cmd_fill, cmd_info, cmd_train
from mocap_fill.progress import set_verbosity


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Every option's help ends with its default, where it has one."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if (
            action.option_strings
            and "%(default)" not in text
            and action.default not in (None, False, [], "==SUPPRESS==")
        ):
            text += " (default: %(default)s)"
        return text


class Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", DefaultsHelpFormatter)
        super().__init__(*args, **kwargs)

    def add_argument(self, *args, **kwargs):
        if not kwargs.get("help") and kwargs.get("default") not in (None, False, []):
            kwargs["help"] = "default: %(default)s"  # argparse shows no help line for an option without help
        return super().add_argument(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="mocap-fill", description="Fill missing markers in motion-capture takes.")
    parser.add_argument("--debug", action="store_true", help="show the full traceback on errors")
    loudness = parser.add_mutually_exclusive_group()
    loudness.add_argument("--quiet", "-q", action="store_true", help="no progress bars or progress lines")
    loudness.add_argument("--verbose", "-v", action="store_true", help="also Prefect's and MLflow's own messages")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)

    train = sub.add_parser("train", help="learn a Liu & McMillan model from C3D takes")
    train.add_argument("inputs", nargs="+", metavar="FILES_OR_DIRS")
    train.add_argument("--out", required=True, metavar="MODEL_DIR")
    train.add_argument(
        "--marker-set",
        default="auto",
        help="auto (the built-in set the files fit: cmu41 or pig59), cmu41, pig59, infer (the labels every "
        "file has) or a JSON file {name, labels}",
    )
    train.add_argument("--seed", type=int, default=None, help="random seed (default 0)")
    train.add_argument("--param", action="append", default=[], metavar="KEY=VALUE", help="a hyper-parameter")
    train.set_defaults(func=cmd_train)

    fill = sub.add_parser("fill", help="fill gaps in C3D takes")
    fill.add_argument("inputs", nargs="+", metavar="INPUTS")
    fill.add_argument("--model", metavar="MODEL_DIR", help="needed by adaptive, liu2006 and global-pca")
    fill.add_argument("--out", required=True, metavar="OUT_DIR")
    fill.add_argument("--method", choices=METHODS, default="adaptive")
    fill.add_argument(
        "--max-std-mm",
        type=float,
        default=None,
        help="adaptive: leave samples whose estimated standard deviation exceeds this missing",
    )
    fill.add_argument(
        "--max-r95-mm",
        type=float,
        default=None,
        help="adaptive: leave samples whose 95 %% radius (r95_mm) exceeds this missing",
    )
    fill.add_argument(
        "--set", action="append", default=[], metavar="KEY=VALUE", help="a fill-time setting of the method"
    )
    fill.add_argument(
        "--subject-take",
        action="append",
        default=[],
        metavar="FILE",
        help="another take of the same subject (its static trial, say): markers a take never shows are "
        "placed where this subject wears them (repeatable)",
    )
    fill.add_argument(
        "--session",
        choices=("on", "off"),
        default="on",
        help="adaptive: fill each take with the other inputs of its session (same folder, same subject) as "
        "subject takes (default on)",
    )
    fill.add_argument("--format", choices=("c3d", "trc", "parquet"), default="c3d")
    fill.add_argument(
        "--lock-timeout-s", type=float, default=60.0, help="wait this long for another fill writing to OUT_DIR"
    )
    fill.add_argument(
        "--marker-set", default="file", help="spline/linear without --model: file (all its points), cmu41, ..."
    )
    fill.add_argument(
        "--report", action="store_true", help="also write OUT_DIR/report.html: every take, worst first, with its gaps"
    )
    fill.set_defaults(func=cmd_fill)

    info = sub.add_parser("info", help="describe takes: frames, rate, markers and their gaps")
    info.add_argument("inputs", nargs="+", metavar="FILE")
    info.add_argument("--marker-set", default="file", help="file (all its points), cmu41, infer or a JSON file")
    info.add_argument("--plot", metavar="OUT.png", help="draw the take's gaps (markers against time) into this PNG")
    info.set_defaults(func=cmd_info)

    evaluate = sub.add_parser("evaluate", help="score methods on test takes under the paper's protocol")
    evaluate.add_argument("inputs", nargs="+", metavar="TEST_FILES")
    evaluate.add_argument("--model", metavar="MODEL_DIR", help="needed by adaptive, liu2006 and global-pca")
    evaluate.add_argument("--methods", default=",".join(METHODS))
    evaluate.add_argument("--missing", default="5,8,10,15,20")
    evaluate.add_argument("--seeds", default="0,1,2")
    evaluate.add_argument("--report", required=True, metavar="REPORT_DIR")
    evaluate.add_argument("--set", action="append", default=[], metavar="METHOD.KEY=VALUE", help="a fill-time setting")
    evaluate.add_argument(
        "--scenarios",
        default="all",
        help="all, or some of protocol,S1,S2,long,single,short,noisy,jump,sparse (comma-separated): the gap scenarios",
    )
    evaluate.set_defaults(func=cmd_evaluate)

    try:
        from pipelines.commands import add_commands
    except ImportError:  # pipelines need prefect and mlflow; the core commands work without
        pass
    else:
        add_commands(sub)

    demo = sub.add_parser("demo", help="train on the bundled sample takes, cut gaps, fill and report RMSE")
    demo.add_argument("--workdir", default=".mocap-fill/demo")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--no-pipeline", action="store_true", help="skip the Prefect/MLflow part")
    demo.set_defaults(func=cmd_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    set_verbosity(args.quiet, args.verbose)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print("mocap-fill: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if args.debug:
            raise
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"mocap-fill: error: {message}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
