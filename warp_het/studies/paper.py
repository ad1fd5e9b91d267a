"""The paper's experiments (Section V) as studies: cells, reports and the reproduction verdicts.

* `compare_encodings`: het from scratch for types x encodings x seeds (Tables III-V, Fig. 3);
* `curriculum_study`: seq and col fine-tuned from the STE het runs (Table VI, Fig. 4);
* `scratch_vs_curriculum`: col from scratch for het+col's budget vs het then col (Fig. 7).

Cells are built by `studies.cell_settings`, so the same (types, encoding, seed, stages) is the
same pipeline in every study: the curriculum study adopts the encoding study's STE het runs and
the scratch study reuses the curriculum study's col runs. `reproduction_markdown` turns the
studies' report.json files into REPRODUCTION.md.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from warp_het.studies.engine import (Cell, StudyContext, StudyOptions, cell_settings, compare_groups, curve_arrays, fmt, fmt_ci,
                      fmt_p, group_stats, new_figure, paired_test, plot_band, save_figure, scaled, stage_value, _hms)

ENC_NAMES = {"none": "No Type", "ohe": "One Hot", "ste": "Signed Type"}
PRIMARY = "eval:cum_reward"
SECONDARY = "train:cum_reward_per_1000"
ALPHA = 0.05

# ------------------------------------------------------------------------------- paper numbers
# Transcribed from the paper (Section V). Table III/IV: final cumulative reward of training over
# 7 runs; Tables V/VI: the best run's 1000-step evaluation. "–" cells are None.
PAPER_TABLE_III = {  # (types, encoding): (mean, std, ci_low, ci_high)
    (2, "none"): (41.8, 40.3, 4.4, 79.1), (3, "none"): (0.0, 0.0, 0.0, 0.0),
    (2, "ohe"): (77.2, 38.6, 41.5, 112.9), (3, "ohe"): (35.1, 9.5, 26.3, 43.8),
    (2, "ste"): (182.9, 5.8, 177.4, 188.3), (3, "ste"): (92.4, 5.9, 87.0, 97.9),
}
PAPER_RANGES = {  # final cumulative reward range over runs, from the text of Section V.A
    (2, "none"): "3 runs ~0, 4 runs 65.1–75.9", (3, "none"): "most runs ~0",
    (2, "ohe"): "37.2–128.6", (3, "ohe"): "20.2–47.6", (2, "ste"): "175.6–191.3", (3, "ste"): "83.1–99.2",
}
PAPER_TABLE_IV = {  # (types, baseline): (t statistic, p-value as printed)
    (2, "none"): (9.14, "0.0007"), (3, "none"): (41.4, "0"), (2, "ohe"): (7.15, "0.003"), (3, "ohe"): (13.5, "0"),
}
# Rows of Tables V and VI: right A,B,C | wrong A,B,C | delay A,B,C | waiting A,B,C | completion | cum. reward
_ROW_KEYS = ("right A", "right B", "right C", "wrong A", "wrong B", "wrong C", "delay A", "delay B", "delay C",
             "waiting A", "waiting B", "waiting C", "task completion", "cumulative reward")


def _paper_row(right, wrong, delay, waiting, completion, reward) -> dict:
    return dict(zip(_ROW_KEYS, (*right, *wrong, *delay, *waiting, completion, reward)))


_N = (None, None, None)
PAPER_TABLE_V = {
    (2, "none"): _paper_row((14.5, 18.2, None), (17.2, 18.1, None), (6.1, 5.6, None), _N, 32.7, 30.4),
    (2, "ohe"): _paper_row((23.4, 23.3, None), (25.4, 25.9, None), (3.9, 4.0, None), _N, 46.7, 46.1),
    (2, "ste"): _paper_row((38.6, 43.3, None), (2.3, 3.3, None), (4.9, 4.3, None), _N, 81.9, 158.2),
    (3, "none"): _paper_row((0.2, 0.1, 0.0), (0.0, 2.0, 0.0), (10.1, 29.9, 30.0), _N, 0.3, 0.2),
    (3, "ohe"): _paper_row((9.4, 0.4, 1.8), (1.4, 7.0, 10.8), (6.5, 43.5, 50.57), _N, 11.6, 4.0),
    (3, "ste"): _paper_row((11.3, 19.0, 14.1), (1.5, 3.0, 2.1), (10.5, 7.2, 8.9), _N, 44.4, 82.2),
}
PAPER_TABLE_VI = {
    ("het", 2): PAPER_TABLE_V[(2, "ste")], ("het", 3): PAPER_TABLE_V[(3, "ste")],
    ("seq", 2): _paper_row((46.9, 46.0, None), (2.1, 1.2, None), (6.3, 3.6, None), _N, 92.9, 182.5),
    ("seq", 3): _paper_row((18.5, 19.5, 18.0), (1.1, 2.8, 0.9), (6.7, 13.4, 5.7), _N, 56.0, 107.2),
    ("col", 2): _paper_row((21.8, 21.7, None), (5.8, 3.2, None), (2.18, 2.21, None), (1.45, None, None), 43.5, 78.0),
    ("col", 3): _paper_row((6.6, 6.4, 6.2), (0.0, 2.7, 5.3), (6.1, 6.3, 6.4), (3.7, 3.2, None), 19.2, 30.4),
}
PAPER_BEFORE_AFTER = {  # Section V.B-C / Fig. 4d,h: mean (std) cumulative reward of training over 7 runs
    ("het", 2): (182.9, 5.8), ("seq", 2): (206.1, 14.7), ("col", 2): (135.8, 15.1),
    ("het", 3): (92.4, 5.9), ("seq", 3): (78.3, 21.5), ("col", 3): (66.16, 16.8),
}
PAPER_SCRATCH = {3: {"scratch": "≈ 0 throughout 30M steps (Fig. 7)", "curriculum": "92.4 after het (20M), ≈ 66.16 after col (30M)"}}

DEFINITIONS = (
    "**Quantities.** *Ours, primary*: cumulative reward per arena per 1000 steps in a 1000-step evaluation of the "
    "final policy on fresh arenas (`summary.cum_reward`, sampled actions). *Ours, training*: the same rate over the "
    "last 5 training iterations (`final_train`). *Paper*: Tables III/IV and Fig. 4d/h are the final cumulative reward "
    "of ML-Agents training (12 robots, their Unity scene); Tables V/VI are one 1000-step evaluation of the best run. "
    "The worlds differ (ours is a 2-D Warp abstraction, DESIGN.md §2), so absolute values are not expected to match; "
    "the comparisons (which encoding wins, by how much relative to the spread, what fine-tuning does) are what is "
    "reproduced. Interaction delay and waiting: ours in seconds (steps × dt); the paper's Table V/VI delay unit is "
    "not stated (its text says steps; its waiting times are in seconds).")


# ------------------------------------------------------------------------------- cells
def het_cell(opts: StudyOptions, types: int, encoding: str, seed: int) -> Cell:
    return Cell(f"het-{types}type-{encoding}-seed{seed}", cell_settings(opts, types, encoding, seed, ("het",)),
                {"types": types, "encoding": encoding, "seed": seed, "stage": "het"})


def fine_tune_cell(opts: StudyOptions, types: int, stage: str, seed: int) -> Cell:
    """`stage` fine-tuned from the STE het run of the same seed (adopted, not retrained)."""
    return Cell(f"{stage}-{types}type-ste-seed{seed}", cell_settings(opts, types, "ste", seed, ("het", stage)),
                {"types": types, "encoding": "ste", "seed": seed, "stage": stage},
                given=(("het", het_cell(opts, types, "ste", seed).name),))


def scratch_cell(opts: StudyOptions, types: int, seed: int) -> Cell:
    from warp_het.curriculum.stages import paper_steps

    steps = scaled(paper_steps(types, "het"), opts.steps_scale) + scaled(paper_steps(types, "col"), opts.steps_scale)
    return Cell(f"colscratch-{types}type-ste-seed{seed}",
                cell_settings(opts, types, "ste", seed, ("col",), steps={"col": steps}),
                {"types": types, "encoding": "ste", "seed": seed, "stage": "col", "arm": "scratch"})


# Seed-major order: a study stopped half-way has every configuration at the first seeds.
def encoding_cells(opts: StudyOptions, encodings: tuple[str, ...]) -> list[Cell]:
    return [het_cell(opts, t, e, s) for s in opts.seeds for t in opts.types for e in encodings]


def curriculum_cells(opts: StudyOptions, fine_tune: tuple[str, ...] = ("seq", "col")) -> list[Cell]:
    cells = []
    for s in opts.seeds:
        for t in opts.types:
            cells.append(het_cell(opts, t, "ste", s))
            cells += [fine_tune_cell(opts, t, stage, s) for stage in fine_tune]
    return cells


def scratch_cells(opts: StudyOptions) -> list[Cell]:
    cells = []
    for s in opts.seeds:
        for t in opts.types:
            cells += [scratch_cell(opts, t, s), het_cell(opts, t, "ste", s), fine_tune_cell(opts, t, "col", s)]
    return cells


# ------------------------------------------------------------------------------- shared report parts
def _values(ctx: StudyContext, stage: str, metric: str, **labels) -> list[float | None]:
    """Per-seed values (in seed order, None where missing) of the cells matching `labels`."""
    out = []
    for seed in ctx.options.seeds:
        cell = next((c for c in ctx.cells if c.labels.get("seed") == seed and c.labels.get("stage") == stage
                     and all(c.labels.get(k) == v for k, v in labels.items())
                     and ("arm" in labels or "arm" not in c.labels)), None)
        out.append(stage_value(ctx.summaries.get(cell.name), stage, metric) if cell else None)
    return out


def _cells_of(ctx: StudyContext, stage: str, **labels) -> list[Cell]:
    return [c for c in ctx.cells if c.labels.get("stage") == stage and all(c.labels.get(k) == v for k, v in labels.items())
            and ("arm" in labels or "arm" not in c.labels)]


def _best(ctx: StudyContext, cells: list[Cell], stage: str) -> tuple[Cell, dict] | None:
    scored = [(stage_value(ctx.summaries.get(c.name), stage, PRIMARY), c) for c in cells]
    scored = [(v, c) for v, c in scored if v is not None]
    if not scored:
        return None
    _, cell = max(scored, key=lambda vc: vc[0])
    return cell, ctx.summaries[cell.name]


def _het_end(summary: dict) -> float:
    """Agent-steps het actually trained (its last iteration may overshoot the budget): where the
    fine-tuning curves start in the plots."""
    het = summary["stages"]["het"]
    return float(het["curve"][-1]["agent_steps"]) if het.get("curve") else float(het["steps"])


def _our_row(summary: dict, stage: str) -> dict:
    """A best run's evaluation in the paper's row keys (delay and waiting in seconds)."""
    st = summary["stages"][stage]
    rows = {r["metric"]: r["mean"] for r in st["rows"]}
    dt = st.get("dt") or 0.1
    out = {}
    for letter in "ABC":
        out[f"right {letter}"] = rows.get(f"right {letter}")
        out[f"wrong {letter}"] = rows.get(f"wrong {letter}")
        out[f"delay {letter}"] = rows.get(f"interaction delay {letter} (s)")
        w = rows.get(f"waiting {letter}")
        out[f"waiting {letter}"] = w * dt if w is not None else None
    out["task completion"] = rows.get("task completion")
    out["cumulative reward"] = rows.get("cumulative reward")
    return out


def _row_cells(row: dict, keys: tuple[str, ...], paper: bool = False) -> str:
    def one(v):
        if paper and v is not None and abs(v * 10 - round(v * 10)) > 1e-6:
            return fmt(v, ".2f")  # keep the paper's two decimals (e.g. 2.18, 50.57)
        return fmt(v)
    return " | ".join(one(row.get(k)) for k in keys)


def _stats_cell(g: dict, spec: str = ".1f") -> str:
    if not g.get("n"):
        return "–"
    if g["n"] < 2:
        return f"{fmt(g['mean'], spec)} (n=1)"
    return f"{fmt(g['mean'], spec)} ± {fmt(g['std'], spec)}"


def _verdict(test: dict | None, better: bool = True) -> str:
    if test is None:
        return "n/a (needs ≥ 2 seeds each)"
    sig = test["welch_p"] is not None and math.isfinite(test["welch_p"]) and test["welch_p"] < ALPHA
    direction = test["mean_diff"] > 0 if better else test["mean_diff"] < 0
    return "yes" if sig and direction else "no"


def _header(ctx: StudyContext, title: str, what: str) -> list[str]:
    o = ctx.options
    done = sum(1 for c in ctx.cells if ctx.summaries.get(c.name) is not None)
    return [f"# {title}", "", what, "",
            f"Seeds {', '.join(map(str, o.seeds))}; type setups {', '.join(map(str, o.types))}; budgets = the paper's × "
            f"{o.steps_scale:g}; preset `{o.preset}`; {done}/{len(ctx.cells)} runs available. Regenerate with "
            f"`--report-only` (from `runs/*.json` alone).", "", DEFINITIONS, ""]


def _img(name: str, alt: str) -> str:
    return f"![{alt}]({name})"


# ------------------------------------------------------------------------------- encoding study
def encoding_report(encodings: tuple[str, ...]):
    def build(ctx: StudyContext) -> tuple[str, dict]:
        types = ctx.options.types
        lines = _header(ctx, "Encoding study: no type vs one-hot vs signed type encoding (Tables III–V, Fig. 3)",
                        "het trained from scratch for every type setup × encoding × seed "
                        "(`python -m pipelines.compare_encodings`).")
        groups, train_groups, tests, train_tests, best = {}, {}, {}, {}, {}
        for t in types:
            for e in encodings:
                groups[f"{t}/{e}"] = group_stats(_values(ctx, "het", PRIMARY, types=t, encoding=e))
                train_groups[f"{t}/{e}"] = group_stats(_values(ctx, "het", SECONDARY, types=t, encoding=e))
            if "ste" in encodings:
                for e in encodings:
                    if e != "ste":
                        tests[f"{t}/{e}"] = compare_groups(groups[f"{t}/ste"]["values"], groups[f"{t}/{e}"]["values"])
                        train_tests[f"{t}/{e}"] = compare_groups(train_groups[f"{t}/ste"]["values"],
                                                                 train_groups[f"{t}/{e}"]["values"])
        cols = [(t, e) for e in encodings for t in types]
        head = " | ".join(f"{ENC_NAMES[e]} {t}-Type" for t, e in cols)
        sep = " | ".join("---:" for _ in cols)
        lines += ["## Table III: cumulative reward across encodings", "",
                  "Per configuration over seeds: mean, sample std, t-based 95% CI of the mean; ours (primary: "
                  "evaluation) beside the paper's (training).", "", f"| metric | {head} |", f"| --- | {sep} |"]

        def row(label, fn):
            lines.append(f"| {label} | " + " | ".join(fn(t, e) for t, e in cols) + " |")

        row("Cum. Reward — ours", lambda t, e: fmt(groups[f"{t}/{e}"].get("mean")))
        row("Cum. Reward — paper", lambda t, e: fmt(PAPER_TABLE_III.get((t, e), (None,))[0]))
        row("Std. Dev. — ours", lambda t, e: fmt(groups[f"{t}/{e}"].get("std")))
        row("Std. Dev. — paper", lambda t, e: fmt(PAPER_TABLE_III.get((t, e), (None, None))[1]))
        row("95% CI — ours", lambda t, e: fmt_ci(groups[f"{t}/{e}"].get("ci_low"), groups[f"{t}/{e}"].get("ci_high")))
        row("95% CI — paper", lambda t, e: fmt_ci(*PAPER_TABLE_III[(t, e)][2:]) if (t, e) in PAPER_TABLE_III else "–")
        row("seeds (n) — ours", lambda t, e: str(groups[f"{t}/{e}"]["n"]))
        lines += ["", "Beyond the paper (Agarwal et al., NeurIPS 2021): interquartile mean with a stratified-bootstrap "
                  "95% CI; the spread of the final values; the training-curve end.", "",
                  f"| metric | {head} |", f"| --- | {sep} |"]
        row("IQM [95% bootstrap CI]", lambda t, e: (f"{fmt(groups[f'{t}/{e}'].get('iqm'))} "
                                                   f"{fmt_ci(groups[f'{t}/{e}'].get('iqm_low'), groups[f'{t}/{e}'].get('iqm_high'))}")
            if groups[f"{t}/{e}"].get("iqm") is not None else "–")
        row("range (min–max) — ours", lambda t, e: f"{fmt(groups[f'{t}/{e}'].get('min'))}–{fmt(groups[f'{t}/{e}'].get('max'))}"
            if groups[f"{t}/{e}"].get("n") else "–")
        row("range — paper (text)", lambda t, e: PAPER_RANGES.get((t, e), "–"))
        row("training end: mean ± std — ours", lambda t, e: _stats_cell(train_groups[f"{t}/{e}"]))
        lines.append("")

        baselines = [e for e in encodings if e != "ste"]
        if "ste" in encodings and baselines:
            tcols = [(t, e) for e in baselines for t in types]
            lines += ["## Table IV: signed type encoding vs each baseline", "",
                      "Independent two-sided t-tests of STE vs the baseline on the per-seed primary values (t > 0: "
                      "STE higher); Cohen's d and Hedges' g on the pooled SD; P(STE > baseline) with a "
                      "stratified-bootstrap 95% CI. Significant: Welch p < 0.05 and STE higher.", "",
                      "| metric | " + " | ".join(f"{ENC_NAMES[e]} vs Signed Type {t}-Type" for t, e in tcols) + " |",
                      "| --- | " + " | ".join("---:" for _ in tcols) + " |"]

            def trow(label, fn):
                lines.append(f"| {label} | " + " | ".join(fn(tests.get(f"{t}/{e}"), t, e) for t, e in tcols) + " |")

            trow("T-Statistic (Student) — ours", lambda r, t, e: fmt(r and r["student_t"], ".2f"))
            trow("T-Statistic — paper", lambda r, t, e: fmt(PAPER_TABLE_IV.get((t, e), (None,))[0], ".2f"))
            trow("p-value (Student) — ours", lambda r, t, e: fmt_p(r and r["student_p"]))
            trow("p-value — paper", lambda r, t, e: PAPER_TABLE_IV.get((t, e), (None, "–"))[1])
            trow("Welch t (df)", lambda r, t, e: f"{fmt(r['welch_t'], '.2f')} ({fmt(r['df_welch'], '.1f')})" if r else "–")
            trow("Welch p", lambda r, t, e: fmt_p(r and r["welch_p"]))
            trow("Cohen's d / Hedges' g", lambda r, t, e: f"{fmt(r['cohens_d'], '.2f')} / {fmt(r['hedges_g'], '.2f')}" if r else "–")
            trow("P(STE > baseline) [95% CI]", lambda r, t, e: f"{fmt(r['poi'], '.2f')} {fmt_ci(r['poi_low'], r['poi_high'], '.2f')}" if r else "–")
            trow("Stat. significance — ours", lambda r, t, e: _verdict(r))
            trow("Stat. significance — paper", lambda r, t, e: "Yes" if (t, e) in PAPER_TABLE_IV else "–")
            lines += ["", "The same tests on the training-curve end (secondary):", "",
                      "| metric | " + " | ".join(f"{ENC_NAMES[e]} vs Signed Type {t}-Type" for t, e in tcols) + " |",
                      "| --- | " + " | ".join("---:" for _ in tcols) + " |",
                      "| Δ mean (STE − baseline) | " + " | ".join(fmt((train_tests.get(f'{t}/{e}') or {}).get('mean_diff')) for t, e in tcols) + " |",
                      "| Welch t / p | " + " | ".join(f"{fmt(r['welch_t'], '.2f')} / {fmt_p(r['welch_p'])}" if (r := train_tests.get(f'{t}/{e}')) else "–" for t, e in tcols) + " |",
                      ""]

        keys = ("right A", "right B", "right C", "wrong A", "wrong B", "wrong C", "delay A", "delay B", "delay C",
                "task completion", "cumulative reward")
        lines += ["## Table V: best run of each configuration, per 1000 evaluation steps", "",
                  "Best run = highest primary value among the seeds; its 1000-step evaluation (mean over the "
                  "evaluation arenas). Delay in seconds.", "",
                  "| setup | encoding | source | " + " | ".join(keys) + " |",
                  "|" + " --- |" * 3 + " ---: |" * len(keys)]
        for t in types:
            for e in encodings:
                found = _best(ctx, _cells_of(ctx, "het", types=t, encoding=e), "het")
                if found:
                    cell, summary = found
                    ours = _our_row(summary, "het")
                    best[f"{t}/{e}"] = {"cell": cell.name, "row": ours}
                    lines.append(f"| {t}-Type | {ENC_NAMES[e]} | ours (seed {cell.labels['seed']}) | {_row_cells(ours, keys)} |")
                if (t, e) in PAPER_TABLE_V:
                    lines.append(f"| {t}-Type | {ENC_NAMES[e]} | paper | {_row_cells(PAPER_TABLE_V[(t, e)], keys, paper=True)} |")
        lines.append("")

        lines += ["## Fig. 3: training curves", "",
                  "Per encoding: every seed's training curve (cumulative reward per arena per 1000 steps); last "
                  "panel: mean over seeds with a t-based 95% CI band (curves interpolated onto the steps all runs "
                  "cover).", ""]
        for t in types:
            fig, axes = new_figure(len(encodings) + 1)
            for ax, e in zip(axes, encodings):
                curves = [curve_arrays(ctx.summaries.get(c.name), "het") for c in _cells_of(ctx, "het", types=t, encoding=e)]
                for c in curves:
                    if c is not None:
                        ax.plot(c[0] / 1e6, c[1], lw=1, alpha=0.8)
                plot_band(axes[-1], curves, ENC_NAMES[e])
                ax.set_title(f"{ENC_NAMES[e]} ({t}-Type)")
            axes[-1].set_title(f"Comparison of the mean ({t}-Type)")
            axes[-1].legend(fontsize=8)
            for ax in axes:
                ax.set_xlabel("agent-steps [M]")
                ax.set_ylabel("cum. reward / 1000 steps")
                ax.grid(alpha=0.3)
            name = save_figure(fig, ctx.study_dir / f"fig3_{t}type.png")
            lines += [_img(name, f"Fig. 3, {t}-type"), ""]
        data = {"primary": PRIMARY, "secondary": SECONDARY, "encodings": list(encodings), "groups": groups,
                "train_groups": train_groups, "tests": tests, "train_tests": train_tests, "best": best}
        return "\n".join(lines), data
    return build


# ------------------------------------------------------------------------------- curriculum study
def curriculum_report(fine_tune: tuple[str, ...]):
    stages = ("het",) + fine_tune

    def build(ctx: StudyContext) -> tuple[str, dict]:
        types = ctx.options.types
        lines = _header(ctx, "Curriculum study: seq and col fine-tuned from het (Table VI, Fig. 4)",
                        "Every STE het run (shared with the encoding study) is fine-tuned on seq and on col for the "
                        "paper's 10M agent-steps (× scale) each (`python -m pipelines.curriculum_study`).")
        groups, train_groups, tests, completion, waiting, full = {}, {}, {}, {}, {}, {}
        for t in types:
            values = {st: _values(ctx, st, PRIMARY, types=t) for st in stages}
            for st in stages:
                groups[f"{t}/{st}"] = group_stats(values[st])
                train_groups[f"{t}/{st}"] = group_stats(_values(ctx, st, SECONDARY, types=t))
            comp = {st: _values(ctx, st, "eval:task_completion", types=t) for st in stages}
            for st in fine_tune:
                tests[f"{t}/{st}"] = {"independent": compare_groups(values[st], values["het"]),
                                      "paired": paired_test(values[st], values["het"])}
                completion[f"{t}/{st}"] = {"het": group_stats(comp["het"]), st: group_stats(comp[st]),
                                           "independent": compare_groups(comp[st], comp["het"]),
                                           "paired": paired_test(comp[st], comp["het"])}
            if "col" in fine_tune:
                full[str(t)] = group_stats(_values(ctx, "col", "eval:full_completions", types=t))
                for letter in "ABC"[:t]:
                    secs = []
                    for c in _cells_of(ctx, "col", types=t):
                        s = ctx.summaries.get(c.name)
                        v = stage_value(s, "col", f"waiting {letter}")
                        secs.append(v * (s["stages"]["col"].get("dt") or 0.1) if v is not None else None)
                    waiting[f"{t}/{letter}"] = group_stats(secs)

        lines += ["## Before and after fine-tuning (Fig. 4d, 4h)", "",
                  "Cumulative reward per 1000 steps over seeds (the paper's 182.9 → 206.1 and → 135.8 for 2-type). "
                  "Rewards of different task modes differ in scale (col pays +2/+4/+6 per completed task), as in "
                  "the paper.", "",
                  "| setup | stage | n | ours: mean ± std | 95% CI | IQM [95% CI] | training end: mean ± std | paper: mean (std) |",
                  "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for t in types:
            for st in stages:
                g = groups[f"{t}/{st}"]
                paper = PAPER_BEFORE_AFTER.get((st, t))
                lines.append(f"| {t}-Type | {st}{' (before)' if st == 'het' else ' (after)'} | {g['n']} | {_stats_cell(g)} | "
                             f"{fmt_ci(g.get('ci_low'), g.get('ci_high'))} | "
                             f"{fmt(g.get('iqm'))} {fmt_ci(g.get('iqm_low'), g.get('iqm_high')) if g.get('iqm') is not None else ''} | "
                             f"{_stats_cell(train_groups[f'{t}/{st}'])} | "
                             f"{f'{paper[0]} ({paper[1]})' if paper else '–'} |")
        lines += ["", "Tests of after vs before (t > 0: higher after fine-tuning). Independent: Student and Welch "
                  "(as the paper's Table IV); paired: scipy `ttest_rel` over seeds (each fine-tuned run starts from "
                  "the het run of its seed).", "",
                  "| setup | comparison | Δ mean | Student t / p | Welch t / p | paired t / p | Cohen's d | P(after > before) [95% CI] |",
                  "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for t in types:
            for st in fine_tune:
                r, pr = tests[f"{t}/{st}"]["independent"], tests[f"{t}/{st}"]["paired"]
                lines.append(f"| {t}-Type | {st} vs het | {fmt(r and r['mean_diff'])} | "
                             f"{_tp(r, 'student')} | {_tp(r, 'welch')} | "
                             f"{(fmt(pr['t'], '.2f') + ' / ' + fmt_p(pr['p'])) if pr else '–'} | "
                             f"{fmt(r and r['cohens_d'], '.2f')} | "
                             f"{(fmt(r['poi'], '.2f') + ' ' + fmt_ci(r['poi_low'], r['poi_high'], '.2f')) if r else '–'} |")
        if "seq" in fine_tune:
            lines += ["", "### Task completion before and after seq fine-tuning", "",
                      "Evaluation task completion per 1000 steps (= Σ right interactions; for seq one per chain stage). "
                      "The paper's best runs: 2-type 81.9 → 92.9, 3-type 44.4 → 56.0 (Table VI).", "",
                      "| setup | het: mean ± std | seq: mean ± std | Δ mean | Welch p | paired p |",
                      "| --- | ---: | ---: | ---: | ---: | ---: |"]
            for t in types:
                c = completion[f"{t}/seq"]
                lines.append(f"| {t}-Type | {_stats_cell(c['het'])} | {_stats_cell(c['seq'])} | "
                             f"{fmt(c['independent'] and c['independent']['mean_diff'])} | "
                             f"{fmt_p(c['independent'] and c['independent']['welch_p'])} | "
                             f"{fmt_p(c['paired'] and c['paired']['p'])} |")
        if "col" in fine_tune:
            lines += ["", "### Collaboration: waiting of the earlier robots", "",
                      "Mean waiting per engagement [s] of each robot type in col, over seeds; the last type completes "
                      "the task on arrival and never waits (the paper: 2-type A 1.45 s; 3-type A 3.7 s, B 3.2 s, best "
                      "run).", "",
                      "| setup | full completions / 1000 steps | " + " | ".join(f"waiting {l} [s]" for l in "ABC") + " |",
                      "| --- | ---: | ---: | ---: | ---: |"]
            for t in types:
                lines.append(f"| {t}-Type | {_stats_cell(full[str(t)])} | " + " | ".join(
                    _stats_cell(waiting[f"{t}/{l}"], ".2f") if f"{t}/{l}" in waiting else "–" for l in "ABC") + " |")

        keys = _ROW_KEYS
        lines += ["", "## Table VI: best run per task setting, per 1000 evaluation steps", "",
                  "Best run = highest primary value among the seeds. Delay and waiting in seconds.", "",
                  "| task setting | setup | source | " + " | ".join(keys) + " |", "|" + " --- |" * 3 + " ---: |" * len(keys)]
        best = {}
        for st in stages:
            for t in types:
                found = _best(ctx, _cells_of(ctx, st, types=t), st)
                if found:
                    cell, summary = found
                    ours = _our_row(summary, st)
                    best[f"{t}/{st}"] = {"cell": cell.name, "row": ours}
                    lines.append(f"| {_SETTING[st]} | {t}-Type | ours (seed {cell.labels['seed']}) | {_row_cells(ours, keys)} |")
                if (st, t) in PAPER_TABLE_VI:
                    lines.append(f"| {_SETTING[st]} | {t}-Type | paper | {_row_cells(PAPER_TABLE_VI[(st, t)], keys, paper=True)} |")
        lines += ["", "## Fig. 4: training curves", "",
                  "het from scratch, then each fine-tuning stage continuing from het's last step (every seed); last "
                  "panel: evaluation cumulative reward per stage, mean with 95% CI, and the paper's means.", ""]
        for t in types:
            fig, axes = new_figure(len(stages) + 1)
            for ax, st in zip(axes, stages):
                for c in _cells_of(ctx, st, types=t):
                    s = ctx.summaries.get(c.name)
                    offset = _het_end(s) if s and st != "het" else 0
                    arr = curve_arrays(s, st, offset=offset)
                    if arr is not None:
                        ax.plot(arr[0] / 1e6, arr[1], lw=1, alpha=0.8)
                ax.set_title(f"{_SETTING[st]} ({t}-Type)")
                ax.set_xlabel("agent-steps [M]")
                ax.set_ylabel("cum. reward / 1000 steps")
                ax.grid(alpha=0.3)
            ax = axes[-1]
            xs = np.arange(len(stages))
            means = [groups[f"{t}/{st}"].get("mean", np.nan) for st in stages]
            err = [[m - groups[f"{t}/{st}"].get("ci_low", m) for m, st in zip(means, stages)],
                   [groups[f"{t}/{st}"].get("ci_high", m) - m for m, st in zip(means, stages)]]
            ax.bar(xs, means, yerr=err, capsize=4, color="#6a9fd4", label="ours (evaluation)")
            paper = [PAPER_BEFORE_AFTER.get((st, t), (np.nan,))[0] for st in stages]
            ax.plot(xs, paper, "k^", label="paper (training)")
            ax.set_xticks(xs, stages)
            ax.set_title(f"Mean cum. reward ({t}-Type)")
            ax.legend(fontsize=8)
            ax.grid(alpha=0.3, axis="y")
            name = save_figure(fig, ctx.study_dir / f"fig4_{t}type.png")
            lines += [_img(name, f"Fig. 4, {t}-type"), ""]
        data = {"primary": PRIMARY, "stages": list(stages), "groups": groups, "train_groups": train_groups,
                "tests": tests, "completion": completion, "waiting": waiting, "full_completions": full, "best": best}
        return "\n".join(lines), data
    return build


_SETTING = {"het": "Heterogeneous", "seq": "Sequential", "col": "Collaborative"}


def _tp(r: dict | None, kind: str) -> str:
    return f"{fmt(r[kind + '_t'], '.2f')} / {fmt_p(r[kind + '_p'])}" if r else "–"


# ------------------------------------------------------------------------------- scratch vs curriculum
def scratch_report(ctx: StudyContext) -> tuple[str, dict]:
    types = ctx.options.types
    lines = _header(ctx, "Scratch vs curriculum on collaborative tasks (Section V.D, Fig. 7)",
                    "col trained from scratch for het's + col's budget (3-type: 30M) against het (20M) then col "
                    "(10M) fine-tuned from it (`python -m pipelines.scratch_vs_curriculum`); STE throughout.")
    arms, train_arms, tests, full = {}, {}, {}, {}
    lines += ["| setup | arm | n | final cum. reward: mean ± std | 95% CI | IQM [95% CI] | full completions / 1000 | "
              "training end | paper |", "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for t in types:
        scratch = _values(ctx, "col", PRIMARY, types=t, arm="scratch")
        curriculum = _values(ctx, "col", PRIMARY, types=t)
        arms[f"{t}/scratch"], arms[f"{t}/curriculum"] = group_stats(scratch), group_stats(curriculum)
        train_arms[f"{t}/scratch"] = group_stats(_values(ctx, "col", SECONDARY, types=t, arm="scratch"))
        train_arms[f"{t}/curriculum"] = group_stats(_values(ctx, "col", SECONDARY, types=t))
        full[f"{t}/scratch"] = group_stats(_values(ctx, "col", "eval:full_completions", types=t, arm="scratch"))
        full[f"{t}/curriculum"] = group_stats(_values(ctx, "col", "eval:full_completions", types=t))
        tests[str(t)] = compare_groups(curriculum, scratch)
        for arm in ("scratch", "curriculum"):
            g = arms[f"{t}/{arm}"]
            lines.append(f"| {t}-Type | {arm} | {g['n']} | {_stats_cell(g)} | {fmt_ci(g.get('ci_low'), g.get('ci_high'))} | "
                         f"{fmt(g.get('iqm'))} {fmt_ci(g.get('iqm_low'), g.get('iqm_high')) if g.get('iqm') is not None else ''} | "
                         f"{_stats_cell(full[f'{t}/{arm}'])} | {_stats_cell(train_arms[f'{t}/{arm}'])} | "
                         f"{PAPER_SCRATCH.get(t, {}).get(arm, '–')} |")
    lines += ["", "Test of curriculum vs scratch (t > 0: curriculum higher):", "",
              "| setup | Δ mean | Student t / p | Welch t / p | Cohen's d | P(curriculum > scratch) [95% CI] |",
              "| --- | ---: | ---: | ---: | ---: | ---: |"]
    for t in types:
        r = tests[str(t)]
        lines.append(f"| {t}-Type | {fmt(r and r['mean_diff'])} | {_tp(r, 'student')} | {_tp(r, 'welch')} | "
                     f"{fmt(r and r['cohens_d'], '.2f')} | "
                     f"{(fmt(r['poi'], '.2f') + ' ' + fmt_ci(r['poi_low'], r['poi_high'], '.2f')) if r else '–'} |")
    lines += ["", "## Fig. 7: training with and without curriculum", "",
              "Mean training curve over seeds with a t-based 95% CI band: col from scratch vs het then col "
              "(col drawn from het's last step on).", ""]
    for t in types:
        fig, axes = new_figure(1, width=6.5, height=3.8)
        ax = axes[0]
        scratch = [curve_arrays(ctx.summaries.get(c.name), "col") for c in _cells_of(ctx, "col", types=t, arm="scratch")]
        het = [curve_arrays(ctx.summaries.get(c.name), "het") for c in _cells_of(ctx, "het", types=t)]
        col = []
        for c in _cells_of(ctx, "col", types=t):
            s = ctx.summaries.get(c.name)
            col.append(curve_arrays(s, "col", offset=_het_end(s)) if s else None)
        plot_band(ax, scratch, "col from scratch", color="tab:red")
        plot_band(ax, het, "curriculum: het", color="tab:blue")
        plot_band(ax, col, "curriculum: col (from het)", color="tab:green")
        ax.set_title(f"{t}-Type collaborative: scratch vs curriculum")
        ax.set_xlabel("agent-steps [M]")
        ax.set_ylabel("cum. reward / 1000 steps")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        name = save_figure(fig, ctx.study_dir / f"fig7_{t}type.png")
        lines += [_img(name, f"Fig. 7, {t}-type"), ""]
    return "\n".join(lines), {"primary": PRIMARY, "arms": arms, "train_arms": train_arms, "full_completions": full,
                              "tests": tests}


# ------------------------------------------------------------------------------- REPRODUCTION.md
STUDIES = ("compare_encodings", "curriculum_study", "scratch_vs_curriculum")
REPRODUCED, PARTLY, NOT, NOT_RUN = "reproduced", "partly reproduced", "not reproduced", "not yet run"


def _load_report(results_dir: Path, study: str) -> dict | None:
    path = Path(results_dir) / study / "report.json"
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def _combine(verdicts: list[bool | None]) -> str:
    """One verdict per type setup (None: not enough runs yet) -> the claim's verdict."""
    known = [v for v in verdicts if v is not None]
    if not known:
        return NOT_RUN
    if len(known) == len(verdicts) and all(known):
        return REPRODUCED
    if len(known) == len(verdicts) and not any(known):
        return NOT
    return PARTLY


def _sig_better(test: dict | None) -> bool | None:
    if not test:
        return None
    p = test.get("welch_p")
    return bool(p is not None and p < ALPHA and test["mean_diff"] > 0)


def _claim_encoding(report: dict | None, baseline: str) -> tuple[str, list[str]]:
    if report is None or baseline not in report.get("encodings", []) or "ste" not in report.get("encodings", []):
        return NOT_RUN, ["the encoding study has not been run with STE and this baseline"]
    verdicts, lines = [], []
    for t in report["options"]["types"]:
        test = report["tests"].get(f"{t}/{baseline}")
        g_ste, g_b = report["groups"][f"{t}/ste"], report["groups"][f"{t}/{baseline}"]
        verdicts.append(_sig_better(test))
        paper = PAPER_TABLE_III.get((t, "ste")), PAPER_TABLE_III.get((t, baseline)), PAPER_TABLE_IV.get((t, baseline))
        if test is None:
            lines.append(f"{t}-type: too few seeds (STE n={g_ste['n']}, {baseline} n={g_b['n']})")
            continue
        ours = (f"{t}-type: STE {fmt(g_ste.get('mean'))} ± {fmt(g_ste.get('std'))} vs {ENC_NAMES[baseline]} "
                f"{fmt(g_b.get('mean'))} ± {fmt(g_b.get('std'))} (n = {g_ste['n']}, {g_b['n']}); Δ = "
                f"{fmt(test['mean_diff'])}, Student t = {fmt(test['student_t'], '.2f')}, p = {fmt_p(test['student_p'])}; "
                f"Welch p = {fmt_p(test['welch_p'])}; d = {fmt(test['cohens_d'], '.2f')}; P(STE > {baseline}) = "
                f"{fmt(test['poi'], '.2f')}.")
        if all(paper):
            ours += (f" Paper: {paper[0][0]} ± {paper[0][1]} vs {paper[1][0]} ± {paper[1][1]}, t = {paper[2][0]}, "
                     f"p = {paper[2][1]}.")
        lines.append(ours)
    return _combine(verdicts), lines


def _claim_seq(report: dict | None) -> tuple[str, list[str]]:
    if report is None or "seq" not in report.get("stages", []):
        return NOT_RUN, ["the curriculum study has not been run with seq"]
    verdicts, lines = [], []
    for t in report["options"]["types"]:
        c = report["completion"].get(f"{t}/seq")
        paired = c and c["paired"]
        if not c or c["independent"] is None:
            verdicts.append(None)
            lines.append(f"{t}-type: too few seeds")
            continue
        p = paired["p"] if paired and paired["p"] is not None else c["independent"]["welch_p"]
        ok = c["seq"]["mean"] > c["het"]["mean"] and p is not None and p < ALPHA
        verdicts.append(bool(ok))
        r = report["groups"][f"{t}/seq"], report["groups"][f"{t}/het"]
        paper = PAPER_TABLE_VI[("het", t)]["task completion"], PAPER_TABLE_VI[("seq", t)]["task completion"]
        pb = PAPER_BEFORE_AFTER[("het", t)][0], PAPER_BEFORE_AFTER[("seq", t)][0]
        lines.append(f"{t}-type: task completion het {fmt(c['het']['mean'])} → seq {fmt(c['seq']['mean'])} per 1000 "
                     f"steps (n = {c['seq']['n']}; paired p = {fmt_p(paired and paired['p'])}, Welch p = "
                     f"{fmt_p(c['independent']['welch_p'])}); cumulative reward {fmt(r[1].get('mean'))} → "
                     f"{fmt(r[0].get('mean'))}. Paper (best run): completion {paper[0]} → {paper[1]}; training reward "
                     f"{pb[0]} → {pb[1]}.")
    return _combine(verdicts), lines


def _claim_col(report: dict | None) -> tuple[str, list[str]]:
    if report is None or "col" not in report.get("stages", []):
        return NOT_RUN, ["the curriculum study has not been run with col"]
    verdicts, lines = [], []
    for t in report["options"]["types"]:
        full, g = report["full_completions"].get(str(t), {}), report["groups"].get(f"{t}/col", {})
        waits = [report["waiting"].get(f"{t}/{l}", {}) for l in "ABC"[:t]]
        if full.get("n", 0) < 2:
            verdicts.append(None)
            lines.append(f"{t}-type: too few seeds")
            continue
        learned = full["ci_low"] > 0 and g.get("ci_low", -1) > 0
        earlier = [w for w in waits[:-1]]
        wait_ok = all(w.get("n", 0) >= 1 and w.get("mean", 0) > 0 for w in earlier) and not waits[-1].get("mean")
        verdicts.append(bool(learned and wait_ok))
        paper_wait = {2: "A 1.45 s", 3: "A 3.7 s, B 3.2 s"}.get(t, "")
        lines.append(f"{t}-type: col cumulative reward {fmt(g.get('mean'))} (95% CI {fmt_ci(g.get('ci_low'), g.get('ci_high'))}), "
                     f"full completions {fmt(full.get('mean'))} per 1000 steps (95% CI {fmt_ci(full.get('ci_low'), full.get('ci_high'))}); "
                     "waiting " + ", ".join(f"{l} {fmt(w.get('mean'), '.2f')} s" for l, w in zip("ABC", waits))
                     + f". Paper: {PAPER_BEFORE_AFTER[('col', t)][0]} ({PAPER_BEFORE_AFTER[('col', t)][1]}); waiting {paper_wait}, last type none.")
    return _combine(verdicts), lines


def _claim_scratch(report: dict | None) -> tuple[str, list[str]]:
    if report is None:
        return NOT_RUN, ["the scratch-vs-curriculum study has not been run"]
    verdicts, lines = [], []
    for t in report["options"]["types"]:
        test, s, c = report["tests"].get(str(t)), report["arms"][f"{t}/scratch"], report["arms"][f"{t}/curriculum"]
        if test is None:
            verdicts.append(None)
            lines.append(f"{t}-type: too few seeds (scratch n={s['n']}, curriculum n={c['n']})")
            continue
        fails = _sig_better(test) and s["mean"] < 0.25 * c["mean"]
        verdicts.append(bool(fails))
        lines.append(f"{t}-type: col from scratch {fmt(s['mean'])} ± {fmt(s['std'])} vs curriculum {fmt(c['mean'])} ± "
                     f"{fmt(c['std'])} (n = {s['n']}, {c['n']}); Δ = {fmt(test['mean_diff'])}, Welch t = "
                     f"{fmt(test['welch_t'], '.2f')}, p = {fmt_p(test['welch_p'])}; Student p = {fmt_p(test['student_p'])}; "
                     f"P(curriculum > scratch) = {fmt(test['poi'], '.2f')}. Paper (3-type): scratch ≈ 0, curriculum ≈ 66.16.")
    return _combine(verdicts), lines


CLAIMS = (
    ("STE beats no type encoding (Tables III–IV)", "compare_encodings",
     "for every type setup: mean final cumulative reward of STE above no encoding, Welch p < 0.05",
     lambda reps: _claim_encoding(reps["compare_encodings"], "none")),
    ("STE beats one-hot encoding (Tables III–IV)", "compare_encodings",
     "for every type setup: mean final cumulative reward of STE above one-hot, Welch p < 0.05",
     lambda reps: _claim_encoding(reps["compare_encodings"], "ohe")),
    ("seq fine-tuning raises task completion (Section V.B, Table VI)", "curriculum_study",
     "for every type setup: mean evaluation task completion after seq above het's, paired t-test over seeds "
     "p < 0.05 (Welch's if the paired test is undefined)",
     lambda reps: _claim_seq(reps["curriculum_study"])),
    ("col is learned with the curriculum and earlier robots wait (Section V.C, Table VI)", "curriculum_study",
     "for every type setup: 95% CI of col's full completions and of its cumulative reward above 0; every type but "
     "the last waits (mean > 0), the last never does", lambda reps: _claim_col(reps["curriculum_study"])),
    ("col from scratch fails (Section V.D, Fig. 7)", "scratch_vs_curriculum",
     "for every type setup: curriculum col above col from scratch with Welch p < 0.05 and scratch's mean below a "
     "quarter of the curriculum's", lambda reps: _claim_scratch(reps["scratch_vs_curriculum"])),
)


DISCUSSION_FILE = "discussion.md"


def reproduction_markdown(results_dir: str | Path = "results") -> tuple[str, dict]:
    """REPRODUCTION.md from results/<study>/report.json: every claim with its verdict and evidence,
    then results/discussion.md (hand-written reasons, if present) and the wall times."""
    results_dir = Path(results_dir)
    reports = {s: _load_report(results_dir, s) for s in STUDIES}
    lines = ["# Reproduction of the paper's claims", "",
             "Generated by `python -m pipelines.reproduction` from `results/<study>/report.json` (each study's "
             "`report.md` has the full tables and plots). A claim is *reproduced* when its test below holds in every "
             "type setup studied, *partly* when in some, *not reproduced* when in none, *not yet run* when its study "
             "has no results. Numbers: final cumulative reward per arena per 1000 steps in a 1000-step evaluation "
             "of each seed's final policy (mean ± sample std over seeds); p-values two-sided. Our world is a 2-D "
             "Warp abstraction of the paper's Unity scene (DESIGN.md §2), so absolute numbers are not expected to "
             "match the paper's; the claims are comparisons, and those are what is tested.", ""]
    verdicts = {}
    lines += ["| claim | verdict | study | budget |", "| --- | --- | --- | --- |"]
    details = []
    for title, study, rule, fn in CLAIMS:
        verdict, evidence = fn(reports)
        verdicts[title] = verdict
        rep = reports[study]
        budget = "–" if rep is None else (f"paper × {rep['options']['steps_scale']:g}, seeds "
                                          f"{','.join(map(str, rep['options']['seeds']))}")
        reduced = rep is not None and rep["options"]["steps_scale"] != 1 and verdict != NOT_RUN
        shown = f"**{verdict}**" + (" (reduced budget)" if reduced else "")
        lines.append(f"| {title} | {shown} | [{study}](results/{study}/report.md) | {budget} |")
        details += [f"### {title}: {verdict}", "", f"Test: {rule}.", ""] + [f"- {e}" for e in evidence if e] + [""]
        if rep is not None and rep["options"]["steps_scale"] != 1:
            details += [f"*Reduced budget (× {rep['options']['steps_scale']:g} of the paper's): not the paper's "
                        "experiment yet.*", ""]
    lines += ["", "## Evidence", ""] + details
    discussion = results_dir / DISCUSSION_FILE
    if discussion.is_file():  # hand-written: why a claim does or does not hold here
        lines += ["## Discussion", "", discussion.read_text().strip(), ""]
    lines += ["## Wall time on this machine", "",
              "| study | runs available | compute wall time of the runs it trained | invocations | their wall time | failed or missing |",
              "| --- | ---: | ---: | ---: | ---: | --- |"]
    total = 0.0
    for study in STUDIES:
        rep = reports[study]
        if rep is None:
            lines.append(f"| {study} | – | – | – | – | not yet run |")
            continue
        w = rep["wall"]
        cells = rep["cells"]
        available = sum(1 for c in cells.values() if c["available"])
        missing = [n for n, c in cells.items() if not c["available"]]
        total += w.get("cells_wall_s") or 0.0
        lines.append(f"| {study} | {available}/{len(cells)} | {_hms(w.get('cells_wall_s'))} | {w.get('invocations')} | "
                     f"{_hms(w.get('invocations_wall_s'))} | {', '.join(missing) if missing else 'none'} |")
    lines += [f"| **all studies** | | **{_hms(total)}** | | | |", "",
              "A run shared by studies (the STE het runs, the curriculum col runs) is counted once, in the study "
              "that trained it; wall time is measured from the start of a run's pipeline to its end (evaluation, "
              "plots and MLflow logging included)."]
    return "\n".join(lines) + "\n", {"verdicts": verdicts}
