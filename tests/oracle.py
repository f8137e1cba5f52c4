"""Independent plain-NumPy/`math` reference implementation ("oracle") of the drilling model.

Written from /work/shared/SPEC.md sections 1-3 and the thesis (Chapter 3, Appendix A) only; it
imports nothing from ``drilljax``.  It follows the original 20-sim/Matlab algorithm: the FULL time
history (theta_k, U_k) of every step is kept and the delayed axial position is found by linear
interpolation in that history (Matlab: ``t_tn = interp1(PHI, time, phi - 2*pi/n)`` followed by
``ut_tn = interp1(time, U, t_tn)``; both interpolations are linear inside one step, so this is the
linear interpolation of U in theta inside the step where theta crossed the delayed angle).

Model (SPEC section 1/3), states advanced by explicit (forward) Euler with constant dt, all states
from the old state:

    S(x) = 1/(1+exp(c1 x + c2)) (overflow-free),  F(W) = tanh(c3 W + c4)
    WOB = zeta eps a d S(d)S(W) + a l sigma S(V)S(d)
    TOB = eps a^2 d/2 S(d)S(W) + a^2 gmu l sigma/2 S(V)S(d)F(W)
    variant 1:  J W' = k_t phi - TOB, phi' = W_o - W, theta' = W, M V' = WOB_o - WOB, U' = V
    variant 2:  J W' = k_p phi + r_p (W_o - W) - TOB, phi' = W_o - W, theta' = W
                M_top V_top' = W_top - F_tool - R_rp V_top
                M_bot V'     = W_bot + F_tool - F_hyd - WOB - R_seal V
                F_tool = k_s x + R_d (V_top - V), x' = V_top - V, U' = V
                tool_none: (M_top+M_bot) V' = W_top + W_bot - F_hyd - WOB - (R_rp+R_seal) V

Depth of cut d = n (U(t) - U_prev).  How U_prev is found:

* Delayed crossing.  Let beta = theta(t) - 2 pi/n.  The delayed time is the LATEST time at which
  theta crossed beta going forward, i.e. the last history index j with theta_j <= beta (then
  theta_{j+1} > beta automatically, because theta now is > beta).  U_prev is the linear
  interpolation of U (or of the surface, see below) between j and j+1 at beta.  For a monotone
  history this is exactly ``np.interp(beta, theta_hist, U_hist)`` / the thesis's interp1 pair.
  "Last index with theta_j <= beta" is answered exactly for ANY history (also after backward
  rotation) with a monotone stack of the strict suffix minima of theta (pop every entry >= the new
  theta, push the new one; the stack is increasing in theta and in index, and the last index with
  theta <= beta is the largest stack entry <= beta).  A moving pointer into the stack makes the
  usual forward-drilling case O(1) amortised; a bisection is the fallback (O(log N)).

* Backward rotation, ``backward="angle"`` (default; the rule given in the brief): U_prev is the
  value left by the most recent forward pass over the delayed ABSOLUTE angle theta(t) - 2 pi/n
  (the latest forward crossing of that angle, as above).  Passes of the current blade itself
  (when it swings back and goes forward again over rock it already cut) are not seen.  For a
  backward creep shorter than one cell this coincides with SPEC's angle-indexed cell buffer.

* ``backward="any-pass"`` (optional): U_prev is the value left by the most recent forward pass of
  ANY blade over the bit's current position modulo 2 pi/n, including the current blade's own
  earlier pass before it swung back (the K -> infinity limit of SPEC's cell buffer; at the
  "front", i.e. when theta(t) is >= every earlier theta, it equals the default).  Extra classes
  beta_m = theta(t) + m 2pi/n, m >= 0, below the historical maximum, are searched with block
  minima/maxima of the history (a few numpy calls per step, only while behind the front); the
  latest crossing over all classes wins.

* ``semantics="surface"``: a second history array holds the rock surface left at each step,
  surf_k = max(U_k, U_prev,k) (down positive, deepest wins); U_prev is then looked up, with the
  same crossing, in surf instead of U.  Recursively surf(theta) = max(U(theta), surf(theta - 2pi/n))
  so U_prev(theta) = max(U at the previous blade's pass, surface left before it).
  ``semantics="delay"`` looks up U itself (the thesis).

Start ``"steady"``: the history is prefilled with the exact steady motion theta = W_o t, U = V0 t
for t = -N dt ... -dt (N dt W_o >= 2pi/n + 2 dt W_o); a delayed angle older than the prefill uses
the analytic steady past U = V0/W_o * beta.  Start ``"rest"``: the history starts at t = 0 and
d = d0 while theta < 2pi/n (Appendix A: ``if phi<(2*pi/n) d=dno``), the surface left there is U.
The test is made on the current angle at every step, as in Appendix A, so it also applies again if
the bit turns back below 2pi/n; d0 is the static steady depth of cut of the configuration.
"""

from __future__ import annotations

import math
from array import array
from bisect import bisect_right

import numpy as np

__all__ = [
    "oracle_simulate",
    "oracle_hydraulic_force",
    "oracle_steady_depth_of_cut",
    "oracle_sigmoid",
    "oracle_forces",
]

_TWO_PI = 2.0 * math.pi
_BLOCK = 1024  # block size of the min/max summaries used by backward="any-pass"


# --------------------------------------------------------------------------------------------
# bit-rock interface
# --------------------------------------------------------------------------------------------
def oracle_sigmoid(x, c1=-2e5, c2=-1.5):
    """S(x) = 1/(1+exp(c1 x + c2)) without overflow (scalar or array)."""
    z = np.asarray(c1 * np.asarray(x, dtype=float) + c2, dtype=float)
    out = np.empty_like(z)
    pos = z > 0
    e = np.exp(-z[pos])
    out[pos] = e / (1.0 + e)
    out[~pos] = 1.0 / (1.0 + np.exp(z[~pos]))
    return out if out.ndim else float(out)


def _s(z):
    """1/(1+exp(z)) for a python float z, overflow-free."""
    if z < 700.0:
        return 1.0 / (1.0 + math.exp(z))
    return math.exp(-z)


def _bit_constants(p):
    a = float(p["radius_m"])
    eps = float(p["epsilon_pa"])
    zeta = float(p["zeta"])
    sigma = float(p["sigma_pa"])
    gmu = float(p["gamma_mu"])
    l_ = float(p["wearflat_length_m"])
    m1 = zeta * eps * a
    b1 = a * l_ * sigma
    m2 = eps * a * a / 2.0
    b2 = a * a * gmu * l_ * sigma / 2.0
    return m1, b1, m2, b2, float(p["c1"]), float(p["c2"]), float(p["c3"]), float(p["c4"])


def _wob_tob(d, om, v, m1, b1, m2, b2, c1, c2, c3, c4):
    hd = _s(c1 * d + c2)
    hw = _s(c1 * om + c2)
    hv = _s(c1 * v + c2)
    hw2 = math.tanh(c3 * om + c4)
    wob = m1 * d * hd * hw + b1 * hv * hd
    tob = m2 * d * hd * hw + b2 * hv * hd * hw2
    return wob, tob


def oracle_forces(p: dict, d: float, omega: float, v: float) -> tuple[float, float]:
    """(WOB, TOB) of SPEC section 1 for scalar d, Omega, V."""
    return _wob_tob(float(d), float(omega), float(v), *_bit_constants(p))


def oracle_hydraulic_force(bhp_psi: float, flow_gpm: float) -> float:
    """F_hyd = F_p + F_bhp [N] (SPEC section 3, Appendix A)."""
    q = float(flow_gpm)
    pr = float(bhp_psi)
    f_p = 0.001 * math.exp(0.339 * q) * 4.44822
    f_bhp = 0.001 * (0.7 * pr * pr - 7.4 * pr + 93.8) * 4.44822
    return f_p + f_bhp


# --------------------------------------------------------------------------------------------
# steady drilling
# --------------------------------------------------------------------------------------------
def _axial_load(variant, p, tool_none):
    """(total applied load W_tot, total linear resistance R) with W_bit = W_tot - R V0."""
    if variant == 1:
        return float(p["wob_n"]), 0.0
    if variant != 2:
        raise ValueError(f"variant must be 1 or 2, got {variant!r}")
    w_top = float(p["applied_weight_n"]) - float(p["weight_bottom_n"])
    w_bot = float(p["weight_bottom_n"])
    f_hyd = oracle_hydraulic_force(p["bhp_psi"], p["flow_gpm"])
    r = float(p["rack_pinion_ns_m"]) + float(p["seal_ns_m"])
    return w_top + w_bot - f_hyd, r


def oracle_steady_depth_of_cut(variant: int, p: dict, blades: int, tool_none: bool = False):
    """Steady depth of cut d0 [m] and ROP V0 = d0 Omega_o/(2 pi) [m/s].

    d0 solves WOB(d0, Omega_o, V0(d0)) = W_bit with the full sigmoid law, W_bit = WOB_o
    (variant 1) or W_top + W_bot - F_hyd - (R_rp + R_seal) V0 (variant 2, also tool "none").
    d0 = 0 when the linear solution d_lin = (W_tot - a l sigma)/(zeta eps a + R Omega_o/2pi) <= 0.
    ``blades`` does not enter (d is the depth per revolution); it is accepted for symmetry.
    """
    if int(blades) < 1:
        raise ValueError("blades must be >= 1")
    m1, b1, m2, b2, c1, c2, c3, c4 = _bit_constants(p)
    om = float(p["omega_rad_s"])
    k = om / _TWO_PI
    w_tot, r = _axial_load(variant, p, tool_none)
    denom = m1 + r * k
    d_lin = (w_tot - b1) / denom
    if not d_lin > 0.0:
        return 0.0, 0.0

    def g(d):
        wob, _ = _wob_tob(d, om, k * d, m1, b1, m2, b2, c1, c2, c3, c4)
        return wob + r * k * d - w_tot

    lo, hi = 0.0, d_lin
    while g(hi) < 0.0:
        hi *= 2.0
        if hi > 1e6:
            raise RuntimeError("steady depth of cut: no bracket")
    # g is increasing on d >= 0 (all sigmoids increase with d, V0 = k d); g(0) < 0 < g(hi).
    for _ in range(400):
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:
            break
        if g(mid) < 0.0:
            lo = mid
        else:
            hi = mid
    d0 = lo if abs(g(lo)) <= abs(g(hi)) else hi
    return d0, k * d0


# --------------------------------------------------------------------------------------------
# history helpers for backward="any-pass"
# --------------------------------------------------------------------------------------------
def _last_index(view, bsum, nfull_blocks, beta, hi, le):
    """Last index i < hi with view[i] <= beta (le=True) or view[i] > beta (le=False); -1 if none.

    bsum holds per-block minima (le) or maxima (not le) of the first nfull_blocks full blocks."""
    if hi <= 0:
        return -1
    b = hi // _BLOCK
    start = b * _BLOCK
    if start < hi:
        seg = view[start:hi]
        nz = np.flatnonzero(seg <= beta) if le else np.flatnonzero(seg > beta)
        if nz.size:
            return start + int(nz[-1])
    b = min(b, nfull_blocks)
    if b > 0:
        bs = bsum[:b]
        nzb = np.flatnonzero(bs <= beta) if le else np.flatnonzero(bs > beta)
        if nzb.size:
            bb = int(nzb[-1])
            seg = view[bb * _BLOCK : (bb + 1) * _BLOCK]
            nz = np.flatnonzero(seg <= beta) if le else np.flatnonzero(seg > beta)
            return bb * _BLOCK + int(nz[-1])
    return -1


# --------------------------------------------------------------------------------------------
# simulation
# --------------------------------------------------------------------------------------------
def oracle_simulate(
    variant: int,
    p: dict,
    *,
    dt: float,
    n_steps: int,
    perturbation: float = 0.01,
    start: str = "steady",
    semantics: str = "delay",
    blades: int,
    tool_none: bool = False,
    save_every: int = 1,
    backward: str = "angle",
) -> dict[str, np.ndarray]:
    """Forward-Euler simulation with full-history depth of cut (see the module docstring).

    Returns arrays with n_steps // save_every samples; sample k is the state at step
    k*save_every (t = k*save_every*dt) and the depth_of_cut/wob/tob computed from that state
    (the values used for its Euler step).  Keys: t, theta, omega, u, v, depth_of_cut, wob, tob,
    and for variant 2 also v_top, tool_compression.
    """
    variant = int(variant)
    if variant not in (1, 2):
        raise ValueError(f"variant must be 1 or 2, got {variant!r}")
    if start not in ("steady", "rest"):
        raise ValueError(f"start must be 'steady' or 'rest', got {start!r}")
    if semantics not in ("delay", "surface"):
        raise ValueError(f"semantics must be 'delay' or 'surface', got {semantics!r}")
    if backward not in ("angle", "any-pass"):
        raise ValueError(f"backward must be 'angle' or 'any-pass', got {backward!r}")
    n = int(blades)
    if n < 1:
        raise ValueError("blades must be >= 1")
    dt = float(dt)
    if not dt > 0.0:
        raise ValueError("dt must be > 0")
    save_every = int(save_every)
    if save_every < 1:
        raise ValueError("save_every must be >= 1")
    n_steps = int(n_steps)
    n_samples = max(n_steps // save_every, 0)
    v2 = variant == 2
    tool_none = bool(tool_none) and v2
    surface = semantics == "surface"
    anypass = backward == "any-pass"
    steady = start == "steady"
    pert = float(perturbation)

    m1, b1, m2, b2, c1, c2, c3, c4 = _bit_constants(p)
    omo = float(p["omega_rad_s"])
    sector = _TWO_PI / n
    inv_n = 1.0 / n
    d0, v0 = oracle_steady_depth_of_cut(variant, p, n, tool_none)
    wob0, tob0 = _wob_tob(d0, omo, v0, m1, b1, m2, b2, c1, c2, c3, c4)

    jj_ = float(p["inertia_kgm2"])
    if v2:
        w_bot = float(p["weight_bottom_n"])
        w_top = float(p["applied_weight_n"]) - w_bot
        f_hyd = oracle_hydraulic_force(p["bhp_psi"], p["flow_gpm"])
        m_top = float(p["mass_top_kg"])
        m_bot = float(p["mass_bottom_kg"])
        k_s = float(p["tool_stiffness_n_m"])
        r_d = float(p["tool_damping_ns_m"])
        r_rp = float(p["rack_pinion_ns_m"])
        r_seal = float(p["seal_ns_m"])
        k_tor = float(p["parasitic_stiffness_nm_rad"])
        r_p = float(p["parasitic_damping_nms_rad"])
        m_all = m_top + m_bot
        w_all = w_top + w_bot - f_hyd
        r_all = r_rp + r_seal
    else:
        wob_o = float(p["wob_n"])
        m_ax = float(p["mass_kg"])
        k_tor = float(p["torsional_stiffness_nm_rad"])

    # ---------------- initial state ----------------
    th = 0.0
    u = 0.0
    vt = 0.0
    x = 0.0
    if steady:
        om = omo
        phi = tob0 / k_tor
        v = v0
        if v2:
            vt = v0
            x = 0.0 if tool_none else (w_top - r_rp * v0) / k_s
            v = (1.0 + pert) * v0
            if tool_none:
                vt = v
        else:
            om = (1.0 + pert) * omo
    else:
        om = 0.0
        phi = 0.0
        v = 0.0

    # ---------------- history ----------------
    if steady:
        if not omo > 0.0:
            raise ValueError("start='steady' needs omega_rad_s > 0")
        n_pre = int(math.ceil(sector / (omo * dt))) + 2
    else:
        n_pre = 0
    n_run = (n_samples - 1) * save_every + 1 if n_samples > 0 else 0
    n_hist = n_pre + n_run + 1
    hth = array("d", bytes(8 * n_hist))
    hu = array("d", bytes(8 * n_hist))
    hs = array("d", bytes(8 * n_hist)) if surface else hu
    # suffix-minimum stack with a -inf sentinel (index -1 = "before the stored history")
    st_th = array("d", [-math.inf])
    st_ix = array("q", [-1])
    for i in range(n_pre):
        tj = (i - n_pre) * dt
        tv = omo * tj
        uv = v0 * tj
        hth[i] = tv
        hu[i] = uv
        if surface:
            hs[i] = uv
        while st_th[-1] >= tv:
            st_th.pop()
            st_ix.pop()
        st_th.append(tv)
        st_ix.append(i)
    h = n_pre
    steady_slope = v0 / omo if steady else 0.0
    u_first = 0.0

    if anypass:
        view = np.frombuffer(hth, dtype=np.float64)
        nblk = n_hist // _BLOCK + 1
        bmin = np.empty(nblk)
        bmax = np.empty(nblk)
        nfull = 0
        while (nfull + 1) * _BLOCK <= h:
            seg = view[nfull * _BLOCK : (nfull + 1) * _BLOCK]
            bmin[nfull] = seg.min()
            bmax[nfull] = seg.max()
            nfull += 1
        hmax = max(hth[:h]) if h else -math.inf  # max theta over history indices < h

    # ---------------- outputs ----------------
    o_th = array("d")
    o_om = array("d")
    o_u = array("d")
    o_v = array("d")
    o_d = array("d")
    o_wob = array("d")
    o_tob = array("d")
    o_vt = array("d")
    o_x = array("d")

    exp = math.exp
    tanh = math.tanh
    pos = 0
    next_rec = 0
    for k in range(n_run):
        # ---- store the current point in the history ----
        hth[h] = th
        hu[h] = u
        if surface:
            hs[h] = u  # provisional (only read if a single step spans a whole sector)
        while st_th[-1] >= th:
            st_th.pop()
            st_ix.pop()
        st_th.append(th)
        st_ix.append(h)

        # ---- depth of cut ----
        if (not steady) and th < sector:
            d = d0
            uprev = u - d0 * inv_n
        else:
            beta = th - sector
            if pos < len(st_th) - 1 and st_th[pos] <= beta:
                while st_th[pos + 1] <= beta:
                    pos += 1
            else:
                pos = bisect_right(st_th, beta) - 1
            j = st_ix[pos]
            if j >= 0:
                ta = hth[j]
                w = (beta - ta) / (hth[j + 1] - ta)
                ya = hs[j]
                uprev = ya + w * (hs[j + 1] - ya)
                tau = j + w
            else:
                uprev = steady_slope * beta if steady else u_first
                tau = -math.inf
            if anypass and th < hmax:
                # latest forward crossing of the classes theta + m*sector (m >= 0) below hmax
                bm = th
                while bm < hmax:
                    istar = _last_index(view, bmax, nfull, bm, h, False)
                    if istar > tau:
                        jj = _last_index(view, bmin, nfull, bm, istar, True)
                        if jj >= 0:
                            ta = hth[jj]
                            w = (bm - ta) / (hth[jj + 1] - ta)
                            if jj + w > tau:
                                tau = jj + w
                                ya = hs[jj]
                                uprev = ya + w * (hs[jj + 1] - ya)
                    bm += sector
            d = n * (u - uprev)
        if surface:
            hs[h] = u if u >= uprev else uprev
        if anypass:
            if th > hmax:
                hmax = th
            if (h + 1) % _BLOCK == 0:
                seg = view[h + 1 - _BLOCK : h + 1]
                bmin[nfull] = seg.min()
                bmax[nfull] = seg.max()
                nfull += 1
        h += 1

        # ---- bit-rock forces ----
        z = c1 * d + c2
        hd = 1.0 / (1.0 + exp(z)) if z < 700.0 else exp(-z)
        z = c1 * om + c2
        hw = 1.0 / (1.0 + exp(z)) if z < 700.0 else exp(-z)
        z = c1 * v + c2
        hv = 1.0 / (1.0 + exp(z)) if z < 700.0 else exp(-z)
        hw2 = tanh(c3 * om + c4)
        wob = m1 * d * hd * hw + b1 * hv * hd
        tob = m2 * d * hd * hw + b2 * hv * hd * hw2

        # ---- record ----
        if k == next_rec:
            next_rec += save_every
            o_th.append(th)
            o_om.append(om)
            o_u.append(u)
            o_v.append(v)
            o_d.append(d)
            o_wob.append(wob)
            o_tob.append(tob)
            if v2:
                o_vt.append(vt)
                o_x.append(x)

        # ---- explicit Euler from the old state ----
        if v2:
            dom = (k_tor * phi + r_p * (omo - om) - tob) / jj_
            if tool_none:
                v_n = v + dt * ((w_all - wob - r_all * v) / m_all)
                vt_n = v_n
                x_n = 0.0
            else:
                f_tool = k_s * x + r_d * (vt - v)
                vt_n = vt + dt * ((w_top - f_tool - r_rp * vt) / m_top)
                v_n = v + dt * ((w_bot + f_tool - f_hyd - wob - r_seal * v) / m_bot)
                x_n = x + dt * (vt - v)
            vt = vt_n
            x = x_n
        else:
            dom = (k_tor * phi - tob) / jj_
            v_n = v + dt * ((wob_o - wob) / m_ax)
        th, om, phi, u, v = th + dt * om, om + dt * dom, phi + dt * (omo - om), u + dt * v, v_n

    out = {
        "t": np.arange(n_samples, dtype=np.float64) * (save_every * dt),
        "theta": np.frombuffer(o_th, dtype=np.float64).copy(),
        "omega": np.frombuffer(o_om, dtype=np.float64).copy(),
        "u": np.frombuffer(o_u, dtype=np.float64).copy(),
        "v": np.frombuffer(o_v, dtype=np.float64).copy(),
        "depth_of_cut": np.frombuffer(o_d, dtype=np.float64).copy(),
        "wob": np.frombuffer(o_wob, dtype=np.float64).copy(),
        "tob": np.frombuffer(o_tob, dtype=np.float64).copy(),
    }
    if v2:
        out["v_top"] = np.frombuffer(o_vt, dtype=np.float64).copy()
        out["tool_compression"] = np.frombuffer(o_x, dtype=np.float64).copy()
    return out
