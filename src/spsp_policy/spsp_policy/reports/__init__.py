"""Results pages: the paper's Table 1 and Fig. 3 from the shipped weights, where training runs
stand, and the generated sections of RESULTS.md and docs/benchmarks.md.

A layer above the learning core: it imports the core (evaluation, policy files, checkpoints),
and no core module imports it (tests/layering.py), so changing how a page looks re-runs no
evaluation (`evaluations.code_fingerprint` covers the code an evaluation imports).

    paper         the paper's layout (Table 1's columns, Fig. 3's sizes) and printed values
    evaluations   each cell evaluated once, unchanged ones reused, journaled as they finish
    cells         how a result shows in a cell (means, differences, mean ± ci)
    table1, fig3, targets   one page part each, from the evaluations
    paper_tables  the command: `python -m spsp_policy.reports.paper_tables`
    progress      `python -m spsp_policy.reports.progress`: runs from their checkpoints
    pages         a page's generated sections between marker comments
"""
