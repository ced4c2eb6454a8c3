"""Aggregate per-seed results into the paper's tables (mean ± std), the forgetting matrices and the targets."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from c4l.ml.strata import TERCILES
from c4l.paper.profiles import BenchProfile
from c4l.paper.rows import TABLE3_ROWS, RowSpec

ROUTINE_COLUMNS: tuple[str, ...] = ("ap", "ar100")
CORNER_COLUMNS: tuple[str, ...] = ("ap", "ap50", "ap75", "ar1", "ar10", "ar100")
COLUMN_TITLES = {"ap": "AP", "ap50": "AP50", "ap75": "AP75", "ar1": "AR1", "ar10": "AR10", "ar100": "AR100"}
SCENARIO_TITLES = {"light_pollution": "Light Pollution", "fog": "Fog"}
VIEWS: tuple[str, ...] = ("split", "external")
VIEW_TITLES = {"split": "scenario test splits (each row's own partition)",
               "external": "fixed external test sets (never partitioned)"}
# issue 7, item 4
TARGET_GAIN = 2.0
TARGET_ROUTINE_DROP = 1.0
TARGET_FORGET = 1.0
# (a, b): a − b is reported paired by seed when both rows ran; mean vs random partitioning is the paper's claim
PAIRED_COMPARISONS: tuple[tuple[str, str], ...] = (("vlm_db", "random"),)
# the retention goal (issue 16): both losses <= 1.0 AP while keeping this share of VLM-C4L's corner AP
RETENTION_CORNER_SHARE = 0.9


def mean_std(values: Sequence[float], *, signed: bool = False) -> dict[str, Any]:
    """Mean, sample std (0 for one value) and the values; a COCO −1 (undefined) is skipped unless `signed`."""
    arr = np.asarray([v for v in values if v is not None and (signed or v >= 0)], dtype=np.float64)
    if arr.size == 0:
        return {"mean": None, "std": None, "n": 0, "values": list(values)}
    std = float(arr.std(ddof=1)) if arr.size > 1 else 0.0
    return {"mean": float(arr.mean()), "std": std, "n": int(arr.size), "values": [float(v) for v in values]}


def _final(row_result: dict[str, Any]) -> dict[str, dict[str, float]]:
    return row_result["rounds"][-1]["eval"]


def _test_set(scenario: str | None, view: str) -> str:
    return "routine" if scenario is None else f"{scenario}/{view}"


def main_table(profile: BenchProfile, rows: Sequence[RowSpec], per_seed: list[dict[str, Any]], view: str) -> dict:
    """Table 2 / 3 columns of each row's final model: routine AP, AR100; per scenario AP … AR100."""
    table: dict[str, dict[str, Any]] = {}
    for row in rows:
        cells: dict[str, Any] = {}
        for col in ROUTINE_COLUMNS:
            cells[f"routine/{col}"] = mean_std([_final(s["rows"][row.name])["routine"][col] for s in per_seed])
        for scenario in profile.rounds:
            for col in CORNER_COLUMNS:
                name = _test_set(scenario, view)
                cells[f"{scenario}/{col}"] = mean_std([_final(s["rows"][row.name])[name][col] for s in per_seed])
        table[row.name] = cells
    return table


def forgetting_matrix(profile: BenchProfile, row: RowSpec, per_seed: list[dict[str, Any]]) -> dict[str, Any]:
    """AP of the model after each round (rows) on each test set (columns), mean ± std over seeds."""
    columns = ["routine", *(f"{s}/split" for s in profile.rounds), *(f"{s}/external" for s in profile.rounds)]
    rounds = per_seed[0]["rows"][row.name]["rounds"]
    labels = ["base" if r["round"] == 0 else f"after round {r['round']} ({r['scenario']})" for r in rounds]
    cells = [[mean_std([s["rows"][row.name]["rounds"][i]["eval"][c]["ap"] for s in per_seed]) for c in columns]
             for i in range(len(rounds))]
    return {"rows": labels, "columns": columns, "ap": cells}


def _mean(table: dict[str, Any], row: str, key: str) -> float:
    value = table[row][key]["mean"]
    return math.nan if value is None else value


def targets(profile: BenchProfile, rows: Sequence[RowSpec], per_seed: list[dict[str, Any]],
            tables: dict[str, dict]) -> dict[str, Any]:
    """Issue 7's four targets, measured on the means over seeds (per-seed values kept beside)."""
    names = {r.name for r in rows}
    out: dict[str, Any] = {}
    gains = {}
    for view in VIEWS:
        for s in profile.rounds:
            c4l, base = _mean(tables[view], "vlm_c4l", f"{s}/ap"), _mean(tables[view], "no_finetune", f"{s}/ap")
            ratio = c4l / base if base > 0 else math.inf
            gains[f"{s}/{view}"] = {"vlm_c4l": c4l, "no_finetune": base, "ratio": ratio, "pass": ratio >= TARGET_GAIN}
    out["corner_gain_2x"] = {"target": f"VLM-C4L corner AP >= {TARGET_GAIN:g}x no fine-tune", "cells": gains,
                             "pass": all(g["pass"] for g in gains.values())}

    base_routine = mean_std([s["rows"]["no_finetune"]["rounds"][0]["eval"]["routine"]["ap"] for s in per_seed])
    final_routine = tables["split"]["vlm_c4l"]["routine/ap"]
    drops = [b - f for b, f in zip(base_routine["values"], final_routine["values"], strict=True)]
    drop = mean_std(drops, signed=True)
    out["routine_drop"] = {"target": f"routine AP drop <= {TARGET_ROUTINE_DROP:g}", "drop": drop,
                           "pass": drop["mean"] is not None and drop["mean"] <= TARGET_ROUTINE_DROP}

    forget = {}
    for t, s in enumerate(profile.rounds[:-1], start=1):
        for view in VIEWS:
            name = _test_set(s, view)
            losses = [r["rows"]["vlm_c4l"]["rounds"][t]["eval"][name]["ap"]
                      - r["rows"]["vlm_c4l"]["rounds"][-1]["eval"][name]["ap"] for r in per_seed]
            stat = mean_std(losses, signed=True)  # negative: the corner case got better in later rounds
            forget[f"{s}/{view}"] = {**stat, "pass": stat["mean"] is not None and stat["mean"] <= TARGET_FORGET}
    out["forgetting"] = {"target": f"round-1 corner AP lost after the last round <= {TARGET_FORGET:g}",
                         "cells": forget, "pass": all(v["pass"] for v in forget.values())}

    rivals = [r for r in (*TABLE3_ROWS, *(r.name for r in rows if r.name.startswith("vlm_c4l_")))
              if r in names and not _same_as_main(r, per_seed)]
    beats = {}
    for rival in rivals:
        for s in profile.rounds:
            c4l, other = _mean(tables["external"], "vlm_c4l", f"{s}/ap"), _mean(tables["external"], rival, f"{s}/ap")
            beats[f"{rival}/{s}"] = {"vlm_c4l": c4l, "rival": other, "margin": c4l - other, "pass": c4l >= other}
    out["beats_ablations"] = {"target": "VLM-C4L >= every ablation row on external corner AP", "cells": beats,
                              "pass": all(b["pass"] for b in beats.values())}
    return out


def _same_as_main(row: str, per_seed: list[dict[str, Any]]) -> bool:
    """An ablation row that is the main VLM-C4L row (same cache key on every seed)."""
    return all(s["rows"][row]["key"] == s["rows"]["vlm_c4l"]["key"] for s in per_seed)


def summarise(profile: BenchProfile, rows: Sequence[RowSpec], per_seed: list[dict[str, Any]]) -> dict[str, Any]:
    """Tables per view, forgetting matrices of every fine-tuned row, the targets, extraction and timing."""
    tables = {view: main_table(profile, rows, per_seed, view) for view in VIEWS}
    forgetting = {r.name: forgetting_matrix(profile, r, per_seed) for r in rows if r.finetune}
    extraction = {
        s: {k: mean_std([p["extraction"][s][k] for p in per_seed]) for k in ("extracted", "precision", "recall")}
        for s in profile.rounds
    }
    timing_keys = sorted({k for p in per_seed for k in p["timing"]})
    timing = {k: mean_std([p["timing"].get(k, -1.0) for p in per_seed]) for k in timing_keys}
    return {"tables": tables, "forgetting": forgetting, "targets": targets(profile, rows, per_seed, tables),
            "extraction": extraction, "timing": timing, "severity_terciles": tercile_table(profile, rows, per_seed),
            "retention": retention_table(profile, rows, per_seed),
            "paired": {f"{a}-{b}": paired_difference(profile, per_seed, a, b)
                       for a, b in PAIRED_COMPARISONS if {a, b} <= {r.name for r in rows}}}


def _interval(diffs: Sequence[float]) -> dict[str, Any]:
    """Mean of paired differences with its two-sided 95% Student-t interval (None below two pairs)."""
    from scipy import stats

    arr = np.asarray(diffs, dtype=np.float64)
    cell: dict[str, Any] = {"mean": float(arr.mean()) if arr.size else None, "n": int(arr.size),
                            "values": [float(v) for v in arr], "ci95": None}
    if arr.size > 1:
        half = float(stats.t.ppf(0.975, arr.size - 1) * arr.std(ddof=1) / np.sqrt(arr.size))
        cell["ci95"] = [cell["mean"] - half, cell["mean"] + half]
    return cell


def paired_difference(profile: BenchProfile, per_seed: list[dict[str, Any]], a: str, b: str) -> dict[str, Any]:
    """Row a − row b, paired by seed (same data, extraction, base model and steps), on each fixed external set's
    final AP and on each of its severity terciles, with a 95% interval over the seeds (issue 19's fair test)."""
    out: dict[str, Any] = {}
    for view in ("external",):  # each row's own test split differs between partitions: not a paired comparison
        for s in profile.rounds:
            name = _test_set(s, view)
            cells = {"all": _interval([_final(p["rows"][a])[name]["ap"] - _final(p["rows"][b])[name]["ap"]
                                       for p in per_seed])}
            for t in TERCILES:
                pairs = [(_final(p["rows"][a])[name].get("terciles", {}).get(t, {}).get("ap"),
                          _final(p["rows"][b])[name].get("terciles", {}).get(t, {}).get("ap")) for p in per_seed]
                cells[t] = _interval([x - y for x, y in pairs if x is not None and y is not None and x >= 0 <= y])
            out[name] = cells
    return out


def retention_table(profile: BenchProfile, rows: Sequence[RowSpec], per_seed: list[dict[str, Any]]) -> dict:
    """Per VLM-C4L variant: what it forgets (test), what it keeps of VLM-C4L's corner AP (external), the val
    mean it is chosen by, its CPU cost, and whether it meets the retention goal; `chosen_on_val` is the variant
    with the best final mean val AP over every task seen (the main row unless another is strictly better)."""
    # the ablation rows that are the main row itself (τ 0.4, core 10%: same cache key) are left out
    variants = [r for r in rows if r.name == "vlm_c4l" or (is_variant(r.name) and not _same_as_main(r.name, per_seed))]
    if "vlm_c4l" not in {r.name for r in variants} or not profile.rounds:
        return {}
    first, last = profile.rounds[0], len(profile.rounds)

    def final_ap(seed: dict[str, Any], row: str, name: str) -> float:
        return float(seed["rows"][row]["rounds"][-1]["eval"][name]["ap"])

    reference = {s: float(np.mean([final_ap(p, "vlm_c4l", f"{s}/external") for p in per_seed]))
                 for s in profile.rounds}
    out: dict[str, Any] = {"goal": {"routine_drop": TARGET_ROUTINE_DROP, "forgetting": TARGET_FORGET,
                                    "corner_share_of_vlm_c4l": RETENTION_CORNER_SHARE}, "rows": {}}
    for row in variants:
        base = [float(p["rows"][row.name]["rounds"][0]["eval"]["routine"]["ap"]) for p in per_seed]
        drop = mean_std([b - final_ap(p, row.name, "routine") for b, p in zip(base, per_seed, strict=True)],
                        signed=True)
        lost = mean_std([float(p["rows"][row.name]["rounds"][1]["eval"][f"{first}/external"]["ap"])
                         - final_ap(p, row.name, f"{first}/external") for p in per_seed], signed=True) \
            if last > 1 else mean_std([])
        corner = {s: mean_std([final_ap(p, row.name, f"{s}/external") for p in per_seed]) for s in profile.rounds}
        share = {s: (corner[s]["mean"] / reference[s] if corner[s]["mean"] is not None and reference[s] > 0
                     else math.nan) for s in profile.rounds}
        val = mean_std([p["rows"][row.name]["rounds"][-1]["train"]["best_val_mean_ap"] for p in per_seed])
        # training CPU seconds from the rounds' own summaries: they survive a re-run that reads the row back
        cpu = mean_std([sum(r["train"]["cpu_s"] for r in p["rows"][row.name]["rounds"][1:]) for p in per_seed])
        meets = (drop["mean"] is not None and drop["mean"] <= TARGET_ROUTINE_DROP
                 and (lost["mean"] is None or lost["mean"] <= TARGET_FORGET)
                 and all(v >= RETENTION_CORNER_SHARE for v in share.values()))
        out["rows"][row.name] = {"label": row.label, "routine_drop": drop, "forgetting": lost,
                                 "corner_external": corner, "corner_share_of_vlm_c4l": share,
                                 "val_mean": val, "cpu_s": cpu, "meets_goal": meets}
    def val_of(name: str) -> float:
        value = out["rows"][name]["val_mean"]["mean"]
        return -math.inf if value is None else value

    chosen = "vlm_c4l"
    for name in out["rows"]:
        if val_of(name) > val_of(chosen):
            chosen = name
    out["chosen_on_val"] = chosen
    return out


def tercile_table(profile: BenchProfile, rows: Sequence[RowSpec], per_seed: list[dict[str, Any]]) -> dict:
    """Final AP per severity tercile (low / mid / high fog beta or glare lift) of every corner test set."""
    table: dict[str, dict[str, Any]] = {}
    for row in rows:
        cells: dict[str, Any] = {}
        for scenario in profile.rounds:
            for view in VIEWS:
                name = _test_set(scenario, view)
                per = [_final(s["rows"][row.name]).get(name, {}).get("terciles") for s in per_seed]
                if all(per):
                    cells[name] = {t: mean_std([p[t]["ap"] for p in per]) for t in TERCILES}
        table[row.name] = cells
    return table


def _fmt(cell: dict[str, Any], digits: int = 1) -> str:
    if cell["mean"] is None:
        return "–"
    if cell["n"] > 1:
        return f"{cell['mean']:.{digits}f} ± {cell['std']:.{digits}f}"
    return f"{cell['mean']:.{digits}f}"


def markdown_table(profile: BenchProfile, rows: Sequence[RowSpec], table: dict[str, Any]) -> list[str]:
    """One paper-shaped Markdown table."""
    head = ["Row", "Routine AP", "Routine AR100"]
    for s in profile.rounds:
        head += [f"{SCENARIO_TITLES.get(s, s)} {COLUMN_TITLES[c]}" for c in CORNER_COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [row.label] + [_fmt(table[row.name][f"routine/{c}"]) for c in ROUTINE_COLUMNS]
        for s in profile.rounds:
            cells += [_fmt(table[row.name][f"{s}/{c}"]) for c in CORNER_COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def is_variant(name: str) -> bool:
    """A VLM-C4L variant row (τ / core-size ablation or replay-share lever), not a row of the main table."""
    return name.startswith(("vlm_c4l_", "lever_"))


def _val_lines(profile: BenchProfile, rows: Sequence[RowSpec], per_seed: list[dict[str, Any]]) -> list[str]:
    """Per VLM-C4L variant and round: each val set's AP at the kept epoch and their mean, mean ± std over seeds."""
    head = ["Row"]
    for t, s in enumerate(profile.rounds, start=1):
        head += [f"round {t}: routine val", *(f"round {t}: {x} val" for x in profile.rounds[:t]),
                 f"round {t}: mean ({s})"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [row.label]
        for t in range(1, len(profile.rounds) + 1):
            picked = []
            for seed in per_seed:
                train = seed["rows"][row.name]["rounds"][t]["train"]
                history = train.get("val_history") or []
                best = train.get("best_epoch")
                picked.append(history[best - 1] if history and best else {})
            for name in ("routine", *profile.rounds[:t]):
                cells.append(_fmt(mean_std([p.get(name, -1.0) for p in picked])))
            cells.append(_fmt(mean_std([seed["rows"][row.name]["rounds"][t]["train"]["best_val_mean_ap"]
                                        for seed in per_seed])))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _forgetting_lines(name: str, label: str, matrix: dict[str, Any]) -> list[str]:
    lines = [f"**{label}** (`{name}`), AP:", "", "| model | " + " | ".join(matrix["columns"]) + " |",
             "|" + "---|" * (len(matrix["columns"]) + 1)]
    for label_row, cells in zip(matrix["rows"], matrix["ap"], strict=True):
        lines.append(f"| {label_row} | " + " | ".join(_fmt(c) for c in cells) + " |")
    return [*lines, ""]


def _target_lines(t: dict[str, Any]) -> list[str]:
    def mark(ok: bool) -> str:
        return "PASS" if ok else "MISS"

    lines = ["| target | cell | measured | result |", "|---|---|---|---|"]
    for cell, g in t["corner_gain_2x"]["cells"].items():
        lines.append(f"| {t['corner_gain_2x']['target']} | {cell} | {g['vlm_c4l']:.1f} vs {g['no_finetune']:.1f} "
                     f"({g['ratio']:.2f}x) | {mark(g['pass'])} |")
    d = t["routine_drop"]
    lines.append(f"| {d['target']} | routine test | {_fmt(d['drop'])} | {mark(d['pass'])} |")
    for cell, f in t["forgetting"]["cells"].items():
        lines.append(f"| {t['forgetting']['target']} | {cell} | {_fmt(f)} | {mark(f['pass'])} |")
    for cell, b in t["beats_ablations"]["cells"].items():
        lines.append(f"| {t['beats_ablations']['target']} | {cell} | {b['vlm_c4l']:.1f} vs {b['rival']:.1f} "
                     f"({b['margin']:+.1f}) | {mark(b['pass'])} |")
    return lines


def _paired_cell(cell: dict[str, Any]) -> str:
    if cell["mean"] is None:
        return "–"
    if cell["ci95"] is None:
        return f"{cell['mean']:+.1f}"
    low, high = cell["ci95"]
    return f"{cell['mean']:+.1f} [{low:+.1f}, {high:+.1f}]"


def tercile_lines(profile: BenchProfile, rows: Sequence[RowSpec], terciles: dict[str, Any], view: str) -> list[str]:
    """Final AP per severity tercile (low / mid / high) of each corner test set of `view`, per main row."""
    head = ["Row", *(f"{s} {t}" for s in profile.rounds for t in TERCILES)]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = terciles.get(row.name, {})
        values = [_fmt(cells.get(f"{s}/{view}", {}).get(t) or {"mean": None}) for s in profile.rounds for t in TERCILES]
        lines.append(f"| {row.label} | " + " | ".join(values) + " |")
    return lines


def retention_lines(retention: dict[str, Any], rounds: Sequence[str]) -> list[str]:
    """The lever table: losses on test, corner AP kept on external, the val mean it is chosen by, cost."""
    first = rounds[0]
    head = ["row", "routine AP drop (test)", f"{first} AP lost after the last round (external)",
            *(f"{s} AP external (share of VLM-C4L's)" for s in rounds), "final mean val AP (the choice)",
            "training CPU s per seed", "meets the goal"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in retention["rows"].values():
        corner = [f"{_fmt(r['corner_external'][s])} ({r['corner_share_of_vlm_c4l'][s] * 100:.0f}%)" for s in rounds]
        lines.append(f"| {r['label']} | {_fmt(r['routine_drop'])} | {_fmt(r['forgetting'])} | "
                     + " | ".join(corner) + f" | {_fmt(r['val_mean'])} | {_fmt(r['cpu_s'], 0)} | "
                     f"{'yes' if r['meets_goal'] else 'no'} |")
    goal = retention["goal"]
    chosen = retention["rows"][retention["chosen_on_val"]]["label"]
    lines += ["", f"Goal: routine drop <= {goal['routine_drop']:g} and {first} lost <= {goal['forgetting']:g} AP "
              f"while keeping >= {goal['corner_share_of_vlm_c4l'] * 100:.0f}% of VLM-C4L's corner AP on every "
              f"external set. Chosen on val (best final mean val AP): **{chosen}**."]
    return lines


def causes_lines(causes: dict[str, Any]) -> list[str]:
    """The forgetting probes: BatchNorm statistics swapped, replay and core set per round, round 1's schedule."""
    lines = ["| round | test set | θ(1) | fine-tuned | fine-tuned + θ(1)'s BN statistics | "
             "θ(1) + the fine-tuned BN statistics |", "|---|---|---|---|---|---|"]
    for r in causes["rounds"]:
        for name, cells in r["ap"].items():
            lines.append(f"| {r['round']} ({r['scenario']}) | {name} | {_fmt(cells['base'])} | "
                         f"{_fmt(cells['fine_tuned'])} | {_fmt(cells['fine_tuned_with_base_bn'])} | "
                         f"{_fmt(cells['base_with_fine_tuned_bn'])} |")
    lines += ["", "| round | core share of the samples trained on | optimizer steps | σ > τ joined | "
              "core size after | core members from each scenario |", "|---|---|---|---|---|---|"]
    for r in causes["rounds"]:
        parts = ", ".join(f"{s} {_fmt(c)}" for s, c in r["core_from_scenarios"].items()) or "none"
        lines.append(f"| {r['round']} ({r['scenario']}) | {_fmt(r['replay_share'], 2)} | "
                     f"{_fmt(r['optimizer_steps'], 0)} | {_fmt(r['sigma_joined'])} | {_fmt(r['core_size_after'])} | "
                     f"{parts} |")
    first = causes["rounds"][0] if causes["rounds"] else None
    if first and causes["round_1_schedule"]:
        sets = list(first["ap"])
        lines += ["", "| round 1 run | optimizer steps | " + " | ".join(f"{s} AP" for s in sets) + " |",
                  "|" + "---|" * (len(sets) + 2)]
        lines.append(f"| as VLM-C4L | {_fmt(first['optimizer_steps'], 0)} | "
                     + " | ".join(_fmt(first["ap"][s]["fine_tuned"]) for s in sets) + " |")
        for name, run in causes["round_1_schedule"].items():
            lines.append(f"| {name.replace('_', ' ')} | {_fmt(run['optimizer_steps'], 0)} | "
                         + " | ".join(_fmt(run["ap"].get(s) or {"mean": None}) for s in sets) + " |")
    return lines


def _cached_rows(results: dict[str, Any]) -> str:
    """Which (seed, row) results came from the cache rather than from this run."""
    cached = [f"{p['seed']}:{name}" for p in results["per_seed"] for name, r in p["rows"].items() if r.get("cached")]
    return ", ".join(cached) if cached else "none"


def _analysis_lines(profile: BenchProfile, summary: dict[str, Any], n_seeds: int) -> list[str]:
    """The sections beyond the paper's tables: paired rows, the retention levers and the forgetting causes."""
    lines: list[str] = []
    for pair, table in (summary.get("paired") or {}).items():
        a, b = pair.split("-", 1)
        lines += ["", f"## {a} − {b}, paired by seed: mean AP difference and 95% t interval "
                  f"({n_seeds} seeds)", "", "| test set | " + " | ".join(("all", *TERCILES)) + " |",
                  "|---|" + "---|" * (1 + len(TERCILES))]
        for name, cells in table.items():
            lines.append(f"| {name} | " + " | ".join(_paired_cell(cells[k]) for k in ("all", *TERCILES)) + " |")
    if summary.get("retention"):
        lines += ["", "## Retention: what each VLM-C4L variant forgets and keeps (choose on val)", ""]
        lines += retention_lines(summary["retention"], profile.rounds)
        chosen = summary["retention"]["chosen_on_val"]
        if chosen != "vlm_c4l" and chosen in summary["forgetting"]:
            lines += ["", "The forgetting matrix of the variant chosen on val:", ""]
            lines += _forgetting_lines(chosen, summary["retention"]["rows"][chosen]["label"],
                                       summary["forgetting"][chosen])
    if summary.get("forgetting_causes"):
        lines += ["", "## Why VLM-C4L forgets (`--causes`, c4l.paper.causes; AP on test, nothing chosen here)", ""]
        lines += causes_lines(summary["forgetting_causes"])
    return lines


def markdown(results: dict[str, Any]) -> str:
    """results.md: provenance, both main tables, forgetting matrices, ablations, targets, timing."""
    profile = BenchProfile(**{**results["profile"], "size": tuple(results["profile"]["size"])})
    rows = [RowSpec(**r) for r in results["rows"]]
    main = [r for r in rows if not is_variant(r.name)]
    ablation = [r for r in rows if r.name == "vlm_c4l" or r.name.startswith("vlm_c4l_")]
    variants = [r for r in rows if r.name == "vlm_c4l" or is_variant(r.name)]
    summary = results["summary"]
    seeds = ", ".join(str(s) for s in results["seeds"])
    lines = [
        f"# c4l bench paper — profile `{profile.name}`, seeds {seeds}",
        "",
        f"- VLM: `{results['vlm']['vlm_id']}` ({results['vlm']['kind']}); detector: `{results['detector']}` at "
        f"{profile.size[0]}x{profile.size[1]}; torch threads: {results['threads']}",
        f"- wall time: {results['wall_s']:.0f} s (cached stages count as read time); rows read from the cache: "
        f"{_cached_rows(results)}",
        "- AP/AR in percent, COCO bbox (3 classes); cells are mean ± sample std over seeds.",
        "",
        "## Extraction (VLM, built-in prompts and thresholds)",
        "",
        "| scenario | extracted | precision | recall |",
        "|---|---|---|---|",
    ]
    for s, e in summary["extraction"].items():
        lines.append(f"| {s} | {_fmt(e['extracted'], 0)} | {_fmt(e['precision'], 3)} | {_fmt(e['recall'], 3)} |")
    for view in VIEWS:
        lines += ["", f"## Main table — {VIEW_TITLES[view]}", ""]
        lines += markdown_table(profile, main, summary["tables"][view])
    if summary.get("severity_terciles"):
        for view in VIEWS:
            lines += ["", f"## AP per severity tercile (fog β, glare lift; low = mildest) — {VIEW_TITLES[view]}",
                      ""]
            lines += tercile_lines(profile, main, summary["severity_terciles"], view)
    lines += ["", "## Forgetting matrices (AP after each round on every test set)", ""]
    for r in rows:
        if r.name in summary["forgetting"] and (r in main):
            lines += _forgetting_lines(r.name, r.label, summary["forgetting"][r.name])
    if len(ablation) > 1:
        for view in VIEWS:
            lines += ["", f"## Ablations (τ, initial core size) — {VIEW_TITLES[view]}", ""]
            lines += markdown_table(profile, ablation, summary["tables"][view])
    if len(variants) > 1:
        lines += ["", "## Levers on val (the selection metric; choose here, never on the test sets)", ""]
        lines += _val_lines(profile, variants, results["per_seed"])
        levers = [r for r in variants if r.name == "vlm_c4l" or r.name.startswith("lever_")]
        if len(levers) > 1:
            for view in VIEWS:
                lines += ["", f"## Levers (replay share, retention recipes) — {VIEW_TITLES[view]}", ""]
                lines += markdown_table(profile, levers, summary["tables"][view])
    lines += _analysis_lines(profile, summary, len(results["seeds"]))
    lines += ["", "## Targets (issue 7, item 4; means over seeds)", ""]
    lines += _target_lines(summary["targets"])
    lines += ["", "## Timing (seconds, mean over seeds)", "", "| stage | s |", "|---|---|"]
    lines += [f"| {k} | {_fmt(v, 0)} |" for k, v in summary["timing"].items()]
    return "\n".join(lines) + "\n"
