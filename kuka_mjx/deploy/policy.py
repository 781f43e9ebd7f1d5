"""Exported policies: plain numpy weights plus metadata, loadable without any training code.

A `policy/` directory holds `weights.npz` (observation normaliser, MLP layers, mean head,
log-std) and `policy.json` (sizes, activation, how actions are clipped and scaled). The
deterministic action is the Gaussian mean, clipped to [-1, 1] exactly as the env clips
it; `Policy.__call__` reproduces Brax's `make_inference_fn(deterministic=True)`.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "kuka_mjx.policy/1"
_ACTIVATIONS = {
    "tanh": np.tanh,
    "relu": lambda x: np.maximum(x, 0.0),
    "swish": lambda x: x / (1.0 + np.exp(-x)),
}


class PolicyError(Exception):
    """A policy directory that is missing, corrupt or does not fit the task."""


class Policy:
    """Deterministic policy: normalise, MLP, mean head, clip to [-1, 1]."""

    def __init__(self, weights: dict[str, np.ndarray], meta: dict[str, Any]):
        self.meta = meta
        self.mean = weights["obs_mean"]
        self.std = weights["obs_std"]
        n_hidden = len(meta["hidden_sizes"])
        self.layers = [(weights[f"hidden_{i}_kernel"], weights[f"hidden_{i}_bias"]) for i in range(n_hidden)]
        self.head = (weights["mean_kernel"], weights["mean_bias"])
        self.log_std = weights["log_std"]
        self.activation = _ACTIVATIONS[meta["activation"]]

    @property
    def observation_size(self) -> int:
        return int(self.meta["observation_size"])

    @property
    def action_size(self) -> int:
        return int(self.meta["action_size"])

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = (np.asarray(obs, np.float32) - self.mean) / self.std
        for kernel, bias in self.layers:
            x = self.activation(x @ kernel + bias)
        return np.clip(x @ self.head[0] + self.head[1], -1.0, 1.0)


def export(path: Path, params: Any, normalizer: Any, meta: dict[str, Any]) -> None:
    """Write `path/weights.npz` and `path/policy.json` from Brax policy params."""
    p = params["params"]
    hidden = p["MLP_0"]
    weights = {
        "obs_mean": np.asarray(normalizer.mean, np.float32),
        "obs_std": np.asarray(normalizer.std, np.float32),
        "mean_kernel": np.asarray(p["Dense_0"]["kernel"]),
        "mean_bias": np.asarray(p["Dense_0"]["bias"]),
        "log_std": np.asarray(p["std_logparam"]["log_value"]),
    }
    for i in range(len(hidden)):
        weights[f"hidden_{i}_kernel"] = np.asarray(hidden[f"hidden_{i}"]["kernel"])
        weights[f"hidden_{i}_bias"] = np.asarray(hidden[f"hidden_{i}"]["bias"])
    bad = sorted(k for k, w in weights.items() if not np.isfinite(w).all())
    if bad:  # a diverged policy is never exported as if it were a result
        raise ValueError(f"refusing to export non-finite (NaN/inf) weights: {', '.join(bad)}")
    path.mkdir(parents=True, exist_ok=True)
    tmp = path / "weights.tmp.npz"
    np.savez(tmp, **weights)
    tmp.replace(path / "weights.npz")
    (path / "policy.json").write_text(json.dumps({"format": FORMAT, **meta}, indent=2) + "\n")


def load(path: str | Path) -> Policy:
    """Load an exported policy; a run directory (containing policy/) works too."""
    path = Path(path)
    if (path / "policy").is_dir():
        path = path / "policy"
    meta_file, weights_file = path / "policy.json", path / "weights.npz"
    robots = sorted(d.name for d in path.glob("robot-*") if (d / "policy.json").is_file())
    if not meta_file.is_file() and robots:  # agent "independent": one policy per robot
        raise PolicyError(
            f"{path} holds one policy per robot ({robots[0]} ... {robots[-1]}); pass one, e.g. {path / robots[0]}"
        )
    if not meta_file.is_file() or not weights_file.is_file():
        raise PolicyError(f"no exported policy in {path} (expected policy.json and weights.npz; run train.py first)")
    try:
        meta = json.loads(meta_file.read_text())
        with np.load(weights_file) as f:
            weights = {k: f[k] for k in f.files}
        if meta.get("format") != FORMAT:
            raise ValueError(f"format {meta.get('format')!r}, expected {FORMAT!r}")
        policy = Policy(weights, meta)
        bad = sorted(k for k, w in weights.items() if not np.isfinite(w).all())
        positive_std = bool((policy.std > 0).all())  # a normaliser's is: a zero one gives NaN actions
        with np.errstate(all="ignore"):  # a warning would be a second line of the one-line error
            policy(np.zeros(policy.observation_size, np.float32))
        sizes_match = (
            policy.head[0].shape[1] == policy.action_size and policy.layers[0][0].shape[0] == policy.observation_size
        )
    except (OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile, IndexError, AttributeError) as e:
        # A truncated or empty weights.npz raises EOFError or BadZipFile; wrong JSON types the others.
        reason = str(e).splitlines()[0][:160] if str(e) else type(e).__name__
        raise PolicyError(f"corrupt policy in {path}: {reason}; re-export it from its run directory") from e
    if bad:
        raise PolicyError(
            f"policy in {path} has non-finite (NaN/inf) weights ({', '.join(bad)}): its training diverged"
        )
    if not positive_std:
        raise PolicyError(f"corrupt policy in {path}: obs_std is not positive; re-export it from its run directory")
    if not sizes_match:
        raise PolicyError(f"policy in {path} has weights that do not match its declared sizes")
    return policy
