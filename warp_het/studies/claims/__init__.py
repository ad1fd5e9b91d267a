"""The paper's claims judged from the studies' report.json files of every world (REPRODUCTION.md).

By concept: `rules` (the registered tests, the claims' quoted sentences and how the tests changed),
`verdicts` (outcomes, Holm, rows and claims), `outcomes` (one outcome per kind of test),
`encoding` (C1, C2, C6, C7), `curriculum` (C3a–C4c, C5) and `reproduction` (the markdown).
"""
