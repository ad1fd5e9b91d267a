"""The encoding study's report: Tables III-V, learning speed and the sign/scale ablation, Fig. 3 (`encoding_report`)."""

from __future__ import annotations

import numpy as np

from warp_het.studies import stats
from warp_het.studies.context import StudyContext
from warp_het.studies.paper_numbers import ENC_NAMES, PAPER_RANGES, PAPER_TABLE_III, PAPER_TABLE_IV, PAPER_TABLE_V
from warp_het.studies.reports.groups import compare_groups, group_stats, significance, speed_test
from warp_het.studies.reports.markdown import fmt, fmt_ci, fmt_p, fmt_steps, img, row_cells, stats_cell, tp
from warp_het.studies.reports.plots import legend, new_figure, plot_band, save_figure
from warp_het.studies.reports.sections import header
from warp_het.studies.reports.values import (PRIMARY, SECONDARY, arena_facts, best_run, cells_of, curve_arrays, our_row,
                                             speed_values, values_of, wrong_share)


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
            legend(axes[-1])
            for ax in axes:
                ax.set_xlabel("agent-steps [M]")
                ax.set_ylabel("cum. reward / 1000 steps")
                ax.grid(alpha=0.3)
            name = save_figure(fig, ctx.study_dir / f"fig3_{t}type.png")
            lines += [img(name, f"Fig. 3, {t}-type"), ""]
        per_seed = per_seed_values(ctx, types, encodings, speed)
        data = {"primary": PRIMARY, "secondary": SECONDARY, "encodings": list(encodings), "groups": groups,
                "train_groups": train_groups, "tests": tests, "train_tests": train_tests, "best": best,
                "speed": speed, "speed_tests": speed_tests, "ablation": ablation,
                "per_seed": per_seed, "wrong_share": {k: group_stats([v for v in p["wrong_share"] if v != "never"])
                                                      for k, p in per_seed.items()},
                "scale": scale_facts(ctx, types, groups)}
        return "\n".join(lines), data
    return build


ABLATIONS = ("ohe_centered", "ohe_scaled")


def per_seed_values(ctx: StudyContext, types, encodings, speed: dict) -> dict:
    """Every seed's numbers the claims test (`warp_het.studies.claims`), in `options.seeds` order
    (None: run missing): final evaluation reward, training-curve end, curve mean, steps to the
    threshold ("never": not reached), and the evaluation's right (= task completion) and wrong
    interactions per 1000 steps."""
    out = {}
    for t in types:
        for e in encodings:
            reach = speed[f"{t}/{e}"]["reach_by_seed"]
            means, _ = speed_values(ctx, "het", None, types=t, encoding=e)
            right = values_of(ctx, "het", "eval:task_completion", types=t, encoding=e)
            wrong = values_of(ctx, "het", "eval:wrong", types=t, encoding=e)
            out[f"{t}/{e}"] = {
                "final": values_of(ctx, "het", PRIMARY, types=t, encoding=e),
                "train_end": values_of(ctx, "het", SECONDARY, types=t, encoding=e),
                "curve_mean": means,
                "reach": [None if r is None else ("never" if not np.isfinite(r) else r) for r in reach],
                "right": right, "wrong": wrong, "wrong_share": wrong_share(right, wrong)}
    return out


def scale_facts(ctx: StudyContext, types, groups: dict) -> dict:
    """Why our numbers are larger than the paper's, per setup: the arena (robots, tasks, side,
    densities: `arena_facts`), STE's evaluation task completion per robot per 1000 steps and the
    steps between one robot's completions, and our mean final reward over the paper's (Table III),
    per encoding."""
    out = {}
    for t in types:
        facts = arena_facts(ctx, "het", types=t)
        if facts is None:
            continue
        completion = group_stats(values_of(ctx, "het", "eval:task_completion", types=t, encoding="ste"))
        per_robot = completion["mean"] / facts["robots"] if completion.get("n") else None
        ratio = {e: groups[f"{t}/{e}"]["mean"] / PAPER_TABLE_III[(t, e)][0]
                 for e in ("ste", "ohe") if groups.get(f"{t}/{e}", {}).get("n") and (t, e) in PAPER_TABLE_III}
        out[str(t)] = dict(facts, ste_completion=completion.get("mean"), ste_completion_per_robot=per_robot,
                           steps_per_completion=1000.0 / per_robot if per_robot else None, ratio_to_paper=ratio)
    return out


def _speed_section(ctx: StudyContext, lines: list[str], types, encodings, groups, train_groups):
    """Learning speed per configuration (the paper's Section V.A.3: STE converges faster), its
    tests of STE vs each baseline, and the ablation table; appends the markdown to `lines`.

    Measures, per seed, from the training curve (cumulative reward per 1000 steps):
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
        shown = fmt_steps(median)
        return f"{shown} ({len(reached)}/{len(values)} reach)"

    lines += ["## Learning speed (Section V.A.3)", "",
              "Beside the final reward: per seed, the training curve's mean over the budget (the area "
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
