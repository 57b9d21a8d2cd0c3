"""Paired comparison of two sets of simulated single-object trials (``pcfgrasp sim compare``).

Two methods, or one method under two settings (weights, opening policy, filters), that ran on the *same*
trials (same experiment seed: the same objects, resting poses, cameras and sensor noise) are compared trial
by trial. Only the discordant trials (one side succeeds, the other fails) carry information about which is
better; under the null hypothesis that both are equally good each discordant trial is a fair coin, so the
exact two-sided binomial test on the discordant counts (McNemar's exact test) gives the p-value. This is
far more sensitive than comparing two success rates as if they came from independent trials, because most
trials end the same way for both sides.

A side is written ``DIR`` or ``DIR:METHOD``: ``DIR`` is an experiment folder (its ``trials.jsonl``) or the
file itself; ``METHOD`` may be left out when the folder holds a single method. Clutter rounds are not
paired (after the first grasp the scenes differ), so they are refused.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scipy.stats import binomtest

from pcfgrasp.data.objects import UNSEEN_CATEGORIES
from pcfgrasp.evaluation.experiments import read_records

__all__ = ["Side", "compare_records", "comparison_markdown", "load_side", "sign_test_p"]

#: The fields that identify a trial: the same values on both sides mean the same scene.
TRIAL_KEY = ("camera", "category", "trial")
#: Fields that must agree between the two sides' records of one trial key (else not the same scene).
SAME_SCENE = ("seed", "object")


@dataclass(frozen=True)
class Side:
    """One side of a comparison: the records of one method.

    Attributes:
        label: how the side is named in the output (``DIR:METHOD``).
        method: the method name in the records.
        records: its single-object trial records (dicts as written to ``trials.jsonl``), one per trial.
        weights_id, setup_id: the version of the method the records are from (``None`` in records
            without them).
    """

    label: str
    method: str
    records: tuple[dict[str, Any], ...]
    weights_id: str | None = None
    setup_id: str | None = None


def load_side(spec: str) -> Side:
    """Read one side, ``DIR`` or ``DIR:METHOD`` (module docstring).

    Args:
        spec: an experiment folder holding ``trials.jsonl`` (or the ``.jsonl`` file), optionally followed
            by ``:METHOD``.

    Returns:
        The :class:`Side`. Where the file holds the method under several weights or settings
        (``weights_id``, ``setup_id``), only the version of its last record is taken; where a trial key
        occurs several times within it, the last record wins.

    Raises:
        FileNotFoundError: no trials file at the path.
        ValueError: the method is not in the file, or is left out while the file holds several methods,
            or the records are clutter rounds.
    """
    path_s, _, method = spec.partition(":")
    if not path_s:
        raise ValueError(f"compare: side {spec!r}: expected DIR or DIR:METHOD")
    path = Path(path_s)
    if path.is_dir():
        path = path / "trials.jsonl"
    if not path.is_file():
        raise FileNotFoundError(f"compare: side {spec!r}: no trials file {path}")
    records = read_records(path)
    if any("scenario" in r for r in records):
        raise ValueError(f"compare: side {spec!r}: {path} holds clutter rounds, which cannot be paired")
    methods = sorted({r["method"] for r in records if "method" in r})
    if not method:
        if len(methods) != 1:
            raise ValueError(f"compare: side {spec!r}: {path} holds methods {methods}; write {path_s}:METHOD")
        method = methods[0]
    if method not in methods:
        raise ValueError(f"compare: side {spec!r}: method {method!r} not in {path} (it holds {methods})")
    mine = [
        r for r in records if r.get("method") == method and all(k in r for k in TRIAL_KEY) and "outcome" in r
    ]
    # a folder may hold the method under several weights or settings (a run resumed after the weights
    # changed): the side is the version written last
    version = (mine[-1].get("weights_id"), mine[-1].get("setup_id")) if mine else (None, None)
    latest: dict[tuple, dict[str, Any]] = {}
    for r in mine:
        if (r.get("weights_id"), r.get("setup_id")) == version:
            latest[tuple(r[k] for k in TRIAL_KEY)] = r
    return Side(f"{path_s}:{method}", method, tuple(latest.values()), *version)


def sign_test_p(wins: int, losses: int) -> float:
    """Exact two-sided p-value that ``wins`` and ``losses`` (discordant trials) come from a fair coin.

    Args:
        wins, losses: counts >= 0 of trials where only one side succeeded.

    Returns:
        The p-value in [0, 1]; 1.0 when there are no discordant trials.
    """
    if wins < 0 or losses < 0:
        raise ValueError(f"sign_test_p: wins and losses must be >= 0, got {wins}, {losses}")
    n = wins + losses
    if n == 0:
        return 1.0
    return float(binomtest(wins, n, 0.5, alternative="two-sided").pvalue)


def _tally(pairs: Iterable[tuple[bool, bool]]) -> dict[str, Any]:
    ps = list(pairs)
    n = len(ps)
    a = sum(x for x, _ in ps)
    b = sum(y for _, y in ps)
    wins = sum((not x) and y for x, y in ps)  # B succeeded where A failed
    losses = sum(x and (not y) for x, y in ps)
    return dict(
        n=n,
        a_success=a,
        b_success=b,
        a_rate=a / n if n else float("nan"),
        b_rate=b / n if n else float("nan"),
        b_wins=wins,
        b_losses=losses,
        both_success=sum(x and y for x, y in ps),
        both_fail=sum((not x) and (not y) for x, y in ps),
        p_value=sign_test_p(wins, losses),
    )


def compare_records(a: Side, b: Side) -> dict[str, Any]:
    """Pair the trials of two sides and count where they differ.

    Args:
        a, b: the two sides (:func:`load_side`); ``b`` is the candidate, ``a`` the reference.

    Returns:
        A dict: ``a``, ``b`` (labels), ``overall``, ``unseen``, ``seen`` and ``per_category`` (category ->)
        tallies with ``n`` (paired trials), ``a_success``, ``b_success``, ``a_rate``, ``b_rate``, ``b_wins``
        (B succeeded where A failed), ``b_losses``, ``both_success``, ``both_fail``, ``p_value`` (exact
        two-sided sign test on the discordant trials); ``only_a`` / ``only_b``: trials without a partner;
        ``a_causes`` / ``b_causes``: outcome counts over the paired trials.

    Raises:
        ValueError: no trial in common, or a trial key whose scene differs between the sides (records
            from runs with different seeds).
    """
    ka = {tuple(r[k] for k in TRIAL_KEY): r for r in a.records}
    kb = {tuple(r[k] for k in TRIAL_KEY): r for r in b.records}
    common = sorted(set(ka) & set(kb), key=str)
    if not common:
        raise ValueError(f"compare: {a.label} and {b.label} share no trial (camera, category, trial)")
    for key in common:
        for f in SAME_SCENE:
            if f in ka[key] and f in kb[key] and ka[key][f] != kb[key][f]:
                raise ValueError(
                    f"compare: trial {key} has {f} {ka[key][f]!r} in {a.label} but {kb[key][f]!r} in "
                    f"{b.label}: not the same scenes (runs with different --seed?)"
                )
    succ = {key: (ka[key]["outcome"] == "success", kb[key]["outcome"] == "success") for key in common}
    cats = sorted({key[1] for key in common})
    out: dict[str, Any] = dict(
        a=a.label,
        b=b.label,
        a_version=dict(weights_id=a.weights_id, setup_id=a.setup_id),
        b_version=dict(weights_id=b.weights_id, setup_id=b.setup_id),
        overall=_tally(succ.values()),
        unseen=_tally(v for k, v in succ.items() if k[1] in UNSEEN_CATEGORIES),
        seen=_tally(v for k, v in succ.items() if k[1] not in UNSEEN_CATEGORIES),
        per_category={c: _tally(v for k, v in succ.items() if k[1] == c) for c in cats},
        only_a=len(set(ka) - set(kb)),
        only_b=len(set(kb) - set(ka)),
    )
    for side, recs in (("a_causes", ka), ("b_causes", kb)):
        counts: dict[str, int] = {}
        for key in common:
            o = recs[key]["outcome"]
            counts[o] = counts.get(o, 0) + 1
        out[side] = dict(sorted(counts.items()))
    return out


def _pct(x: float) -> str:
    return "n/a" if not math.isfinite(x) else f"{100 * x:.1f}"


def _p(x: float) -> str:
    return f"{x:.3f}" if x >= 0.001 else f"{x:.1e}"


def comparison_markdown(c: dict[str, Any]) -> str:
    """The comparison of :func:`compare_records` as a Markdown table (one row per category, then the
    unseen, seen and overall rows) with the failure causes of both sides below it."""
    unpaired = c["only_a"] or c["only_b"]
    lines = [
        f"A = `{c['a']}` (weights {c['a_version']['weights_id']}, setup {c['a_version']['setup_id']}), "
        f"B = `{c['b']}` (weights {c['b_version']['weights_id']}, setup {c['b_version']['setup_id']}): "
        f"{c['overall']['n']} paired trials"
        + (f" ({c['only_a']} only in A, {c['only_b']} only in B, left out)" if unpaired else ""),
        "",
        "| category | n | A % | B % | B won | B lost | p (sign test) |",
        "|---|---|---|---|---|---|---|",
    ]

    def row(name: str, t: dict[str, Any]) -> str:
        return (f"| {name} | {t['n']} | {_pct(t['a_rate'])} | {_pct(t['b_rate'])} | {t['b_wins']} | "
                f"{t['b_losses']} | {_p(t['p_value'])} |")

    for cat, t in c["per_category"].items():
        lines.append(row(cat + ("*" if cat in UNSEEN_CATEGORIES else ""), t))
    for name in ("unseen", "seen", "overall"):
        if c[name]["n"]:
            lines.append(row(f"**{name}**", c[name]))
    lines += ["", "Outcomes over the paired trials:", ""]
    causes = sorted(set(c["a_causes"]) | set(c["b_causes"]))
    lines.append("| side | " + " | ".join(causes) + " |")
    lines.append("|---" * (len(causes) + 1) + "|")
    for side in ("a", "b"):
        lines.append(f"| {side.upper()} | " + " | ".join(str(c[f"{side}_causes"].get(o, 0)) for o in causes)
                     + " |")
    return "\n".join(lines) + "\n"
