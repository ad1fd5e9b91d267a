"""The paper's study reports: tables beside the paper's numbers, tests and figures, for each study.

`encoding_report` (Tables III–V, Fig. 3), `curriculum_report` (Table VI, Fig. 4) and
`scratch_report` (Fig. 7) build report.md and the data of report.json from a `StudyContext`.
"""

from __future__ import annotations

import numpy as np

from warp_het.studies.engine import StudyContext
from warp_het.studies.paper_numbers import (ENC_NAMES, PAPER_BEFORE_AFTER, PAPER_RANGES, PAPER_SCRATCH,
                                            PAPER_TABLE_III, PAPER_TABLE_IV, PAPER_TABLE_V, PAPER_TABLE_VI, ROW_KEYS)
from warp_het.studies import stats
from warp_het.studies.paper_tables import (ALPHA, PRIMARY, SECONDARY, SETTING, best_run, cells_of, header, het_end, img,
                                           our_row, row_cells, significance, speed_test, speed_values, stats_cell, tp,
                                           values_of)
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

        speed, speed_tests, ablation = _speed_section(ctx, lines, types, encodings, groups, train_groups)

        keys = ("right A", "right B", "right C", "wrong A", "wrong B", "wrong C", "delay A", "delay B", "delay C",
                "task completion", "cumulative reward")
        lines += ["## Table V: best run of each configuration, per 1000 evaluation steps", "",
                  "Best run = the seed with the highest training-curve end (as the paper picks it); its 1000-step "
                  "evaluation on fresh arenas of the evaluation seed (mean over the evaluation arenas), so the "
                  "numbers shown never chose the run. Delay in seconds.", "",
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
                "train_groups": train_groups, "tests": tests, "train_tests": train_tests, "best": best,
                "speed": speed, "speed_tests": speed_tests, "ablation": ablation}
        return "\n".join(lines), data
    return build


ABLATIONS = ("ohe_centered", "ohe_scaled")


def _speed_section(ctx: StudyContext, lines: list[str], types, encodings, groups, train_groups):
    """Learning speed per configuration (the paper's Section V.A.3: STE converges faster), its
    tests of STE vs each baseline, and the ablation table; appends the markdown to `lines`.

    Pre-registered measures, per seed, from the training curve (cumulative reward per 1000 steps):
    its mean over the budget (the area under the curve / the budget) and the agent-steps at which
    its trailing mean of `stats.REACH_WINDOW` points first reaches 90% of STE's mean final
    training reward of that type setup (inf: never). Tests: Welch t on the curve means, two-sided
    Mann–Whitney U on the steps (a run that never reaches ranks last)."""
    speed, tests, ablation = {}, {}, {}
    for t in types:
        ste_end = train_groups.get(f"{t}/ste", {}).get("mean")
        threshold = 0.9 * ste_end if ste_end is not None else None
        for e in encodings:
            means, reach = speed_values(ctx, "het", threshold, types=t, encoding=e)
            speed[f"{t}/{e}"] = {"curve_mean": group_stats(means), "reach": [r for r in reach if r is not None],
                                 "reach_by_seed": reach, "threshold": threshold}
        for e in encodings:
            if e != "ste" and "ste" in encodings:
                tests[f"{t}/{e}"] = {"curve_mean": compare_groups(speed[f"{t}/ste"]["curve_mean"]["values"],
                                                                  speed[f"{t}/{e}"]["curve_mean"]["values"]),
                                     "reach": speed_test(speed[f"{t}/ste"]["reach"], speed[f"{t}/{e}"]["reach"])}
        for e in ABLATIONS:
            if e in encodings:
                for other in ("ste", "ohe"):
                    if other in encodings:
                        ablation[f"{t}/{e}/{other}"] = {
                            "final": compare_groups(groups[f"{t}/{e}"]["values"], groups[f"{t}/{other}"]["values"]),
                            "curve_mean": compare_groups(speed[f"{t}/{e}"]["curve_mean"]["values"],
                                                         speed[f"{t}/{other}"]["curve_mean"]["values"]),
                            "reach": speed_test(speed[f"{t}/{e}"]["reach"], speed[f"{t}/{other}"]["reach"])}

    def steps_cell(values: list[float]) -> str:
        if not values:
            return "–"
        reached = [v for v in values if np.isfinite(v)]
        median = float(np.median(values))
        shown = f"{median / 1e6:.2f}M" if np.isfinite(median) else "never"
        return f"{shown} ({len(reached)}/{len(values)} reach)"

    lines += ["## Learning speed (Section V.A.3)", "",
              "Pre-registered beside the final reward: per seed, the training curve's mean over the budget (the area "
              "under the curve divided by the budget) and the agent-steps until the trailing mean of "
              f"{stats.REACH_WINDOW} curve points first reaches 90% of STE's mean final training reward of the setup "
              "(threshold in the table; runs that never reach it are counted as never). Tests vs STE: Welch t on "
              "the curve means; two-sided Mann–Whitney U on the steps (never ranks last); P(STE faster) = P(STE's "
              "steps < the other's).", "",
              "| setup | encoding | curve mean: mean ± std | median steps to 90% of STE's end | threshold | "
              "curve mean: Welch t / p vs STE | steps: U p vs STE | P(STE faster) |",
              "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for t in types:
        for e in encodings:
            s, r = speed[f"{t}/{e}"], tests.get(f"{t}/{e}", {})
            lines.append(f"| {t}-Type | {ENC_NAMES[e]} | {stats_cell(s['curve_mean'])} | {steps_cell(s['reach'])} | "
                         f"{fmt(s['threshold'])} | {tp(r.get('curve_mean'), 'welch') if r else '–'} | "
                         f"{fmt_p(r['reach']['p']) if r.get('reach') else '–'} | "
                         f"{fmt(r['reach']['p_a_smaller'], '.2f') if r.get('reach') else '–'} |")
    lines.append("")
    if ablation:
        lines += ["### Where STE's advantage comes from: sign or scale", "",
                  "STE = 2 · one-hot − 1 on the type dimensions: one-hot scaled by 2 and shifted by −1. The ablations "
                  "take the two apart: centred one-hot (one-hot − 1/N: the shift, entries of both signs, one-hot's "
                  "scale) and scaled one-hot (2 · one-hot: STE's scale, no negative entries). Each against STE and "
                  "against one-hot (Δ = ablation − other; speed in steps: P(ablation faster)).", "",
                  "| setup | ablation | vs | final: Δ, Welch p | curve mean: Δ, Welch p | steps: P(faster), U p |",
                  "| --- | --- | --- | ---: | ---: | ---: |"]
        for key, r in ablation.items():
            t, e, other = key.split("/")

            def delta(x):
                return f"{fmt(x['mean_diff'])}, {fmt_p(x['welch_p'])}" if x else "–"
            lines.append(f"| {t}-Type | {ENC_NAMES[e]} | {ENC_NAMES[other]} | {delta(r['final'])} | "
                         f"{delta(r['curve_mean'])} | "
                         f"{(fmt(r['reach']['p_a_smaller'], '.2f') + ', ' + fmt_p(r['reach']['p'])) if r['reach'] else '–'} |")
        lines.append("")
    return speed, tests, ablation


def also_value(summary: dict | None, stage: str, who: str, mode: str, key: str) -> float | None:
    """A headline number of the evaluation of `stage`'s final policy (`who` "policy") or of the
    random policy (`who` "random") in `mode` (`PipelineSettings.also_evaluate_in`)."""
    if summary is None or stage not in summary.get("stages", {}):
        return None
    v = summary["stages"][stage].get("also", {}).get(who, {}).get(mode, {}).get("summary", {}).get(key)
    return float(v) if isinstance(v, (int, float)) and np.isfinite(v) else None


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
            arms = {}
            for key in sorted(set(TRANSFER_METRICS.values())):
                arms[key] = {
                    "random": [also_value(het.get(s), "het", "random", m, key) for s in ctx.options.seeds],
                    "transferred": [also_value(het.get(s), "het", "policy", m, key) for s in ctx.options.seeds],
                    "control": [also_value(control.get(s), "het", "policy", m, key) for s in ctx.options.seeds],
                    "tuned": [stage_value(tuned.get(s), m, f"eval:{key}") for s in ctx.options.seeds]}
            a, b = arms[TRANSFER_METRICS["a"]], arms[TRANSFER_METRICS["b"]]
            out[f"{t}/{m}"] = {
                "metrics": TRANSFER_METRICS,
                "groups": {key: {arm: group_stats(v) for arm, v in by_arm.items()} for key, by_arm in arms.items()},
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
            ax.legend(fontsize=8)
            ax.grid(alpha=0.3, axis="y")
            name = save_figure(fig, ctx.study_dir / f"fig4_{t}type.png")
            lines += [img(name, f"Fig. 4, {t}-type"), ""]
        data = {"primary": PRIMARY, "stages": list(stages), "groups": groups, "train_groups": train_groups,
                "tests": tests, "completion": completion, "waiting": waiting, "full_completions": full, "best": best,
                "transfer": transfer, "col_units": units}
        return "\n".join(lines), data
    return build


LEARNED_MIN = 1.0
LEARNED_TIMES_RANDOM = 2.0


def learned(full: float | None, random: float | None) -> bool | None:
    """Whether a col run learned anything: evaluation full completions at least LEARNED_MIN per
    1000 steps and LEARNED_TIMES_RANDOM x the random policy's on the same arenas."""
    if full is None or random is None:
        return None
    return full >= LEARNED_MIN and full >= LEARNED_TIMES_RANDOM * random


def _scratch_seeds(ctx: StudyContext, lines: list[str], types) -> dict:
    """Every seed's scratch and curriculum col result, and how many scratch runs learn anything
    (a mean over seeds hides the one or two that do)."""
    out = {}
    lines += ["", "### Every seed", "",
              f"col per 1000 evaluation steps. A run *learns something* when its full completions are ≥ {LEARNED_MIN:g} "
              f"and ≥ {LEARNED_TIMES_RANDOM:g} × the random policy's on the same arenas (the STE het run's random "
              "baseline of the seed).", "",
              "| setup | seed | scratch: cum. reward | scratch: full completions | random: full completions | "
              "scratch learns something | curriculum: cum. reward | curriculum: full completions |",
              "| --- | ---: | ---: | ---: | ---: | --- | ---: | ---: |"]
    for t in types:
        rows = []
        for seed in ctx.options.seeds:
            pick = lambda **kw: next((ctx.summaries.get(c.name) for c in cells_of(ctx, **kw)  # noqa: E731
                                      if c.labels.get("seed") == seed), None)
            scratch, curriculum = pick(stage="col", types=t, arm="scratch"), pick(stage="col", types=t)
            het = pick(stage="het", types=t, encoding="ste")
            row = {"seed": seed, "scratch": stage_value(scratch, "col", PRIMARY),
                   "scratch_full": stage_value(scratch, "col", "eval:full_completions"),
                   "random_full": also_value(het, "het", "random", "col", "full_completions"),
                   "curriculum": stage_value(curriculum, "col", PRIMARY),
                   "curriculum_full": stage_value(curriculum, "col", "eval:full_completions")}
            row["learned"] = learned(row["scratch_full"], row["random_full"])
            rows.append(row)
            shown = {True: "yes", False: "no", None: "–"}[row["learned"]]
            lines.append(f"| {t}-Type | {seed} | {fmt(row['scratch'])} | {fmt(row['scratch_full'])} | "
                         f"{fmt(row['random_full'])} | {shown} | {fmt(row['curriculum'])} | {fmt(row['curriculum_full'])} |")
        known = [r["learned"] for r in rows if r["learned"] is not None]
        out[str(t)] = {"rows": rows, "learned": sum(known), "known": len(known)}
    lines += ["", "Scratch runs that learn something: " + "; ".join(
        f"{t}-type {out[str(t)]['learned']} of {out[str(t)]['known']}" for t in types) + "."]
    return out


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
    per_seed = _scratch_seeds(ctx, lines, types)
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
                              "tests": tests, "per_seed": per_seed}



def scaling_report(encodings: tuple[str, ...] = ("ohe", "ste")):
    """Beyond the paper: STE vs one-hot as the number of robot types N grows (het from scratch)."""

    def build(ctx: StudyContext) -> tuple[str, dict]:
        from scipy import stats as sps

        types = ctx.options.types
        lines = header(ctx, "Type scaling: STE vs one-hot as the number of robot types grows (beyond the paper)",
                       "het trained from scratch for N robot types (Table I's presets for 2 and 3; beyond, 4 robots "
                       "and 20 tasks per type in an arena grown to keep the density), budget 10M × (N − 1) agent-steps "
                       "(the paper's 10M and 20M, continued), STE vs one-hot (`python -m pipelines.type_scaling`). The "
                       "paper's argument (Section III.A: one-hot's gradient reaches one weight column per type, STE's "
                       "all of them) predicts that STE's advantage grows with N.")
        per_n, advantage = {}, {}
        for t in types:
            groups = {e: group_stats(values_of(ctx, "het", PRIMARY, types=t, encoding=e)) for e in encodings}
            end = group_stats(values_of(ctx, "het", SECONDARY, types=t, encoding="ste"))
            threshold = 0.9 * end["mean"] if end.get("n") else None
            speed = {e: speed_values(ctx, "het", threshold, types=t, encoding=e) for e in encodings}
            curve = {e: group_stats(speed[e][0]) for e in encodings}
            reach = {e: [r for r in speed[e][1] if r is not None] for e in encodings}
            tests = {"final": compare_groups(groups["ste"]["values"], groups["ohe"]["values"]),
                     "curve_mean": compare_groups(curve["ste"]["values"], curve["ohe"]["values"]),
                     "reach": speed_test(reach["ste"], reach["ohe"])}
            per_n[str(t)] = {"groups": groups, "curve_mean": curve, "reach": reach, "threshold": threshold,
                             "tests": tests}
            if groups["ste"].get("n") and groups["ohe"].get("n") and curve["ste"].get("n") and curve["ohe"].get("n"):
                advantage[str(t)] = {
                    "final": groups["ste"]["mean"] - groups["ohe"]["mean"],
                    "final_rel": (groups["ste"]["mean"] - groups["ohe"]["mean"]) / abs(groups["ste"]["mean"] or 1.0),
                    "curve_mean": curve["ste"]["mean"] - curve["ohe"]["mean"],
                    "curve_rel": (curve["ste"]["mean"] - curve["ohe"]["mean"]) / abs(curve["ste"]["mean"] or 1.0)}
        trend = {}
        ns = [int(t) for t in advantage]
        for key in ("final_rel", "curve_rel"):
            ys = [advantage[str(t)][key] for t in ns]
            if len(ns) >= 3:
                fit = sps.linregress(ns, ys)
                rho = sps.spearmanr(ns, ys)
                trend[key] = {"slope": float(fit.slope), "p": float(fit.pvalue), "spearman": float(rho.statistic),
                              "spearman_p": float(rho.pvalue), "n": len(ns)}
        lines += ["## STE vs one-hot per number of types", "",
                  "Per N over seeds: final evaluation reward (mean ± std), the training curve's mean over the budget "
                  "(learning speed), median agent-steps to 90% of STE's final training reward; tests STE vs one-hot "
                  "(Welch p on final and curve mean, Mann–Whitney p on the steps). Relative advantage = (STE − "
                  "one-hot) / STE.", "",
                  "| N | budget | final: one-hot | final: STE | Welch p | curve mean: one-hot | curve mean: STE | Welch p | "
                  "steps to 90%: one-hot | STE | U p | relative advantage: final / curve mean |",
                  "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]

        def med(values):
            return _steps_text(float(np.median(values)) if values else None) + (
                f" ({sum(np.isfinite(values))}/{len(values)})" if values else "")
        for t in types:
            r = per_n[str(t)]
            cells = cells_of(ctx, "het", types=t, encoding="ste")
            budget = cells[0].settings.plan()[0].steps if cells else None
            a = advantage.get(str(t))
            lines.append(
                f"| {t} | {f'{budget / 1e6:g}M' if budget else '–'} | {stats_cell(r['groups']['ohe'])} | "
                f"{stats_cell(r['groups']['ste'])} | {fmt_p(r['tests']['final'] and r['tests']['final']['welch_p'])} | "
                f"{stats_cell(r['curve_mean']['ohe'])} | {stats_cell(r['curve_mean']['ste'])} | "
                f"{fmt_p(r['tests']['curve_mean'] and r['tests']['curve_mean']['welch_p'])} | {med(r['reach']['ohe'])} | "
                f"{med(r['reach']['ste'])} | {fmt_p(r['tests']['reach'] and r['tests']['reach']['p'])} | "
                f"{(fmt(100 * a['final_rel'], '.1f') + '% / ' + fmt(100 * a['curve_rel'], '.1f') + '%') if a else '–'} |")
        summary = []
        for key, what in (("curve_rel", "learning speed (curve mean)"), ("final_rel", "final reward")):
            tr = trend.get(key)
            if tr is None:
                summary.append(f"- STE's relative advantage in {what} vs N: needs results for at least 3 values of N.")
                continue
            grows = tr["slope"] > 0 and tr["p"] < ALPHA
            summary.append(f"- STE's relative advantage in {what} {'grows' if grows else 'does not measurably grow'} "
                           f"with N: slope {fmt(100 * tr['slope'], '.2f')} percentage points per type (linear fit over "
                           f"N = {', '.join(map(str, ns))}, p = {fmt_p(tr['p'])}; Spearman ρ = "
                           f"{fmt(tr['spearman'], '.2f')}, p = {fmt_p(tr['spearman_p'])}).")
        lines += ["", "## Does STE's advantage grow with N?", "", *summary, ""]
        fig, axes = new_figure(3, width=4.4)
        xs = np.array(types, float)
        for e, color in zip(encodings, ("tab:orange", "tab:blue")):
            for ax, source in ((axes[0], "groups"), (axes[1], "curve_mean")):
                g = [per_n[str(t)][source][e] for t in types]
                mean = np.array([x.get("mean", np.nan) for x in g])
                low = np.array([x.get("ci_low", x.get("mean", np.nan)) for x in g])
                high = np.array([x.get("ci_high", x.get("mean", np.nan)) for x in g])
                ax.errorbar(xs, mean, yerr=[mean - low, high - mean], marker="o", capsize=4, color=color,
                            label=ENC_NAMES[e])
        axes[0].set_title("final evaluation reward")
        axes[1].set_title("training-curve mean over the budget")
        for ax in axes[:2]:
            ax.set_ylabel("cum. reward / 1000 steps")
        for key, style in (("final_rel", "s--"), ("curve_rel", "o-")):
            axes[2].plot(ns, [100 * advantage[str(t)][key] for t in ns], style,
                         label="final" if key == "final_rel" else "curve mean")
        axes[2].axhline(0, color="k", lw=0.8)
        axes[2].set_title("STE's relative advantage")
        axes[2].set_ylabel("(STE − one-hot) / STE [%]")
        for ax in axes:
            ax.set_xlabel("robot types N")
            ax.set_xticks(xs)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
        name = save_figure(fig, ctx.study_dir / "type_scaling.png")
        lines += [img(name, "STE vs one-hot against the number of types"), ""]
        return "\n".join(lines), {"primary": PRIMARY, "encodings": list(encodings), "per_n": per_n,
                                  "advantage": advantage, "trend": trend, "summary_lines": summary}
    return build


def _steps_text(value: float | None) -> str:
    if value is None:
        return "–"
    return f"{value / 1e6:.2f}M" if np.isfinite(value) else "never"
