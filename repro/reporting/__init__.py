"""What the paper reports, from the store's runs and the analyses: Table 1, Table 2 and the claims.

- `table1`: Table 1 and the comparisons the paper draws (`repro table`), from the MLflow store alone;
- `table2`: Table 2 (RSA, linear-dynamics R², rotation quality), from the runs' hidden-state captures;
- `claims`: the paper's claims as verdicts (`claims.md`, `claims.csv`).

Above the analyses and below the figure stage (tests/test_layering.py): the figure stage writes Table 2 and the
claims beside the figures; nothing here draws.
"""
