"""``pcfgrasp bench``: benchmarks that print numbers (median milliseconds), never timed assertions.

Sub-commands, each in its own module with ``add_arguments(parser)`` and ``run(args) -> int``:

- ``pcfgrasp bench ops``: the point-cloud operators (:mod:`pcfgrasp.bench.ops`).
- ``pcfgrasp bench models``: the networks per stage (:mod:`pcfgrasp.bench.models`).
- ``pcfgrasp bench pipeline``: the whole planner per stage (:mod:`pcfgrasp.bench.pipeline`).
- ``pcfgrasp bench train``: training-step throughput of trainer set-ups side by side
  (:mod:`pcfgrasp.bench.train`).
- ``pcfgrasp bench serve``: the grasp service's reliability under load and faults
  (:mod:`pcfgrasp.bench.serve`; needs the ``serve`` extra).

Shared helpers: :func:`median_ms` (timing) and the text output of the tables: :class:`Column` and
:func:`format_table` (fixed-width columns), :func:`format_values` (``"key value, key value"`` lines) and
:func:`format_count` (``582.2 k``, ``2.47 G``).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

_BENCHES: dict[str, tuple[str, str]] = {
    "ops": ("pcfgrasp.bench.ops", "point-cloud operators: FPS, PCF ball query, chamfer"),
    "models": ("pcfgrasp.bench.models", "networks: parameters, MACs, per-stage forward time"),
    "pipeline": (
        "pcfgrasp.bench.pipeline",
        "end-to-end planner latency per stage vs a Contact-GraspNet-style run",
    ),
    "train": (
        "pcfgrasp.bench.train",
        "training-step samples/s of trainer set-ups side by side (fp32, bf16, compiled)",
    ),
    "serve": (
        "pcfgrasp.bench.serve",
        "the grasp service over loopback: load, faults, soak, restart and shutdown",
    ),
}


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``bench`` and its sub-commands to the top-level CLI."""
    parser = subparsers.add_parser("bench", help="print speed benchmarks (median milliseconds)")
    sub = parser.add_subparsers(dest="bench", metavar="BENCH")
    for name, (module, help_text) in _BENCHES.items():
        if importlib.util.find_spec(module) is None:  # a benchmark whose module is not written yet
            continue
        p = sub.add_parser(name, help=help_text)
        mod = importlib.import_module(module)
        mod.add_arguments(p)
        p.set_defaults(func=mod.run)
    parser.set_defaults(func=lambda args: parser.print_help() or 0)


def median_ms(fn, repeats: int = 20, warmup: int = 3) -> float:
    """Median wall time of ``fn()`` in milliseconds over ``repeats`` calls after ``warmup`` calls."""
    import statistics
    import time

    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times)


# ------------------------------------------------------------------------------------------ text tables


@dataclass(frozen=True)
class Column:
    """One fixed-width column of :func:`format_table`.

    Attributes:
        key: the row's key of the value (and the header text, unless ``title`` is given).
        width: minimum width in characters (longer cells are not cut, they shift the rest of the line).
        align: ``"<"`` (left, for text) or ``">"`` (right, for numbers); header and cells alike.
        fmt: format spec of the value, e.g. ``".1f"`` (``""``: ``str(value)``).
        missing: the cell text when the row has no value (key absent or ``None``).
        title: header text (default ``key``).
    """

    key: str
    width: int
    align: str = "<"
    fmt: str = ""
    missing: str = "-"
    title: str | None = None

    def __post_init__(self) -> None:
        if self.align not in ("<", ">"):
            raise ValueError(f"align: expected '<' or '>', got {self.align!r}")
        if self.width < 0:
            raise ValueError(f"width: expected a non-negative number of characters, got {self.width}")

    def header(self) -> str:
        """The padded header cell."""
        return f"{self.key if self.title is None else self.title:{self.align}{self.width}}"

    def cell(self, row: Mapping[str, Any]) -> str:
        """The padded cell of ``row``: ``format(row[key], fmt)``, or ``missing``."""
        value = row.get(self.key)
        text = self.missing if value is None else format(value, self.fmt)
        return f"{text:{self.align}{self.width}}"


def format_table(columns: Sequence[Column], rows: Iterable[Mapping[str, Any]]) -> str:
    """A fixed-width text table: the header line, a rule of ``-`` as long as the header, one line per row.

    Cells are separated by one space, each padded to its column's width (see :class:`Column`); the lines
    are joined by newlines (no trailing newline).
    """
    header = " ".join(c.header() for c in columns)
    lines = [header, "-" * len(header)]
    lines.extend(" ".join(c.cell(row) for c in columns) for row in rows)
    return "\n".join(lines)


def format_values(
    values: Mapping[str, Any], fmt: str | Callable[[Any], str] = ".1f", unit: str = ""
) -> str:
    """``"key value<unit>, key value<unit>, ..."``, each value formatted by ``fmt`` (a spec or a function)."""
    def one(v: Any) -> str:
        return fmt(v) if callable(fmt) else format(v, fmt)

    return ", ".join(f"{k} {one(v)}{unit}" for k, v in values.items())


def format_count(n: float) -> str:
    """A count with an SI-style suffix: ``999``, ``1.5 k``, ``12.35 M``, ``2.47 G`` (parameters, MACs)."""
    if n >= 1e9:
        return f"{n / 1e9:.2f} G"
    if n >= 1e6:
        return f"{n / 1e6:.2f} M"
    if n >= 1e3:
        return f"{n / 1e3:.1f} k"
    return str(int(n))
