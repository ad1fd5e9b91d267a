"""From tests to verdicts: one outcome per (test, type setup), Holm within a claim, rows and claims.

A `Outcome` is one hypothesis: its raw p (or, for a criterion without one, whether it holds), the
smallest p its test can reach at its n, whether the effect goes the claimed way, and whether its
runs are all in. `judge` adjusts the p-values of a claim's deciding outcomes by Holm and gives each
a status; `combine` turns statuses into the verdict of a row or a claim (module docstring of
`warp_het.studies.claims.rules`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from warp_het.studies import stats
from warp_het.studies.claims.rules import RULE_BY_ID, Rule
from warp_het.studies.reports.groups import ALPHA
from warp_het.studies.reports.markdown import fmt_p

REPRODUCED, PARTLY, NOT, NOT_RUN, INTERIM = ("reproduced", "partly reproduced", "not reproduced", "not yet run",
                                             "interim")
HOLDS, FAILS, UNDECIDABLE, WAITING, MISSING = "holds", "fails", "undecidable", "interim", "missing"


@dataclass
class Outcome:
    """One test in one type setup."""

    setup: str
    line: str
    p: float | None = None
    p_min: float = 0.0
    direction: bool = True
    holds: bool | None = None
    """For a criterion without a p-value: whether it holds (None: a p-value test)."""
    n: int = 0
    complete: bool = True
    """False while some of the runs it needs are still to come."""
    known: bool = True
    """False when there is nothing to test (no runs)."""
    after: str = ""
    """Shown after the p-value (the paper's numbers beside ours)."""
    p_adj: float | None = None
    status: str = MISSING

    @property
    def decidable(self) -> bool:
        return self.holds is not None or self.p_min < ALPHA


@dataclass
class Row:
    """One registered test (`rule`) over the type setups."""

    rule: Rule
    outcomes: list[Outcome] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def deciding(self) -> bool:
        return self.rule.deciding

    @property
    def verdict(self) -> str:
        return combine([o.status for o in self.outcomes], [o.n for o in self.outcomes])


def row(rule_id: str) -> Row:
    return Row(RULE_BY_ID[rule_id])


def judge(rows: list[Row]) -> None:
    """Holm within the claim (its deciding outcomes that have a p and can be decided), then every
    outcome's status; reported rows are judged on their raw p."""
    family = [o for r in rows if r.deciding for o in r.outcomes if o.known and o.p is not None and o.decidable]
    for o, adj in zip(family, stats.holm([_finite(o.p) for o in family])):
        o.p_adj = adj
    for r in rows:
        for o in r.outcomes:
            o.status = _status(o, o.p_adj if r.deciding else o.p)


def _finite(p: float) -> float:
    return 1.0 if p is None or not math.isfinite(p) else float(p)


def _status(o: Outcome, p: float | None) -> str:
    if not o.known:
        return MISSING
    if not o.complete:
        return WAITING
    if not o.decidable:
        return UNDECIDABLE
    if o.holds is not None:
        return HOLDS if o.holds else FAILS
    return HOLDS if (p is not None and math.isfinite(p) and p < ALPHA and o.direction) else FAILS


def combine(statuses: list[str], ns: list[int] | None = None) -> str:
    """Statuses -> verdict: interim while any is waiting for runs; reproduced when every decidable
    one holds, not reproduced when none does, partly otherwise; "cannot be decided at n = …" when
    every known one is undecidable; not yet run when none is known."""
    ns = ns or [0] * len(statuses)
    known = [(s, n) for s, n in zip(statuses, ns) if s != MISSING]
    if not known:
        return NOT_RUN
    if any(s == WAITING for s, _ in known):
        return INTERIM
    decided = [s for s, _ in known if s in (HOLDS, FAILS)]
    if not decided:
        sizes = sorted({n for s, n in known if s == UNDECIDABLE})
        return f"cannot be decided at n = {', '.join(map(str, sizes))}"
    if all(s == HOLDS for s in decided):
        return REPRODUCED
    return PARTLY if HOLDS in decided else NOT


def claim_verdict(rows: list[Row]) -> str:
    deciding = [o for r in rows if r.deciding for o in r.outcomes]
    return combine([o.status for o in deciding], [o.n for o in deciding])


def undecided_note(rows: list[Row]) -> str:
    """" (k tests cannot be decided at n = 3, left out)" beside a verdict, or ""."""
    left = [o for r in rows if r.deciding for o in r.outcomes if o.status == UNDECIDABLE]
    if not left or all(o.status in (UNDECIDABLE, MISSING) for r in rows if r.deciding for o in r.outcomes):
        return ""
    sizes = ", ".join(map(str, sorted({o.n for o in left})))
    return f" ({len(left)} test{'s' * (len(left) > 1)} cannot be decided at n = {sizes}, left out)"


def p_text(o: Outcome, deciding: bool) -> str:
    """"p = 0.0012 (Holm 0.0048)" for an outcome; its smallest attainable p where that bars it."""
    if o.p is None:
        return ""
    shown = f"p = {fmt_p(o.p)}"
    if deciding and o.p_adj is not None:
        shown += f" (Holm {fmt_p(o.p_adj)})"
    if not o.decidable:
        shown += f"; smallest attainable p at n = {o.n}: {fmt_p(o.p_min)} ≥ {ALPHA:g}, cannot be decided"
    return shown
