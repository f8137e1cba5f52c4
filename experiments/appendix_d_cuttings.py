"""Appendix D (ARMA 15-764): Table 1's sieve analysis of sample #36 and a Fig. 6/11-style bar PSD.

Table 1 (``data/thesis/appendix_d_table1.csv``) is run through ``identification.cuttings``
as the mass of a 100 g portion (the paper sieves 100 g, so weight % = grams): our weight %,
cumulative % retained and coarseness index beside the printed ones, and the Rosin-Rammler
d' and m that the paper does not print for this sample. The paper's bar-PSD data (Figs. 6,
11-13) are not printed either, so the bar PSD is drawn for the shipped synthetic section
``data/examples/cuttings`` (8 samples at WOB 40-90 kN with regrinding above 72 kN, made by
``experiments/make_cuttings_example.py`` from known Rosin-Rammler laws), laid out as Fig. 11:
(a) the bar PSD, (b) WOB and ROP, (c) CI and d', with the fitted d' against its truth.

Writes results/appendix_d_table1.csv (per size fraction, thesis and ours),
results/appendix_d_summary.csv (CI and the RR fit of #36), results/appendix_d_section.csv
(the example section: per sample, ours and the truth), results/appendix_d_threshold.csv (the
WOB where d' and CI turn over: the break of a continuous two-segment least-squares line,
against the example's 72 kN and the paper's 70-75 kN) and results/appendix_d_table1.png,
results/appendix_d_bar_psd.png.

    python experiments/appendix_d_cuttings.py [--quick] [--out results]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np
import pandas as pd

from experiments import common
from identification.cuttings import analyse, analyse_sample
from identification.cuttings_plots import fraction_labels, sieve_axis

EXAMPLE = common.REPO / "data" / "examples" / "cuttings"
THESIS_CI = 335.15
THRESHOLD_KN = (70.0, 75.0)  # §4.3.1
TRUE_BREAK_KN = 72.0  # experiments/make_cuttings_example.py


def hinge_break(w, y, n_grid: int = 401) -> float:
    """Break point w0 of the continuous two-segment least-squares line y = a + b w + c max(w - w0, 0)."""
    grid = np.linspace(w[1], w[-2], n_grid)
    ssr = []
    for w0 in grid:
        design = np.column_stack([np.ones_like(w), w, np.maximum(w - w0, 0.0)])
        coef, *_ = np.linalg.lstsq(design, y, rcond=None)
        ssr.append(float(np.sum((y - design @ coef) ** 2)))
    return float(grid[int(np.argmin(ssr))])


def table1(run):
    thesis = common.read_thesis_table("appendix_d_table1.csv")
    sample = analyse_sample(thesis.mesh_um, thesis.weight_pct, "36")
    ours = sample.table()
    rows = pd.DataFrame({
        "size_range_mm": thesis.size_range_mm, "mesh_um": thesis.mesh_um,
        "thesis_weight_pct": thesis.weight_pct, "weight_pct": ours.weight_pct,
        "thesis_cumulative_pct": thesis.cumulative_weight_pct, "cumulative_retained_pct": ours.cumulative_retained_pct,
        "cumulative_passing_pct": ours.cumulative_passing_pct,
        "cumulative_diff_pct_points": ours.cumulative_retained_pct - thesis.cumulative_weight_pct})
    rr = sample.rosin_rammler
    summary = pd.DataFrame([
        {"quantity": "coarseness_index", "thesis": THESIS_CI, "ours": sample.coarseness_index, "stderr": np.nan},
        {"quantity": "sum_weight_pct", "thesis": 100.0, "ours": float(thesis.weight_pct.sum()), "stderr": np.nan},
        {"quantity": "rr_dprime_um", "thesis": np.nan, "ours": rr.dprime_um, "stderr": rr.dprime_um_stderr},
        {"quantity": "rr_m", "thesis": np.nan, "ours": rr.m, "stderr": rr.m_stderr},
        {"quantity": "rr_dprime_um_ols_stderr", "thesis": np.nan, "ours": rr.ols_dprime_um_stderr, "stderr": np.nan},
        {"quantity": "rr_m_ols_stderr", "thesis": np.nan, "ours": rr.ols_m_stderr, "stderr": np.nan},
        {"quantity": "rr_r2", "thesis": np.nan, "ours": rr.r2, "stderr": np.nan},
    ])
    run.csv("appendix_d_table1.csv", rows)
    run.csv("appendix_d_summary.csv", summary)

    import matplotlib.pyplot as plt

    fig, (ax_psd, ax_rr) = plt.subplots(1, 2, figsize=(10, 3.8))
    sieve = sample.mesh_um > 0
    ax_psd.semilogx(sample.mesh_um[sieve], sample.cumulative_passing_pct[sieve], "o-", color="C0", label="ours")
    ax_psd.semilogx(thesis.mesh_um[sieve], 100 - thesis.cumulative_weight_pct[sieve], "x", ms=9, color="k",
                    label="Table 1 (100 − cumulative retained)")
    ax_psd.set_xlabel("sieve mesh size x (µm, log scale)")
    ax_psd.set_ylabel("cumulative passing (% by weight)")
    ax_psd.set_ylim(0, 100)
    ax_psd.legend()
    ax_psd.set_title(f"Table 1, sample #36: CI = {sample.coarseness_index:.2f} (printed: {THESIS_CI})")
    grid = np.geomspace(200, 4000, 50)
    ax_rr.semilogx(rr.x_um, np.log(-np.log(rr.retained_fraction)), "o", color="C1", label="sieves, 0 < R < 1")
    ax_rr.semilogx(grid, rr.m * np.log(grid) + rr.intercept, "-", color="C1",
                   label=f"d′ = {rr.dprime_um:.0f} ± {rr.dprime_um_stderr:.0f} µm, m = {rr.m:.3f} ± {rr.m_stderr:.3f}")
    ax_rr.axhline(0, color="k", lw=0.6, ls=":")
    ax_rr.set_xlabel("sieve mesh size x (µm, log scale)")
    ax_rr.set_ylabel("ln(−ln R)  (R: cumulative fraction retained)")
    ax_rr.legend(loc="lower right")
    for ax in (ax_psd, ax_rr):
        sieve_axis(ax, thesis.mesh_um)
    ax_rr.set_title("Rosin–Rammler line of sample #36")
    for ax, label in zip((ax_psd, ax_rr), "ab", strict=True):
        common.panel_label(ax, f"({label})")
    fig.tight_layout()
    run.png("appendix_d_table1.png", fig)
    return rows, summary


def section(run):
    result = analyse(EXAMPLE / "sieves.csv", EXAMPLE / "samples.csv")
    truth = pd.read_csv(EXAMPLE / "truth.csv")
    table = result.table()
    table["true_dprime_um"] = truth.dprime_um.to_numpy()
    table["true_m"] = truth.m.to_numpy()
    table["dprime_error_in_stderr"] = (table.rr_dprime_um - table.true_dprime_um) / table.rr_dprime_um_stderr
    table["m_error_in_stderr"] = (table.rr_m - table.true_m) / table.rr_m_stderr
    run.csv("appendix_d_section.csv", table)
    wob = table.wob_n.to_numpy() / 1e3
    run.csv("appendix_d_threshold.csv", pd.DataFrame([
        {"size_measure": name, "break_wob_kn": hinge_break(wob, table[column].to_numpy()),
         "true_break_wob_kn": TRUE_BREAK_KN, "thesis_lo_kn": THRESHOLD_KN[0], "thesis_hi_kn": THRESHOLD_KN[1]}
        for name, column in (("rr_dprime_um", "rr_dprime_um"), ("coarseness_index", "coarseness_index"))]))

    import matplotlib.pyplot as plt

    wob_kn = table.wob_n.to_numpy() / 1e3
    fig = plt.figure(figsize=(11, 7.2))
    grid = fig.add_gridspec(2, 2, width_ratios=(1.35, 1), hspace=0.35, wspace=0.3)
    ax_bar = fig.add_subplot(grid[:, 0])
    sizes = result.sieves_um
    labels = fraction_labels(sizes)
    cmap = plt.get_cmap("cividis")
    bottom = np.zeros(len(table))
    x = np.arange(len(table))
    for j, size in enumerate(sizes):
        heights = np.array([float(s.weight_pct[s.mesh_um == size].sum()) for s in result.samples])
        ax_bar.bar(x, heights, bottom=bottom, color=cmap(j / (len(sizes) - 1)), edgecolor="white", lw=0.5,
                   label=labels[j])
        bottom += heights
    ax_bar.set_xticks(x)
    ax_bar.set_xticklabels([f"{s}\n{w:.0f}" for s, w in zip(table.sample_id, wob_kn, strict=True)], fontsize=8)
    ax_bar.set_xlabel("sample / WOB (kN)")
    ax_bar.set_ylabel("weight retained (%)")
    ax_bar.set_ylim(0, 100)
    ax_bar.grid(False)
    handles, names = ax_bar.get_legend_handles_labels()
    ax_bar.legend(handles[::-1], names[::-1], fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=4)
    ax_perf = fig.add_subplot(grid[0, 1])
    ax_perf.plot(x, wob_kn, "^-", color="C2", label="WOB (kN)")
    ax_perf.plot(x, table.rop_m_h, "v-", color="C3", label="ROP (m/h)")
    ax_perf.plot(x, table.rop_n_m_h, "v--", color="C4", label="ROP_n at 100 rpm (m/h)")
    ax_perf.set_ylabel("WOB (kN), ROP (m/h)")
    ax_perf.legend(fontsize=7)
    ax_size = fig.add_subplot(grid[1, 1])
    ax_size.plot(x, table.coarseness_index, "o-", color="C0", label="CI (-)")
    ax_size.set_ylabel("coarseness index CI (-)")
    twin = ax_size.twinx()
    twin.errorbar(x, table.rr_dprime_um, yerr=table.rr_dprime_um_stderr, fmt="s-", color="C1", capsize=3,
                  label="d′ fitted (µm)")
    twin.plot(x, table.true_dprime_um, "k+", ms=9, label="d′ true (µm)")
    twin.set_ylabel("RR mean size d′ (µm)")
    twin.grid(False)
    lines = ax_size.get_legend_handles_labels()
    more = twin.get_legend_handles_labels()
    ax_size.legend(lines[0] + more[0], lines[1] + more[1], fontsize=7, loc="upper left", bbox_to_anchor=(0.06, 1.0))
    lo, hi = np.interp(THRESHOLD_KN, wob_kn, x)
    for ax in (ax_perf, ax_size):
        ax.axvspan(lo, hi, color="0.85", zorder=0)
        ax.set_xticks(x)
        ax.set_xticklabels(table.sample_id, fontsize=8)
        ax.set_xlabel("sample")
    ax_size.text((lo + hi) / 2, ax_size.get_ylim()[0], "70–75 kN\n(§4.3.1)", ha="center", va="bottom", fontsize=7,
                 zorder=5)
    for ax, label in zip((ax_bar, ax_perf, ax_size), "abc", strict=True):
        common.panel_label(ax, f"({label})")
    fig.suptitle("Fig. 11-style PSD analysis of the synthetic grey-shale section (data/examples/cuttings): "
                 "(a) bar PSD, (b) performance, (c) size", fontsize=9)
    run.png("appendix_d_bar_psd.png", fig)
    return table


def main(argv=None) -> int:
    args = common.parser(__doc__.splitlines()[0]).parse_args(argv)
    run = common.Run("appendix_d_cuttings", args)
    common.style()
    rows, summary = table1(run)
    table = section(run)  # instant: --quick runs the same
    print(common.markdown_table(rows, ".4g"))
    print(common.markdown_table(summary, ".5g"))
    print(common.markdown_table(pd.read_csv(run.out / "appendix_d_threshold.csv"), ".4g"))
    print(common.markdown_table(table[["sample_id", "wob_n", "rop_n_m_h", "coarseness_index", "rr_dprime_um",
                                       "rr_dprime_um_stderr", "true_dprime_um", "rr_m", "rr_m_stderr", "true_m"]]))
    run.finish()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
