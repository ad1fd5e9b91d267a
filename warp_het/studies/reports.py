"""The paper's study reports: tables beside the paper's numbers, tests and figures, for each study.

`encoding_report` (Tables III–V, Fig. 3), `curriculum_report` (Table VI, Fig. 4) and
`scratch_report` (Fig. 7) build report.md and the data of report.json from a `StudyContext`.
"""

from __future__ import annotations

import numpy as np

from warp_het.studies.engine import StudyContext
from warp_het.studies.paper_numbers import (ENC_NAMES, PAPER_BEFORE_AFTER, PAPER_RANGES, PAPER_SCRATCH,
                                            PAPER_TABLE_III, PAPER_TABLE_IV, PAPER_TABLE_V, PAPER_TABLE_VI, ROW_KEYS)
from warp_het.studies.paper_tables import (PRIMARY, SECONDARY, SETTING, best_run, cells_of, header, het_end, img,
                                           our_row, row_cells, significance, stats_cell, tp, values_of)
from warp_het.studies.report import (compare_groups, curve_arrays, fmt, fmt_ci, fmt_p, group_stats, new_figure,
                                     paired_test, plot_band, save_figure, stage_value)

def encoding_report(encodings: tuple[str, ...]):
    def build(ctx: StudyContext) -> tuple[str, dict]:
        types = ctx.options.types
        lines = header(ctx, "Encoding study: no type vs one-hot vs signed type encoding (Tables III–V, Fig. 3)",
                        "het trained from scratch for every type setup × encoding × seed "
                        "(`python -m pipelines.compare_encodings`).")
        groups, train_groups, tests, train_tests, best = {}, {}, {}, {}, {}
        for t in types:
            for e in encodings:
                groups[f"{t}/{e}"] = group_stats(values_of(ctx, "het", PRIMARY, types=t, encoding=e))
                train_groups[f"{t}/{e}"] = group_stats(values_of(ctx, "het", SECONDARY, types=t, encoding=e))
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
        row("training end: mean ± std — ours", lambda t, e: stats_cell(train_groups[f"{t}/{e}"]))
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
            trow("Stat. significance — ours", lambda r, t, e: significance(r))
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
                found = best_run(ctx, cells_of(ctx, "het", types=t, encoding=e), "het")
                if found:
                    cell, summary = found
                    ours = our_row(summary, "het")
                    best[f"{t}/{e}"] = {"cell": cell.name, "row": ours}
                    lines.append(f"| {t}-Type | {ENC_NAMES[e]} | ours (seed {cell.labels['seed']}) | {row_cells(ours, keys)} |")
                if (t, e) in PAPER_TABLE_V:
                    lines.append(f"| {t}-Type | {ENC_NAMES[e]} | paper | {row_cells(PAPER_TABLE_V[(t, e)], keys, paper=True)} |")
        lines.append("")

        lines += ["## Fig. 3: training curves", "",
                  "Per encoding: every seed's training curve (cumulative reward per arena per 1000 steps); last "
                  "panel: mean over seeds with a t-based 95% CI band (curves interpolated onto the steps all runs "
                  "cover).", ""]
        for t in types:
            fig, axes = new_figure(len(encodings) + 1)
            for ax, e in zip(axes, encodings):
                curves = [curve_arrays(ctx.summaries.get(c.name), "het") for c in cells_of(ctx, "het", types=t, encoding=e)]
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
            lines += [img(name, f"Fig. 3, {t}-type"), ""]
        data = {"primary": PRIMARY, "secondary": SECONDARY, "encodings": list(encodings), "groups": groups,
                "train_groups": train_groups, "tests": tests, "train_tests": train_tests, "best": best}
        return "\n".join(lines), data
    return build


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

        keys = ROW_KEYS
        lines += ["", "## Table VI: best run per task setting, per 1000 evaluation steps", "",
                  "Best run = highest primary value among the seeds. Delay and waiting in seconds.", "",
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
            ax.legend(fontsize=8)
            ax.grid(alpha=0.3, axis="y")
            name = save_figure(fig, ctx.study_dir / f"fig4_{t}type.png")
            lines += [img(name, f"Fig. 4, {t}-type"), ""]
        data = {"primary": PRIMARY, "stages": list(stages), "groups": groups, "train_groups": train_groups,
                "tests": tests, "completion": completion, "waiting": waiting, "full_completions": full, "best": best}
        return "\n".join(lines), data
    return build


def scratch_report(ctx: StudyContext) -> tuple[str, dict]:
    types = ctx.options.types
    lines = header(ctx, "Scratch vs curriculum on collaborative tasks (Section V.D, Fig. 7)",
                    "col trained from scratch for het's + col's budget (3-type: 30M) against het (20M) then col "
                    "(10M) fine-tuned from it (`python -m pipelines.scratch_vs_curriculum`); STE throughout.")
    arms, train_arms, tests, full = {}, {}, {}, {}
    lines += ["| setup | arm | n | final cum. reward: mean ± std | 95% CI | IQM [95% CI] | full completions / 1000 | "
              "training end | paper |", "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for t in types:
        scratch = values_of(ctx, "col", PRIMARY, types=t, arm="scratch")
        curriculum = values_of(ctx, "col", PRIMARY, types=t)
        arms[f"{t}/scratch"], arms[f"{t}/curriculum"] = group_stats(scratch), group_stats(curriculum)
        train_arms[f"{t}/scratch"] = group_stats(values_of(ctx, "col", SECONDARY, types=t, arm="scratch"))
        train_arms[f"{t}/curriculum"] = group_stats(values_of(ctx, "col", SECONDARY, types=t))
        full[f"{t}/scratch"] = group_stats(values_of(ctx, "col", "eval:full_completions", types=t, arm="scratch"))
        full[f"{t}/curriculum"] = group_stats(values_of(ctx, "col", "eval:full_completions", types=t))
        tests[str(t)] = compare_groups(curriculum, scratch)
        for arm in ("scratch", "curriculum"):
            g = arms[f"{t}/{arm}"]
            lines.append(f"| {t}-Type | {arm} | {g['n']} | {stats_cell(g)} | {fmt_ci(g.get('ci_low'), g.get('ci_high'))} | "
                         f"{fmt(g.get('iqm'))} {fmt_ci(g.get('iqm_low'), g.get('iqm_high')) if g.get('iqm') is not None else ''} | "
                         f"{stats_cell(full[f'{t}/{arm}'])} | {stats_cell(train_arms[f'{t}/{arm}'])} | "
                         f"{PAPER_SCRATCH.get(t, {}).get(arm, '–')} |")
    lines += ["", "Test of curriculum vs scratch (t > 0: curriculum higher):", "",
              "| setup | Δ mean | Student t / p | Welch t / p | Cohen's d | P(curriculum > scratch) [95% CI] |",
              "| --- | ---: | ---: | ---: | ---: | ---: |"]
    for t in types:
        r = tests[str(t)]
        lines.append(f"| {t}-Type | {fmt(r and r['mean_diff'])} | {tp(r, 'student')} | {tp(r, 'welch')} | "
                     f"{fmt(r and r['cohens_d'], '.2f')} | "
                     f"{(fmt(r['poi'], '.2f') + ' ' + fmt_ci(r['poi_low'], r['poi_high'], '.2f')) if r else '–'} |")
    lines += ["", "## Fig. 7: training with and without curriculum", "",
              "Mean training curve over seeds with a t-based 95% CI band: col from scratch vs het then col "
              "(col drawn from het's last step on).", ""]
    for t in types:
        fig, axes = new_figure(1, width=6.5, height=3.8)
        ax = axes[0]
        scratch = [curve_arrays(ctx.summaries.get(c.name), "col") for c in cells_of(ctx, "col", types=t, arm="scratch")]
        het = [curve_arrays(ctx.summaries.get(c.name), "het") for c in cells_of(ctx, "het", types=t)]
        col = []
        for c in cells_of(ctx, "col", types=t):
            s = ctx.summaries.get(c.name)
            col.append(curve_arrays(s, "col", offset=het_end(s)) if s else None)
        plot_band(ax, scratch, "col from scratch", color="tab:red")
        plot_band(ax, het, "curriculum: het", color="tab:blue")
        plot_band(ax, col, "curriculum: col (from het)", color="tab:green")
        ax.set_title(f"{t}-Type collaborative: scratch vs curriculum")
        ax.set_xlabel("agent-steps [M]")
        ax.set_ylabel("cum. reward / 1000 steps")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        name = save_figure(fig, ctx.study_dir / f"fig7_{t}type.png")
        lines += [img(name, f"Fig. 7, {t}-type"), ""]
    return "\n".join(lines), {"primary": PRIMARY, "arms": arms, "train_arms": train_arms, "full_completions": full,
                              "tests": tests}

