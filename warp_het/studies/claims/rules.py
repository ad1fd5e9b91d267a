"""The registered tests of the paper's claims: what each test computes, its threshold, whether it
decides the verdict, and when it was fixed — the file a referee reads before the results.

Every claim (`CLAIM_TEXTS`) quotes the paper's own sentences; every test (`RULES`) names its
statistic, its threshold and the date and commit at which it was fixed, and says which data
existed by then. `HISTORY` lists how the tests changed; REPRODUCTION.md renders both
("Registered tests", "How the tests changed"). The rules as fixed on `REGISTERED` are the rules
for every run committed after it (the paper-scale grid under the new grid rule included); a later
change is appended to `HISTORY`, never edited into an earlier entry.

Conventions of every test (`warp_het.studies.claims.verdicts`):
- α = `reports.groups.ALPHA` (0.05) after Holm's step-down correction within a family: the deciding tests of one claim in
  one world (each type setup's test is one hypothesis). Raw and adjusted p are shown side by side.
- Two-sided p with the direction checked, unless a test says one-sided.
- Rank and spread tests take exact permutation p-values over every split of the runs (never the
  normal approximation). A test whose smallest attainable p at its n is not below α "cannot be
  decided at n = …": it is shown and left out of the verdict.
- A test whose runs are not all finished reads "interim" and gives no verdict.
"""

from __future__ import annotations

from dataclasses import dataclass

REGISTERED = ("2026-12-19", "f1a80ab")
"""When the present rules were fixed (f1a80ab, 2026-12-19 00:16 UTC; labelled 2026-12-18 until
2026-12-25, see `HISTORY`): after every run summary committed so far existed (the default world's
whole grid; the paper_scale world's compare_encodings and 14 of 40 curriculum runs). Nothing here
is pre-registered for those runs; it is for every run after it."""

REPLICATION_SEEDS = tuple(range(7, 14))
"""The default world's registered replication (issue 38, 2026-12-25): its paper grid again on seeds
7–13, which no rule has seen, results under results/replication/default/. It is judged by these
rules as they stand at the commit it starts from (this file, `verdicts`, `outcomes`, `encoding`,
`curriculum` and `studies.stats`); no rule was changed for it. Seeds 0–6 keep their verdicts."""

FIRST_RULES = ("2026-12-14", "4b1c985")
"""The first rules (one test per claim), committed before any study had run."""
GRID_RULES = ("2026-12-16", "2536cc4")
"""Rows added after the first grid's results (7104634, 2026-12-14) had been read."""


@dataclass(frozen=True)
class ClaimText:
    key: str
    title: str
    study: str
    quotes: tuple[tuple[str, str], ...]
    """(where in the paper, its sentence), verbatim."""


@dataclass(frozen=True)
class Rule:
    id: str
    claim: str
    label: str
    statistic: str
    deciding: bool
    since: tuple[str, str]
    """(date, commit) when this test was first fixed in this form (thresholds and Holm: REGISTERED)."""
    seen: str
    """Which results existed when it was fixed."""
    reads: str = ""
    """Which of the claim's sentences this test reads, where a claim quotes more than one."""


_V_A3 = ("V.A.3", "The training curves shown in Fig. 3c and Fig. 3g illustrate faster convergence and higher "
                  "cumulative rewards compared to the baseline methods.")
_V_A4 = ("V.A.4", "In all comparisons, the p-values were below 0.005, confirming that the performance improvements "
                  "of the proposed encoding are statistically significant.")
_III_A = ("III.A", "We empirically compared STE with OHE in our experiments and the results show that STE achieves "
                   "comparable or slightly improved convergence while maintaining stable learning across runs.")
_III_B = ("III.B", "Once heterogeneous-task training converged, we evaluated whether the learned policy could "
                   "generalize to more complex scenarios without architectural modifications. Observing that the "
                   "behaviors transferred to the new environments with minimal disruption, we proceeded to fine-tune "
                   "the policy for the new tasks.")

CLAIM_TEXTS = (
    ClaimText("C1", "STE beats no type encoding, in final reward and in learning speed", "compare_encodings",
              (_V_A3, _V_A4)),
    ClaimText("C2", "STE beats one-hot encoding, in final reward and in learning speed", "compare_encodings",
              (_V_A3, _V_A4, _III_A)),
    ClaimText("C3a", "the het policy transfers to seq", "curriculum_study",
              (_III_B, ("III.B.1", "After confirming that the agents could perform the sequential steps using the "
                                   "transferred policy, we conducted additional fine-tuning."))),
    ClaimText("C3b", "seq fine-tuning refines the transferred policy", "curriculum_study",
              (("III.B.1", "Each configuration was trained for 10 million further steps to allow the agents to "
                           "internalize the sequential workflow, reduce unnecessary movement, and improve temporal "
                           "coordination. This refinement led to more efficient and reliable multi-step execution."),)),
    ClaimText("C3c", "seq-in-seq task completion above het-in-het (Table VI)", "curriculum_study",
              (("V.B.1", "Specifically, there is a 15% increase in correct task interactions, a 13.4% increase in "
                         "task completion rate, and a 15.1% increase in cumulative reward."),
               ("V.B.1", "In particular, correct task interactions increase by 26.7%, task completion rate improves "
                         "by 30%, cumulative reward increases by 15.1%, and incorrect task interactions decrease by "
                         "37.5%, with no significant change in task interaction delay."))),
    ClaimText("C4a", "the het policy transfers to col", "curriculum_study", (_III_B,)),
    ClaimText("C4b", "col fine-tuning refines the transferred policy", "curriculum_study",
              (("V.C", "Additional training was then performed to enable coordinated task execution among multiple "
                       "robots."),)),
    ClaimText("C4c", "col is learned from het, and the earlier robots wait", "curriculum_study",
              (("V.C", "Nevertheless, the robots successfully learned to coordinate and complete the collaborative "
                       "tasks."),
               ("V.C.1", "The average waiting times for Robot_A and Robot_B are 3.7 and 3.2 seconds, respectively, "
                         "while Robot_C, which arrives last, does not experience waiting time."))),
    ClaimText("C5", "col from scratch fails", "scratch_vs_curriculum",
              (("V.D", "The results show that robots failed to learn meaningful collaborative behaviors when trained "
                       "from scratch. Across all runs, cumulative rewards remained close to zero throughout "
                       "training, indicating that the agents were unable to discover effective coordination "
                       "strategies."),)),
    ClaimText("C6", "STE improves task specialization", "compare_encodings",
              (("Abstract", "Experimental results show that STE significantly improves task specialization and "
                            "learning stability compared with baselines."),
               ("V.A.2", "Robots again exhibited comparable numbers of correct and incorrect task interactions, "
                         "indicating weak task specialization."),
               ("V.A.4", "The No Type Encoding configuration appears to produce the lowest number of incorrect "
                         "interactions; however, this occurs because the robots fail to learn meaningful movement "
                         "behaviors and rarely interact with tasks."))),
    ClaimText("C7", "STE improves learning stability", "compare_encodings",
              (("Abstract", "Experimental results show that STE significantly improves task specialization and "
                            "learning stability compared with baselines."),
               ("V.A.3", "Unlike the previous approaches, the training curves exhibit minimal variation among the "
                         "seven runs, indicating stable and robust policy learning."),
               ("V.A.4", "It also exhibits the lowest standard deviation among the valid methods, with values of 5.8 "
                         "and 5.9 for the two-type and three-type configurations, respectively, indicating stable "
                         "learning across runs. Although the three-type configuration with No Type Encoding shows a "
                         "near-zero standard deviation, this occurs because the robots fail to learn meaningful "
                         "behaviors and consistently achieve near-zero rewards; therefore, this result does not "
                         "provide meaningful insight."))),
)

_NONE_SEEN = "none: fixed before any study had run"
_FIRST_SEEN = "the first grid's results (2026-12-14, 7104634), same design, earlier protocol"
_ALL_SEEN = "every run summary committed by then (default world complete; paper_scale v1 C1/C2 and 14/40 curriculum runs)"

RULES = (
    # C1 / C2 -------------------------------------------------------------------------------------
    *[r for base, claim in (("none", "C1"), ("ohe", "C2")) for r in (
        Rule(f"{claim}.final", claim, "final evaluation reward: STE above",
             "Welch t on the seeds' final evaluation rewards, two-sided, STE higher", True, FIRST_RULES, _NONE_SEEN,
             "V.A.3 “higher cumulative rewards”, V.A.4"),
        Rule(f"{claim}.final_train", claim, "the same on the training-curve end (Table III's metric)",
             "Welch t on the seeds' final training rewards, two-sided, STE higher", False, REGISTERED, _ALL_SEEN,
             "Table III's metric; evaluation stays deciding, fixed first"),
        Rule(f"{claim}.curve", claim, "learning speed: training-curve mean over the budget above",
             "Welch t on the seeds' curve means (area under the curve / budget), two-sided, STE higher", True,
             GRID_RULES, _FIRST_SEEN, "V.A.3 “faster convergence”"),
        Rule(f"{claim}.steps", claim, "learning speed: agent-steps to 90% of STE's final training reward fewer",
             "Mann–Whitney U, exact permutation p, two-sided, STE fewer (never reached ranks last)", True, GRID_RULES,
             _FIRST_SEEN, "V.A.3 “faster convergence”"),
    )],
    Rule("C2.comparable", "C2", "III.A's reading: STE's convergence comparable or better (not slower)",
         "holds unless a speed test finds STE slower (raw p < 0.05, STE lower / later)", False, REGISTERED, _ALL_SEEN,
         "III.A “comparable or slightly improved convergence”"),
    # C3 -------------------------------------------------------------------------------------------
    Rule("C3a.a", "C3a", "(a) the transferred π_het completes seq chains above a uniform-random policy",
         "paired t over seeds on full completions, same evaluation arenas, two-sided, π_het higher", True, GRID_RULES,
         _FIRST_SEEN),
    Rule("C3b.b", "C3b", "(b) seq fine-tuning raises seq task completion over the transferred π_het",
         "paired t over seeds on task completion, two-sided, fine-tuned higher", True, GRID_RULES, _FIRST_SEEN),
    Rule("C3b.control", "C3b", "(b′) … and over the compute-matched control (π_het trained as long more in het)",
         "paired t over seeds on task completion, two-sided, fine-tuned higher", True, GRID_RULES, _FIRST_SEEN),
    Rule("C3c.c", "C3c", "(c) seq-in-seq task completion above het-in-het (Table VI)",
         "paired t over seeds on evaluation task completion, two-sided, seq higher", True, FIRST_RULES, _NONE_SEEN),
    # C4 -------------------------------------------------------------------------------------------
    Rule("C4a.a", "C4a", "(a) the transferred π_het completes col tasks above a uniform-random policy",
         "paired t over seeds on full completions, same evaluation arenas, two-sided, π_het higher", True, GRID_RULES,
         _FIRST_SEEN),
    Rule("C4b.b", "C4b", "(b) col fine-tuning raises col task completion over the transferred π_het",
         "paired t over seeds on task completion, two-sided, fine-tuned higher", True, GRID_RULES, _FIRST_SEEN),
    Rule("C4b.control", "C4b", "(b′) … and over the compute-matched control",
         "paired t over seeds on task completion, two-sided, fine-tuned higher", True, GRID_RULES, _FIRST_SEEN),
    Rule("C4c.full", "C4c", "col's full completions above the uniform-random policy's on the same arenas",
         "paired t over seeds, two-sided, col higher", True, REGISTERED, _ALL_SEEN),
    Rule("C4c.reward", "C4c", "col's cumulative reward above the uniform-random policy's on the same arenas",
         "paired t over seeds, two-sided, col higher", True, REGISTERED, _ALL_SEEN),
    Rule("C4c.wait", "C4c", "every earlier type waits (mean waiting per engagement above 0)",
         "one-sample t over seeds, one-sided (mean > 0), one test per earlier type", True, REGISTERED, _ALL_SEEN),
    # C5 -------------------------------------------------------------------------------------------
    Rule("C5.mean", "C5", "curriculum col above col from scratch, and scratch's mean below a quarter of it",
         "Welch t, two-sided, curriculum higher; and mean(scratch) < 0.25 · mean(curriculum)", True, FIRST_RULES,
         _NONE_SEEN),
    Rule("C5.mean_train", "C5", "the same on the training-curve end (Fig. 7's metric)",
         "Welch t, two-sided, curriculum higher; and mean(scratch) < 0.25 · mean(curriculum)", False, REGISTERED,
         _ALL_SEEN),
    Rule("C5.seeds", "C5", "every seed: no scratch run learns something",
         "count of scratch runs with full completions ≥ 1 and ≥ 2 × the random policy's on the same arenas; "
         "holds at 0 (“across all runs”)", True, REGISTERED, _ALL_SEEN),
    # C6 -------------------------------------------------------------------------------------------
    *[Rule(f"C6.{base}", "C6", f"wrong share of all interactions lower than {name}'s",
           "wrong / (right + wrong) per seed in the evaluation; Mann–Whitney U, exact permutation p, one-sided (STE "
           "lower); a seed with no interaction ranks last (it shows no specialization)", True, REGISTERED, _ALL_SEEN)
      for base, name in (("ohe", "one-hot"), ("none", "no encoding"))],
    # C7 -------------------------------------------------------------------------------------------
    *[Rule(f"C7.{what}.{base}", "C7", f"spread over seeds of the {label} smaller than {name}'s",
           "Brown–Forsythe: absolute deviations from each group's median, exact permutation p, one-sided (STE "
           "smaller); scipy.stats.levene(center='median') beside it", base == "ohe", REGISTERED, _ALL_SEEN,
           "V.A.4 “among the valid methods”: no encoding is reported, not deciding (the paper sets its near-zero "
           "spread aside)" if base == "none" else "")
      for what, label in (("final", "final evaluation reward"), ("curve", "training-curve mean"))
      for base, name in (("ohe", "one-hot"), ("none", "no encoding"))],
)
RULE_BY_ID = {r.id: r for r in RULES}


@dataclass(frozen=True)
class Change:
    when: tuple[str, str]
    what: str
    after: str
    verdicts: str = ""


HISTORY = (
    Change(FIRST_RULES, "One test per claim, before any run: C1/C2 STE's final evaluation reward above no encoding "
           "/ one-hot (Welch p < 0.05); C3 seq's task completion above het's (paired p < 0.05); C4 col's 95% CI of "
           "full completions and reward above 0, earlier types wait, the last never does; C5 curriculum above scratch "
           "(Welch) with scratch below a quarter of it.", "no results",
           "first grid (7104634, 2026-12-14): C1 reproduced, C2 not reproduced, C3 not reproduced, C4 reproduced, "
           "C5 reproduced"),
    Change(GRID_RULES, "Rows added after the first grid's results had been read: C1/C2 learning speed (curve mean, "
           "steps to 90%; deciding); C3 rows (a) transfer, (b) refinement and (b′) against a compute-matched control "
           "(deciding), the first grid's C3 test demoted to row (c), “reported, not part of the verdict”; C4 rows "
           "(a), (b), (b′) (only (b) deciding); C5 per-seed count (reported). The speed rows were called "
           "“pre-registered” though the first grid's curves had been read.", _FIRST_SEEN,
           "protocol-2 grid (2fbb12c, 2026-12-17): default C1 reproduced, C2 partly, C3 reproduced, C4 reproduced, "
           "C5 reproduced; paper_scale C1 partly, C2 partly, C3 partly (interim), C4 and C5 not yet run"),
    Change(REGISTERED, "The paper's own sentences decide: C3 split into C3a/C3b/C3c and col likewise into "
           "C4a/C4b/C4c, row (c) deciding again; C4c tests col against the uniform-random policy on the same arenas "
           "(paired) instead of a CI against 0, which a random policy passes, and the last type's zero wait is a "
           "property of the rule, not a test; C5's per-seed count deciding; new C6 (task specialization, wrong share) "
           "and C7 (stability, Brown–Forsythe); Holm within each claim and world; exact permutation p for rank "
           "tests; a test that cannot reach p < 0.05 at its n is not a verdict; interim rows are not verdicts; the "
           "training-curve end shown beside each final-reward test.", _ALL_SEEN),
    # Recorded on 2026-12-25 (issue 38): changes an audit found missing above, each under its own date.
    Change(REGISTERED, "Not said in the entry above: C4a's row (a) (π_het above the uniform-random policy in col) "
           "and C4b's row (b′) (fine-tuned above the compute-matched control) became deciding at the registration; "
           "under the rules of 2026-12-16 only C4's row (b) decided. Both were promoted after the default world's "
           "runs they judge existed and had been read.", _ALL_SEEN,
           "protocol-2 grid (2fbb12c, 2026-12-17), C4 with only (b) deciding: default reproduced"),
    Change(("2026-12-19", "c93f0e4"), "Not a test change, a change of the data a column is judged on: the "
           "paper_scale world's grid sensor took ML-Agents' wall rule (protocol 3), and its 34 runs under the old "
           "rule (results/paper_scale_v1/: compare_encodings at 7 seeds 2-type and 3 seeds 3-type, 14 of 40 "
           "curriculum runs) were judged by the registered tests in a column of their own until the protocol-3 grid "
           "was complete, then retired (479c071, 2026-12-24; git history keeps them).",
           "34 paper_scale runs under the old wall rule",
           "retired column (v1, as last rendered before 479c071): C1 reproduced, C2 partly, C3a reproduced, C4a "
           "partly, C6 reproduced, C7 partly; C3b, C3c, C4b, C4c interim; C5 not run"),
    Change(("2026-12-24", "479c071"), "Not a test change: the seed allowance (`ALL_SEEDS_BUDGET_S`, a world's "
           "grid runs every seed when its compute fits) went 5 h (6e7dab7, 2026-12-17) → 12 h (ea5f12d, "
           "2026-12-24, from the first paper_scale runs' iteration times) → 16 h (c0616f3, 2026-12-24, from 45 "
           "runs' wall times) → 17 h (479c071), each time after paper_scale runs had shown what the grid costs; "
           "the last after the complete grid had used 16:40:48, which the 16 h allowance would have cut. The "
           "paper_scale grid ran all 7 seeds for both setups throughout: no verdict rests on the allowance.",
           "the complete paper_scale grid (91 runs)"),
    Change(("2026-12-25", "—"), "The registration's label: `REGISTERED` read 2026-12-18 while its commit f1a80ab "
           "is dated 2026-12-19 00:16 UTC; it now reads 2026-12-19. Every rule fixed “on 2026-12-18 (f1a80ab)” "
           "was fixed by that commit.", "every run of both worlds' grids"),
)
