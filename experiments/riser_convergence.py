"""The riser's natural frequencies against the number of segments and the continuous beam (issue 35).

The lumped model (``drilljax riser --modes``: the linearisation about the static state, no time
integration) at n = 10, 20, 40, 80, 160 segments, beside the continuous tensioned Euler-Bernoulli beam
with the same data, which we compute ourselves by Galerkin finite elements (Hermite cubics):

    EI y'''' - (T(x) y')' = omega^2 m y,   0 <= x <= d (x the depth from the top joint),

with EI = E I of the pipe, m = m_y / l (pipe, mud and added mass per length, as the lumped lateral
mass), T(x) = T_top - w x (T_top = k_tension (W_f - W_b)_total, w = (W_f - W_b) per length: the
lumped model's tension, decision 3 of drilljax.riser._model), y = 0 at both ends and a rotary
spring k_joint on the slope at each end (the lumped model's end joints). The element matrices are
the textbook ones (bending, geometric stiffness at the element's mid-point tension, consistent
mass); the beam is converged by doubling the elements (the table's last column: the change from
half as many).

Writes results/riser_convergence.csv, .md and .png.

    python experiments/riser_convergence.py [--quick] [--out results]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: this checkout's packages, not an installed copy's
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import matplotlib
import numpy as np
import pandas as pd
from scipy import sparse
from scipy.sparse.linalg import eigsh

from drilljax import outputs
from drilljax.riser import derive, linear_modes, load_riser_config

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

SEGMENTS = (10, 20, 40, 80, 160)
TENSIONS = (1.1, 1.6)
BEAM_ELEMENTS = (200, 400, 800)
THESIS_OMEGA_N1 = {1.1: 0.1036, 1.6: 0.1646}  # Table 2 (rad/s)


def beam_frequencies(p, elements: int, modes: int = 2) -> np.ndarray:
    """The continuous beam's first ``modes`` lateral frequencies [rad/s] (the module's docstring)."""
    c = derive(p, 10)  # per-length values do not depend on n
    length = float(p.water_depth_m)
    per_length_mass = float(c.mass_lateral_kg / c.length_m)
    ei = float(p.youngs_modulus_pa * c.second_moment_m4)
    w = float((c.weight_n - c.buoyancy_n) / c.length_m)
    t_top = float(p.top_tension_factor) * w * length
    h = length / elements
    dofs = 2 * (elements + 1)  # (y, y') at every node
    rows, cols, k_values, m_values = [], [], [], []
    kb = ei / h**3 * np.array([[12, 6 * h, -12, 6 * h], [6 * h, 4 * h * h, -6 * h, 2 * h * h],
                               [-12, -6 * h, 12, -6 * h], [6 * h, 2 * h * h, -6 * h, 4 * h * h]])
    kg0 = 1 / (30 * h) * np.array([[36, 3 * h, -36, 3 * h], [3 * h, 4 * h * h, -3 * h, -h * h],
                                   [-36, -3 * h, 36, -3 * h], [3 * h, -h * h, -3 * h, 4 * h * h]])
    me = per_length_mass * h / 420 * np.array([[156, 22 * h, 54, -13 * h], [22 * h, 4 * h * h, 13 * h, -3 * h * h],
                                               [54, 13 * h, 156, -22 * h], [-13 * h, -3 * h * h, -22 * h, 4 * h * h]])
    local_rows, local_cols = np.meshgrid(np.arange(4), np.arange(4), indexing="ij")
    for e in range(elements):
        tension = t_top - w * (e + 0.5) * h
        rows.append(2 * e + local_rows.ravel())
        cols.append(2 * e + local_cols.ravel())
        k_values.append((kb + tension * kg0).ravel())
        m_values.append(me.ravel())
    ends = [1, dofs - 1]  # the end joints' rotary springs on the slope
    rows += [np.array(ends)]
    cols += [np.array(ends)]
    k_values += [np.full(2, float(p.joint_stiffness_nm_rad))]
    m_values += [np.zeros(2)]
    r, c_ = np.concatenate(rows), np.concatenate(cols)
    k = sparse.csc_matrix((np.concatenate(k_values), (r, c_)), shape=(dofs, dofs))
    m = sparse.csc_matrix((np.concatenate(m_values), (r, c_)), shape=(dofs, dofs))
    free = np.array([i for i in range(dofs) if i not in (0, dofs - 2)])  # y = 0 at both ends
    k, m = k[free][:, free], m[free][:, free]
    # shift-invert about 0: the lowest modes of the sparse banded problem, exact as a dense eigh's
    lam = eigsh(k, k=modes, M=m, sigma=0.0, which="LM", return_eigenvectors=False)
    return np.sqrt(np.sort(lam))


def table(quick: bool) -> pd.DataFrame:
    rows = []
    segments = SEGMENTS[:2] if quick else SEGMENTS
    elements = BEAM_ELEMENTS[:2] if quick else BEAM_ELEMENTS
    for k_tension in TENSIONS:
        cfg = load_riser_config({"kind": "riser", "preset": "appendix-c-table1",
                                 "riser": {"top_tension_factor": k_tension}})
        beams = [beam_frequencies(cfg.params, e) for e in elements]
        beam, coarser = beams[-1], beams[-2]
        for n in segments:
            p = load_riser_config({"kind": "riser", "preset": "appendix-c-table1",
                                   "riser": {"top_tension_factor": k_tension, "segments": n}}).params
            omega = np.asarray(linear_modes(p, n).omega_lateral_rad_s[:2])
            rows.append({"k_tension": k_tension, "segments": n, "omega_n1_rad_s": omega[0], "omega_n2_rad_s": omega[1],
                         "beam_omega_n1_rad_s": beam[0], "beam_omega_n2_rad_s": beam[1],
                         "n1_vs_beam_pct": 100 * (omega[0] / beam[0] - 1),
                         "n2_vs_beam_pct": 100 * (omega[1] / beam[1] - 1),
                         "beam_elements": elements[-1],
                         "beam_n1_change_from_half_pct": 100 * (beam[0] / coarser[0] - 1),
                         "thesis_omega_n1_rad_s": THESIS_OMEGA_N1[k_tension]})
    return pd.DataFrame(rows)


def shear_compliance_pct(p) -> float:
    """-1/2 mean(T)/(kappa G A) in %: what the lumped model's shear springs take off a tension-dominated
    frequency (its joints' shear springs act along the inertial y axis and carry the tension's lateral
    load in series with it), which the Euler-Bernoulli beam leaves out."""
    c = derive(p, 10)
    w = float((c.weight_n - c.buoyancy_n) / c.length_m)
    length = float(p.water_depth_m)
    mean_tension = float(p.top_tension_factor) * w * length - w * length / 2
    return -50.0 * mean_tension / float(p.shear_coefficient * p.shear_modulus_pa * c.area_pipe_m2)


def figure(frame: pd.DataFrame, floors: dict):
    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    for i, (k_tension, group) in enumerate(frame.groupby("k_tension")):
        ax.semilogx(group.segments, group.n1_vs_beam_pct, "o-", color=f"C{i}", label=f"ω_n1, k_tension {k_tension:g}")
        ax.semilogx(group.segments, group.n2_vs_beam_pct, "s--", color=f"C{i}", label=f"ω_n2, k_tension {k_tension:g}")
        ax.axhline(floors[k_tension], color=f"C{i}", lw=0.8, ls=":",
                   label=f"−½ mean(T)/κGA = {floors[k_tension]:.3f} % (k_tension {k_tension:g})")
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xlabel("segments n [-]")
    ax.set_ylabel("(lumped − continuous beam) / beam [%]")
    ax.set_title("lumped riser's lateral frequencies against the continuous tensioned beam", fontsize=10)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, which="both")
    return fig


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two segment counts, coarser beams (CI)")
    ap.add_argument("--out", default="results")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    frame = table(args.quick)
    floors = {k: shear_compliance_pct(load_riser_config({"kind": "riser", "preset": "appendix-c-table1",
                                                         "riser": {"top_tension_factor": k}}).params)
              for k in TENSIONS}
    frame["shear_compliance_pct"] = frame.k_tension.map(floors)
    outputs.write_csv(out / "riser_convergence.csv", frame)
    shown = frame[["k_tension", "segments", "omega_n1_rad_s", "beam_omega_n1_rad_s", "n1_vs_beam_pct",
                   "omega_n2_rad_s", "beam_omega_n2_rad_s", "n2_vs_beam_pct", "thesis_omega_n1_rad_s"]]
    lines = ["# The riser's lateral frequencies against n and the continuous beam (experiments/riser_convergence.py)",
             "", f"Beam: {frame.beam_elements.iloc[0]} Hermite elements; its ω_n1 changed by at most "
             f"{frame.beam_n1_change_from_half_pct.abs().max():.1e} % from half as many.", "",
             "| " + " | ".join(shown.columns) + " |", "|" + "---|" * len(shown.columns)]
    for row in shown.itertuples(index=False):
        lines.append("| " + " | ".join(f"{v:.5g}" if isinstance(v, float) else str(v) for v in row) + " |")
    lines += ["", "The lumped model's limit sits below the Euler-Bernoulli beam by its shear springs' compliance "
              "under the tension, -1/2 mean(T)/(kappa G A): " + ", ".join(
                  f"{v:.3f} % at k_tension {k:g}" for k, v in floors.items()) + "."]
    outputs.write_text(out / "riser_convergence.md", "\n".join(lines) + "\n")
    outputs.save_figure(out / "riser_convergence.png", figure(frame, floors))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
