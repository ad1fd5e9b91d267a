"""The type-scaling report (beyond the paper: STE vs one-hot as the number of robot types N grows,
`scaling_report`) and its section of REPRODUCTION.md (`scaling_markdown`)."""

from __future__ import annotations

import math
import posixpath

import numpy as np

from warp_het.studies.context import StudyContext
from warp_het.studies.regression import interaction_fit
from warp_het.studies.reports.groups import compare_groups, group_stats, speed_test
from warp_het.studies.reports.markdown import fmt, fmt_ci, fmt_p, fmt_steps, img, stats_cell
from warp_het.studies.reports.plots import legend, new_figure, save_figure
from warp_het.studies.reports.sections import header
from warp_het.studies.reports.values import PRIMARY, SECONDARY, arena_facts, speed_values, values_of


SCALING_TERMS = ("intercept", "ste", "n", "ste:n")
"""The coefficients of the type-scaling regression, y ~ encoding x N with STE = 1 and one-hot = 0."""


SCALING_TERM_MEANING = {"intercept": "one-hot at N = 0 (an extrapolation)",
                        "ste": "STE − one-hot at N = 0 (an extrapolation)",
                        "n": "one-hot's change per added type",
                        "ste:n": "change of the STE − one-hot gap per added type (the interaction)"}


SCALING_RESPONSES = {"final": "final evaluation reward", "curve_mean": "training-curve mean"}
"""The two responses regressed: `PRIMARY` of every run, and its training curve's mean over the budget."""


SCALING_FIGURE = "type_scaling.png"


SCALING_ENC = {"ohe": "one-hot", "ste": "STE"}
"""The encodings' names in the type-scaling text (as in its headings and lines)."""


def _scaling_confounds(ctx: StudyContext, types) -> dict:
    """Per N, what else changes with N, read from the cells' own settings (`arena_facts` of het)."""
    return {str(t): facts for t in types if (facts := arena_facts(ctx, "het", types=t)) is not None}


def _scaling_fit(runs: list[dict], response: str) -> dict:
    """`regression.interaction_fit` of `response` over every run that has it (STE = 1, one-hot = 0),
    or {"error", "n"} when the runs cannot support the four coefficients."""
    rows = [r for r in runs if r[response] is not None and r["encoding"] in ("ohe", "ste")]
    try:
        fit = interaction_fit([float(r["encoding"] == "ste") for r in rows], [r["n"] for r in rows],
                              [r[response] for r in rows], names=SCALING_TERMS)
    except ValueError as error:
        return {"error": str(error), "n": len(rows)}
    return {**fit, "ns": sorted({r["n"] for r in rows}), "response": response}


def _growth(values: list[float]) -> str:
    """"same" (every N alike), "grows" (never smaller at a larger N) or "changes"."""
    if all(math.isclose(v, values[0]) for v in values):
        return "same"
    return "grows" if all(b > a or math.isclose(a, b) for a, b in zip(values, values[1:])) else "changes"


def _regression_lines(regression: dict) -> list[str]:
    """The summary lines: per response, the interaction's estimate, CI and p."""
    lines = []
    for key, what in SCALING_RESPONSES.items():
        fit = regression.get(key) or {"error": "not computed", "n": 0}
        if "error" in fit:
            lines.append(f"- {what.capitalize()}: no regression over {fit['n']} runs ({fit['error']}).")
            continue
        c, level = fit["coefficients"]["ste:n"], f"{100 * fit['confidence']:g}%"
        lines.append(f"- {what.capitalize()}: the STE − one-hot gap changes by {fmt(c['estimate'], '+.1f')} "
                     f"cum. reward / 1000 steps per added type ({level} CI {fmt(c['ci_low'])} to {fmt(c['ci_high'])}, "
                     f"p = {fmt_p(c['p'])}; OLS of y ~ 1 + STE + N + STE × N over {fit['n']} runs at N = "
                     f"{', '.join(map(str, fit['ns']))}, residual df {fit['df']}).")
    return lines


def _coefficient_table(regression: dict) -> list[str]:
    """Every coefficient of both fits (estimate, CI, p) and each fit's R² and residual SD."""
    fits = {k: regression.get(k) for k in SCALING_RESPONSES}
    fits = {k: f for k, f in fits.items() if f and "error" not in f}
    if not fits:
        return []
    level = f"{100 * next(iter(fits.values()))['confidence']:g}%"
    lines = ["| term | meaning | " + " | ".join(f"{SCALING_RESPONSES[k]}: estimate ({level} CI) | p" for k in fits) + " |",
             "| --- | --- |" + " ---: | ---: |" * len(fits)]
    for term in SCALING_TERMS:
        cs = [f["coefficients"][term] for f in fits.values()]
        cells = [f"{fmt(c['estimate'])} {fmt_ci(c['ci_low'], c['ci_high'])} | {fmt_p(c['p'])}" for c in cs]
        lines.append(f"| {term} | {SCALING_TERM_MEANING[term]} | " + " | ".join(cells) + " |")
    lines += ["", "Fit: " + "; ".join(f"{SCALING_RESPONSES[k]} R² {fmt(f['r2'], '.3f')}, residual SD {fmt(f['sigma'])}"
                                      for k, f in fits.items()) + "."]
    return lines


def _seed_table(report: dict) -> list[str]:
    """Per N: each seed's final reward and curve mean, one-hot and STE, beside their mean ± std."""
    seeds = report["options"]["seeds"]
    shown = ", ".join(map(str, seeds))
    head, rule = ["N"], ["---:"]
    for key in SCALING_RESPONSES:
        for e in ("ohe", "ste"):
            head += [f"{'final' if key == 'final' else 'curve mean'}, {SCALING_ENC[e]}: seeds {shown}", "mean ± std"]
            rule += ["---:", "---:"]
    head.append("gap STE − one-hot of the means: final / curve mean")
    rule.append("---:")
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join(rule) + " |"]
    for n, r in report["per_n"].items():
        row = [n]
        for key, groups in (("final", r["groups"]), ("curve_mean", r["curve_mean"])):
            for e in ("ohe", "ste"):
                row += [", ".join(fmt(v) for v in r["per_seed"][key][e]), stats_cell(groups[e])]
        a = report["advantage"].get(n)
        row.append(f"{fmt(a['final'], '+.1f')} / {fmt(a['curve_mean'], '+.1f')}" if a else "–")
        lines.append("| " + " | ".join(row) + " |")
    return lines


def _spread_line(report: dict) -> str:
    """Where OLS's one residual spread is strained: each response's widest (N, encoding) cell vs the median cell."""
    parts = []
    for key, source in (("final", "groups"), ("curve_mean", "curve_mean")):
        cells = [(g["std"], n, e) for n, r in report["per_n"].items() for e, g in r[source].items() if g.get("std") is not None]
        if cells:
            std, n, e = max(cells)
            parts.append(f"{SCALING_RESPONSES[key]}: widest N = {n} {SCALING_ENC.get(e, e)} (std {fmt(std)}), median cell std "
                         f"{fmt(float(np.median([c[0] for c in cells])))}")
    return ("OLS assumes a gap linear in N and one residual spread for every (N, encoding) cell; the seeds show where "
            "that is strained (" + "; ".join(parts) + "), so the p values are approximate.") if parts else ""


CONFOUND_LABELS = {"robots": "robots per arena", "tasks": "tasks per arena", "arena_side_m": "arena side",
                   "robots_per_100m2": "robot density", "tasks_per_100m2": "task density", "budget": "budget"}


def _confound_lines(confounds: dict) -> list[str]:
    """The table of what else changes with N and the sentence saying what that does to the regression."""
    if not confounds:
        return []
    lines = ["| N | robots per arena (per type) | tasks per arena (per label) | arena side [m] | robots / 100 m² | "
             "tasks / 100 m² | budget [agent-steps] |", "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for n, c in confounds.items():
        lines.append(f"| {n} | {c['robots']} ({', '.join(map(str, c['robots_per_type']))}) | {c['tasks']} "
                     f"({', '.join(map(str, c['tasks_per_label']))}) | {fmt(c['arena_side_m'], '.2f')} | "
                     f"{fmt(c['robots_per_100m2'], '.2f')} | {fmt(c['tasks_per_100m2'], '.2f')} | {c['budget'] / 1e6:g}M |")
    ns = list(confounds)
    growth = {k: _growth([confounds[n][k] for n in ns]) for k in CONFOUND_LABELS}
    grown = [CONFOUND_LABELS[k] for k, g in growth.items() if g == "grows"]
    same = [CONFOUND_LABELS[k] for k, g in growth.items() if g == "same"]
    other = [CONFOUND_LABELS[k] for k, g in growth.items() if g == "changes"]
    said = [f"{', '.join(grown)} grow{'s' * (len(grown) == 1)} with N alongside the number of types"] * bool(grown)
    said += [f"{', '.join(other)} change{'s' * (len(other) == 1)} with N otherwise"] * bool(other)
    said += [f"{', '.join(same)} {'is' if len(same) == 1 else 'are'} the same at every N"] * bool(same)
    verdict = (" So the regression's N slope and interaction measure \"more types with this preset family\", not the "
               "number of types alone.") if grown or other else ""
    return lines + ["", f"Read from the runs' settings (the arena each trained in and its het budget), over N = "
                        f"{', '.join(ns)}: {'; '.join(said)}.{verdict}"]


def scaling_markdown(report: dict | None, link: str) -> list[str]:
    """REPRODUCTION.md's section "Beyond the paper: more robot types" from a type_scaling report.json.

    `report`: the parsed report.json (None: the study has not been run); `link`: the path of its
    report.md as seen from REPRODUCTION.md (e.g. "results/default/type_scaling/report.md"); the
    figure is linked beside it. Returns the section's lines, heading first, ending with a blank line."""
    lines = ["## Beyond the paper: more robot types", ""]
    if report is None:
        return lines + ["`python -m pipelines.type_scaling` has not been run yet.", ""]
    figure = posixpath.join(posixpath.dirname(link), SCALING_FIGURE)
    lines += [f"From [type_scaling]({link}) (het, STE vs one-hot, seeds {','.join(map(str, report['options']['seeds']))}): "
              "every seed beside the means, one regression over every run, and what else changes with N.", "",
              *_seed_table(report), "", "The gap's change with N, one least-squares fit over every run:", "",
              *report.get("summary_lines", []), "", *_coefficient_table(report.get("regression", {})), "",
              *_confound_lines(report.get("confounds", {})), "", f"![STE vs one-hot against N]({figure})"]
    return lines + [""]


def _scaling_figure(ctx: StudyContext, per_n: dict, advantage: dict, regression: dict, encodings) -> str:
    """Every seed's final reward and curve mean against N with the fitted lines of each encoding, and the
    gap of the means per N with the fitted gap."""
    fig, axes = new_figure(3, width=4.4)
    types = [int(n) for n in per_n]
    grid = np.linspace(min(types), max(types), 50)
    for e, color, shift in zip(encodings, ("tab:orange", "tab:blue"), (-0.06, 0.06)):
        for ax, key in zip(axes[:2], SCALING_RESPONSES):
            pts = [(int(n) + shift, v) for n, r in per_n.items() for v in r["per_seed"][key][e] if v is not None]
            if pts:
                ax.plot(*zip(*pts), "o", color=color, alpha=0.7, label=f"{SCALING_ENC.get(e, e)} (each seed)")
            fit = regression.get(key, {})
            if "coefficients" in fit and e in ("ohe", "ste"):
                b = {k: v["estimate"] for k, v in fit["coefficients"].items()}
                d = float(e == "ste")
                ax.plot(grid, b["intercept"] + b["ste"] * d + (b["n"] + b["ste:n"] * d) * grid, "--", color=color,
                        label=f"{SCALING_ENC.get(e, e)} (OLS fit)")
    for ax, key in zip(axes[:2], SCALING_RESPONSES):
        ax.set_title(SCALING_RESPONSES[key])
        ax.set_ylabel("cum. reward / 1000 steps")
    for key, color in zip(SCALING_RESPONSES, ("tab:green", "tab:purple")):
        ns = [int(n) for n in advantage]
        axes[2].plot(ns, [advantage[str(n)][key] for n in ns], "o", color=color,
                     label=f"{SCALING_RESPONSES[key]}: means")
        fit = regression.get(key, {})
        if "coefficients" in fit:
            c = fit["coefficients"]
            axes[2].plot(grid, c["ste"]["estimate"] + c["ste:n"]["estimate"] * grid, "--", color=color, label="OLS fit")
    axes[2].axhline(0, color="k", lw=0.8)
    axes[2].set_title("gap STE − one-hot")
    axes[2].set_ylabel("cum. reward / 1000 steps")
    for ax in axes:
        ax.set_xlabel("robot types N")
        ax.set_xticks(types)
        ax.grid(alpha=0.3)
        legend(ax, fontsize=7)
    return save_figure(fig, ctx.study_dir / SCALING_FIGURE)


def scaling_report(encodings: tuple[str, ...] = ("ohe", "ste")):
    """Beyond the paper: STE vs one-hot as the number of robot types N grows (het from scratch).

    The question "does STE's advantage grow with N?" is answered by one regression over every run
    (reward ~ encoding × N, `regression.interaction_fit`), for the final reward and the curve mean,
    beside every seed's value and what else changes with N (`_scaling_confounds`)."""

    def build(ctx: StudyContext) -> tuple[str, dict]:
        types = ctx.options.types
        lines = header(ctx, "Type scaling: STE vs one-hot as the number of robot types grows (beyond the paper)",
                       "het trained from scratch for N robot types, budget 10M × (N − 1) agent-steps (the paper's 10M "
                       "and 20M, continued), STE vs one-hot (`python -m pipelines.type_scaling`); the arena of each N is "
                       "in \"What else changes with N\" below. The paper's argument (Section III.A: one-hot's gradient "
                       "reaches one weight column per type, STE's all of them) predicts that STE's advantage grows "
                       "with N; here that is the interaction of one regression over every run.")
        per_n, advantage, runs = {}, {}, []
        for t in types:
            finals = {e: values_of(ctx, "het", PRIMARY, types=t, encoding=e) for e in encodings}
            groups = {e: group_stats(finals[e]) for e in encodings}
            end = group_stats(values_of(ctx, "het", SECONDARY, types=t, encoding="ste"))
            threshold = 0.9 * end["mean"] if end.get("n") else None
            speed = {e: speed_values(ctx, "het", threshold, types=t, encoding=e) for e in encodings}
            curve = {e: group_stats(speed[e][0]) for e in encodings}
            reach = {e: [r for r in speed[e][1] if r is not None] for e in encodings}
            tests = {"final": compare_groups(groups["ste"]["values"], groups["ohe"]["values"]),
                     "curve_mean": compare_groups(curve["ste"]["values"], curve["ohe"]["values"]),
                     "reach": speed_test(reach["ste"], reach["ohe"])}
            per_n[str(t)] = {"groups": groups, "curve_mean": curve, "reach": reach, "threshold": threshold,
                             "tests": tests, "per_seed": {"final": finals, "curve_mean": {e: speed[e][0] for e in encodings}}}
            runs += [{"n": t, "encoding": e, "seed": s, "final": f, "curve_mean": c}
                     for e in encodings for s, f, c in zip(ctx.options.seeds, finals[e], speed[e][0])
                     if f is not None or c is not None]
            if groups["ste"].get("n") and groups["ohe"].get("n") and curve["ste"].get("n") and curve["ohe"].get("n"):
                advantage[str(t)] = {
                    "final": groups["ste"]["mean"] - groups["ohe"]["mean"],
                    "final_rel": (groups["ste"]["mean"] - groups["ohe"]["mean"]) / abs(groups["ste"]["mean"] or 1.0),
                    "curve_mean": curve["ste"]["mean"] - curve["ohe"]["mean"],
                    "curve_rel": (curve["ste"]["mean"] - curve["ohe"]["mean"]) / abs(curve["ste"]["mean"] or 1.0)}
        regression = {key: _scaling_fit(runs, key) for key in SCALING_RESPONSES}
        confounds = _scaling_confounds(ctx, types)
        summary = _regression_lines(regression)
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
            r, a = per_n[str(t)], advantage.get(str(t))
            budget = confounds.get(str(t), {}).get("budget")
            lines.append(
                f"| {t} | {f'{budget / 1e6:g}M' if budget else '–'} | {stats_cell(r['groups']['ohe'])} | "
                f"{stats_cell(r['groups']['ste'])} | {fmt_p(r['tests']['final'] and r['tests']['final']['welch_p'])} | "
                f"{stats_cell(r['curve_mean']['ohe'])} | {stats_cell(r['curve_mean']['ste'])} | "
                f"{fmt_p(r['tests']['curve_mean'] and r['tests']['curve_mean']['welch_p'])} | {med(r['reach']['ohe'])} | "
                f"{med(r['reach']['ste'])} | {fmt_p(r['tests']['reach'] and r['tests']['reach']['p'])} | "
                f"{(fmt(100 * a['final_rel'], '.1f') + '% / ' + fmt(100 * a['curve_rel'], '.1f') + '%') if a else '–'} |")
        data = {"primary": PRIMARY, "encodings": list(encodings), "per_n": per_n, "advantage": advantage,
                "runs": runs, "regression": regression, "confounds": confounds, "summary_lines": summary}
        view = {"options": {"seeds": list(ctx.options.seeds)}, **data}
        lines += ["", "## Every seed", "",
                  "Each seed's final evaluation reward and training-curve mean (cum. reward / 1000 steps), in seed "
                  "order (– : no run), beside the mean ± std over seeds.", "", *_seed_table(view), "",
                  "## How the STE − one-hot gap changes with N: one regression over every run", "",
                  "Ordinary least squares over every run, y ~ 1 + STE + N + STE × N (STE = 1 for STE, 0 for one-hot; N "
                  "the number of types), once with y the final evaluation reward and once the training-curve mean. The "
                  "STE × N coefficient is how much the STE − one-hot gap changes per added type; t-tests and CIs use "
                  "the residual df.", "", *summary, "", *_coefficient_table(regression), "", _spread_line(view), "",
                  "## What else changes with N", "", *_confound_lines(confounds), ""]
        name = _scaling_figure(ctx, per_n, advantage, regression, encodings)
        lines += [img(name, "STE vs one-hot against the number of types"), "",
                  "Points: each seed (one-hot left, STE right of each N); dashed: the OLS fit of each encoding and of "
                  "their gap.", ""]
        return "\n".join(lines), data
    return build
