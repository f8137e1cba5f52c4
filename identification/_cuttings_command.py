"""``drilljax cuttings`` (SPEC §7): sieve data to PSD, coarseness index and Rosin–Rammler.

    drilljax cuttings SIEVES.csv [--samples SAMPLES.csv] [--out DIR] [--force] [--quiet]

Writes ``cuttings.csv`` (one row per sample), ``cuttings.json`` and ``psd.png``,
``rosin_rammler.png``, ``bar_psd.png``, ``trends.png`` to DIR (default ``out/cuttings``). The
files are written as a set (``drilljax.outputs.output_set``): all of them into a temporary folder
inside DIR, then renamed into place, one writer per folder (a second one is refused), and a DIR
holding another command's set is refused unless ``--force``. A bad file: the message (file,
line, column) on stderr, exit status 2, nothing written. Warnings are one line each,
``warning: …``. ``--quiet``: no table, one line ``wrote ...``.

The main CLI registers it with ``add_cuttings_command(subparsers)``.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

from drilljax.cli import EXIT_USAGE, add_output_arguments

OUTPUTS = ("cuttings.csv", "cuttings.json", "psd.png", "rosin_rammler.png", "bar_psd.png", "trends.png")


def run_cuttings(sieves_path, samples_path=None, out_dir="out/cuttings", *, dpi: int = 120):
    """Load, analyse, draw, and write the SPEC §7 output set under ``out_dir``.

    Returns the :class:`identification.cuttings.CuttingsResult`. Raises DataError (bad
    input) before anything is written; ``drilljax.outputs.OutputBusy`` or OSError for the folder.
    """
    import matplotlib.pyplot as plt

    from drilljax import outputs
    from identification import cuttings_plots as plots
    from identification.cuttings import analyse

    result = analyse(sieves_path, samples_path)  # every input check, before any folder is touched
    table = result.table()
    payload = result.to_json_dict()
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise NotADirectoryError(f"{out_dir} exists and is not a folder")
    with outputs.output_set(out_dir) as tmp:  # the lock is taken before the figures are drawn
        outputs.write_csv(tmp / "cuttings.csv", table)
        outputs.write_json(tmp / "cuttings.json", payload)
        for name, draw in (("psd.png", plots.plot_psd), ("rosin_rammler.png", plots.plot_rosin_rammler),
                           ("bar_psd.png", plots.plot_bar_psd), ("trends.png", plots.plot_trends)):
            fig = draw(result)
            try:
                outputs.save_figure(tmp / name, fig, dpi=dpi)
            finally:
                plt.close(fig)
    return result


def format_table(result) -> str:
    """The per-sample results as a short text table."""
    table = result.table()
    lines = [f"{'sample':<12} {'CI':>8} {'d′ (µm)':>16} {'m':>14}" + (" ROP_n (m/h)" if "rop_n_m_h" in table else "")]
    for _, row in table.iterrows():
        line = (f"{row.sample_id!s:<12} {row.coarseness_index:>8.2f} "
                f"{row.rr_dprime_um:>8.1f} ± {row.rr_dprime_um_stderr:<5.2g} "
                f"{row.rr_m:>6.3f} ± {row.rr_m_stderr:<5.2g}")
        if "rop_n_m_h" in table:
            line += f" {row.rop_n_m_h:>11.3g}"
        lines.append(line)
    return "\n".join(lines)


def _cmd_cuttings(args) -> int:
    from drilljax.outputs import OutputBusy
    from identification.cuttings import CuttingsWarning
    from identification.data import DataError

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", CuttingsWarning)
            result = run_cuttings(args.sieves, args.samples, args.out)
    except (DataError, OutputBusy) as err:
        print(f"drilljax cuttings: {err}\nNothing was written.", file=sys.stderr)
        return EXIT_USAGE
    except OSError as err:
        print(f"drilljax cuttings: cannot write --out {args.out}: {err}\nNothing was written.", file=sys.stderr)
        return EXIT_USAGE
    seen = set()
    for note in caught:
        message = str(note.message)
        if message not in seen:
            seen.add(message)
            print(f"drilljax cuttings: warning: {message}", file=sys.stderr)
    print(f"wrote {Path(args.out)}/" + ", ".join(OUTPUTS))
    if not args.quiet:
        print(format_table(result))
    return 0


def add_cuttings_command(subparsers) -> argparse.ArgumentParser:
    """Register ``cuttings`` on an argparse subparsers object; returns its parser."""
    p = subparsers.add_parser(
        "cuttings",
        help="sieve analysis of cuttings: PSD, coarseness index, Rosin-Rammler (thesis Appendix D)",
        description="Per sample: weight % and cumulative % retained and passing, the coarseness index, the "
                    "Rosin-Rammler d' and m with standard errors, and ROP normalised to 100 rpm. Writes "
                    "cuttings.csv, cuttings.json, psd.png, rosin_rammler.png, bar_psd.png and trends.png.",
    )
    p.add_argument("sieves", metavar="SIEVES.csv",
                   help="sieve data in long form: sample_id, mesh_um, retained_g (pan: mesh_um = 0), SPEC §7")
    p.add_argument("--samples", metavar="SAMPLES.csv", default=None,
                   help="per-sample drilling data: sample_id and any of depth_m, wob_n, rop_m_h, rpm, bit, tool, "
                        "formation")
    add_output_arguments(p, "cuttings")
    p.set_defaults(func=_cmd_cuttings)
    return p
