"""The ``pcfgrasp`` command line.

Each sub-command lives in the module that owns its concept and registers itself through a
``register(subparsers)`` function listed in :data:`_COMMAND_MODULES`; this file only wires them together,
applies the process-level performance settings (:mod:`pcfgrasp._runtime`) and turns user errors into one
line on stderr with a non-zero exit status (2 for bad input, 1 for other failures), never a traceback.
Set ``PCFGRASP_DEBUG=1`` to see the traceback.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys
from collections.abc import Sequence

from pcfgrasp._runtime import reexec_with_tcmalloc, tune_allocator
from pcfgrasp._version import __version__

# Modules with a ``register(subparsers) -> None`` function. Later sub-commands are appended here.
_COMMAND_MODULES: tuple[str, ...] = (
    "pcfgrasp.inference.cli",
    "pcfgrasp.data.cli",
    "pcfgrasp.training.cli",
    "pcfgrasp.evaluation.cli",
    "pcfgrasp.bench",
    "pcfgrasp.service.cli",
)


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level argument parser with every sub-command registered."""
    parser = argparse.ArgumentParser(
        prog="pcfgrasp",
        description=(
            "PCF-Grasp: ranked 6-DoF Franka Panda grasps from one depth view, "
            "with point-completion shape features. Pure PyTorch, CPU or GPU."
        ),
    )
    parser.add_argument("--version", action="version", version=f"pcfgrasp {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _COMMAND_MODULES:
        if importlib.util.find_spec(name) is None:  # sub-command not part of this build
            continue
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``pcfgrasp`` console script; returns the process exit status.

    Args:
        argv: arguments after the program name; ``None`` reads ``sys.argv`` and, as the process's own
            entry point, may restart it once with tcmalloc preloaded (see :mod:`pcfgrasp._runtime`).
    """
    if argv is None:
        reexec_with_tcmalloc(sys.argv[1:])
    tune_allocator()
    parser = build_parser()
    args = parser.parse_args(list(argv) if argv is not None else None)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 0
    try:
        result = args.func(args)
    except KeyboardInterrupt:
        print("pcfgrasp: interrupted", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        if os.environ.get("PCFGRASP_DEBUG") == "1":
            raise
        print(f"pcfgrasp {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        if os.environ.get("PCFGRASP_DEBUG") == "1":
            raise
        print(f"pcfgrasp {args.command}: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    return int(result or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
