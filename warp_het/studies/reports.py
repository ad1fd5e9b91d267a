"""The scratch-vs-curriculum (Fig. 7) and type-scaling reports (`scratch_report`, `scaling_report`).

The encoding and curriculum studies' reports are `reports_encoding` and `reports_curriculum`;
all three build report.md and the data of report.json from a `StudyContext`.
"""

from __future__ import annotations

import numpy as np

from warp_het.studies.engine import StudyContext
from warp_het.studies.paper_numbers import ENC_NAMES, PAPER_SCRATCH
from warp_het.studies.paper_tables import (ALPHA, PRIMARY, SECONDARY, cells_of, header, het_end, img,
                                           speed_test, speed_values, stats_cell, tp,
                                           values_of)
from warp_het.studies.report import (compare_groups, curve_arrays, fmt, fmt_ci, fmt_p, fmt_steps, group_stats, legend,
                                     new_figure, plot_band, save_figure, stage_value)
from warp_het.studies.reports_curriculum import also_value
from warp_het.studies.stats import trend_test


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
        legend(ax)
        name = save_figure(fig, ctx.study_dir / f"fig7_{t}type.png")
        lines += [img(name, f"Fig. 7, {t}-type"), ""]
    return "\n".join(lines), {"primary": PRIMARY, "arms": arms, "train_arms": train_arms, "full_completions": full,
                              "tests": tests, "per_seed": per_seed}



def scaling_report(encodings: tuple[str, ...] = ("ohe", "ste")):
    """Beyond the paper: STE vs one-hot as the number of robot types N grows (het from scratch)."""

    def build(ctx: StudyContext) -> tuple[str, dict]:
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
                trend[key] = trend_test(ns, ys)
        lines += ["## STE vs one-hot per number of types", "",
                  "Per N over seeds: final evaluation reward (mean ± std), the training curve's mean over the budget "
                  "(learning speed), median agent-steps to 90% of STE's final training reward; tests STE vs one-hot "
                  "(Welch p on final and curve mean, Mann–Whitney p on the steps). Relative advantage = (STE − "
                  "one-hot) / STE.", "",
                  "| N | budget | final: one-hot | final: STE | Welch p | curve mean: one-hot | curve mean: STE | Welch p | "
                  "steps to 90%: one-hot | STE | U p | relative advantage: final / curve mean |",
                  "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]

        def med(values):
            return fmt_steps(float(np.median(values)) if values else None) + (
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
                           f"{fmt(tr['spearman'], '.2f')}, permutation p = {fmt_p(tr['spearman_p'])}).")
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
            legend(ax)
        name = save_figure(fig, ctx.study_dir / "type_scaling.png")
        lines += [img(name, "STE vs one-hot against the number of types"), "",
                  "Error bars: t-based 95% confidence intervals of the mean over seeds (wide with 2–3 seeds).", ""]
        return "\n".join(lines), {"primary": PRIMARY, "encodings": list(encodings), "per_n": per_n,
                                  "advantage": advantage, "trend": trend, "summary_lines": summary}
    return build

