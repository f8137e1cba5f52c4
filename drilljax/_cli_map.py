"""``drilljax map``: a stability map over two config keys, to map.csv and map.png (SPEC §6).

    drilljax map CONFIG.toml --x KEY=LO:HI:N --y KEY=LO:HI:N [--set KEY=VALUE]... [--out DIR]
                 [--force] [--chunk-cells N] [--quiet]
                 [--distributed [--coordinator HOST:PORT --num-processes N --process-id I]]

``--x operation.omega_rad_s=5:25:41`` sweeps Omega_o over ``numpy.linspace(5, 25,
41)`` [rad/s]; values are in the key's SI unit (N, Pa, m, rad/s, ...). Every
argument, the config and every swept value are checked before any compute (an
unknown key with the closest valid one, as ``--set``); errors go to stderr with
status 2. A rerun with the same arguments resumes an interrupted map from
``DIR/map.csv`` (default DIR: ``out/map``). ``--quiet``: no progress bar and no
regime table, one line ``wrote ...``.

The lead wires :func:`add_map_command` into ``drilljax.cli.build_parser``.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from drilljax.cli import EXIT_USAGE
from drilljax.config import SCHEMA

_PERTURBATION = next(spec for spec in SCHEMA if spec.full == "numerics.perturbation")

OUTPUTS = ("map.csv", "map.meta.json", "map.png")


class AxisError(ValueError):
    """A ``--x``/``--y`` argument that is not ``KEY=LO:HI:N``."""


def parse_axis(text: str, flag: str = "--x") -> tuple:
    """``"KEY=LO:HI:N"`` -> ``(KEY, numpy.linspace(LO, HI, N))``.

    LO and HI are floats in the key's SI unit, N >= 1 an integer; N = 1 needs
    LO = HI. Raises AxisError naming the flag and what is wrong.
    """
    import numpy as np

    key, eq, spec = str(text).partition("=")
    key = key.strip()
    example = f"e.g. {flag} operation.wob_n=30000:90000:25"
    if not eq or not key:
        raise AxisError(f"{flag} {text!r}: expected KEY=LO:HI:N with KEY as section.key ({example})")
    parts = spec.split(":")
    if len(parts) != 3:
        raise AxisError(f"{flag} {text!r}: expected LO:HI:N after '{key}=', got {spec!r} ({example})")
    try:
        lo, hi = float(parts[0]), float(parts[1])
    except ValueError:
        raise AxisError(f"{flag} {text!r}: LO and HI must be numbers, got {parts[0]!r} and {parts[1]!r}") \
            from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise AxisError(f"{flag} {text!r}: LO and HI must be finite")
    try:
        n = int(parts[2])
    except ValueError:
        raise AxisError(f"{flag} {text!r}: N must be an integer number of values, got {parts[2]!r}") from None
    if n < 1:
        raise AxisError(f"{flag} {text!r}: N = {n} must be >= 1")
    from drilljax.maps import MAX_AXIS_VALUES

    if n > MAX_AXIS_VALUES:
        raise AxisError(f"{flag} {text!r}: N = {n:,} values, more than {MAX_AXIS_VALUES:,}; sweep a coarser grid")
    if n == 1 and lo != hi:
        raise AxisError(f"{flag} {text!r}: N = 1 needs LO = HI (one value), got {lo:g} and {hi:g}")
    if n > 1 and lo == hi:
        raise AxisError(f"{flag} {text!r}: LO = HI = {lo:g} with N = {n} repeats one value; use N = 1")
    return key, np.linspace(lo, hi, n)


def run_map(config, x, y, out_dir, quiet: bool = False, *, chunk_cells=None, title: str | None = None,
            metric: str = "stick_slip_severity", starts=()):
    """Compute (or resume) a map and write ``out_dir``/map.csv, map.meta.json and map.png.

    Args:
      config: validated base Config.
      x, y: ``(key, values)`` as for ``drilljax.maps.stability_map``.
      out_dir: output directory (created), labelled as a map's (``drilljax.outputs.output_claim``: a folder
        holding another command's set is refused unless the command line's --force).
      quiet: no progress bar.
      chunk_cells: cells per chunk (default by backend).
      title: figure title (default: the config's source and duration).
      starts: other start kicks to run each cell from (``stability_map``'s ``starts``).

    Returns the map DataFrame. Raises ConfigError / MapResumeError before any compute.
    """
    import jax

    from drilljax import _plotting, outputs
    from drilljax.maps import plot_map, stability_map, validate_grid

    out_dir = Path(out_dir)
    # Validate before creating anything, so a refused map leaves no directory behind.
    validate_grid(config, x, y)
    writer = jax.process_index() == 0  # multi-host: process 0 writes, the others compute
    if not writer:
        return stability_map(config, x, y, chunk_cells=chunk_cells, out_csv=out_dir / "map.csv",
                             progress=not quiet, starts=starts)
    # One writer per folder for the whole run: the CSV grows chunk by chunk, and two maps
    # appending to one file interleave their rows (outputs.OutputBusy names the holder).
    with outputs.folder_lock(out_dir), outputs.output_claim(out_dir, OUTPUTS):  # labelled as a map's folder
        frame = stability_map(config, x, y, chunk_cells=chunk_cells, out_csv=out_dir / "map.csv",
                              progress=not quiet, starts=starts)
        where = Path(config.source).name if config.source else f"variant {config.variant}"
        fig = plot_map(frame, x[0], y[0], title=title or f"{where}: {config.duration_s:g} s per cell, "
                       f"window from {config.window_start_s:g} s", metric=metric)
        outputs.save_figure(out_dir / "map.png", fig)
        _plotting.close(fig)
    return frame


def load_grid_config(args, x, y):
    """The config of a grid command (``map``, ``stability``) with both axes checked before any compute.

    An axis key that is not in the config gets the closest valid one, as ``--set`` does
    (``Config.get``); then every swept value goes through ``drilljax.maps.validate_grid``.
    Raises ConfigError naming the flag, key or value.
    """
    from drilljax.config import ConfigError, load_config
    from drilljax.maps import validate_grid

    config = load_config(args.config, overrides=args.set)
    for flag, text, key in (("--x", args.x, x[0]), ("--y", args.y, y[0])):
        try:
            config.get(key)
        except KeyError as err:
            raise ConfigError(f"{flag} {text}: {err.args[0]}") from None
    validate_grid(config, x, y)
    return config


def add_axis_arguments(p, set_example: str) -> None:
    """``--x``, ``--y`` and ``--set`` of a grid command."""
    p.add_argument("--x", required=True, metavar="KEY=LO:HI:N",
                   help="x axis: config key and linspace(LO, HI, N), e.g. operation.omega_rad_s=5:25:41")
    p.add_argument("--y", required=True, metavar="KEY=LO:HI:N",
                   help="y axis, e.g. operation.wob_n=30000:90000:25")
    p.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help=f"override a config key (repeatable), e.g. --set {set_example}")


def _cmd_map(args) -> int:
    from drilljax.config import ConfigError
    from drilljax.maps import MapResumeError
    from drilljax.outputs import OutputBusy

    try:
        x = parse_axis(args.x, "--x")
        y = parse_axis(args.y, "--y")
    except AxisError as err:
        print(f"drilljax map: {err}", file=sys.stderr)
        return EXIT_USAGE
    from drilljax.maps import map_metrics

    if args.metric not in map_metrics():
        print(f"drilljax map: --metric {args.metric!r}: expected one of {', '.join(map_metrics())}",
              file=sys.stderr)
        return EXIT_USAGE
    if args.chunk_cells is not None and args.chunk_cells < 1:
        print(f"drilljax map: --chunk-cells {args.chunk_cells} must be >= 1", file=sys.stderr)
        return EXIT_USAGE
    problem = _distributed_argument_problem(args)
    if problem:
        print(f"drilljax map: {problem}", file=sys.stderr)
        return EXIT_USAGE
    try:
        starts = parse_starts(args.starts)
    except AxisError as err:
        print(f"drilljax map: {err}", file=sys.stderr)
        return EXIT_USAGE
    try:
        config = load_grid_config(args, x, y)  # every refusal before the distributed runtime starts
        if args.distributed:
            _initialize_distributed(args)
        frame = run_map(config, x, y, Path(args.out), quiet=args.quiet, chunk_cells=args.chunk_cells,
                        metric=args.metric, starts=starts)
    except (ConfigError, MapResumeError, OutputBusy) as err:
        print(f"drilljax map: {err}", file=sys.stderr)
        return EXIT_USAGE
    out = Path(args.out)
    if args.distributed:
        import jax

        if jax.process_index() != 0:
            return 0
    counts = frame["regime"].where(frame["fault"] == "", "fault").value_counts()
    print(f"wrote {out}/map.csv, map.meta.json, map.png ({len(frame)} cells)")
    if args.quiet:
        return 0
    for regime, count in counts.items():
        print(f"  {regime:<24} {count:6d} cells")
    if starts:
        for motion, count in frame["settled_motion"].where(frame["fault"] == "", "fault").value_counts().items():
            print(f"  settled motion {motion:<13} {count:6d} cells")
    return 0


def parse_starts(text) -> tuple:
    """``--starts P1,P2,...``: the start kicks (numerics.perturbation values), each in that key's range."""
    if not text:
        return ()
    values = []
    for part in text.split(","):
        try:
            value = float(part)
        except ValueError:
            raise AxisError(f"--starts {text!r}: {part!r} is not a number") from None
        lo, hi = _PERTURBATION.lo, _PERTURBATION.hi
        if not (np.isfinite(value) and lo <= value <= hi):
            raise AxisError(f"--starts {text!r}: {part!r} must be a kick in [{lo:g}, {hi:g}], the range of "
                            "numerics.perturbation (V(0) = (1 + p) V0)")
        values.append(value)
    return tuple(values)


def _distributed_argument_problem(args) -> str:
    """What is wrong with the multi-host arguments, or "" (checked before anything starts)."""
    given = [name for name in ("coordinator", "num_processes", "process_id") if getattr(args, name) is not None]
    if given and not args.distributed:
        return f"--{given[0].replace('_', '-')} needs --distributed"
    n, i = args.num_processes, args.process_id
    if n is not None and n < 1:
        return f"--num-processes {n}: must be >= 1"
    if i is not None and (i < 0 or (n is not None and i >= n)):
        return f"--process-id {i}: must be in 0..{n - 1 if n is not None else 'N-1'} (--num-processes {n})"
    return ""


def _initialize_distributed(args) -> None:
    """``jax.distributed.initialize`` before any computation (one process per host).

    Without ``--coordinator``/``--num-processes``/``--process-id`` JAX reads
    ``JAX_COORDINATOR_ADDRESS`` or detects the cluster (SLURM, Open MPI, ...).
    """
    import jax

    # CPU hosts need a cross-process collectives backend for the result gather;
    # GPUs use NCCL and ignore this.
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(coordinator_address=args.coordinator, num_processes=args.num_processes,
                               process_id=args.process_id)


def add_map_command(subparsers) -> argparse.ArgumentParser:
    """Register ``map`` on an ``argparse`` subparsers object; returns its parser (``func`` set)."""
    p = subparsers.add_parser(
        "map", help="stability map over two config keys (map.csv, map.png)",
        description="Simulate every cell of a grid over two physical parameters and label its regime "
                    "(SPEC §6). Values are in the key's SI unit. A rerun resumes an interrupted map.")
    from drilljax.cli import add_config_argument, add_output_arguments

    add_config_argument(p, "TOML configuration (SPEC §4)")
    add_axis_arguments(p, "numerics.duration_s=30")
    p.add_argument("--starts", default=None, metavar="P1,P2,...",
                   help="also run every cell from these start kicks (numerics.perturbation values, e.g. "
                        "-0.5,0.1,0.3) and a twin kick, and mark the cells whose settled motion depends on the "
                        "start: columns start_spread, twin_spread, settled_motion (unique | coexisting | chaotic)")
    add_output_arguments(p, "map")
    p.add_argument("--chunk-cells", type=int, default=None, metavar="N",
                   help="cells per chunk (default: 256 on CPU, 16384 on GPU)")
    p.add_argument("--metric", default="stick_slip_severity", metavar="NAME",
                   help="the map.csv column shown as the heatmap beside the regimes (default: "
                        "stick_slip_severity; e.g. axial_severity, wob_std_n, mse_pa)")
    g = p.add_argument_group("multi-host (docs/maps.md): run the same command once per host")
    g.add_argument("--distributed", action="store_true",
                   help="call jax.distributed.initialize() first; the map is sharded over every host's "
                        "devices and process 0 writes the outputs")
    g.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                   help="coordinator address (default: $JAX_COORDINATOR_ADDRESS or cluster detection)")
    g.add_argument("--num-processes", type=int, default=None, metavar="N", help="number of processes")
    g.add_argument("--process-id", type=int, default=None, metavar="I", help="this process, 0..N-1")
    p.set_defaults(func=_cmd_map)
    return p
