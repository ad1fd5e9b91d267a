"""The scratch-vs-curriculum report (Section V.D, Fig. 7: `scratch_report`): col from scratch against het then col."""

from __future__ import annotations

from warp_het.studies.context import StudyContext
from warp_het.studies.paper_numbers import PAPER_SCRATCH
from warp_het.studies.reports.groups import compare_groups, group_stats
from warp_het.studies.reports.markdown import fmt, fmt_ci, img, stats_cell, tp
from warp_het.studies.reports.plots import legend, new_figure, plot_band, save_figure
from warp_het.studies.reports.sections import header
from warp_het.studies.reports.values import (PRIMARY, SECONDARY, also_value, cells_of, curve_arrays, het_end,
                                             stage_value, values_of)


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
