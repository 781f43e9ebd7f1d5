"""The console scripts (pyproject.toml [project.scripts]): each installs the interrupt handler,
then imports its command. A script pointing straight at `kuka_mjx.runs.train:main` would import
JAX first, seconds in which a Ctrl-C is a KeyboardInterrupt traceback instead of exit 130."""

from __future__ import annotations

from importlib import import_module

from kuka_mjx.stop import STOP


def _run(module: str) -> int:
    STOP.early()
    # Imported here on purpose, after the handler (tests/project/test_imports.py: the one dynamic import).
    return import_module(module).main()


def train() -> int:
    return _run("kuka_mjx.runs.train")


def sweep() -> int:
    return _run("kuka_mjx.study.sweep")


def report() -> int:
    return _run("kuka_mjx.study.report")


def transfer() -> int:
    return _run("kuka_mjx.study.transfer")


def dose() -> int:
    return _run("kuka_mjx.study.dose")


def evaluate() -> int:
    return _run("kuka_mjx.runs.evaluate")


def rollout() -> int:
    return _run("kuka_mjx.deploy.rollout")


def export() -> int:
    return _run("kuka_mjx.deploy.export")


def bench() -> int:
    return _run("kuka_mjx.tools.bench")
