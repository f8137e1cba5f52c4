"""The package layout's one rule: imports point down. identification uses drilljax, never the reverse;
the command line reaches identification's commands through entry points (pyproject.toml)."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _imported_modules(path: Path) -> set:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def test_drilljax_never_imports_identification():
    # drilljax/cli.py imported identification.commands for regress, fit, synth and the demo.
    offenders = {str(p.relative_to(ROOT)): sorted(m for m in _imported_modules(p)
                                                   if m.split(".")[0] == "identification")
                 for p in (ROOT / "drilljax").rglob("*.py")}
    assert not {k: v for k, v in offenders.items() if v}


# drilljax's modules before issue 12 made them private (drilljax/_analysis.py, ...): still an error
# in a file that no test runs (an experiment, a notebook)
RENAMED = {"analysis", "batch", "bit_rock", "cli_map", "drops", "field_string", "history", "integrator", "lab_rig",
           "parameters", "plotting", "presets", "simulation"}
# Benchmarks of drilljax's compiled programs, not users of its API: they time and print the HLO of
# the private jitted blocks (bench_simulate) and swap the step's module for an earlier build
# (bench_switch_builds), as a test of one private module may import it.
READS_PRIVATES = {"experiments/bench_simulate.py", "experiments/bench_switch_builds.py",
                  "experiments/bench_step_phases.py"}


def _private_drilljax(module: str) -> bool:
    parts = module.split(".")
    return parts[0] == "drilljax" and any(p.startswith("_") or (i == 1 and p in RENAMED)
                                          for i, p in enumerate(parts[1:], 1))


def _private_drilljax_uses(source: str) -> list:
    """``drilljax._x`` (or a renamed module) imported, or reached as an attribute of drilljax."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [a.name for a in node.names if _private_drilljax(a.name)]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if _private_drilljax(node.module):
                found.append(node.module)
            elif node.module == "drilljax":
                found += [f"drilljax.{a.name}" for a in node.names if _private_drilljax(f"drilljax.{a.name}")]
        elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "drilljax":
            if _private_drilljax(f"drilljax.{node.attr}"):
                found.append(f"drilljax.{node.attr}")
    return found


def _notebook_code(path: Path) -> str:
    cells = json.loads(path.read_text(encoding="utf-8"))["cells"]
    lines = [line for c in cells if c["cell_type"] == "code" for line in "".join(c["source"]).splitlines()]
    # IPython magics and shell escapes are not Python
    return "\n".join("" if line.lstrip().startswith(("%", "!")) else line for line in lines)


def test_nothing_outside_drilljax_imports_its_private_modules():
    # issue 12: identification, the experiments and the notebooks use drilljax's public API
    # (drilljax/__init__.py, drilljax.config, .maps, .riser, .outputs, .cli)
    sources = {str(p.relative_to(ROOT)): p.read_text(encoding="utf-8")
               for folder in ("identification", "experiments") for p in sorted((ROOT / folder).rglob("*.py"))}
    sources.update({str(p.relative_to(ROOT)): _notebook_code(p) for p in sorted((ROOT / "notebooks").glob("*.ipynb"))})
    assert len(sources) > 40 and any(k.endswith(".ipynb") for k in sources)
    offenders = {name: uses for name, source in sources.items()
                 if name not in READS_PRIVATES and (uses := _private_drilljax_uses(source))}
    assert not offenders, offenders


def test_nothing_outside_identification_imports_its_private_modules():
    # the experiments, the notebooks and the tests use identification's public names
    # (identification.__all__ and its public modules: data, estimators, fitting, regression, ...)
    sources = {str(p.relative_to(ROOT)): p.read_text(encoding="utf-8")
               for folder in ("experiments", "tests") for p in sorted((ROOT / folder).rglob("*.py"))}
    sources.update({str(p.relative_to(ROOT)): _notebook_code(p) for p in sorted((ROOT / "notebooks").glob("*.ipynb"))})
    offenders = {}
    for name, source in sources.items():
        for node in ast.walk(ast.parse(source)):
            modules = ([a.name for a in node.names] if isinstance(node, ast.Import)
                       else [node.module or ""] + [f"{node.module}.{a.name}" for a in node.names]
                       if isinstance(node, ast.ImportFrom) else [])
            bad = [m for m in modules if m.startswith("identification.") and any(
                part.startswith("_") for part in m.split(".")[1:])]
            if bad:
                offenders[name] = bad
    assert not offenders, offenders


def test_the_private_import_check_sees_each_form():
    for line in ("import drilljax._simulation", "import drilljax.simulation as s", "from drilljax._batch import x",
                 "from drilljax import _history", "from drilljax import integrator", "drilljax._plotting.close(f)",
                 "from drilljax.config._schema import SCHEMA", "from drilljax.riser._model import drag_force"):
        assert _private_drilljax_uses(line), line
    for line in ("import drilljax", "from drilljax import simulate, outputs", "from drilljax.config import Config",
                 "from drilljax.maps import stability_map", "drilljax.simulate(p, s)", "from drilljax.cli import main"):
        assert not _private_drilljax_uses(line), line


def test_the_command_line_finds_identifications_commands_through_entry_points():
    from drilljax.cli import build_parser

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert {"simulate", "map", "riser", "demo", "regress", "fit", "synth", "cuttings"} <= set(sub.choices)


def test_importing_drilljax_and_simulating_loads_no_identification_module():
    script = textwrap.dedent("""
        import sys
        import drilljax
        cfg = drilljax.load_config({"preset": "lab-single-strong"}, {"numerics.duration_s": 0.01})
        drilljax.simulate(cfg.params, cfg.settings)
        print(sorted(m for m in sys.modules if m.split(".")[0] == "identification"))
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, check=True)
    assert done.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize("jax_first", [False, True])
def test_xla_flags_are_set_before_jax_starts_and_never_after(jax_first):
    # Set after JAX's backend has started, XLA_FLAGS would do nothing: drilljax warns instead.
    script = textwrap.dedent(f"""
        import os, warnings
        os.environ.pop("XLA_FLAGS", None)
        warnings.simplefilter("always")
        import jax
        if {jax_first}:
            jax.devices()
        with warnings.catch_warnings(record=True) as caught:
            import drilljax
        print(repr(os.environ.get("XLA_FLAGS")), jax.config.jax_enable_x64, len(jax.devices()))
        print([str(w.message)[:60] for w in caught if issubclass(w.category, RuntimeWarning)])
    """)
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "DRILLJAX_CPU_DEVICES")}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, check=True,
                          env={**env, "DRILLJAX_CPU_DEVICES": "2"})
    flags, warned = done.stdout.strip().splitlines()[-2:]
    if jax_first:
        assert flags == "None True 1" and "imported after JAX started its backend" in warned, done.stdout
    else:
        assert "xla_cpu_small_while_loop_byte_threshold" in flags and flags.endswith("True 2"), done.stdout
        assert warned == "[]", done.stdout


def test_the_code_passes_ruff():
    # pyproject.toml's [tool.ruff] rules; CI runs only the test command, so lint is a test.
    ruff = Path(sys.executable).with_name("ruff")
    command = [str(ruff)] if ruff.exists() else [sys.executable, "-m", "ruff"]
    done = subprocess.run([*command, "check", "--output-format", "concise", "drilljax", "identification", "tests",
                           "experiments"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr


def _first_line(tree: ast.Module, wanted) -> int | None:
    return next((node.lineno for node in tree.body if any(wanted(sub) for sub in ast.walk(node))), None)


def _imports_ours(node) -> bool:
    ours = ("drilljax", "identification", "experiments")
    if isinstance(node, ast.Import):
        return any(alias.name.split(".")[0] in ours for alias in node.names)
    return isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").split(".")[0] in ours


def _inserts_sys_path(node) -> bool:
    return (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "insert"
            and ast.unparse(node.func.value) == "sys.path")


@pytest.mark.parametrize("script", sorted(p.name for p in (ROOT / "experiments").glob("*.py")))
def test_experiment_scripts_put_their_own_checkout_first_on_sys_path(script):
    # identification_study.py imported drilljax before its sys.path line: run from a second checkout (a git
    # worktree) it fitted with the installed copy's drilljax, whose lab default was imex-euler, and
    # reported that as the worktree's imex-switch study. stiff_integration.py had no sys.path line at
    # all and, run as its docstring says, stopped at "No module named 'experiments'".
    tree = ast.parse((ROOT / "experiments" / script).read_text(encoding="utf-8"))
    first_import = _first_line(tree, _imports_ours)
    if first_import is None or script in ("__init__.py", "common.py"):
        return  # imports nothing of ours, or is only ever imported (experiments.common)
    guard = _first_line(tree, _inserts_sys_path)
    assert guard is not None and guard < first_import, (
        f"experiments/{script}: line {first_import} imports drilljax, identification or experiments before "
        f"sys.path.insert(0, <the checkout>) (line {guard})")
