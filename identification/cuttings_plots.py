"""The four cuttings figures of SPEC §7 (thesis Appendix D, Figs. 3, 4, 6, 11).

Each function takes a :class:`identification.cuttings.CuttingsResult` and returns a
Matplotlib Figure (the caller saves and closes it):

* :func:`plot_psd`: cumulative % passing against sieve size on a log axis (Fig. 4);
* :func:`plot_rosin_rammler`: ln(−ln R) against ln x with the fitted lines and d′ (Fig. 3);
* :func:`plot_bar_psd`: one stacked bar per sample, a colour per size fraction (Fig. 6);
* :func:`plot_trends`: CI, d′, WOB and ROP against sample or depth (Fig. 11 b, c), and against WOB
  with the regrinding threshold marked.
"""

from __future__ import annotations

import math

# No matplotlib.use() here: a library must not switch a notebook's backend.
import matplotlib.pyplot as plt
import numpy as np

__all__ = ["plot_psd", "plot_rosin_rammler", "plot_bar_psd", "plot_trends", "fraction_labels", "sieve_axis"]

_MARKERS = "osD^vP*Xh<>p"


def _colors(n: int):
    cmap = plt.get_cmap("viridis" if n > 10 else "tab10")
    return [cmap(i / max(n - 1, 1)) if n > 10 else cmap(i) for i in range(n)]


def _legend(ax, n: int):
    if n <= 12:
        ax.legend(fontsize=7, ncol=2 if n > 6 else 1, title="sample", title_fontsize=7)


def sieve_axis(ax, sizes_um) -> None:
    """A log x axis ticked at the sieve sizes [µm] (plain numbers, no crowded minor labels)."""
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator

    sizes = sorted({float(x) for x in sizes_um if x > 0})
    ax.set_xscale("log")
    ax.xaxis.set_major_locator(FixedLocator(sizes))
    ax.xaxis.set_major_formatter(plt.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_locator(NullLocator())
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.tick_params(axis="x", labelsize=8)


def plot_psd(result, title: str = ""):
    """Cumulative % passing against sieve mesh size (log axis), one curve per sample."""
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    colors = _colors(len(result))
    for k, s in enumerate(result.samples):
        sieve = s.mesh_um > 0
        ax.plot(s.mesh_um[sieve], s.cumulative_passing_pct[sieve], marker=_MARKERS[k % len(_MARKERS)], ms=4,
                color=colors[k], lw=1.0, label=s.sample_id)
    sieve_axis(ax, result.sieves_um)
    ax.set_xlabel("sieve mesh size x (µm, log scale)")
    ax.set_ylabel("cumulative passing (% by weight)")
    ax.set_ylim(0, 100)
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title(title or "Particle size distribution (the further right, the coarser)")
    _legend(ax, len(result))
    fig.tight_layout()
    return fig


def plot_rosin_rammler(result, title: str = ""):
    """The Rosin–Rammler diagram: ln(−ln R) against x on log axes, points, fitted lines, d′ at R = 36.79 %."""
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    colors = _colors(len(result))
    lo = min((s.rosin_rammler.x_um.min() for s in result.samples if s.rosin_rammler.n_points), default=100.0)
    hi = max((s.rosin_rammler.x_um.max() for s in result.samples if s.rosin_rammler.n_points), default=1000.0)
    grid = np.geomspace(lo / 1.5, hi * 1.5, 50)
    for k, s in enumerate(result.samples):
        rr = s.rosin_rammler
        if rr.n_points == 0:
            continue
        y = np.log(-np.log(rr.retained_fraction))
        label = s.sample_id
        if math.isfinite(rr.dprime_um):
            label += f": d′ = {rr.dprime_um:.0f} µm, m = {rr.m:.2f}"
            ax.plot(grid, rr.m * np.log(grid) + rr.intercept, "-", lw=0.8, color=colors[k])
        ax.plot(rr.x_um, y, _MARKERS[k % len(_MARKERS)], ms=4, color=colors[k], label=label)
    ax.axhline(0.0, color="k", lw=0.7, ls=":")
    ax.text(grid[0], 0.05, "R = 36.79 % (x = d′)", fontsize=7, va="bottom")
    sieve_axis(ax, result.sieves_um)
    ax.set_xlabel("sieve mesh size x (µm, log scale)")
    ax.set_ylabel("ln(−ln R)   (R: cumulative fraction retained)")
    right = ax.secondary_yaxis("right", functions=(lambda y: y, lambda y: y))
    ticks = np.array([1, 5, 20, 36.79, 60, 80, 95, 99])
    right.set_yticks(np.log(-np.log(ticks / 100)))
    right.set_yticklabels([f"{t:g}" for t in ticks])
    right.set_ylabel("cumulative retained R (%)")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title(title or "Rosin–Rammler diagram: R(x) = exp(−(x/d′)^m)")
    if len(result) <= 12:
        ax.legend(fontsize=6.5, loc="upper left")
    fig.tight_layout()
    return fig


def fraction_labels(sieves_um) -> list:
    """Labels of the size fractions retained on each sieve (coarsest first, the pan last), in µm."""
    sieves = [x for x in sieves_um if x > 0]
    labels = [f"> {sieves[0]:g} µm"]
    labels += [f"{lo:g}–{hi:g} µm" for hi, lo in zip(sieves[:-1], sieves[1:])]
    labels.append(f"< {sieves[-1]:g} µm (pan)")
    return labels


def plot_bar_psd(result, title: str = "", x_labels=None):
    """The bar PSD diagram (Appendix D Fig. 6): one bar per sample, stacked weight % per size fraction.

    The coarsest fraction sits at the bottom; the colours run from dark (coarse) to light
    (the pan). ``x_labels`` replaces the sample ids under the bars (e.g. the WOB).
    """
    sizes = result.sieves_um
    labels = fraction_labels(sizes)
    cmap = plt.get_cmap("cividis")
    colors = [cmap(i / max(len(sizes) - 1, 1)) for i in range(len(sizes))]
    n = len(result)
    fig, ax = plt.subplots(figsize=(max(5.0, 0.55 * n + 3.2), 4.4))
    x = np.arange(n)
    bottom = np.zeros(n)
    for j, size in enumerate(sizes):
        heights = np.array([float(s.weight_pct[s.mesh_um == size].sum()) for s in result.samples])
        ax.bar(x, heights, bottom=bottom, color=colors[j], edgecolor="white", lw=0.5, width=0.75, label=labels[j])
        for i in range(n):
            if heights[i] >= 6:
                shade = "white" if j < len(sizes) / 2 else "black"
                ax.text(x[i], bottom[i] + heights[i] / 2, f"{heights[i]:.0f}", ha="center", va="center",
                        fontsize=6.5, color=shade)
        bottom += heights
    ax.set_xticks(x)
    ax.set_xticklabels(x_labels if x_labels is not None else [s.sample_id for s in result.samples],
                       rotation=0 if n <= 10 else 60, fontsize=8)
    ax.set_xlabel("sample")
    ax.set_ylabel("weight retained (%)")
    ax.set_ylim(0, 100)
    handles, names = ax.get_legend_handles_labels()
    ax.legend(handles[::-1], names[::-1], fontsize=7, title="size fraction", title_fontsize=7,
              loc="center left", bbox_to_anchor=(1.01, 0.5))
    ax.set_title(title or "Bar PSD diagram: weight % per size fraction (coarsest at the bottom)")
    ax.grid(False)
    fig.tight_layout()
    return fig


def _wob_unit(wob_n) -> tuple:
    """(unit, factor from N) of a WOB axis: kN from 10 kN up (field wells), N below (the lab rig)."""
    return ("kN", 1e-3) if float(np.nanmax(wob_n)) >= 1e4 else ("N", 1.0)


def _sample_panels(axes, table, x) -> None:
    """CI, d′ (±1 SE), WOB and ROP (and ROP_n) against ``x``, one per axis."""
    ax = axes[0]
    ax.plot(x, table.coarseness_index, "o-", color="C0")
    ax.set_ylabel("coarseness index CI (-)")
    ax = axes[1]
    ax.errorbar(x, table.rr_dprime_um, yerr=table.rr_dprime_um_stderr, fmt="s-", color="C1", capsize=3)
    ax.set_ylabel("RR mean size d′ (µm)")
    ax = axes[2]
    if "wob_n" in table:
        unit, factor = _wob_unit(table.wob_n)
        ax.plot(x, table.wob_n * factor, "^-", color="C2")
        ax.set_ylabel(f"WOB ({unit})")
    else:
        ax.text(0.5, 0.5, "no wob_n in the samples file", ha="center", va="center", transform=ax.transAxes)
        ax.set_ylabel("WOB")
    _rop_panel(axes[3], table, x)
    for a in axes:
        a.grid(True, alpha=0.3)


def _rop_panel(ax, table, x) -> None:
    if "rop_m_h" in table:
        ax.plot(x, table.rop_m_h, "v-", color="C3", label="ROP")
        if "rop_n_m_h" in table:
            ax.plot(x, table.rop_n_m_h, "v--", color="C4", label="ROP_n (at 100 rpm, eq. 1)")
        ax.legend(fontsize=7, loc="upper left")
    else:
        ax.text(0.5, 0.5, "no rop_m_h in the samples file", ha="center", va="center", transform=ax.transAxes)
    ax.set_ylabel("ROP (m/h)")


def _against_wob(axes, table) -> None:
    """CI, d′ and ROP against WOB, each size with its two-segment fit and regrinding threshold
    (:func:`identification.cuttings.regrinding_threshold`) marked, and the fit's SSR scan."""
    from matplotlib.ticker import NullFormatter

    from identification.cuttings import REGRIND_MAX_SSR_RATIO, regrinding_threshold

    order = np.argsort(table.wob_n.to_numpy(), kind="stable")
    table = table.iloc[order].reset_index(drop=True)
    unit, factor = _wob_unit(table.wob_n)
    w = table.wob_n.to_numpy(float)
    x = w * factor
    axes[0].plot(x, table.coarseness_index, "o", color="C0", label="sample")
    axes[0].set_ylabel("coarseness index CI (-)")
    axes[1].errorbar(x, table.rr_dprime_um, yerr=table.rr_dprime_um_stderr, fmt="s", color="C1", capsize=3,
                     label="sample (±1 SE)")
    axes[1].set_ylabel("RR mean size d′ (µm)")
    _rop_panel(axes[2], table, x)
    found = []
    grid = np.linspace(w.min(), w.max(), 200)
    for ax, column, name, colour in ((axes[0], "coarseness_index", "CI", "C0"),
                                     (axes[1], "rr_dprime_um", "d′", "C1")):
        th = regrinding_threshold(w, table[column])
        if th.breaks_n.size:
            ax.plot(grid * factor, th.line(grid), "-", lw=0.9, color=colour, alpha=0.7, label="two-segment fit")
            if th.ssr_line > 0:
                axes[3].plot(th.breaks_n * factor, th.ssr / th.ssr_line, color=colour, label=name)
        if th.detected:
            found.append((name, th.wob_n * factor, colour))
            ax.axvline(th.wob_n * factor, color="k", lw=0.9, ls="--")
            at = f"{th.wob_n * factor:.1f} kN" if unit == "kN" else f"{th.wob_n:.0f} N"
            ax.annotate(f"regrinding threshold\n{at} ({name})",
                        (th.wob_n * factor, 0.04), xycoords=("data", "axes fraction"), xytext=(4, 0),
                        textcoords="offset points", fontsize=7, ha="left", va="bottom",
                        bbox=dict(boxstyle="round,pad=0.15", fc="w", ec="none", alpha=0.8))
        else:
            ax.text(0.99, 0.04, f"no regrinding threshold in {name}: {th.reason}", transform=ax.transAxes,
                    ha="right", va="bottom", fontsize=7, color="0.3",
                    bbox=dict(boxstyle="round,pad=0.15", fc="w", ec="none", alpha=0.8))
        ax.legend(fontsize=7, loc="upper left")
    for name, at, colour in found:
        for ax in axes[2:]:
            ax.axvline(at, color=colour, lw=0.9, ls="--", label=f"threshold ({name})" if ax is axes[3] else None)
    ax = axes[3]
    if ax.lines:
        ax.axhline(REGRIND_MAX_SSR_RATIO, color="0.4", lw=0.7, ls=":",
                   label=f"detection limit {REGRIND_MAX_SSR_RATIO:g}")
        ax.set_yscale("log")
        # plain numbers (0.9, 0.01), not 9×10⁻¹: the minor ones labelled only on a narrow range
        plain = plt.FuncFormatter(lambda v, _: f"{v:g}")
        lo, hi = ax.get_ylim()
        ax.yaxis.set_major_formatter(plain)
        ax.yaxis.set_minor_formatter(plain if hi < 10 * lo else NullFormatter())
        ax.legend(fontsize=7, loc="upper right")
    else:
        ax.text(0.5, 0.5, "too few distinct WOBs for a two-segment fit", ha="center", va="center",
                transform=ax.transAxes)
    ax.set_ylabel("SSR / straight line's\n(two-segment fit)")
    axes[-1].set_xlabel(f"WOB ({unit}); two-segment fit: break point")
    for a in axes:
        a.grid(True, alpha=0.3)


def plot_trends(result, title: str = ""):
    """CI, d′ (with ±1 SE), WOB and ROP (and ROP_n) against depth, or against the sample where depth is absent.

    With a ``wob_n`` column (at least two distinct WOBs) a left column plots CI, d′ and ROP
    against WOB, as §4.3.1 reads the regrinding threshold, with the threshold that
    :func:`identification.cuttings.regrinding_threshold` finds in CI and in d′ marked by a
    vertical line (or a note saying why none), and the two-segment fit's SSR against its break
    point. Panels whose column the samples file lacks say so instead of plotting.
    """
    table = result.table()
    by_depth = "depth_m" in table
    x = table["depth_m"].to_numpy() if by_depth else np.arange(len(table))
    by_wob = "wob_n" in table and np.unique(table.wob_n.to_numpy(float)).size >= 2
    if by_wob:
        fig, grid = plt.subplots(4, 2, figsize=(12.0, 8.6), sharex="col", constrained_layout=True)
        _against_wob(grid[:, 0], table)
        axes = grid[:, 1]
        grid[0, 0].set_title("against WOB: the regrinding threshold (§4.3.1)", fontsize=10)
        axes[0].set_title("against depth" if by_depth else "per sample", fontsize=10)
    else:
        fig, axes = plt.subplots(4, 1, figsize=(6.4, 8.0), sharex=True, constrained_layout=True)
    _sample_panels(axes, table, x)
    if by_depth:
        axes[-1].set_xlabel("depth (m)")
    else:
        axes[-1].set_xticks(x)
        axes[-1].set_xticklabels(table.sample_id, rotation=0 if len(x) <= 10 else 60, fontsize=8)
        axes[-1].set_xlabel("sample")
    fig.suptitle(title or "Cuttings size and drilling parameters")
    return fig
