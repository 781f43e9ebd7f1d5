"""Turn a sweep's results into REPORT.md: the paper's figures, a table per scenario, the claims.

    python -m sweeps.report RESULTS_DIR

Reads every complete run directory (config.json, metrics.csv, final.json) under RESULTS_DIR
and writes there REPORT.md, fig2_score.png / fig2_success.png (base + IF/IV/OF/OV x 5/15/25,
laid out like the paper's Fig. 2), fig3_score.png / fig3_success.png (the four extra cases
of Fig. 3) and, when other scenarios were run, other_score.png / other_success.png.
If RESULTS_DIR/evaluations.json holds re-evaluations of the final policies on many more
episodes (`python -m kuka_mjx.evaluate RESULTS_DIR/*/ --json RESULTS_DIR/evaluations.json`),
the report adds their table; the verdicts still read only the training evaluations.

Every claim of the paper's "Simulation Results" is checked by one fixed rule (VERDICT_RULE,
written into the report before any number) applied in code: a claim is split into parts,
each part scores in [0, 1], and the mean decides the verdict. Scenarios that were not run
make their parts "not tested", never failed.
"""

import sys

from kuka_mjx.study.report import main

if __name__ == "__main__":
    sys.exit(main())
