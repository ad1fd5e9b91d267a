"""The study reports (report.md and report.json of each study, built from a `StudyContext`), by concept.

One module per study's report: `encoding` (Tables III-V, Fig. 3), `curriculum` (Table VI, Fig. 4),
`scratch` (Fig. 7) and `scaling` (type scaling, and its REPRODUCTION.md section). What they share:
`values` (numbers read from the cells' summaries), `groups` (group statistics and tests), `markdown`
(how numbers and table cells are written), `plots` (figures) and `sections` (the header and runs
section of every report).
"""
