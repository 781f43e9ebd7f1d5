"""Run the paper's study: scenarios x seeds, batched into a few vmapped training programs.

    python -m sweeps.run --scenarios all --seeds 0-2 --out results/     # 17 x 3 runs, 4M steps each
    python -m sweeps.run --scenarios base,OF15 --seeds 0,3 --steps 1e6 --preset fast --out results/
    python -m sweeps.run ... --batch 8                # at most 8 runs per compiled program
    python -m sweeps.run ... --backend ray --address auto   # each group a Ray task on a cluster
    python -m sweeps.run ... --compare-sequential     # time batched vs one run after another

Each run lands in DIR/<scenario>-s<seed>/ in train.py's layout. Rerunning the same command
resumes: complete runs are skipped, incomplete ones are cleared and restarted (see
kuka_mjx/study/sweep.py). Then `python -m sweeps.report DIR` writes the report.
"""

import sys

from kuka_mjx.study.sweep import main, parse_args

__all__ = ["main", "parse_args"]

if __name__ == "__main__":
    sys.exit(main())
