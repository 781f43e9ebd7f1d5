"""The test suite, a package mirroring kuka_mjx/: tests/<part>/test_*.py tests kuka_mjx/<part>/, and
tests/project/ the whole project (imports, packaging, pins, fuzzing every CLI, the regression guard).

Every folder is a package (an __init__.py), so pytest imports each test module by its dotted name
(tests.envs.test_reach) with the checkout's root on sys.path: two folders may hold the same file
name, and `from tests.helpers import ...` / `from tests.conftest import ...` resolve from any folder
(and under pytest-xdist, in every worker) to the one module pytest itself loaded.
"""
