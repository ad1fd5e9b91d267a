"""The curriculum study's report: before/after fine-tuning, transfer then refinement, col in the paper's units, Table VI, Fig. 4 (`curriculum_report`)."""

from __future__ import annotations

import numpy as np

from warp_het.studies.context import StudyContext
from warp_het.studies.paper_numbers import PAPER_BEFORE_AFTER, PAPER_TABLE_VI, ROW_KEYS
from warp_het.studies.reports.groups import compare_groups, group_stats, paired_test
from warp_het.studies.reports.markdown import SETTING, fmt, fmt_ci, fmt_p, img, row_cells, stats_cell, tp
from warp_het.studies.reports.plots import legend, new_figure, save_figure
from warp_het.studies.reports.sections import header
from warp_het.studies.reports.values import (PRIMARY, SECONDARY, also_value, best_run, cells_of, curve_arrays, het_end,
                                             our_row, stage_value, values_of)


TRANSFER_METRICS = {"a": "full_completions", "b": "task_completion"}
"""(a) the transferred policy performs the mode's whole chains / col tasks; (b) fine-tuning
raises the mode's task completion (the paper's Table VI metric)."""


def _transfer_section(ctx: StudyContext, lines: list[str], types, fine_tune) -> dict:
    """Transfer, then refinement (Section III.B), per setup and fine-tuned mode: on the same
    evaluation arenas of each seed, the random policy, pi_het (transferred, zero-shot), the
    control (pi_het trained the fine-tuning budget more in het) and the fine-tuned policy; paired
    t-tests over seeds: (a) transferred vs random, (b) fine-tuned vs transferred, (b') fine-tuned
    vs control."""
    out = {}
    for t in types:
        het = {c.labels["seed"]: ctx.summaries.get(c.name) for c in cells_of(ctx, "het", types=t, encoding="ste")}
        control = {c.labels["seed"]: ctx.summaries.get(c.name)
                   for c in cells_of(ctx, "het", types=t, encoding="ste", arm="control")}
        for m in fine_tune:
            tuned = {c.labels["seed"]: ctx.summaries.get(c.name) for c in cells_of(ctx, m, types=t)}
            # pi_het as the fine-tuned cell adopted it (the het run it started from, even if the het
            # cell was trained again since on a machine without its checkpoint), else the het cell
            start = {s: tuned[s] if also_value(tuned.get(s), "het", "policy", m, "task_completion") is not None
                     else het.get(s) for s in ctx.options.seeds}
            arms = {}
            for key in sorted(set(TRANSFER_METRICS.values()) | {"cum_reward"}):
                arms[key] = {
                    "random": [also_value(start[s], "het", "random", m, key) for s in ctx.options.seeds],
                    "transferred": [also_value(start[s], "het", "policy", m, key) for s in ctx.options.seeds],
                    "control": [also_value(control.get(s), "het", "policy", m, key) for s in ctx.options.seeds],
                    "tuned": [stage_value(tuned.get(s), m, f"eval:{key}") for s in ctx.options.seeds]}
            a, b = arms[TRANSFER_METRICS["a"]], arms[TRANSFER_METRICS["b"]]
            out[f"{t}/{m}"] = {
                "metrics": TRANSFER_METRICS,
                "groups": {key: {arm: group_stats(v) for arm, v in by_arm.items()} for key, by_arm in arms.items()},
                "by_seed": arms,
                "a": paired_test(a["transferred"], a["random"]),
                "b": paired_test(b["tuned"], b["transferred"]),
                "b_control": paired_test(b["tuned"], b["control"])}
    if not out:
        return out
    lines += ["", "## Transfer, then refinement (Section III.B)", "",
              "The paper: “after confirming that the agents could perform the sequential steps using the transferred "
              "policy, we conducted additional fine-tuning … more efficient and reliable multi-step execution”. On the "
              "same fresh evaluation arenas of each seed: a uniform-random policy; π_het zero-shot (the transferred "
              "policy); the control, π_het trained the fine-tuning budget more in het (compute-matched); and the "
              "fine-tuned policy. Per 1000 steps, mean ± std over seeds; paired t-tests over seeds (Δ = first − "
              "second). (a) uses full completions (whole seq chains / col tasks), (b) task completion (Table VI's "
              "metric).", "",
              "| setup | mode | metric | random | π_het (transferred) | control (het + budget) | fine-tuned |",
              "| --- | --- | --- | ---: | ---: | ---: | ---: |"]
    for key, r in out.items():
        t, m = key.split("/")
        for metric in sorted(r["groups"]):
            g = r["groups"][metric]
            lines.append(f"| {t}-Type | {m} | {metric.replace('_', ' ')} | {stats_cell(g['random'])} | "
                         f"{stats_cell(g['transferred'])} | {stats_cell(g['control'])} | {stats_cell(g['tuned'])} |")
    lines += ["", "| setup | mode | (a) transferred − random: Δ, paired p | (b) fine-tuned − transferred: Δ, paired p | "
              "(b') fine-tuned − control: Δ, paired p |", "| --- | --- | ---: | ---: | ---: |"]

    def cell(p):
        return f"{fmt(p['mean_diff'])}, {fmt_p(p['p'])} (n={p['n_pairs']})" if p else "–"
    for key, r in out.items():
        t, m = key.split("/")
        lines.append(f"| {t}-Type | {m} | {cell(r['a'])} | {cell(r['b'])} | {cell(r['b_control'])} |")
    return out


def paper_units(summary: dict | None, stage: str) -> float | None:
    """Table VI's col reward, 2 x task completion - wrong interactions (the paper's 78.0 = 2 x 43.5
    - 9.0), from a stage's evaluation summary."""
    c, w = stage_value(summary, stage, "eval:task_completion"), stage_value(summary, stage, "eval:wrong")
    return 2.0 * c - w if c is not None and w is not None else None


def _col_units_section(ctx: StudyContext, lines: list[str], types) -> dict:
    """col's reward in the paper's units beside ours (the asymmetric +2/+4/+6 per stage)."""
    out = {}
    lines += ["", "### col in the paper's units", "",
              "Table VI's col rewards equal 2 · task completion − wrong interactions (78.0 = 2 · 43.5 − 9.0); ours pay "
              "+2/+4/+6 by the type that completes a stage (docs/DESIGN.md §2). Both, per 1000 evaluation steps, mean ± "
              "std over seeds:", "", "| setup | ours: cumulative reward | paper's units: 2 · completion − wrong | "
              "paper: Fig. 4 training reward, mean (std) | paper: Table VI best run |", "| --- | ---: | ---: | ---: | ---: |"]
    for t in types:
        cells = cells_of(ctx, "col", types=t)
        ours = group_stats([stage_value(ctx.summaries.get(c.name), "col", PRIMARY) for c in cells])
        units = group_stats([paper_units(ctx.summaries.get(c.name), "col") for c in cells])
        out[str(t)] = {"ours": ours, "paper_units": units}
        paper = PAPER_BEFORE_AFTER.get(("col", t))
        best = PAPER_TABLE_VI.get(("col", t), {}).get("cumulative reward")
        lines.append(f"| {t}-Type | {stats_cell(ours)} | {stats_cell(units)} | "
                     f"{f'{paper[0]} ({paper[1]})' if paper else '–'} | {fmt(best)} |")
    return out


def curriculum_report(fine_tune: tuple[str, ...]):
    stages = ("het",) + fine_tune

    def build(ctx: StudyContext) -> tuple[str, dict]:
        types = ctx.options.types
        lines = header(ctx, "Curriculum study: seq and col fine-tuned from het (Table VI, Fig. 4)",
                        "Every STE het run (shared with the encoding study) is fine-tuned on seq and on col for the "
                        "paper's 10M agent-steps (× scale) each (`python -m pipelines.curriculum_study`).")
        groups, train_groups, tests, completion, waiting, full = {}, {}, {}, {}, {}, {}
        for t in types:
            values = {st: values_of(ctx, st, PRIMARY, types=t) for st in stages}
            for st in stages:
                groups[f"{t}/{st}"] = group_stats(values[st])
                train_groups[f"{t}/{st}"] = group_stats(values_of(ctx, st, SECONDARY, types=t))
            comp = {st: values_of(ctx, st, "eval:task_completion", types=t) for st in stages}
            for st in fine_tune:
                tests[f"{t}/{st}"] = {"independent": compare_groups(values[st], values["het"]),
                                      "paired": paired_test(values[st], values["het"])}
                completion[f"{t}/{st}"] = {"het": group_stats(comp["het"]), st: group_stats(comp[st]),
                                           "by_seed": {"het": comp["het"], st: comp[st]},
                                           "independent": compare_groups(comp[st], comp["het"]),
                                           "paired": paired_test(comp[st], comp["het"])}
            if "col" in fine_tune:
                full[str(t)] = group_stats(values_of(ctx, "col", "eval:full_completions", types=t))
                for letter in "ABC"[:t]:
                    secs = []
                    for c in cells_of(ctx, "col", types=t):
                        s = ctx.summaries.get(c.name)
                        v = stage_value(s, "col", f"waiting {letter}")
                        secs.append(v * (s["stages"]["col"].get("dt") or 0.1) if v is not None else None)
                    waiting[f"{t}/{letter}"] = dict(group_stats(secs), by_seed=secs)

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
                lines.append(f"| {t}-Type | {st}{' (before)' if st == 'het' else ' (after)'} | {g['n']} | {stats_cell(g)} | "
                             f"{fmt_ci(g.get('ci_low'), g.get('ci_high'))} | "
                             f"{fmt(g.get('iqm'))} {fmt_ci(g.get('iqm_low'), g.get('iqm_high')) if g.get('iqm') is not None else ''} | "
                             f"{stats_cell(train_groups[f'{t}/{st}'])} | "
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
                             f"{tp(r, 'student')} | {tp(r, 'welch')} | "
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
                lines.append(f"| {t}-Type | {stats_cell(c['het'])} | {stats_cell(c['seq'])} | "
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
                lines.append(f"| {t}-Type | {stats_cell(full[str(t)])} | " + " | ".join(
                    stats_cell(waiting[f"{t}/{l}"], ".2f") if f"{t}/{l}" in waiting else "–" for l in "ABC") + " |")

        transfer = _transfer_section(ctx, lines, types, fine_tune)
        units = _col_units_section(ctx, lines, types) if "col" in fine_tune else {}

        keys = ROW_KEYS
        lines += ["", "## Table VI: best run per task setting, per 1000 evaluation steps", "",
                  "Best run = the seed with the highest training-curve end; its evaluation on fresh arenas (the "
                  "numbers shown never chose the run). Delay and waiting in seconds.", "",
                  "| task setting | setup | source | " + " | ".join(keys) + " |", "|" + " --- |" * 3 + " ---: |" * len(keys)]
        best = {}
        for st in stages:
            for t in types:
                found = best_run(ctx, cells_of(ctx, st, types=t), st)
                if found:
                    cell, summary = found
                    ours = our_row(summary, st)
                    best[f"{t}/{st}"] = {"cell": cell.name, "row": ours}
                    lines.append(f"| {SETTING[st]} | {t}-Type | ours (seed {cell.labels['seed']}) | {row_cells(ours, keys)} |")
                if (st, t) in PAPER_TABLE_VI:
                    lines.append(f"| {SETTING[st]} | {t}-Type | paper | {row_cells(PAPER_TABLE_VI[(st, t)], keys, paper=True)} |")
        lines += ["", "## Fig. 4: training curves", "",
                  "het from scratch, then each fine-tuning stage continuing from het's last step (every seed); last "
                  "panel: evaluation cumulative reward per stage, mean with 95% CI, and the paper's means.", ""]
        for t in types:
            fig, axes = new_figure(len(stages) + 1)
            for ax, st in zip(axes, stages):
                for c in cells_of(ctx, st, types=t):
                    s = ctx.summaries.get(c.name)
                    offset = het_end(s) if s and st != "het" else 0
                    arr = curve_arrays(s, st, offset=offset)
                    if arr is not None:
                        ax.plot(arr[0] / 1e6, arr[1], lw=1, alpha=0.8)
                ax.set_title(f"{SETTING[st]} ({t}-Type)")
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
            legend(ax)
            ax.grid(alpha=0.3, axis="y")
            name = save_figure(fig, ctx.study_dir / f"fig4_{t}type.png")
            lines += [img(name, f"Fig. 4, {t}-type"), ""]
        data = {"primary": PRIMARY, "stages": list(stages), "groups": groups, "train_groups": train_groups,
                "tests": tests, "completion": completion, "waiting": waiting, "full_completions": full, "best": best,
                "transfer": transfer, "col_units": units}


        return "\n".join(lines), data
    return build
