"""Root pytest configuration: ``pytest --nbmake notebooks`` runs the notebooks at a small size.

pytest imports this file before nbmake starts any kernel, and the kernels inherit the
environment, so every notebook sees ``DRILLJAX_NOTEBOOK_QUICK=1`` and uses short runs,
coarse maps and a small fit (see the ``QUICK`` cell near the top of each notebook).
The stored outputs come from a full run (the variable unset).

The rest only makes ``pytest -n 2 --nbmake tests notebooks`` (the CI command) take less wall
time; no test computes anything else because of it. Most of the suite's time is XLA compiling
(two thirds of tests/test_fitting.py's), and a program compiled by one process is compiled
again by every other that needs it:

- One JAX compilation cache for the whole run: ``JAX_COMPILATION_CACHE_DIR`` is set to a fresh
  empty folder before any of the run's processes imports JAX (the pytest-xdist workers, the
  notebook kernels and the ``python -m drilljax`` subprocesses inherit it) and removed when the
  run ends, so every run, in CI as here, starts cold and shares only what it compiles itself.
  A cached executable is the one XLA compiled for the same program, flags and devices (JAX's
  cache key), so it computes what a fresh compile would. A cache the caller set up
  (``JAX_COMPILATION_CACHE_DIR`` already in the environment) is used as it is.
- pytest-xdist's work stealing instead of its default "load" (``-n`` without ``--dist``): each
  worker starts on one contiguous half of the tests and takes tests off the end of the other's
  queue when it runs dry, so a module's tests mostly run in one process, where what they compile
  is compiled once, and the workers finish together. ("load" spread each of the six simulator
  and fit modules, test_fitting/riser/simulate/integrator/modes/switch, over both workers: 1291
  compiles and 483 CPU-s for them, against 1094 and 390 s with work stealing, 799 compiles serially.)
- The notebooks first, the slowest first: each is one item of up to two minutes; last in
  collection order, they could keep one worker busy after the other had finished.
"""

import atexit
import os
import shutil
import tempfile

os.environ["DRILLJAX_NOTEBOOK_QUICK"] = "1"

if "JAX_COMPILATION_CACHE_DIR" not in os.environ:  # the pytest process itself, not one that inherited it
    _cache = tempfile.mkdtemp(prefix="drilljax-tests-jax-cache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
    # JAX keeps only programs that took 1 s to compile; most of the suite's take 0.1-1 s.
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.1")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)

# The notebooks' order in the run: the slowest first (QUICK sizes, measured on 2 cores).
NOTEBOOKS_FIRST = ("02_identification.ipynb", "04_sensitivities.ipynb", "01_quickstart.ipynb")


def pytest_configure(config):
    asked = [a for a in (*config.invocation_params.args, *os.environ.get("PYTEST_ADDOPTS", "").split())
             if a.startswith("--dist") or a in ("-d", "--distload")]
    if getattr(config.option, "dist", "no") == "load" and not asked:
        config.option.dist = "worksteal"


def pytest_collection_modifyitems(config, items):
    def rank(item):
        if item.path.suffix != ".ipynb":
            return len(NOTEBOOKS_FIRST) + 1
        return NOTEBOOKS_FIRST.index(item.path.name) if item.path.name in NOTEBOOKS_FIRST else len(NOTEBOOKS_FIRST)

    items.sort(key=rank)  # stable: the tests keep their order, after the notebooks

