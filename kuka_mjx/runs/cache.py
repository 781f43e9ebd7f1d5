"""XLA's persistent compilation cache, shared by every command that trains."""

from __future__ import annotations

import os
from pathlib import Path

import jax


def enable_compilation_cache(path: Path | None = None) -> None:
    """Reuse XLA programs across processes: a second `train.py` starts in seconds."""
    path = path or Path(os.environ.get("KUKA_MJX_CACHE", Path.home() / ".cache" / "kuka_mjx" / "xla"))
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
