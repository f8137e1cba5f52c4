"""Command line: ``drilljax simulate | regress | fit | map | synth | cuttings | riser | demo`` (SPEC §6-§8).

Every argument and config is checked before any compute; errors name the key,
file or argument and exit with status 2. A run that faults exits with status 1
and writes nothing.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np

# The one table of exit statuses (SPEC §6), used by every command, here and in identification.
EXIT_OK = 0
EXIT_FAILED = 1  # a run that faulted, or an unexpected error
EXIT_USAGE = 2  # bad input: a config, CSV or argument, named; or a busy output folder
EXIT_INTERRUPTED = 130  # Ctrl-C (SIGINT): 128 + 2, the shell's convention
EXIT_TERMINATED = 143  # SIGTERM: 128 + 15

# The one meaning of --quiet and --force, in every command's help (SPEC §6).
QUIET_HELP = ("no progress bars and no tables: only the result files and one line 'wrote ...' (warnings and "
              "errors still go to stderr)")
FORCE_HELP = ("write into --out even if it holds another command's output set (its .drilljax-set), replacing "
              "that set; without it such a folder is refused before any compute")


def add_output_arguments(parser: argparse.ArgumentParser, command: str, *, quiet: bool = True) -> None:
    """``--out`` (default ``out/COMMAND``: each command's own folder), ``--force`` and ``--quiet``."""
    parser.add_argument("--out", default=f"out/{command}", metavar="DIR",
                        help=f"output folder (default: out/{command}); a command refuses a folder holding "
                             "another command's outputs (see --force)")
    parser.add_argument("--force", action="store_true", help=FORCE_HELP)
    if quiet:
        parser.add_argument("--quiet", action="store_true", help=QUIET_HELP)


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("drilljax")
    except PackageNotFoundError:  # pragma: no cover - running from a tree that was never installed
        return "unknown (not installed)"


def _print_summary(summary: dict, stream=None, indent: str = "  ") -> None:
    stream = stream or sys.stdout
    width = max(len(k) for k in summary)
    for key, value in summary.items():
        shown = f"{value:.6g}" if isinstance(value, float) else str(value)
        print(f"{indent}{key:<{width}}  {shown}", file=stream)


def operating_point_title(config) -> str:
    """A plot title from the operating point (what was simulated), not the config's path."""
    p = config.params
    if config.variant == 1:
        return (f"field string (variant 1): WOB_o = {float(p.wob_n) / 1e3:.4g} kN, "
                f"Ω_o = {float(p.omega_rad_s):.4g} rad/s")
    tool = config.get("rig.tool")
    if tool == "custom":
        tool = f"k_s = {float(p.tool_stiffness_n_m) / 1e3:.4g} kN/m, R_d = {float(p.tool_damping_ns_m):.4g} N·s/m"
    else:
        tool = f"tool {tool}"
    return (f"lab rig (variant 2), {tool}: applied weight {float(p.applied_weight_n):.5g} N, "
            f"Ω_o = {float(p.omega_rad_s):.4g} rad/s, {float(p.bhp_psi):.4g} psi")


def run_simulation(config, out_dir: Path, *, quiet: bool = False, title: str | None = None) -> dict:
    """Simulate a validated Config and write timeseries.csv, summary.json and plot.png.

    The simulation runs before anything is written, and the files are written as a set
    (``drilljax.outputs.output_set``), so a fault or an interruption leaves ``out_dir`` as it was.
    """
    from drilljax import _plotting, outputs
    from drilljax._analysis import trajectory_frame
    from drilljax._simulation import simulate, summary_dict

    out_dir = Path(out_dir)
    with outputs.folder_lock(out_dir):  # a second writer is refused before the compute, not after
        outputs.refuse_clash(out_dir)  # and so is a folder holding another command's set
        trajectory = simulate(config.params, config.settings, progress=not quiet)
        summary = summary_dict(trajectory.summary)
        fig = _plotting.plot_trajectory(
            trajectory,
            omega0_rad_s=float(config.params.omega_rad_s),
            window_start_s=config.window_start_s,
            title=title or operating_point_title(config),
        )
        try:
            # A set: an interruption leaves the previous run's three files or this run's, never a mix.
            with outputs.output_set(out_dir) as tmp:
                outputs.write_csv(tmp / "timeseries.csv", trajectory_frame(trajectory))
                outputs.write_json(
                    tmp / "summary.json",
                    {**summary, "variant": config.variant, "duration_s": config.duration_s,
                     "window_start_s": config.window_start_s},
                )
                outputs.save_figure(tmp / "plot.png", fig)
        finally:
            _plotting.close(fig)
    return summary


def _cmd_simulate(args) -> int:
    from drilljax._simulation import SimulationError
    from drilljax.config import ConfigError, load_config
    from drilljax.outputs import OutputBusy

    try:
        config = load_config(args.config, overrides=args.set)
    except ConfigError as err:
        print(f"drilljax simulate: {err}", file=sys.stderr)
        return EXIT_USAGE
    out_dir = Path(args.out)
    note = config.inheritance_note()
    if note and not args.quiet:
        print(note)
    try:
        summary = run_simulation(config, out_dir, quiet=args.quiet)
    except SimulationError as err:
        print(f"drilljax simulate: {err}\nNothing was written.", file=sys.stderr)
        return EXIT_FAILED
    except OutputBusy as err:
        print(f"drilljax simulate: {err}\nNothing was computed.", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {out_dir}/timeseries.csv, summary.json, plot.png")
    if not args.quiet:
        _print_summary(summary)
    return 0


def whole_number(text: str, minimum: int = 1) -> int:
    """An option's whole number >= ``minimum`` (an argparse ``type``; argparse names the option in the
    refusal). identification's commands take theirs from here too."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"{text!r}: must be at least {minimum}")
    return value


def _cmd_riser(args) -> int:
    """``drilljax riser``: the marine riser of Appendix C (SPEC §8)."""
    from drilljax.config import ConfigError
    from drilljax.outputs import OutputBusy
    from drilljax.riser import RiserError, load_riser_config, run_riser, run_riser_modes

    try:
        config = load_riser_config(args.config, overrides=args.set)
    except ConfigError as err:
        print(f"drilljax riser: {err}", file=sys.stderr)
        return EXIT_USAGE
    try:
        if args.modes is not None:  # the linearisation only: no time integration
            summary = run_riser_modes(config, Path(args.out), count=args.modes)
        else:
            summary = run_riser(config, Path(args.out), quiet=args.quiet)
    except OutputBusy as err:  # a busy folder, or another command's set: the input's to change
        print(f"drilljax riser: {err}\nNothing was written.", file=sys.stderr)
        return EXIT_USAGE
    except RiserError as err:
        print(f"drilljax riser: {err}\nNothing was written.", file=sys.stderr)
        return EXIT_FAILED
    print(f"wrote {args.out}/modes.csv, mode_shapes.csv, summary.json, modes.png" if args.modes is not None
          else f"wrote {args.out}/timeseries.csv, summary.json and the plots")
    if not args.quiet:
        _print_summary({k: v for k, v in summary.items() if not isinstance(v, list)})
    return 0


DEMO_CASES = (
    # Titles name what was simulated; the plot's last title line is the regime the run itself reached.
    ("field", "table4.1-sim3", "Table 4.1 sim 3 (Ω_o = 19.15 rad/s)"),
    ("field-stick-slip", "table4.1-sim2", "Table 4.1 base at Ω_o = 10 rad/s"),
    ("lab", "lab-single-strong", "Lab rig, single-strong tool, 1894 N, 120 psi"),
)


def _plugins(group: str) -> list:
    """The installed entry points of ``group``, loaded, by name: ``drilljax.commands`` (each
    ``register(subparsers)`` adds commands) and ``drilljax.demo`` (each ``stage(out, quiet, quick)``
    runs a part of the demo). ``identification`` provides both (pyproject.toml), so that this
    package never imports the one built on it."""
    from importlib.metadata import entry_points

    return [ep.load() for ep in sorted(entry_points(group=group), key=lambda ep: ep.name)]


def _demo_map(out: Path, quiet: bool, quick: bool = False) -> None:
    try:
        from drilljax._cli_map import run_map
    except ImportError:  # pragma: no cover
        return
    from drilljax.config import load_config

    print("\n== Coarse WOB x Omega stability map of the field preset (Table 4.1 base)")
    n = 3 if quick else 4
    config = load_config({"preset": "table4.1-sim2"}, overrides={"numerics.duration_s": 10.0 if quick else 15.0})
    run_map(config, ("operation.wob_n", np.linspace(30e3, 90e3, n)),
            ("operation.omega_rad_s", np.linspace(8.0, 24.0, n)), out / "map", quiet)


# The demo's folders under its --out: the three runs, then the identification's and the map's.
DEMO_FOLDERS = (*(case[0] for case in DEMO_CASES), "regress", "fit", "map")


def _cmd_demo(args) -> int:
    import contextlib
    import io

    from drilljax import outputs

    out = Path(args.out)
    for name in DEMO_FOLDERS:  # every folder checked before the first run, not after minutes of it
        reason = outputs.clash_reason(out / name)
        if reason:
            print(f"drilljax demo: {reason}. Nothing was computed.", file=sys.stderr)
            return EXIT_USAGE
    started = time.perf_counter()
    # --quiet: the stages' tables are not shown (warnings and errors still are, on stderr)
    with contextlib.redirect_stdout(io.StringIO()) if args.quiet else contextlib.nullcontext():
        _demo_stages(args, out)
    elapsed = time.perf_counter() - started
    if args.quiet:
        made = [name for name in DEMO_FOLDERS if (out / name).is_dir()]
        print(f"wrote {out}/: {', '.join(made)} (demo finished in {elapsed:.1f} s)")
    else:
        print(f"\ndemo finished in {elapsed:.1f} s; outputs under {out}/")
    return 0


def _demo_stages(args, out: Path) -> None:
    from drilljax.config import load_config

    for name, preset_name, title in DEMO_CASES:
        overrides = {"numerics.duration_s": 15.0 if args.quick else 30.0} if name.startswith("field") else {}
        if name == "field-stick-slip":
            overrides["operation.omega_rad_s"] = 10.0
        config = load_config({"preset": preset_name}, overrides=overrides)
        print(f"\n== {title}  ->  {out / name}")
        summary = run_simulation(config, out / name, quiet=args.quiet, title=title)
        _print_summary(summary)
    if not args.no_identification:
        stages = _plugins("drilljax.demo")
        if not stages:
            print("\n(the identification package is not installed: skipping the regression and fit)")
        for stage in stages:
            stage(out, args.quiet, args.quick)
    if not args.no_map:
        _demo_map(out, args.quiet, args.quick)


def add_config_argument(parser: argparse.ArgumentParser, help_text: str) -> None:
    """The config as SPEC §6 writes it for this command (positional) or as ``--config``, the way
    regress, fit and synth take it; :func:`main` checks that exactly one is given."""
    parser.add_argument("config", nargs="?", default=None, help=f"{help_text}; or give it as --config")
    parser.add_argument("--config", dest="config_option", default=None, metavar="CONFIG",
                        help="the same, as an option (as regress, fit and synth take it)")


def _resolve_config(args) -> str:
    """Merge the positional config and ``--config`` into ``args.config``; a usage problem or ""."""
    if not hasattr(args, "config_option"):
        return ""
    given = [c for c in (args.config, args.config_option) if c is not None]
    if not given:
        return "the config is required: drilljax {0} CONFIG.toml (or --config CONFIG.toml)".format(args.command)
    if len(given) == 2 and given[0] != given[1]:
        return f"two configs given ({given[0]} and --config {given[1]}); give one"
    args.config = given[0]
    return ""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="drilljax",
        description="Differentiable simulation of rotary drilling with a PDC bit (bit-rock interaction).",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("simulate", help="simulate one configuration",
                       description="Simulate one configuration (SPEC §4: its preset, its keys and the --set "
                                   "overrides) and write timeseries.csv, summary.json (the SPEC §6 metrics over "
                                   "the analysis window, with the regime) and plot.png.")
    add_config_argument(p, "TOML configuration (SPEC §4)")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config key (repeatable), e.g. --set numerics.duration_s=5")
    add_output_arguments(p, "simulate")
    p.set_defaults(func=_cmd_simulate)

    for register in _plugins("drilljax.commands"):  # regress, fit, synth, cuttings (identification)
        register(sub)
    p = sub.add_parser("riser", help="marine riser of Appendix C (SPEC §8)",
                       description="Simulate the marine riser of thesis Appendix C (SPEC §8: a lumped-segment "
                                   "model under waves, current and top tension) and write timeseries.csv, "
                                   "summary.json (ω_n1, displacements, stresses) and its plots (docs/riser.md).")
    add_config_argument(p, "riser TOML configuration (SPEC §8; kind = \"riser\")")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a config key (repeatable), e.g. --set riser.top_tension_factor=1.6")
    p.add_argument("--modes", type=whole_number, nargs="?", const=5, default=None, metavar="N",
                   help="only the first N (default 5) natural frequencies and lateral mode shapes of the "
                        "linearisation about the static state, in seconds for any riser.segments: modes.csv, "
                        "mode_shapes.csv, summary.json, modes.png (no time integration)")
    add_output_arguments(p, "riser")
    p.set_defaults(func=_cmd_riser)
    try:
        from drilljax._cli_map import add_map_command
    except ImportError:  # pragma: no cover - the maps module is optional while it is built
        add_map_command = None
    if add_map_command is not None:
        add_map_command(sub)
    from drilljax._cli_stability import add_stability_command

    add_stability_command(sub)

    p = sub.add_parser("demo", help="the pipeline on presets and shipped data",
                       description="Run the whole pipeline on presets and the shipped lab-like data "
                                   "(data/examples): two field-string runs and the lab rig, the regression and "
                                   "the fit of the shipped data, and a coarse stability map, each in its folder "
                                   "under --out (" + ", ".join(DEMO_FOLDERS) + ").")
    add_output_arguments(p, "demo")
    p.add_argument("--no-identification", action="store_true", help="skip the regression and fit")
    p.add_argument("--no-map", action="store_true", help="skip the stability map")
    p.add_argument("--quick", action="store_true",
                   help="about a minute on 2 cores: shorter field runs, a 3 x 3 map, and of the identification "
                        "the regression and the drop tests only; without it the demo also fits every parameter "
                        "to the shipped data through the simulator (the fit alone: about 2.5 minutes on 2 cores, "
                        "as the README's Quickstart states)")
    p.set_defaults(func=_cmd_demo)
    return parser


def _one_line_warning(message, category, filename, lineno, file=None, line=None, *, command=None):
    # A user sees what the warning says, not the source line that raised it, prefixed like every other
    # line a command prints to stderr.
    prefix = f"drilljax {command}: " if command else ""
    print(f"{prefix}warning: {' '.join(str(message).split())}", file=file or sys.stderr)


def main(argv=None) -> int:
    """Parse, check the output folder, run; exit codes: 0 done, 1 a run faulted, 2 usage, 130 interrupted
    (SIGINT), 143 terminated (SIGTERM)."""
    import warnings

    from drilljax.outputs import OutputBusy, clash_reason, command_scope, unwritable_reason

    as_program = argv is None  # the drilljax command itself, not a call from Python
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    args = build_parser().parse_args(argv)
    problem = _resolve_config(args)
    if problem:
        print(f"drilljax {args.command}: {problem}", file=sys.stderr)
        return EXIT_USAGE
    force = bool(getattr(args, "force", False))
    if getattr(args, "out", None) is not None:
        reason = unwritable_reason(args.out) or clash_reason(args.out, args.command, force)
        if reason:
            print(f"drilljax {args.command}: --out: {reason}. Nothing was computed.", file=sys.stderr)
            return EXIT_USAGE
    shown = warnings.showwarning
    warnings.showwarning = functools.partial(_one_line_warning, command=args.command)
    previous_term = _terminate_as_interrupt()
    try:
        with command_scope(args.command, force=force):  # every output set it writes is labelled as its own
            return args.func(args)
    except OutputBusy as err:  # a second writer, or another command's set that appeared meanwhile
        print(f"drilljax {args.command}: {err}. Nothing was written.", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as err:
        terminated = isinstance(err, Terminated)
        print(f"drilljax {args.command}: {'terminated' if terminated else 'interrupted'}; finished files are whole, "
              f"unfinished ones were not written", file=sys.stderr)
        code = (128 + err.signum) if terminated else EXIT_INTERRUPTED
        if as_program:
            _exit_now(code)
        return code
    except OSError as err:  # a full disk, a folder that vanished: the environment, not the input
        if debug:
            raise
        print(f"drilljax {args.command}: {err.strerror or err}: {err.filename or ''}. Nothing was written.",
              file=sys.stderr)
        return EXIT_FAILED
    except Exception as err:  # noqa: BLE001 - the last line of defence: one line, not a traceback
        if debug:
            raise
        print(f"drilljax {args.command}: internal error: {type(err).__name__}: {err} "
              f"(rerun with --debug for the traceback)", file=sys.stderr)
        return EXIT_FAILED
    finally:
        warnings.showwarning = shown
        for signum, handler in (previous_term or {}).items():
            signal.signal(signum, handler)


def _exit_now(code: int) -> None:
    """End the process at once with ``code``, the output sets and locks already cleaned up. Why not return:
    a signal during a compile leaves XLA's threads running, and the interpreter's finalisation then
    segfaulted (exit 139 after "terminated", a SIGTERM 3.5 s into `drilljax simulate`)."""
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised where the program runs: a KeyboardInterrupt, so every clean-up written for
    Ctrl-C (output sets, locks) runs for it too, told apart only for the exit status (128 + the signal:
    143, 129; not 130)."""

    def __init__(self, signum: int = signal.SIGTERM):
        super().__init__()
        self.signum = int(signum)


def _terminate_as_interrupt():
    """SIGTERM and SIGHUP (a closed terminal: it left the lock behind) raise :class:`Terminated`, so output
    sets and locks clean up as on Ctrl-C; returns the old handlers by signal (None off the main thread)."""
    def handler(signum, frame):
        raise Terminated(signum)

    try:
        return {signum: signal.signal(signum, handler) for signum in (signal.SIGTERM, signal.SIGHUP)}
    except ValueError:  # not the main thread (a test runner's worker): leave it
        return None


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
