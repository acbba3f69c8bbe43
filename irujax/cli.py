"""The ``irujax`` command.

Each subcommand lives in ``irujax/commands/<name>.py`` with two functions:
``add_arguments(parser)`` and ``run(args) -> int``; heavy imports happen inside ``run``.
User errors (``IrujaxError``) print one line, ``irujax: error: <file>: <field>: <message>``,
and exit 2 without a traceback; SIGINT (Ctrl-C) exits 130 and SIGTERM 143, with one line.
"""

import argparse
import importlib
import logging
import shlex
import sys
import time

from irujax.errors import IrujaxError

STARTED = time.perf_counter()
"""When this process imported the CLI (before JAX): the origin of start-up times."""

# name -> (module, one-line help). The order is the order of ``irujax --help``.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("irujax.commands.demo", "simulate, map and evaluate one small intersection, offline"),
    "info": ("irujax.commands.info", "describe a V2X-Seq / DAIR-V2X infrastructure-side directory"),
    "simulate": ("irujax.commands.simulate", "write synthetic roadside sequences in the SPD layout"),
    "map": ("irujax.commands.map", "build a vector map of an intersection from a sequence"),
    "eval": ("irujax.commands.eval", "evaluate a predicted map against a ground-truth map"),
    "profile": ("irujax.commands.profile", "time mapping per stage against the number of frames"),
    "map-many": ("irujax.commands.map_many", "map many sequences (locally or on Ray)"),
    "diff": ("irujax.commands.diff", "element-level changes between two maps of one intersection"),
    "view": ("irujax.commands.view", "one self-contained HTML page to inspect a map, offline"),
    "segment": ("irujax.commands.segment", "what the networks see: class masks of images and BEV grids"),
    "check-calib": ("irujax.commands.check_calib", "check the LiDAR-camera extrinsic against the paint both see"),
    "adapt": ("irujax.commands.adapt", "fine-tune the camera network at one site from the LiDAR's paint"),
    "warmup": ("irujax.commands.warmup", "compile irujax map's programs into the user's cache"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="irujax",
        description="Vectorized HD semantic maps of intersections from roadside camera + LiDAR.",
        epilog="Run 'irujax demo' first: it needs no data and no network.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    parser.add_argument("-q", "--quiet", action="store_true", help="only errors")
    # the same flags after the command (irujax map ... -q); only set when given there
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS,
                        help="more log output")  # fmt: skip
    common.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                        help="only errors")  # fmt: skip
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as e:
            if e.name == module_name:
                continue  # a command not built yet is simply not offered
            raise
        p = sub.add_parser(
            name,
            help=help_text,
            description=(module.__doc__ or help_text).strip(),
            formatter_class=argparse.RawDescriptionHelpFormatter,
            parents=[common],
        )
        module.add_arguments(p)
        p.set_defaults(_module=module)
    return parser


def _configure_logging(verbose: int, quiet: bool) -> None:
    level = logging.ERROR if quiet else (logging.DEBUG if verbose > 1 else logging.INFO)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", force=True)
    if verbose < 2:
        for noisy in ("jax", "absl", "orbax", "flax", "etils", "matplotlib", "PIL"):
            logging.getLogger(noisy).setLevel(logging.WARNING)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code.

    SIGINT and SIGTERM are handled from the first line on, before any heavy import (JAX is
    imported by the commands, not by ``import irujax``): an interrupt at any time stops the
    run with one line and nothing written.
    """
    from irujax import atomic

    with atomic.interrupt_guard():
        try:
            parser = build_parser()
            args = parser.parse_args(argv)
            # the command as the user typed it, for provenance records (model cards)
            typed = sys.argv[1:] if argv is None else argv
            args.command_line = shlex.join(["irujax", *map(str, typed)])
            if getattr(args, "_module", None) is None:
                parser.print_help()
                return 2
            _configure_logging(args.verbose, args.quiet)
            code = int(args._module.run(args) or 0)
            atomic.raise_if_interrupted()  # a signal whose exception was dropped (gc callback)
            return code
        except IrujaxError as e:
            print(f"irujax: error: {e}", file=sys.stderr)
            return e.exit_code
        except KeyboardInterrupt as e:
            print("irujax: interrupted", file=sys.stderr)
            return 128 + getattr(e, "signum", 2)
        except Exception:
            # an interrupt inside a C extension's import surfaces as e.g. ImportError
            signum = atomic.interrupted()
            if signum is None:
                raise
            logging.getLogger(__name__).debug("after signal %d:", signum, exc_info=True)
            print("irujax: interrupted", file=sys.stderr)
            return 128 + signum


if __name__ == "__main__":
    sys.exit(main())
