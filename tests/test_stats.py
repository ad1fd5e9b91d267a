"""warp_het.studies.stats: summaries, t-tests, effect sizes, IQM, stratified bootstrap, P(improvement)."""

import math

import numpy as np
import pytest
from scipy import stats as sps

from warp_het.studies import stats as S

A = [1.0, 2.0, 3.0, 4.0, 5.0]
B = [2.0, 4.0, 6.0, 8.0, 10.0]


# ----------------------------------------------------------------------------- summary


def test_summary_hand_computed():
    s = S.summary(A)
    # mean = 15/5 = 3; squared deviations 4+1+0+1+4 = 10 -> var = 10/4 = 2.5, std = sqrt(2.5)
    assert s["n"] == 5
    assert s["mean"] == pytest.approx(3.0)
    assert s["std"] == pytest.approx(1.5811388300841898)  # sqrt(2.5)
    assert s["sem"] == pytest.approx(0.7071067811865476)  # sqrt(2.5)/sqrt(5) = sqrt(0.5)
    # t_{0.975, df=4} = 2.7764451 (t table: 2.776); half width = 2.7764451 * 0.7071068 = 1.9632432
    assert s["ci_low"] == pytest.approx(3.0 - 1.9632432, abs=1e-6)
    assert s["ci_high"] == pytest.approx(3.0 + 1.9632432, abs=1e-6)


@pytest.mark.parametrize("confidence", [0.8, 0.9, 0.95, 0.99])
def test_summary_matches_scipy_t_interval(confidence):
    x = np.random.default_rng(1).normal(50.0, 7.0, size=7)
    s = S.summary(x, confidence=confidence)
    lo, hi = sps.t.interval(confidence, len(x) - 1, loc=np.mean(x), scale=sps.sem(x))
    assert s["mean"] == pytest.approx(np.mean(x))
    assert s["std"] == pytest.approx(np.std(x, ddof=1))
    assert s["sem"] == pytest.approx(sps.sem(x))
    assert s["ci_low"] == pytest.approx(lo)
    assert s["ci_high"] == pytest.approx(hi)


def test_summary_paper_table_iii_ci_consistency():
    # Paper Table III, Signed Type 2-type: mean 182.9, SD 5.8, n = 7 -> reported CI (177.4, 188.3).
    # Any sample with that mean/SD must reproduce the interval: 182.9 -/+ 2.4469 * 5.8 / sqrt(7).
    z = np.array([-3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0])
    x = 182.9 + 5.8 * z / np.std(z, ddof=1)
    s = S.summary(x)
    assert s["std"] == pytest.approx(5.8)
    assert s["ci_low"] == pytest.approx(177.54, abs=0.01)  # paper rounds to 177.4
    assert s["ci_high"] == pytest.approx(188.26, abs=0.01)  # paper: 188.3


def test_summary_constant_values_zero_width():
    s = S.summary([4.0, 4.0, 4.0])
    assert s["std"] == 0.0 and s["ci_low"] == 4.0 and s["ci_high"] == 4.0


# ----------------------------------------------------------------------------- t-test / effect sizes


def test_t_test_hand_computed():
    r = S.t_test(A, B)
    # mean(A) = 3, var(A) = 2.5; mean(B) = 6, var(B) = 40/4 = 10; diff = -3
    assert r["mean_diff"] == pytest.approx(-3.0)
    # Student: s_p^2 = (4*2.5 + 4*10)/8 = 6.25, s_p = 2.5; se = 2.5*sqrt(2/5) = sqrt(2.5);
    # t = -3/sqrt(2.5) = -sqrt(3.6) = -1.8973666, df = 8
    assert r["student_t"] == pytest.approx(-1.8973665961010275)
    assert r["df_student"] == 8.0
    # Welch: se^2 = 2.5/5 + 10/5 = 2.5 -> same t; df = 2.5^2 / (0.5^2/4 + 2^2/4) = 6.25/1.0625 = 5.8823529
    assert r["welch_t"] == pytest.approx(-1.8973665961010275)
    assert r["df_welch"] == pytest.approx(100.0 / 17.0)
    # Cohen's d = -3 / s_p = -3 / 2.5 = -1.2
    assert r["cohens_d"] == pytest.approx(-1.2)
    # Hedges: J(8) = Gamma(4) / (sqrt(4) * Gamma(3.5)) = 6 / (2 * 15*sqrt(pi)/8) = 0.9027033; g = -1.2 * J
    assert r["hedges_g"] == pytest.approx(-1.2 * 0.9027033336764099)
    # p-values: two-sided tail of t(8) and t(5.88) at 1.8974 (checked against scipy below)
    assert r["student_p"] == pytest.approx(0.09434977284243762)
    assert r["welch_p"] == pytest.approx(0.10753119493062728)


def test_hedges_correction_close_to_approximation():
    for df in [2, 5, 8, 12, 40, 200]:
        assert S.hedges_correction(df) == pytest.approx(1.0 - 3.0 / (4.0 * df - 1.0), abs=2e-3 if df > 2 else 0.02)
    assert S.hedges_correction(8) == pytest.approx(0.9027033336764099)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("sizes", [(7, 7), (5, 9), (2, 3), (12, 4)])
def test_t_test_matches_scipy(seed, sizes):
    rng = np.random.default_rng(seed)
    a = rng.normal(10.0, 3.0, size=sizes[0])
    b = rng.normal(12.0, 1.0 + seed, size=sizes[1])
    r = S.t_test(a, b)
    st = sps.ttest_ind(a, b, equal_var=True)
    we = sps.ttest_ind(a, b, equal_var=False)
    assert r["student_t"] == pytest.approx(st.statistic, rel=1e-10)
    assert r["student_p"] == pytest.approx(st.pvalue, rel=1e-8)
    assert r["df_student"] == pytest.approx(st.df)
    assert r["welch_t"] == pytest.approx(we.statistic, rel=1e-10)
    assert r["welch_p"] == pytest.approx(we.pvalue, rel=1e-8)
    assert r["df_welch"] == pytest.approx(we.df, rel=1e-10)
    na, nb = len(a), len(b)
    sp = math.sqrt(((na - 1) * np.var(a, ddof=1) + (nb - 1) * np.var(b, ddof=1)) / (na + nb - 2))
    assert r["cohens_d"] == pytest.approx((np.mean(a) - np.mean(b)) / sp)
    assert r["mean_diff"] == pytest.approx(np.mean(a) - np.mean(b))


def test_t_test_sign_convention_and_antisymmetry():
    ab, ba = S.t_test(A, B), S.t_test(B, A)
    for key in ["mean_diff", "student_t", "welch_t", "cohens_d", "hedges_g"]:
        assert ab[key] == pytest.approx(-ba[key])
    for key in ["student_p", "welch_p", "df_student", "df_welch"]:
        assert ab[key] == pytest.approx(ba[key])


def test_t_test_zero_variance_groups():
    # Paper's 3-type "No Type" runs are all ~0 (SD 0.0): one constant group keeps everything finite,
    # and Welch's df reduces to n_other - 1.
    ste = [92.0, 85.0, 95.0, 90.0, 99.0, 93.0, 92.8]
    zero = [0.0] * 7
    r = S.t_test(ste, zero)
    assert np.isfinite(r["student_t"]) and np.isfinite(r["welch_t"]) and np.isfinite(r["cohens_d"])
    assert r["df_welch"] == pytest.approx(6.0)
    assert r["welch_p"] == pytest.approx(sps.ttest_ind(ste, zero, equal_var=False).pvalue)
    # Both constant and different: t = +-inf, p = 0 (scipy's convention); equal: NaN.
    r = S.t_test([1.0, 1.0, 1.0], [2.0, 2.0, 2.0])
    assert r["student_t"] == -math.inf and r["student_p"] == 0.0
    assert r["welch_t"] == -math.inf and r["welch_p"] == 0.0
    assert r["cohens_d"] == -math.inf
    r = S.t_test([1.0, 1.0], [1.0, 1.0, 1.0])
    assert math.isnan(r["student_t"]) and math.isnan(r["student_p"]) and math.isnan(r["cohens_d"])


# ----------------------------------------------------------------------------- IQM


def test_iqm_known_arrays():
    # 0..99: cut int(0.25*100) = 25 from each end -> mean of 25..74 = (25 + 74)/2 = 49.5
    assert S.iqm(np.arange(100)) == pytest.approx(49.5)
    # sorted [1..7, 100], n = 8 -> cut 2 each end -> mean(3, 4, 5, 6) = 4.5 (outlier ignored)
    assert S.iqm([1, 2, 3, 4, 100, 5, 6, 7]) == pytest.approx(4.5)
    # n = 3: int(0.75) = 0 values cut -> plain mean
    assert S.iqm([1.0, 2.0, 9.0]) == pytest.approx(4.0)
    # 2-D [runs, tasks] is pooled: values 0..11 -> cut 3 each end -> mean(3..8) = 5.5
    assert S.iqm(np.arange(12.0).reshape(4, 3)) == pytest.approx(5.5)


@pytest.mark.parametrize("n", [1, 4, 7, 10, 33])
def test_iqm_matches_trim_mean(n):
    x = np.random.default_rng(n).standard_cauchy(n)
    assert S.iqm(x) == pytest.approx(sps.trim_mean(x, 0.25))


# ----------------------------------------------------------------------------- stratified bootstrap


def _scores(runs, tasks=3, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(loc=np.arange(tasks) * 2.0, scale=1.0, size=(runs, tasks))


def test_bootstrap_point_equals_iqm_and_contains_point():
    x = _scores(10)
    point, low, high = S.stratified_bootstrap_ci(x, reps=2000, seed=0)
    assert point == S.iqm(x)
    assert low <= point <= high
    assert low < high


def test_bootstrap_deterministic_given_seed():
    x = _scores(8)
    assert S.stratified_bootstrap_ci(x, seed=3) == S.stratified_bootstrap_ci(x, seed=3)
    assert S.stratified_bootstrap_ci(x, seed=3) != S.stratified_bootstrap_ci(x, seed=4)


def test_bootstrap_width_shrinks_with_more_runs():
    widths = []
    for runs in [5, 20, 100]:
        _, low, high = S.stratified_bootstrap_ci(_scores(runs, seed=runs), reps=1000, seed=0)
        widths.append(high - low)
    assert widths[0] > widths[1] > widths[2] > 0


def test_bootstrap_width_grows_with_confidence():
    x = _scores(10)
    w = [np.subtract(*S.stratified_bootstrap_ci(x, confidence=c)[2:0:-1]) for c in [0.5, 0.9, 0.99]]
    assert w[0] < w[1] < w[2]


def test_bootstrap_is_stratified_by_task():
    # Runs are resampled only within their own column, and every replicate keeps the shape.
    x = np.array([[0.0, 100.0], [1.0, 101.0], [2.0, 102.0]])
    seen = []

    def stat(m):
        assert m.shape == (3, 2)
        assert set(m[:, 0]) <= {0.0, 1.0, 2.0} and set(m[:, 1]) <= {100.0, 101.0, 102.0}
        seen.append(1)
        return float(np.mean(m))

    S.stratified_bootstrap_ci(x, statistic=stat, reps=50)
    assert len(seen) == 51  # point + 50 replicates
    # Constant-within-task columns: a stratified mean never changes, a pooled resample would.
    c = np.array([[0.0, 10.0]] * 6)
    assert S.stratified_bootstrap_ci(c, statistic=np.mean) == (5.0, 5.0, 5.0)


def test_bootstrap_fast_paths_equal_generic_path():
    x = _scores(9)
    assert S.stratified_bootstrap_ci(x, statistic=S.iqm, reps=300) == pytest.approx(
        S.stratified_bootstrap_ci(x, statistic=lambda m: S.iqm(m), reps=300)
    )
    assert S.stratified_bootstrap_ci(x, statistic=np.mean, reps=300) == pytest.approx(
        S.stratified_bootstrap_ci(x, statistic=lambda m: float(np.mean(m)), reps=300)
    )


def test_bootstrap_1d_input():
    v = np.random.default_rng(2).normal(size=7)
    one = S.stratified_bootstrap_ci(v, reps=500)
    assert one == S.stratified_bootstrap_ci(v[:, None], reps=500)
    seen_ndim = []
    S.stratified_bootstrap_ci(v, statistic=lambda m: seen_ndim.append(m.ndim) or 0.0, reps=3)
    assert seen_ndim == [1, 1, 1, 1]


def test_bootstrap_one_task_is_the_plain_percentile_bootstrap():
    # One task: the runs resampled with replacement, reps x n draws of default_rng(seed), percentiles.
    v = np.array([180.1, 185.2, 176.3, 190.0, 182.4, 181.7, 184.6])
    idx = np.random.default_rng(0).integers(0, 7, size=(2000, 7))
    reference = np.percentile(sps.trim_mean(v[idx], 0.25, axis=1), [2.5, 97.5])
    point, low, high = S.stratified_bootstrap_ci(v)
    assert point == pytest.approx(sps.trim_mean(v, 0.25))
    assert (low, high) == pytest.approx(tuple(reference), rel=1e-12)


# ----------------------------------------------------------------------------- probability of improvement


def test_poi_identical_separated_ties():
    x = np.random.default_rng(0).normal(size=(7, 2))
    assert S.probability_of_improvement(x, x) == pytest.approx(0.5)
    assert S.probability_of_improvement(x + 100.0, x) == 1.0
    assert S.probability_of_improvement(x, x + 100.0) == 0.0
    assert S.probability_of_improvement([3.0, 3.0, 3.0], [3.0, 3.0]) == 0.5


def test_poi_hand_computed():
    # x = [3, 4], y = [1, 3]: pairs (3>1)=1, (3=3)=1/2, (4>1)=1, (4>3)=1 -> 3.5/4 = 0.875
    assert S.probability_of_improvement([3.0, 4.0], [1.0, 3.0]) == pytest.approx(0.875)
    # x = [1, 2, 3], y = [2, 2]: 0 + 0 + 1/2 + 1/2 + 1 + 1 = 3 over 6 pairs -> 0.5
    assert S.probability_of_improvement([1.0, 2.0, 3.0], [2.0, 2.0]) == pytest.approx(0.5)
    # averaged over tasks: task 0 fully better (1.0), task 1 fully worse (0.0) -> 0.5
    assert S.probability_of_improvement([[5.0, 0.0], [6.0, 1.0]], [[1.0, 8.0], [2.0, 9.0]]) == pytest.approx(0.5)


@pytest.mark.parametrize("seed", range(4))
def test_poi_matches_mann_whitney(seed):
    rng = np.random.default_rng(seed)
    x, y = rng.integers(0, 5, size=(6, 3)), rng.integers(0, 5, size=(9, 3))  # integer -> many ties
    expected = np.mean(
        [sps.mannwhitneyu(x[:, m], y[:, m]).statistic / (6 * 9) for m in range(3)]
    )
    assert S.probability_of_improvement(x, y) == pytest.approx(expected)
    assert S.probability_of_improvement(x, y) + S.probability_of_improvement(y, x) == pytest.approx(1.0)


def test_poi_ci():
    rng = np.random.default_rng(5)
    x, y = rng.normal(1.0, 1.0, size=(8, 2)), rng.normal(0.0, 1.0, size=(10, 2))
    point, low, high = S.probability_of_improvement_ci(x, y, reps=1000, seed=1)
    assert point == S.probability_of_improvement(x, y)
    assert 0.0 <= low <= point <= high <= 1.0 and low < high
    assert S.probability_of_improvement_ci(x, y, reps=1000, seed=1) == (point, low, high)
    assert S.probability_of_improvement_ci(x + 100.0, y, reps=200) == (1.0, 1.0, 1.0)


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: S.summary([1.0]), "values"),
        (lambda: S.summary([]), "values"),
        (lambda: S.summary([1.0, math.nan]), "values"),
        (lambda: S.summary([1.0, math.inf]), "values"),
        (lambda: S.summary([[1.0, 2.0]]), "values"),
        (lambda: S.summary(["a", "b"]), "values"),
        (lambda: S.summary([1.0, 2.0], confidence=1.0), "confidence"),
        (lambda: S.t_test([1.0], [1.0, 2.0]), "a"),
        (lambda: S.t_test([1.0, 2.0], [3.0]), "b"),
        (lambda: S.t_test([1.0, 2.0], [3.0, math.nan]), "b"),
        (lambda: S.t_test([], [1.0, 2.0]), "a"),
        (lambda: S.hedges_correction(1.0), "df"),
        (lambda: S.iqm([]), "values"),
        (lambda: S.iqm([1.0, math.nan]), "values"),
        (lambda: S.stratified_bootstrap_ci([1.0]), "scores"),
        (lambda: S.stratified_bootstrap_ci(np.zeros((0, 3))), "scores"),
        (lambda: S.stratified_bootstrap_ci(np.zeros((2, 2, 2))), "scores"),
        (lambda: S.stratified_bootstrap_ci([1.0, 2.0], reps=0), "reps"),
        (lambda: S.stratified_bootstrap_ci([1.0, 2.0], confidence=0.0), "confidence"),
        (lambda: S.stratified_bootstrap_ci([1.0, 2.0], statistic=3), "statistic"),
        (lambda: S.probability_of_improvement([], [1.0]), "x"),
        (lambda: S.probability_of_improvement([1.0], [math.inf]), "y"),
        (lambda: S.probability_of_improvement(np.zeros((3, 2)), np.zeros((3, 3))), "tasks"),
        (lambda: S.probability_of_improvement_ci([1.0], [1.0, 2.0]), "x"),
        (lambda: S.probability_of_improvement_ci([1.0, 2.0], [1.0, 2.0], reps=-1), "reps"),
    ],
)
def test_validation_errors(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_module_imports_no_warp_or_torch():
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(S))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module.split(".")[0])
    assert names <= {"__future__", "math", "warnings", "collections", "typing", "numpy", "scipy"}
