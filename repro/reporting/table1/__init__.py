"""Table 1 and the comparisons the paper draws (`repro table`), from the MLflow store alone.

For every Table 1 row and data fraction: mean (std over seeds, ddof = 1; `repro.aggregate`) of the validation
accuracy (%) and the joint MSE (x10^2) at the best checkpoint (lowest validation loss; `best/*` metrics), beside
the paper's value and the difference. The paper's rows always have a line; a row of the catalogue that the
paper does not have (a variant, a row beyond the paper) has one once the store holds a run of it or the grid
asks for it, with paper value "-". A cell that has no finished run says why (not in this profile's grid, or the
reason its run failed). A cell with a seed that has not converged (`repro.training.convergence`) is never a
plain number: it carries a dagger and a footnote naming the seed and why (`?`: convergence cannot be told).
Writes `paper_figures/table1.{md,csv,tex}` and `table1_comparisons.{md,csv}`; with runs of more than one
dataset condition (`dataset.conditions`), `table1_conditions.{md,csv}` puts them side by side.

One module per job, the data flowing down the list:

- `runs`: which runs the table reads (the cells' runs, every profile's, every dataset condition's);
- `compute`: the paper's values and the table's cells (`table1`), the conditions side by side;
- `comparisons`: the paper's pairwise comparisons (Welch, Hedges' g, bootstrap intervals: `repro.stats`);
- `render`: one row builder (`table1_rows`) that both the markdown and the LaTeX table print, and the other
  tables, captions and footnotes;
- `write`: the files (`write_tables`).
"""
