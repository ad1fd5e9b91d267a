"""The paper's numbers (Section V, Tables III–VI, Fig. 4 and 7), transcribed, and the definitions our reports use beside them."""

from __future__ import annotations

ENC_NAMES = {"none": "No Type", "ohe": "One Hot", "ste": "Signed Type", "ohe_centered": "Centred One Hot",
             "ohe_scaled": "Scaled One Hot"}
"""Display names of the encodings (warp_het.sim.config.ENCODINGS); the last two are our ablations."""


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
ROW_KEYS = ("right A", "right B", "right C", "wrong A", "wrong B", "wrong C", "delay A", "delay B", "delay C",
             "waiting A", "waiting B", "waiting C", "task completion", "cumulative reward")


def _paper_row(right, wrong, delay, waiting, completion, reward) -> dict:
    return dict(zip(ROW_KEYS, (*right, *wrong, *delay, *waiting, completion, reward)))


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
    "last training iterations, at least one episode long (`final_train`). *Paper*: Tables III/IV and Fig. 4d/h are the final cumulative reward "
    "of ML-Agents training (12 robots, their Unity scene); Tables V/VI are one 1000-step evaluation of the best run. "
    "The worlds differ (ours is a 2-D Warp abstraction, docs/DESIGN.md §2), so absolute values are not expected to match; "
    "the comparisons (which encoding wins, by how much relative to the spread, what fine-tuning does) are what is "
    "reproduced. Interaction delay and waiting: ours in seconds (steps × dt); the paper's Table V/VI delay unit is "
    "not stated (its text says steps; its waiting times are in seconds).")

