"""PPO's own hyperparameters: the algorithm, its rollouts and its networks — nothing about the task."""

from __future__ import annotations

import dataclasses
import math

ACTIVATIONS = ("tanh", "relu", "swish")
ADVANTAGE_NORMALIZATIONS = ("batch", "robot")
GROUP_WEIGHTINGS = ("none", "balanced")
# Loop counts and layer widths: far beyond any run (the default unroll is 1200 steps, 8 epochs,
# (64, 64) layers), so a typo is a one-line error, not a compile that never ends.
MAX_COUNT = 100_000
MAX_WIDTH = 65_536


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Brax's clipped PPO as the study runs it (the paper's code: BatchPPO, KL-penalty PPO; see README).

    Defaults are the paper's released configuration where Brax allows, except the network width
    (the `paper` preset restores it; README, "Learning").
    """

    learning_rate: float = 1e-4
    adaptive_kl: bool = True  # Brax's ADAPTIVE_KL schedule, nearest to the paper's KL target
    desired_kl: float = 0.01
    # Ceiling of the adaptive schedule. Brax's default 1e-2 is where the rate sat all run on the
    # original arm, and the late swings came with it (README, "Learning": 10 seeds, min 0.70).
    max_learning_rate: float = 1e-3
    # Scale every step by 1 - (steps done / total steps), as CleanRL's `anneal_lr`: the rate
    # (adaptive or fixed) reaches zero at the end of the budget, so the final policy is not the
    # last sample of a full-rate walk. On `base`, 10 seeds: min 0.908 -> 0.992 (README, "Learning").
    anneal_learning_rate: bool = True
    discounting: float = 0.995
    # 1: Monte-Carlo returns within the unroll, as the original's BatchPPO (README, "Learning":
    # with 0.95 and 20-step unrolls, 5 seeds on the original arm ended at 0.70-0.98).
    gae_lambda: float = 1.0
    # False: advantages computed once per update from the collecting networks, SGD on shuffled
    # transitions (losses.py). True: Brax's loss, GAE recomputed in every sequence minibatch.
    recompute_advantages: bool = False
    # "batch": advantages normalised over each minibatch (Brax, CleanRL). "robot": over each
    # robot's own unroll, so a perturbed minority's biased advantages do not steer the shared
    # policy (docs/results.md, robust methods; needs recompute_advantages False).
    advantage_normalization: str = "batch"
    # "none": every transition counts once. "balanced": the clean and the perturbed group weigh
    # the same in the loss (5 OF robots as much as 25 clean ones), as if the minority's
    # transitions were oversampled (docs/results.md). Uses only which robots the simulator perturbs,
    # never at run time; needs recompute_advantages False.
    group_weighting: str = "none"
    clipping_epsilon: float = 0.2
    entropy_cost: float = 0.0
    reward_scaling: float = 0.01  # rewards of +-1000 would swamp a (40, 20) value net
    max_grad_norm: float = 1.0
    # One episode-length unroll per robot per update: 30 x 1200 = 36k transitions, as the
    # original's 30 episodes per update.
    unroll_length: int = 1200
    unrolls_per_update: int = 1  # sequences per robot per update
    num_minibatches: int = 4
    update_epochs: int = 8
    # Wider than the paper's (40, 20) (`--preset paper`): on `base`, six seeds of those ended
    # at 0.77 mean success, one never learning; (64, 64) at 0.95 (README, "Learning").
    policy_hidden: tuple[int, ...] = (64, 64)
    value_hidden: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    init_log_std: float = -1.0
    # Scale of the policy's output layer at init: near zero, so the first policy does not
    # push every robot's (unobserved, accumulating) target off to one workspace corner.
    init_mean_scale: float = 0.01

    def check(self) -> None:
        """Choices among the known ones, counts and widths >= 1, rates finite and positive; ValueError."""
        for name, choices in (("activation", ACTIVATIONS), ("advantage_normalization", ADVANTAGE_NORMALIZATIONS),
                              ("group_weighting", GROUP_WEIGHTINGS)):  # fmt: skip
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} must be one of {', '.join(choices)}, got {getattr(self, name)!r}")
        if self.recompute_advantages and (self.advantage_normalization != "batch" or self.group_weighting != "none"):
            raise ValueError("advantage_normalization='robot' and group_weighting='balanced' need "
                             "recompute_advantages=False")  # fmt: skip
        for name in ("unroll_length", "unrolls_per_update", "num_minibatches", "update_epochs"):
            if not 1 <= getattr(self, name) <= MAX_COUNT:
                raise ValueError(f"{name} must be in [1, {MAX_COUNT:,}], got {getattr(self, name)}")
        for name in ("policy_hidden", "value_hidden"):
            widths = getattr(self, name)
            if not widths or not all(1 <= w <= MAX_WIDTH for w in widths):
                raise ValueError(f"{name} must be 1 or more layer widths in [1, {MAX_WIDTH:,}], got {widths}")
        for name in ("learning_rate", "max_learning_rate", "desired_kl", "reward_scaling", "max_grad_norm"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {getattr(self, name)}")
        for name in ("discounting", "gae_lambda", "clipping_epsilon"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)}")
        if not (math.isfinite(self.entropy_cost) and self.entropy_cost >= 0):
            raise ValueError(f"entropy_cost must be a finite number >= 0, got {self.entropy_cost}")
