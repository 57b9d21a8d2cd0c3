"""Paired comparison of simulated trials (pcfgrasp.evaluation.compare, ``pcfgrasp sim compare``)."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from pcfgrasp.cli import main
from pcfgrasp.evaluation.compare import compare_records, comparison_markdown, load_side, sign_test_p


def _brute_p(wins: int, losses: int) -> float:
    """Two-sided exact binomial p-value by enumeration: the probability, under a fair coin, of every
    outcome no more likely than the observed one."""
    n = wins + losses
    if n == 0:
        return 1.0
    probs = [math.comb(n, k) / 2**n for k in range(n + 1)]
    return min(1.0, sum(p for p in probs if p <= probs[wins] * (1 + 1e-9)))


@pytest.mark.parametrize("wins, losses", [(0, 0), (1, 0), (5, 5), (31, 12), (17, 3), (0, 9), (2, 7)])
def test_sign_test_matches_enumeration(wins, losses):
    assert sign_test_p(wins, losses) == pytest.approx(_brute_p(wins, losses), rel=1e-9)


def test_sign_test_rejects_negative_counts():
    with pytest.raises(ValueError, match="wins and losses"):
        sign_test_p(-1, 3)


def _write(path, records):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(json.dumps(r) + "\n" for r in records))


def _records(method, outcomes, categories, seed0=0):
    out = []
    for i, (cat, o) in enumerate(zip(categories, outcomes, strict=True)):
        out.append(dict(method=method, camera="opposite", category=cat, trial=i, seed=seed0 + i,
                        object=f"{cat}_{seed0 + i}", outcome=o))
    return out


def test_counts_match_a_brute_force_tally(tmp_path):
    rng = np.random.default_rng(3)
    cats = [("apple", "book")[i % 2] for i in range(40)]
    oa = rng.choice(["success", "collision", "empty"], size=40).tolist()
    ob = rng.choice(["success", "slipped"], size=40).tolist()
    _write(tmp_path / "a" / "trials.jsonl", _records("pcf", oa, cats))
    _write(tmp_path / "b" / "trials.jsonl", _records("pcf", ob, cats) + _records("pointnet", oa, cats))
    c = compare_records(load_side(str(tmp_path / "a")), load_side(f"{tmp_path / 'b'}:pcf"))
    sa = [o == "success" for o in oa]
    sb = [o == "success" for o in ob]
    wins = sum(not x and y for x, y in zip(sa, sb, strict=True))
    losses = sum(x and not y for x, y in zip(sa, sb, strict=True))
    t = c["overall"]
    assert (t["n"], t["a_success"], t["b_success"]) == (40, sum(sa), sum(sb))
    assert (t["b_wins"], t["b_losses"]) == (wins, losses)
    assert t["both_success"] + t["both_fail"] + wins + losses == 40
    assert t["p_value"] == pytest.approx(_brute_p(wins, losses))
    # apple is unseen, book seen; the per-category tallies add up to the overall one
    assert c["unseen"]["n"] == c["per_category"]["apple"]["n"] == 20
    assert c["seen"]["b_wins"] + c["unseen"]["b_wins"] == wins
    assert sum(c["a_causes"].values()) == 40 and c["b_causes"].get("slipped", 0) == ob.count("slipped")
    md = comparison_markdown(c)
    assert "| apple* | 20 |" in md and "**overall** | 40 |" in md


def test_identical_sides_do_not_differ(tmp_path):
    cats = ["mouse"] * 10
    _write(tmp_path / "t.jsonl", _records("pcf", ["success", "empty"] * 5, cats))
    side = load_side(str(tmp_path / "t.jsonl"))
    c = compare_records(side, side)
    assert c["overall"]["b_wins"] == c["overall"]["b_losses"] == 0 and c["overall"]["p_value"] == 1.0


def test_gzip_records_read_as_the_plain_file(tmp_path):
    import gzip

    recs = _records("pcf", ["success", "empty", "collision"], ["mouse", "apple", "book"])
    _write(tmp_path / "t.jsonl", recs)
    with gzip.open(tmp_path / "t.jsonl.gz", "wt", encoding="utf-8") as f:
        f.write((tmp_path / "t.jsonl").read_text() + '{"method": "pcf", "cut')  # a line cut short
    plain, packed = load_side(str(tmp_path / "t.jsonl")), load_side(str(tmp_path / "t.jsonl.gz"))
    assert compare_records(plain, packed)["overall"]["both_fail"] == 2
    assert compare_records(plain, packed)["overall"]["n"] == 3


def test_unpaired_and_mismatched_trials(tmp_path):
    cats = ["bowl"] * 6
    _write(tmp_path / "a.jsonl", _records("pcf", ["success"] * 6, cats))
    _write(tmp_path / "b.jsonl", _records("pcf", ["empty"] * 4, cats[:4]))
    c = compare_records(load_side(str(tmp_path / "a.jsonl")), load_side(str(tmp_path / "b.jsonl")))
    assert c["overall"]["n"] == 4 and c["only_a"] == 2 and c["only_b"] == 0
    # other seeds: same keys, other scenes
    _write(tmp_path / "c.jsonl", _records("pcf", ["empty"] * 6, cats, seed0=100))
    with pytest.raises(ValueError, match="not the same scenes"):
        compare_records(load_side(str(tmp_path / "a.jsonl")), load_side(str(tmp_path / "c.jsonl")))


def test_resumed_duplicates_keep_the_last_record(tmp_path):
    recs = _records("pcf", ["empty"], ["apple"]) + _records("pcf", ["success"], ["apple"])
    _write(tmp_path / "a.jsonl", recs)
    side = load_side(str(tmp_path / "a.jsonl"))
    assert len(side.records) == 1 and side.records[0]["outcome"] == "success"


def test_a_side_is_the_version_written_last(tmp_path):
    cats = ["apple"] * 4
    old = [dict(r, weights_id="w1", setup_id="s") for r in _records("pcf", ["empty"] * 4, cats)]
    new = [dict(r, weights_id="w2", setup_id="s") for r in _records("pcf", ["success"] * 3, cats[:3])]
    _write(tmp_path / "a.jsonl", old + new)
    side = load_side(str(tmp_path / "a.jsonl"))
    assert side.weights_id == "w2" and len(side.records) == 3
    assert all(r["outcome"] == "success" for r in side.records)


def test_bad_sides(tmp_path):
    cats = ["apple", "apple"]
    _write(tmp_path / "two" / "trials.jsonl", _records("pcf", ["success"] * 2, cats)
           + _records("pointnet", ["empty"] * 2, cats))
    with pytest.raises(ValueError, match="holds methods"):
        load_side(str(tmp_path / "two"))
    with pytest.raises(ValueError, match="'oracle' not in"):
        load_side(f"{tmp_path / 'two'}:oracle")
    with pytest.raises(FileNotFoundError):
        load_side(str(tmp_path / "missing"))
    _write(tmp_path / "clutter.jsonl", [dict(method="pcf", scenario="close", round=0, outcomes=[])])
    with pytest.raises(ValueError, match="clutter"):
        load_side(str(tmp_path / "clutter.jsonl"))
    right = [dict(r, camera="right") for r in _records("pcf", ["success"] * 2, cats)]
    _write(tmp_path / "other.jsonl", right)
    with pytest.raises(ValueError, match="share no trial"):
        compare_records(load_side(f"{tmp_path / 'two'}:pcf"), load_side(str(tmp_path / "other.jsonl")))


def test_cli_prints_writes_and_fails_cleanly(tmp_path, capsys):
    cats = [c for c, _ in itertools.product(("apple", "box"), range(5))]
    _write(tmp_path / "run" / "trials.jsonl", _records("pcf", ["success"] * 10, cats)
           + _records("pointnet", ["success", "empty"] * 5, cats))
    out_json, out_md = tmp_path / "c.json", tmp_path / "c.md"
    argv = ["sim", "compare", f"{tmp_path / 'run'}:pointnet", f"{tmp_path / 'run'}:pcf",
            "--json", str(out_json), "--markdown", str(out_md)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert printed == out_md.read_text()
    c = json.loads(out_json.read_text())
    assert c["overall"]["b_wins"] == 5 and c["overall"]["b_losses"] == 0
    assert main(["sim", "compare", str(tmp_path / "run"), f"{tmp_path / 'run'}:pcf"]) != 0
    err = capsys.readouterr().err
    assert "holds methods" in err and "Traceback" not in err
