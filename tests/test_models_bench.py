"""``pcfgrasp bench models`` runs and prints its table (a smoke test: one tiny configuration), and the
shared table formatting of :mod:`pcfgrasp.bench`."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from pcfgrasp.bench import Column, format_count, format_table, format_values
from pcfgrasp.bench.models import count_macs, synthetic_view
from pcfgrasp.cli import main
from pcfgrasp.models import GraspNetConfig, build_model, prepare_for_inference


@pytest.mark.slow
def test_bench_models_cli_prints_a_table(capsys, tmp_path) -> None:
    out_json = tmp_path / "bench.json"
    rc = main(["bench", "models", "--sizes", "compact", "--variants", "pointnet", "--dtypes", "fp32",
               "--repeats", "1", "--warmup", "0", "--json", str(out_json)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "median forward ms per stage" in text and "compact" in text and "pointnet" in text
    rows = json.loads(out_json.read_text())
    assert rows[0]["params"] == 582_177 and rows[0]["ms"]["fp32"]["total"] > 0
    assert rows[0]["macs"]["completion"] == 0 and rows[0]["macs"]["backbone"] > 0


def test_mac_count_is_analytic() -> None:
    """The heads' MACs are exactly sum(in * out) * points over their linear layers."""
    net = prepare_for_inference(build_model(GraspNetConfig.compact("pointnet")))
    macs = count_macs(net, synthetic_view(1))
    per_point = 4 * 64 * 64 + 64 * (3 + 3 + 1 + 10)
    assert macs["heads"] == per_point * 1024
    # pre-grouping makes the first layer cheaper than grouping first
    plain = build_model(GraspNetConfig.compact("pointnet", pregroup=False)).eval()
    with torch.no_grad():
        assert sum(count_macs(plain, synthetic_view(1)).values()) > sum(macs.values())


def test_format_table_alignment_and_header() -> None:
    cols = (
        Column("name", 6),
        Column("ms", 7, ">", ".1f"),
        Column("ratio", 5, ">", ".2f", missing=""),
        Column("n", 5, ">", title="count"),
    )
    rows = [{"name": "ab", "ms": 1.25, "ratio": 2.0, "n": 3}, {"name": "longer-name", "ms": 1234.56, "n": 10}]
    lines = format_table(cols, rows).split("\n")
    assert lines == [
        "name        ms ratio count",
        "-" * 26,
        "ab         1.2  2.00     3",
        "longer-name  1234.6          10",  # a cell wider than its column is not cut; '' for no ratio
    ]
    # right-aligned cells end where their header ends, left-aligned ones start where it starts
    assert lines[0].index("ms") + 2 == lines[2].index("1.2") + 3
    assert lines[0].index("ratio") + 5 == lines[2].index("2.00") + 4
    assert len(lines[0]) == len(lines[2]) and lines[2].startswith("ab ")
    assert format_table(cols, []).split("\n") == lines[:2]
    assert format_table((Column("a", 3, ">"),), [{"a": None}, {}]) == "  a\n---\n  -\n  -"
    with pytest.raises(ValueError, match="align"):
        Column("x", 3, "^")


def test_format_values_and_count() -> None:
    assert format_values({"a": 1.25, "b": 10.0}, ".1f", " ms") == "a 1.2 ms, b 10.0 ms"
    assert format_values({"x": 0.000123}, ".3g") == "x 0.000123"
    assert format_values({"p": 1500, "q": 2.5e9}, format_count) == "p 1.5 k, q 2.50 G"
    assert [format_count(n) for n in (0, 999, 1000, 582_177, 12_345_678, 2.47e9)] == [
        "0", "999", "1.0 k", "582.2 k", "12.35 M", "2.47 G",
    ]


@pytest.mark.slow
def test_bench_train_prints_samples_per_second(capsys, tmp_path) -> None:
    out_json = tmp_path / "train.json"
    src = Path(__file__).resolve().parents[1] / "src"  # this tree as the "other" trainer: same function
    rc = main(["bench", "train", "--variants", "fp32", "--against", str(src), "--warmup", "0", "--steps", "1",
               "--rounds", "2", "--batch-size", "2", "--json", str(out_json)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "samples/s" in text and f"fp32 of {src}" in text
    rows = json.loads(out_json.read_text())["rows"]
    assert [r["steps"] for r in rows] == [2, 2]
    assert all(r["samples_s"] > 0 for r in rows) and rows[0]["ratio"] == 1.0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--variants", "fp64"], "--variants"),
        (["--steps", "0"], "--steps"),
        (["--against", "/nonexistent"], "--against"),
        (["--config", "completion_compact"], "--config"),
    ],
)
def test_bench_train_bad_arguments(args, message, capsys) -> None:
    assert main(["bench", "train", *args]) != 0
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
