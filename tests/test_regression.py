"""`warp_het.studies.regression` against hand computations and scipy, and the type-scaling report built on it."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from warp_het.sim.presets import by_types
from warp_het.studies.cells import scaling_steps
from warp_het.studies.regression import INTERACTION_TERMS, interaction_design, interaction_fit, ols
from warp_het.studies.reports.scaling import SCALING_TERMS, scaling_markdown

ROOT = Path(__file__).resolve().parent.parent
SCALING_JSON = ROOT / "results" / "default" / "type_scaling" / "report.json"


def test_exact_fit_recovers_the_coefficients_with_zero_error():
    n = np.array([2, 3, 4, 5, 6] * 2, float)
    ste = np.repeat([0.0, 1.0], 5)
    y = 2.0 + 3.0 * ste + 0.5 * n - 1.5 * ste * n
    fit = interaction_fit(ste, n, y)
    assert list(fit["coefficients"]) == list(INTERACTION_TERMS)
    got = [fit["coefficients"][k]["estimate"] for k in INTERACTION_TERMS]
    assert got == pytest.approx([2.0, 3.0, 0.5, -1.5], abs=1e-12)
    assert fit["n"] == 10 and fit["df"] == 6 and fit["rss"] == pytest.approx(0.0, abs=1e-20)
    assert fit["r2"] == pytest.approx(1.0)
    for c in fit["coefficients"].values():
        assert c["se"] < 1e-12 and c["ci_low"] == pytest.approx(c["estimate"]) == pytest.approx(c["ci_high"])


def test_one_predictor_matches_linregress():
    rng = np.random.default_rng(7)
    x = rng.uniform(0.0, 10.0, 23)
    y = 1.7 - 0.8 * x + rng.normal(0.0, 2.0, 23)
    fit = ols(np.column_stack([np.ones_like(x), x]), y, names=("a", "b"))
    ref = sps.linregress(x, y)
    a, b = fit["coefficients"]["a"], fit["coefficients"]["b"]
    assert b["estimate"] == pytest.approx(ref.slope, rel=1e-12)
    assert a["estimate"] == pytest.approx(ref.intercept, rel=1e-12)
    assert b["se"] == pytest.approx(ref.stderr, rel=1e-10)
    assert a["se"] == pytest.approx(ref.intercept_stderr, rel=1e-10)
    assert b["p"] == pytest.approx(ref.pvalue, rel=1e-8)
    assert fit["r2"] == pytest.approx(ref.rvalue ** 2, rel=1e-12) and fit["df"] == 21
    half = sps.t.ppf(0.975, 21) * ref.stderr
    assert (b["ci_low"], b["ci_high"]) == pytest.approx((ref.slope - half, ref.slope + half), rel=1e-10)
    wide = ols(np.column_stack([np.ones_like(x), x]), y, confidence=0.99)["coefficients"]["x1"]
    assert wide["ci_high"] - wide["ci_low"] == pytest.approx(2 * sps.t.ppf(0.995, 21) * ref.stderr, rel=1e-10)


def test_interaction_is_the_difference_of_the_two_groups_slopes_by_hand():
    """With a 0/1 indicator and its interaction the fit is the two groups' own lines; the interaction's
    variance is the pooled residual variance times 1/Sxx of each group."""
    rng = np.random.default_rng(3)
    x0, x1 = np.array([2, 2, 3, 3, 4, 5, 6], float), np.array([2, 3, 3, 4, 5, 5, 6, 6], float)
    y0 = 900 - 150 * x0 + rng.normal(0, 30, x0.size)
    y1 = 950 - 40 * x1 + rng.normal(0, 30, x1.size)
    fit = interaction_fit(np.r_[np.zeros(x0.size), np.ones(x1.size)], np.r_[x0, x1], np.r_[y0, y1])
    c = fit["coefficients"]

    def line(x, y):
        sxx = float(np.sum((x - x.mean()) ** 2))
        slope = float(np.sum((x - x.mean()) * (y - y.mean()))) / sxx
        intercept = y.mean() - slope * x.mean()
        return slope, intercept, float(np.sum((y - intercept - slope * x) ** 2)), sxx
    s0, i0, rss0, sxx0 = line(x0, y0)
    s1, i1, rss1, sxx1 = line(x1, y1)
    df = x0.size + x1.size - 4
    se = math.sqrt((rss0 + rss1) / df * (1 / sxx0 + 1 / sxx1))
    assert c["intercept"]["estimate"] == pytest.approx(i0) and c["x"]["estimate"] == pytest.approx(s0)
    assert c["indicator"]["estimate"] == pytest.approx(i1 - i0)
    assert c["indicator:x"]["estimate"] == pytest.approx(s1 - s0)
    assert fit["df"] == df and fit["rss"] == pytest.approx(rss0 + rss1)
    assert c["indicator:x"]["se"] == pytest.approx(se)
    t = (s1 - s0) / se
    assert c["indicator:x"]["t"] == pytest.approx(t)
    assert c["indicator:x"]["p"] == pytest.approx(2 * sps.t.sf(abs(t), df))
    assert c["indicator:x"]["ci_low"] == pytest.approx(s1 - s0 - sps.t.ppf(0.975, df) * se)


def test_design_columns():
    d = interaction_design([0, 1, 1], [2, 3, 4])
    assert d.tolist() == [[1, 0, 2, 0], [1, 1, 3, 3], [1, 1, 4, 4]]


@pytest.mark.parametrize("design, response, kwargs, message", [
    (np.ones((3, 4)), np.ones(3), {}, "needs more rows than coefficients"),
    (np.ones((4, 4)), np.ones(4), {}, "got 4 rows for 4 coefficients"),
    (np.ones((5, 2)), np.ones(4), {}, "response: has 4 values but design has 5 rows"),
    (np.ones(5), np.ones(5), {}, "design: expected a 2-D array"),
    (np.ones((5, 2)), [1, 2, np.nan, 4, 5], {}, "response: contains non-finite"),
    (np.ones((5, 2)), np.arange(5.0), {}, "linearly dependent (rank 1)"),
    (np.c_[np.ones(5), np.arange(5.0)], np.arange(5.0), {"names": ("a",)}, "names: need 2 distinct names"),
    (np.c_[np.ones(5), np.arange(5.0)], np.arange(5.0), {"confidence": 1.0}, "confidence: must be a number in (0, 1)"),
    (np.empty((0, 2)), np.empty(0), {}, "design: is empty"),
    ([["a", "b"]], [1], {}, "design: could not convert"),
])
def test_bad_input_is_named(design, response, kwargs, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        ols(design, response, **kwargs)


def test_bad_interaction_input_is_named():
    with pytest.raises(ValueError, match="indicator: must be 0 or 1 in every row, got \\[0.0, 2.0\\]"):
        interaction_design([0, 2], [1, 2])
    with pytest.raises(ValueError, match="need one value each per row, got 2 and 3"):
        interaction_design([0, 1], [1, 2, 3])
    with pytest.raises(ValueError, match="linearly dependent"):  # one encoding only: no gap to estimate
        interaction_fit([1, 1, 1, 1, 1], [2, 3, 4, 5, 6], [5, 4, 3, 2, 0])


@pytest.fixture(scope="module")
def scaling():
    return json.loads(SCALING_JSON.read_text())


def test_committed_regression_is_the_two_encodings_own_lines(scaling):
    """The committed report's interaction is STE's slope minus one-hot's, fitted on every run apart."""
    runs = scaling["runs"]
    assert len(runs) == len(scaling["cells"]) == sum(1 for c in scaling["cells"].values() if c["available"])
    for key in ("final", "curve_mean"):
        fit = scaling["regression"][key]
        slopes = {}
        for e in ("ohe", "ste"):
            n = [r["n"] for r in runs if r["encoding"] == e]
            slopes[e] = sps.linregress(n, [r[key] for r in runs if r["encoding"] == e]).slope
        c = fit["coefficients"]["ste:n"]
        assert list(fit["coefficients"]) == list(SCALING_TERMS) and fit["n"] == len(runs) and fit["df"] == len(runs) - 4
        assert c["estimate"] == pytest.approx(slopes["ste"] - slopes["ohe"], rel=1e-9)
        assert fit["coefficients"]["n"]["estimate"] == pytest.approx(slopes["ohe"], rel=1e-9)
        assert c["ci_low"] < c["estimate"] < c["ci_high"] and 0.0 <= c["p"] <= 1.0


def test_committed_seed_values_and_confounds(scaling):
    """Every seed's value is the run's; the confounds are what the presets and the budget rule say."""
    for n, r in scaling["per_n"].items():
        for e in ("ohe", "ste"):
            assert r["per_seed"]["final"][e] == [next(x["final"] for x in scaling["runs"] if x["n"] == int(n)
                                                      and x["encoding"] == e and x["seed"] == s)
                                                 for s in scaling["options"]["seeds"]]
            assert np.mean(r["per_seed"]["final"][e]) == pytest.approx(r["groups"][e]["mean"])
        cfg, c = by_types(int(n)), scaling["confounds"][n]
        assert (c["robots"], c["tasks"], c["budget"]) == (cfg.robot_count, cfg.task_count, scaling_steps(int(n)))
        assert c["arena_side_m"] == pytest.approx(cfg.arena_size)
    assert [c["robots"] for c in scaling["confounds"].values()] == [12, 12, 16, 20, 24]
    assert [c["tasks"] for c in scaling["confounds"].values()] == [50, 60, 80, 100, 120]
    assert [c["arena_side_m"] for c in scaling["confounds"].values()] == pytest.approx(
        [20.0] + [20.0 * math.sqrt(n / 3) for n in (3, 4, 5, 6)])
    assert [c["budget"] for c in scaling["confounds"].values()] == [(n - 1) * 10_000_000 for n in range(2, 7)]
    assert "trend" not in scaling and not any("Spearman" in line for line in scaling["summary_lines"])


def test_scaling_markdown_renders_seeds_regression_confounds_and_figure(scaling):
    lines = scaling_markdown(scaling, "results/default/type_scaling/report.md")
    text = "\n".join(lines)
    assert lines[0] == "## Beyond the paper: more robot types" and lines[-1] == ""
    assert "[type_scaling](results/default/type_scaling/report.md)" in text
    assert "![STE vs one-hot against N](results/default/type_scaling/type_scaling.png)" in text
    rows = [line for line in lines if line.startswith("| ") and line.split("|")[1].strip().isdigit()]
    four = next(r for r in rows if r.split("|")[1].strip() == "4")
    assert ", ".join(f"{v:.1f}" for v in scaling["per_n"]["4"]["per_seed"]["final"]["ohe"]) in four
    assert all(line in lines for line in scaling["summary_lines"])
    c = scaling["regression"]["final"]["coefficients"]["ste:n"]
    assert f"the STE − one-hot gap changes by {c['estimate']:+.1f} cum. reward / 1000 steps per added type" in text
    assert f"95% CI {c['ci_low']:.1f} to {c['ci_high']:.1f}" in text
    assert "\"more types with this preset family\", not the number of types alone" in text
    assert "| 6 | 24 (4, 4, 4, 4, 4, 4) | 120 (20, 20, 20, 20, 20, 20) | 28.28 |" in text
    assert scaling_markdown(None, "x/report.md")[2] == "`python -m pipelines.type_scaling` has not been run yet."
