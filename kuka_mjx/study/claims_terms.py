"""The verdict rule's terms: the thresholds fixed before any number, the robot groups a part
reads, and the words of a part's outcome and of a claim's verdict.

The claims modules (claims_measures, claims_rules, claims) read them from here;
kuka_mjx.study.claims re-exports them for the report and its tables.
"""

from __future__ import annotations

SUCCESS_MIN = 0.8  # a seed converges: final success (its group) >= this, and its curve has plateaued
SENSITIVITY = (0.7, 0.8, 0.9)  # every verdict is also shown at these levels
PLATEAU_RISE = 0.1  # plateau: the last window's mean success exceeds the window before by less than this
CONVERGE_FRACTION = 0.5  # "S converges": the Wilson interval of its converging seeds' fraction lies above this
LAST_FRACTION = 0.2  # the last ceil(0.2 n) training evaluations (at least 2)
STABILITY_MARGIN = 0.02  # "A is not less stable than B": A's instability exceeds B's by less than this
REPRODUCED, PARTLY, NOT_REPRODUCED, UNDECIDED, NOT_TESTED = (
    "reproduced", "partly", "not reproduced", "undecided", "not tested",
)  # fmt: skip
HOLDS, CONTRADICTED = "holds", "contradicted"
NO_DIFFERENCE = "no difference detected at this sample size"
GROUPS = ("all", "clean", "perturbed")
BOTH = "both"  # "converges" per seed in every group at once: "a policy that works for both subsets"
