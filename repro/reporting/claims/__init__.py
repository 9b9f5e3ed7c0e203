"""The paper's claims as verdicts: `paper_figures/claims.md` and `claims.csv`, from the runs and the headline.

Every claim quotes the paper's own sentence (with its section), states its rule up front and is judged by that
rule, never by hand (docs/figures.md "Claims"). One module per job:

- `rules`: the thresholds, the parts (superiority, equivalence, sign, threshold) and `judge`, which makes a
  verdict of them under the floor gate and against the cheap null;
- `evidence`: one condition's runs, their captures and scores read once, the step-only floor and the nulls;
- `accuracy` (claims 1-4), `curves` (5, 6), `headline` (7-9), `maps` (10, 11): the tests;
- `catalogue`: each claim's sentence, rule, paper numbers and test;
- `kept`: the figure stage's numbers kept for the claims (`headline_<condition>.csv`, `gradcam_shares_<condition>.csv`);
- `report`: `claims.md` and `claims.csv`.
"""
