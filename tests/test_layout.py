"""The package layout's one rule: imports point down. identification uses drilljax, never the reverse;
the command line reaches identification's commands through entry points (pyproject.toml)."""

from __future__ import annotations

import ast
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
