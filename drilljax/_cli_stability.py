"""``drilljax stability``: the linear stability of steady drilling over two config keys (SPEC §9).

    drilljax stability CONFIG.toml --x KEY=LO:HI:N --y KEY=LO:HI:N [--set KEY=VALUE]... [--overlay MAP.csv]
                       [--out DIR] [--force] [--quiet]

Writes ``stability.csv`` (one row per cell, the map's cell order: the two keys, then
``drilljax.stability.STABILITY_COLUMNS``) and ``stability.png`` as one set. Every argument,
the config, every swept value and the overlay file are checked before any compute.
"""

from __future__ import annotations

import argparse
import io
import sys
from pathlib import Path

from drilljax.cli import EXIT_USAGE

OUTPUTS = ("stability.csv", "stability.png")


class OverlayError(ValueError):
    """A --overlay file that cannot be drawn over this grid."""


def read_overlay(path, x_key: str, y_key: str):
    """The map.csv of ``--overlay`` as a DataFrame; OverlayError names the file and what is wrong."""
    import pandas as pd

    from drilljax.inputs import read_regular_file

    try:
        raw = read_regular_file(path)
    except (OSError, ValueError) as err:
        raise OverlayError(f"--overlay {path}: {err}") from None
    try:
        frame = pd.read_csv(io.BytesIO(raw), comment="#")
    except (ValueError, pd.errors.ParserError, UnicodeDecodeError) as err:
        raise OverlayError(f"--overlay {path}: not a CSV file ({err})") from None
    missing = [c for c in (x_key, y_key, "regime") if c not in frame.columns]
    if missing:
        raise OverlayError(f"--overlay {path}: missing column(s) {', '.join(missing)}; it must be the map.csv of a "
                           f"`drilljax map` over the same keys ({x_key}, {y_key})")
    for key in (x_key, y_key):
        values = pd.to_numeric(frame[key], errors="coerce")
        if values.isna().any():
            line = int(values.isna().to_numpy().argmax()) + 2
            raise OverlayError(f"--overlay {path}: line {line}, column {key!r}: not a number")
    return frame


def run_stability(config, x, y, out_dir, *, overlay=None, quiet: bool = False, title: str | None = None):
    """Compute the grid of rightmost roots and write ``out_dir``/stability.csv and stability.png as a set."""
    from drilljax import _plotting, outputs
    from drilljax.stability import plot_stability, stability_grid

    out_dir = Path(out_dir)
    with outputs.folder_lock(out_dir):
        outputs.refuse_clash(out_dir)
        frame = stability_grid(config, x, y)
        where = Path(config.source).name if config.source else f"variant {config.variant}"
        fig = plot_stability(frame, x[0], y[0], overlay=overlay,
                             title=title or f"{where}: rightmost characteristic root of steady drilling")
        try:
            with outputs.output_set(out_dir) as tmp:
                outputs.write_csv(tmp / "stability.csv", frame)
                outputs.save_figure(tmp / "stability.png", fig)
        finally:
            _plotting.close(fig)
    return frame


def _cmd_stability(args) -> int:
    from drilljax._cli_map import AxisError, load_grid_config, parse_axis
    from drilljax.config import ConfigError
    from drilljax.outputs import OutputBusy

    try:
        x = parse_axis(args.x, "--x")
        y = parse_axis(args.y, "--y")
    except AxisError as err:
        print(f"drilljax stability: {err}", file=sys.stderr)
        return EXIT_USAGE
    try:
        config = load_grid_config(args, x, y)
        overlay = read_overlay(args.overlay, x[0], y[0]) if args.overlay else None
        frame = run_stability(config, x, y, Path(args.out), overlay=overlay, quiet=args.quiet)
    except (ConfigError, OverlayError, OutputBusy) as err:
        print(f"drilljax stability: {err}", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {args.out}/stability.csv, stability.png ({len(frame)} cells)")
    if not args.quiet:
        unstable = int((~frame["stable"]).sum())
        print(f"  unstable (Re λ > 0) {unstable:6d} cells, stable {len(frame) - unstable:6d}")
        for mode, count in frame["mode"].value_counts().items():
            print(f"  rightmost mode {mode:<10} {count:6d} cells")
        worst = frame.loc[frame["rightmost_real_1_s"].idxmax()]
        print(f"  largest growth rate {worst['rightmost_real_1_s']:.4g} 1/s at {worst['frequency_hz']:.4g} Hz "
              f"({x[0]} = {worst[x[0]]:.6g}, {y[0]} = {worst[y[0]]:.6g})")
    return 0


def add_stability_command(subparsers) -> argparse.ArgumentParser:
    """Register ``stability`` on an ``argparse`` subparsers object; returns its parser."""
    p = subparsers.add_parser(
        "stability", help="linear stability of steady drilling over two config keys (stability.csv, .png)",
        description="The rightmost characteristic root of the linearised delay model about steady drilling "
                    "(SPEC §9, docs/stability.md) at every cell of a grid over two physical parameters: its "
                    "growth rate, frequency, mode and the margin. Seconds for a 256 x 256 grid; no simulation.")
    from drilljax._cli_map import add_axis_arguments
    from drilljax.cli import add_config_argument, add_output_arguments

    add_config_argument(p, "TOML configuration (SPEC §4)")
    add_axis_arguments(p, "rig.tool=double-strong")
    p.add_argument("--overlay", default=None, metavar="MAP.csv",
                   help="the map.csv of a `drilljax map` over the same two keys: its simulated regimes are drawn "
                        "over the linear boundary")
    add_output_arguments(p, "stability")
    p.set_defaults(func=_cmd_stability)
    return p
