"""The `aerotool` command. Each subcommand lives in its own module, imported only when used."""

from __future__ import annotations

import argparse
import importlib
import re
import sys

from aerotool.errors import UsageError
from aerotool.mission.model import MissionError
from aerotool.offboard.errors import UsageError as OffboardUsageError
from aerotool.sitl_plant.errors import UsageError as PlantUsageError

USAGE_ERRORS = (MissionError, UsageError, PlantUsageError, OffboardUsageError)
"""One line on stderr and exit 2: each layer has its own usage-error type (the two sides never
import the top), this is where they meet."""

NEGATIVE_NUMBERS = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?"
                              r"(,\s*[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?)*,?$")
"""A negative number or a comma-separated list of numbers starting with one (`-0.2,0,-0.3`,
`-1e-3`): a value, never an option, wherever it appears on the command line (no aerotool option
looks like a number)."""


class _Parser(argparse.ArgumentParser):
    """argparse with negative numbers and number lists taken as values: `--tool -0.2,0,-0.3`.

    argparse decides "value or option?" with its `_negative_number_matcher` (a plain number only,
    e.g. -0.2, not -0.2,0,-0.3); ours also matches lists and exponents. Subparsers are built
    with the parser's own class, so every subcommand has it."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = NEGATIVE_NUMBERS


# subcommand -> (module, one-line help). Each module has `add_arguments(parser)` and `run(args)`.
SUBCOMMANDS = {
    "fly": ("aerotool.fly", "fly a mission: SITL plant + offboard controller, one MCAP log"),
    "plant": ("aerotool.sitl_plant.main", "run the SITL plant alone (for MAVSDK, QGroundControl, ...)"),
    "offboard": ("aerotool.offboard.main", "run the offboard controller alone against a PX4-like autopilot"),
    "review": ("aerotool.review", "summarise a run's MCAP log and plot it"),
    "analyze": ("aerotool.analyze", "internal dynamics of a tool offset: equilibria, Theorem 1"),
    "bench": ("aerotool.bench", "measure real-time factors and per-part costs"),
    "check": ("aerotool.check", "validate a mission file and print its resolved values"),
    "sweep": ("aerotool.sweep", "fly many missions (grid / Latin hypercube x seeds) on every "
                                "core or a Dask cluster into one table; `sweep review DIR`"),
}


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="aerotool", description=__doc__)
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name, (modname, helptext) in SUBCOMMANDS.items():
        sp = sub.add_parser(name, help=helptext, description=helptext)
        sp.set_defaults(_module=modname)
        # Arguments are declared by the module; import lazily only the one being parsed would
        # need two passes, so modules keep their imports light at top level.
        try:
            mod = importlib.import_module(modname)
        except ModuleNotFoundError as e:
            if e.name and modname.startswith(e.name):
                sp.set_defaults(_missing=True)
                continue
            raise
        mod.add_arguments(sp)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    if getattr(args, "_missing", False):
        print(f"aerotool {args.command}: not built yet", file=sys.stderr)
        return 2
    mod = importlib.import_module(args._module)
    try:
        return int(mod.run(args) or 0)
    except USAGE_ERRORS as e:
        print(f"aerotool {args.command}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # `aerotool review LOG | head`: the reader left; stay quiet like other Unix tools
        import os
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    # `python -m aerotool.cli`: dispatch through the imported module so that its exception classes
    # are the ones the subcommands raise.
    from aerotool.cli import main as _main
    sys.exit(_main())
