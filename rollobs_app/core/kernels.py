"""The compiled engine's kernels: ``Simulation._step`` of the NumPy engine, written
out member by member and compiled with numba (docs/model.md, "Engines").

Every function here repeats, loop by loop, an operation of ``simulation``,
``observer``, ``estimator``, ``transport``, ``stepping`` or ``signals``, and says which;
the step's own functions have the NumPy engine's names (``_point``, ``_begin``,
``_measure``, ``_plant_substep``, ``_observer_substep``, ``_predicted``; ``_advance`` and
``_substep``, its loop over substeps, are written in ``members_chunk``, the one step
loop). The arithmetic is the same; only the order of some sums differs, so the two
engines agree to rounding (``tests/test_compiled.py`` holds them to 1e-10 of each
series' size, ``tests/test_kernels.py`` each kernel against its NumPy function). Arrays
keep the NumPy engine's layout: member b first, then components. What the kernels take
is declared once, by name, in ``core.records`` (named tuples, read by attribute).

``advance_batch`` takes each member through a whole chunk (``members_chunk``), a
batch's members shared among threads; a single run is a batch of one. Compiled once
into numba's on-disk cache (``cache=True``); every callee is compiled for one
signature only (no literal or unsigned arguments), and there is one step loop, for a
single run and a batch: numba compiles a function's callees first and then
re-optimises their code with its own, so each compiled level above the substeps costs
about as much as all the code below it (a second loop, lockstep ``advance``, and a
``member_chunk`` under ``members_chunk`` took 20–30 s more of the first compilation).
``core.compiled`` compiles the big callees in two processes at once the first time.

Every array a kernel takes, alone or in a record, costs numba an atomic reference count
on entry and another on exit (its pruning pass removes them in small leaf functions
only). So the records cross once a chunk, into ``members_chunk``; what
runs every step or substep takes only what it reads (``_plant_substep`` and
``_observer_substep`` the fields of ``records.Params`` they need, bound once a chunk;
``sample_member`` no parameters), and no function sits between a step loop and its
substeps (``_advance``) or its start points (``_begin``). Passing whole records down
every substep made a run ~40 % slower.
"""

from __future__ import annotations

import functools
import math
from concurrent.futures import ThreadPoolExecutor

import numba  # noqa: F401 - compiled.Compiled asks it for the thread count (NUMBA_NUM_THREADS)
import numpy as np
from numba import njit

from .records import Scratch

HALF_PI = np.pi / 2


# --- signals.SteeringBank, measured.Measured ------------------------------------------------
@njit(cache=True)
def steer(sp, b, t, U, rate):
    """``SteeringBank.__call__`` of member b: U(t), dU/dt into U, rate (nU,): the sines,
    then each other kind present, then the ramp of a steering edit in progress
    (signals._ramp). sp: ``records.Steering``."""
    S, L, C, T, E = sp.sines, sp.lane, sp.chirp, sp.table, sp.ramp
    nU, K = S.A.shape[1], S.A.shape[2]
    for i in range(nU):
        u = 0.0
        r = 0.0
        for k in range(K):
            u += S.A[b, i, k] * math.sin(S.w[b, i, k] * t + S.p[b, i, k])
            r += S.Aw[b, i, k] * math.sin(S.w[b, i, k] * t + S.p_rate[b, i, k])
        u += S.c[b, i]
        r += 0.0  # the rate's offset (SteeringBank's), kept for the same rounding
        if L.on:  # signals._LaneChanges
            A1, Ab, t0, T1, Th, T2 = L.A1[b, i], L.A2[b, i], L.t0[b, i], L.T1[b, i], L.Th[b, i], L.T2[b, i]
            om1, om2 = L.w1[b, i], L.w2[b, i]
            tau = t - t0
            tau2 = tau - T1 - Th
            du = 0.0
            dr = 0.0
            if tau >= 0 and tau < T1:
                du += A1 * math.sin(om1 * tau)
                dr += A1 * om1 * math.cos(om1 * tau)
            if tau2 >= 0 and tau2 < T2:
                du -= Ab * math.sin(om2 * tau2)
                dr -= Ab * om2 * math.cos(om2 * tau2)
            u += du
            r += dr
        if C.on:  # signals._Chirps
            A, t0, f0, f1, Tc = C.A[b, i], C.t0[b, i], C.f0[b, i], C.f1[b, i], C.T[b, i]
            kk, cc, phi_end = C.k[b, i], C.c[b, i], C.phi_end[b, i]
            tau = t - t0
            inside = min(max(tau, 0.0), Tc)
            if C.log[b, i]:
                f = f0 * math.exp(inside / cc)
                ph = 2 * np.pi * (f0 * cc * math.expm1(inside / cc))
            else:
                f = f0 + kk * inside
                ph = 2 * np.pi * (f0 * inside + 0.5 * kk * inside**2)
            if tau > Tc:
                ph = phi_end + 2 * np.pi * f1 * (tau - Tc)
            if tau >= 0:
                u += A * math.sin(ph)
                r += 2 * np.pi * f * A * math.cos(ph)
        if T.on:  # signals._Tables
            tT, tV, tS = T.T, T.V, T.slope
            M = tT.shape[2]
            kseg = -1
            for m in range(M):
                if tT[b, i, m] <= t:
                    kseg = m
            if kseg < 0:
                u += tV[b, i, 0]
            elif kseg >= M - 1:
                u += tV[b, i, M - 1]
            else:
                u += tV[b, i, kseg] + tS[b, i, kseg] * (t - tT[b, i, kseg])
                r += tS[b, i, kseg]
        tau = t - E.t0[b, i]  # signals._ramp
        Ts = E.T[b, i]
        if Ts > 0 and tau >= 0 and tau < Ts:
            x = tau / Ts
            om = 1.0 - x
            dU, dR = E.dU[b, i], E.drate[b, i]
            u += dU * om * om * (1.0 + 2.0 * x) + dR * Ts * x * om * om
            r += -6.0 * dU * x * om / Ts + dR * om * (1.0 - 3.0 * x)
        U[i] = u
        rate[i] = r


@njit(cache=True)
def inputs(sp, log, b, t, U, rate):
    """``Problem.inputs``: U(t), dU/dt of member b, from the steering or, on a measured log
    (``records.Log``), the log's (``Measured.inputs``)."""
    if log.on:
        log_read(log.t, log.U, log.U_rate, t, U, rate)
        return
    steer(sp, b, t, U, rate)


@njit(cache=True)
def log_read(lt, a, b, t, out_a, out_b):
    """``Measured._at`` of the series a and b (n, m) at time t into out_a, out_b (m,):
    linear between samples, held before the first and after the last."""
    n = lt.size
    k = min(max(np.searchsorted(lt, t, side="right") - 1, 0), n - 2)
    w = min(max((t - lt[k]) / (lt[k + 1] - lt[k]), 0.0), 1.0)
    for i in range(out_a.size):
        out_a[i] = (1.0 - w) * a[k, i] + w * a[k + 1, i]
        out_b[i] = (1.0 - w) * b[k, i] + w * b[k + 1, i]


# --- signals.Schedule ---------------------------------------------------------------------
@njit(cache=True)
def schedule_row(times, t):
    """The row of ``Schedule.at(t)``: the last time ≤ t (the first row before any)."""
    k = 0
    for q in range(1, times.size):
        if times[q] <= t:
            k = q
    return k


# --- core.system.CompiledForm and the System's matrices -------------------------------------
@njit(cache=True)
def sigma(form, b, v, out):
    """Σ(v) of ``CompiledForm`` for member b (form: ``records.Form``); α = 1 takes no power."""
    for i in range(v.size):
        r = abs(v[i] / form.v_s[b, i])
        if form.alpha[b, i] != 1.0:
            r = r ** form.alpha[b, i]
        mu = form.mu_c[b, i] + (form.mu_s[b, i] - form.mu_c[b, i]) * math.exp(-r)
        out[i] = -form.s[b, i] * abs(v[i]) / mu


@njit(cache=True)
def source(theta, S, out):
    """``System.source`` with Σ(v) known: the source term a = Θ Σ(v) (diagonal)."""
    for i in range(S.size):
        out[i] = theta[i] * S[i]


@njit(cache=True)
def matvec(M, x, out):
    for i in range(M.shape[0]):
        acc = 0.0
        for j in range(M.shape[1]):
            acc += M[i, j] * x[j]
        out[i] = acc


# --- transport: functionals and steps -------------------------------------------------------
@njit(cache=True)
def contributions(W, mask, z, C):
    """C[i, j] = Σ_q W[i, j, q] z[j, q] (``_Grid.contributions``); blocks that are zero skipped."""
    nz, n = z.shape
    for i in range(nz):
        for j in range(nz):
            acc = 0.0
            if mask[i, j]:
                for q in range(n):
                    acc += W[i, j, q] * z[j, q]
            C[i, j] = acc


@njit(cache=True)
def contributions_both(W, mask, W3, mask3, z, C, C3):
    """``contributions`` to 𝒦1 (weights W, into C) and to 𝒦2 (W3, into C3) in one pass
    over z, each sum in two halves, over the even and the odd points: four sums side by
    side, which a core adds at once (a sequential sum waits on each addition)."""
    nz, n = z.shape
    for i in range(nz):
        for j in range(nz):
            a0 = a1 = c0 = c1 = 0.0
            if mask[i, j] or mask3[i, j]:
                for q in range(0, n - 1, 2):
                    a0 += W[i, j, q] * z[j, q]
                    a1 += W[i, j, q + 1] * z[j, q + 1]
                    c0 += W3[i, j, q] * z[j, q]
                    c1 += W3[i, j, q + 1] * z[j, q + 1]
                if n % 2:
                    a0 += W[i, j, n - 1] * z[j, n - 1]
                    c0 += W3[i, j, n - 1] * z[j, n - 1]
            C[i, j] = a0 + a1
            C3[i, j] = c0 + c1


@njit(cache=True)
def drive_rest(C3, a, h1, v, out):
    """``plant.drive_rest``: Θ Σ(v) 𝒦2[z] + h1(v) into out, with a = Θ Σ(v) (diagonal),
    C3 the contributions of z to 𝒦2 (``contributions_both``) and h1 linear (its
    coefficients h1)."""
    for i in range(out.size):
        acc = 0.0
        for j in range(out.size):
            acc += C3[i, j]
        out[i] = a[i] * acc + h1[i] * v[i]


@njit(cache=True)
def with_rest(C3, a, h1, v, rest, G1, out, tmp):
    """The rest of the drive (``drive_rest``) into rest, and G1 rest added to out: the
    plant's dX/dt (``plant.plant``) or the observer's g_rest (``observer.observer``)."""
    drive_rest(C3, a, h1, v, rest)
    matvec(G1, rest, tmp)
    for i in range(out.size):
        out[i] += tmp[i]


@njit(cache=True)
def exprel(x):
    if x == 0.0:
        x = 1e-300
    return math.expm1(x) / x


@njit(cache=True)
def characteristics_step(z, out, a0, b0, a1, b1, k, m, tau, frac2):
    """``Characteristics.step`` for one member: z (nz, 2K) → out; Δt/k, m/k segments in."""
    nz, n = z.shape
    mk = m // k
    m2 = 2 * mk
    for i in range(nz):
        xlast = 0.0
        zlast = 0.0
        prev = 0.0
        for q in range(mk + 1):
            f = frac2[q] * k
            x = (a1[i] - (a1[i] - a0[i]) * f) * tau[q]
            zin = (b1[i] - (b1[i] - b0[i]) * f) * tau[q] * exprel(x)
            if q > 0:
                out[i, 2 * (q - 1)] = prev
                out[i, 2 * (q - 1) + 1] = zin
            prev = zin
            xlast = x
            zlast = zin
        g = math.exp(xlast)
        for q in range(n - m2):
            out[i, m2 + q] = g * z[i, q] + zlast


@njit(cache=True)
def upwind_step(z, out, a0, b0, lam, dt, k):
    """``Upwind.step`` (diagonal source) for one member."""
    nz, n = z.shape
    hk = dt / k
    for i in range(nz):
        out[i, 0] = 0.0
        for q in range(1, n):
            rate = a0[i] * z[i, q] + b0[i] - lam[i] * (z[i, q] - z[i, q - 1])
            out[i, q] = z[i, q] + hk * rate


@njit(cache=True)
def interp(idx, w, z, q):
    """Value q of ``Interp`` for one member's component: w0 z[idx0] + w1 z[idx1]."""
    return w[q, 0] * z[idx[q, 0]] + w[q, 1] * z[idx[q, 1]]


@njit(cache=True)
def quadratic(D, O, z):
    """Σ_q D_q z_q² + O_q z_q z_{q+1} over one member's components (``flat_gram``)."""
    acc = 0.0
    for i in range(z.shape[0]):
        n = z.shape[1]
        for q in range(n - 1):
            acc += D[i, q] * z[i, q] * z[i, q] + O[i, q] * z[i, q] * z[i, q + 1]
        acc += D[i, n - 1] * z[i, n - 1] * z[i, n - 1]
    return acc


# --- stepping.fitted_integral ---------------------------------------------------------------
@njit(cache=True)
def fitted_integral(h, a0, a1, C0, C1, out):
    """Σ_j w0_j C0_ij + w1_j C1_ij with the weights of ``fitted_weights`` at x = ½(a0 + a1) h."""
    nz = C0.shape[0]
    for i in range(nz):
        out[i] = 0.0
    for j in range(nz):
        x = 0.5 * (a0[j] + a1[j]) * h
        if abs(x) < 1e-5:
            x = 1e-5
        em1 = math.expm1(x)
        phi1 = em1 / x
        w1 = h * (phi1 - 1.0) / (x * phi1)
        w0 = h * phi1 - w1 * (em1 + 1.0)
        for i in range(nz):
            out[i] += w0 * C0[i, j] + w1 * C1[i, j]


# --- the display pose (system.planar_pose) -------------------------------------------------------
@njit(cache=True)
def pose_rate(body, X, P, out):
    u, w, om = body[0, 0], body[1, 0], body[2, 0]
    for j in range(X.shape[0]):
        u += body[0, j + 1] * X[j]
        w += body[1, j + 1] * X[j]
        om += body[2, j + 1] * X[j]
    c0 = math.cos(P[0])
    c1 = math.cos(P[0] - HALF_PI)
    out[0] = om
    out[1] = u * c0 - w * c1
    out[2] = u * c1 + w * c0


# --- the point at a step's end or start (plant.plant, plant.exact_measurements, observer) ------
@njit(cache=True)
def plant_point(b, A1, A2, G1, G2, form, X, U, theta, v, S, a, bb, C, K1z, f, tmp):
    """``plant.plant``, given C: the contributions of z (``contributions``), where there is
    no rest of the drive (``with_rest`` adds it)."""
    nz = v.size
    matvec(A2, X, v)
    matvec(G2, U, tmp)
    for i in range(nz):
        v[i] += tmp[i]
    sigma(form, b, v, S)
    source(theta, S, a)
    for i in range(nz):
        bb[i] = form.c * v[i]
    for i in range(nz):
        acc = 0.0
        for j in range(nz):
            acc += C[i, j]
        K1z[i] = acc
    matvec(A1, X, f)
    matvec(G1, K1z, tmp)
    for i in range(f.size):
        f[i] += tmp[i]


@njit(cache=True)
def measurements(A2, G2, c_gain, theta, v, S, bb, f, U_rate, Y1, Y2, phi, tmp, tmp2):
    """Y1 = h2(v), Y2 = −Θ phi + h2' (A2 f + G2 dU/dt), phi = −Σ Y1 (``exact_measurements``)."""
    matvec(A2, f, tmp)
    matvec(G2, U_rate, tmp2)
    for i in range(v.size):
        Y1[i] = bb[i]
        phi[i] = -S[i] * Y1[i]
        Y2[i] = -theta[i] * phi[i] + c_gain * (tmp[i] + tmp2[i])


# --- plant.Sensor (sens: records.Sensor) ------------------------------------------------------
@njit(cache=True)
def draw(sens, b):
    """``Sensor._draw`` for member b: two rows of its pool."""
    r = sens.pos[b]
    for i in range(sens.noise1.shape[1]):
        sens.noise1[b, i] = sens.std1[b, i] * sens.pool[b, r, i]
        sens.noise2[b, i] = sens.std2[b, i] * sens.pool[b, r + 1, i]
    sens.pos[b] = r + 2


@njit(cache=True)
def read_sensor(sens, b, t, Y1, Y2, Y1m, Y2m):
    """``Sensor.read``: the measured Y1, Y2 into Y1m, Y2m; False when they are the exact ones."""
    nz = Y1.size
    if sens.rate > 0:
        kk = math.floor(t * sens.rate + 1e-9)
        if kk > sens.sample_k[b] or not sens.has_held[b]:
            sens.sample_k[b] = kk
            if sens.noisy:
                draw(sens, b)
            for i in range(nz):
                sens.held1[b, i] = Y1[i] + sens.noise1[b, i]
                sens.held2[b, i] = Y2[i] + sens.noise2[b, i]
            sens.has_held[b] = True
        for i in range(nz):
            Y1m[i] = sens.held1[b, i]
            Y2m[i] = sens.held2[b, i]
        return True
    if sens.noisy:
        for i in range(nz):
            Y1m[i] = Y1[i] + sens.noise1[b, i]
            Y2m[i] = Y2[i] + sens.noise2[b, i]
        return True
    return False


@njit(cache=True)
def inputs_point(b, form, rho, Y1m, Y2m, vm, Sm, phim, u):
    """``estimator_inputs`` from measured Y1, Y2: vm = h2⁻¹(Y1), Σ(vm), phi, the filter inputs.
    Returns Z1 = 1ᵀY1."""
    for i in range(Y1m.size):
        vm[i] = form.c_inv * Y1m[i]
    sigma(form, b, vm, Sm)
    for i in range(Y1m.size):
        phim[i] = -Sm[i] * Y1m[i]
    return exact_inputs(rho, Y1m, Y2m, phim, u)


@njit(cache=True)
def observer_point(G2, L1, vm, Sm, U, theta_hat, a_hat, Ch, K1zh, g_rest, tmp):
    """``observer``, given Ch: the contributions of ẑ (``contributions``): â = Θ̂ Σ(vm),
    𝒦1[ẑ] by component, g_rest = −L1 (vm − G2 U), where there is no rest of the drive
    (``with_rest`` adds G1 times it)."""
    nz = vm.size
    source(theta_hat, Sm, a_hat)
    for i in range(nz):
        acc = 0.0
        for j in range(nz):
            acc += Ch[i, j]
        K1zh[i] = acc
    matvec(G2, U, tmp)
    for i in range(nz):
        tmp[i] = vm[i] - tmp[i]
    matvec(L1, tmp, g_rest)
    for i in range(g_rest.size):
        g_rest[i] = -g_rest[i]


# --- estimator.Estimator.step -------------------------------------------------------------
@njit(cache=True)
def estimator_step(h, vt, rho, psi, Gamma, filt, RQ, th, Pm, pv, u0, u1, Z1_0, Z1_1, w):
    """The ϑ-method on (ζ1, ζ2, phi_f), (R, Q) and θ̂, in place; w: scratch (≥ 4 nz² + 4 nz)."""
    nz = th.size
    nf = 2 + nz
    den = 1.0 + vt * rho * h
    fa, fb0, fb1 = (1.0 - (1.0 - vt) * rho * h) / den, (1.0 - vt) * h / den, vt * h / den
    den = 1.0 + vt * psi * h
    ga, gb0, gb1 = (1.0 - (1.0 - vt) * psi * h) / den, (1.0 - vt) * h / den, vt * h / den
    zeta0 = filt[0] + filt[1]
    for q in range(nf):
        filt[q] = fa * filt[q] + fb0 * u0[q] + fb1 * u1[q]
    zeta1 = filt[0] + filt[1]
    norm = 1.0
    for i in range(nz):
        norm += filt[2 + i] * filt[2 + i]
    R0 = w[: nz * nz]
    Q0 = w[nz * nz : nz * nz + nz]
    for q in range(nz * nz):
        R0[q] = RQ[q]
    for i in range(nz):
        Q0[i] = RQ[nz * nz + i]
    for i in range(nz):
        p1 = filt[2 + i] / norm
        for j in range(nz):
            P1 = p1 * filt[2 + j]
            RQ[i * nz + j] = ga * RQ[i * nz + j] + gb0 * Pm[i, j] + gb1 * P1
            Pm[i, j] = P1
        RQ[nz * nz + i] = ga * RQ[nz * nz + i] + gb0 * (-(Z1_0 - zeta0) * pv[i]) + gb1 * (-(Z1_1 - zeta1) * p1)
        pv[i] = p1
    # rhs = θ̂ − (1 − ϑ)hΓ(R0 θ̂ + Q0) − ϑhΓ Q1, then (I + ϑhΓR1) θ̂1 = rhs
    r = w[nz * nz + nz : nz * nz + 2 * nz]
    for i in range(nz):
        acc = Q0[i]
        for j in range(nz):
            acc += R0[i * nz + j] * th[j]
        r[i] = acc
    rhs = w[nz * nz + 2 * nz : nz * nz + 3 * nz]
    for i in range(nz):
        a0 = 0.0
        a1 = 0.0
        for j in range(nz):
            a0 += Gamma[i, j] * r[j]
            a1 += Gamma[i, j] * RQ[nz * nz + j]
        rhs[i] = th[i] - (1.0 - vt) * h * a0 - vt * h * a1
    if vt == 0.0:
        for i in range(nz):
            th[i] = rhs[i]
        return
    A = w[nz * nz + 3 * nz : 2 * nz * nz + 3 * nz].reshape((nz, nz))
    for i in range(nz):
        for j in range(nz):
            acc = 0.0
            for q in range(nz):
                acc += Gamma[i, q] * RQ[q * nz + j]
            A[i, j] = vt * h * acc + (1.0 if i == j else 0.0)
    solve_into(A, rhs, th)


@njit(cache=True)
def solve_into(A, b, x):
    """A x = b: Cramer's rule for 2 × 2 (``estimator.solve``), Gaussian elimination with
    partial pivoting otherwise (A and b are overwritten)."""
    n = b.size
    if n == 2:
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        x0 = (A[1, 1] * b[0] - A[0, 1] * b[1]) / det
        x[1] = (-A[1, 0] * b[0] + A[0, 0] * b[1]) / det
        x[0] = x0
        return
    for c in range(n):
        p = c
        for r in range(c + 1, n):
            if abs(A[r, c]) > abs(A[p, c]):
                p = r
        for q in range(n):
            A[c, q], A[p, q] = A[p, q], A[c, q]
        b[c], b[p] = b[p], b[c]
        for r in range(c + 1, n):
            f = A[r, c] / A[c, c]
            for q in range(c, n):
                A[r, q] -= f * A[c, q]
            b[r] -= f * b[c]
    for r in range(n - 1, -1, -1):
        acc = b[r]
        for q in range(r + 1, n):
            acc -= A[r, q] * x[q]
        x[r] = acc / A[r, r]


@njit(cache=True)
def exact_inputs(rho, Y1, Y2, phi, u):
    """The filter inputs (ϱ Z1, Z2, phi) from Y1, Y2 and the regressor phi; returns Z1.
    Exact measurements take the plant's phi, measured ones ``inputs_point``'s."""
    nz = Y1.size
    Z1 = 0.0
    Z2 = 0.0
    for i in range(nz):
        Z1 += Y1[i]
        Z2 += Y2[i]
    u[0] = rho * Z1
    u[1] = Z2
    for i in range(nz):
        u[2 + i] = phi[i]
    return Z1


# --- simulation.Simulation: the start point, a step, a batch of steps -----------------------
@njit(cache=True)
def _measure(A2, G2, form, rho, b, sens, t, theta, v, S, bb, f, U_rate, Y1, Y2, phi, Y1m, Y2m, vm, Sm, u, tmp, tmp2):
    """``Simulation._measure``: the exact measurements Y1, Y2 of the plant point (v, Σ(v),
    h2(v), f), what the sensor reads of them into Y1m, Y2m, and the estimator's inputs
    (vm, Σ(vm), u) from those, for member b (A2, G2: its matrices, rho its ϱ). Returns Z1.
    (Arrays, not the parameters' record: a record passed to a kernel costs a reference
    count of each of its arrays, in and out, which is dear once per substep.)"""
    measurements(A2, G2, form.c, theta, v, S, bb, f, U_rate, Y1, Y2, phi, tmp, tmp2)
    if read_sensor(sens, b, t, Y1, Y2, Y1m, Y2m):
        return inputs_point(b, form, rho, Y1m, Y2m, vm, Sm, phi, u)
    Y1m[:] = Y1
    Y2m[:] = Y2
    Z1 = exact_inputs(rho, Y1, Y2, phi, u)
    vm[:] = v
    Sm[:] = S
    return Z1


@njit(cache=True)
def _point(b, t, st, start, sens, par, sched, sp, log, use_held):
    """``Simulation._point``: the plant, measurements and observer at time t for member b,
    into ``start`` (``records.Start``)."""
    s = start
    T, Th = par.T, par.T_hat
    nz = s.theta.shape[1]
    row = schedule_row(sched.times, t)
    for i in range(nz):
        s.theta[b, i] = sched.values[b, row, i]
    U_rate = np.empty(s.U.shape[1])
    inputs(sp, log, b, t, s.U[b], U_rate)
    v = np.empty(nz)
    S = np.empty(nz)
    tmp = np.empty(max(nz, st.X.shape[1]))
    vm = np.empty(nz)
    Sm = np.empty(nz)
    phim = np.empty(nz)
    C3 = np.empty((nz, nz))
    if log.on:  # a measured log: no plant, the measurements are read
        log_read(log.t, log.Y1, log.Y2, t, s.Y1[b], s.Y2[b])
        s.Z1[b] = inputs_point(b, par.form, par.rho[b], s.Y1[b], s.Y2[b], vm, Sm, phim, s.u[b])
    else:
        if par.form.rest:
            contributions_both(T.W1[b], T.mask[b], T.W3[b], T.mask3[b], st.z[b], s.C[b], C3)
        else:
            contributions(T.W1[b], T.mask[b], st.z[b], s.C[b])
        plant_point(
            b,
            par.A1[b],
            par.A2[b],
            par.G1[b],
            par.G2[b],
            par.form,
            st.X[b],
            s.U[b],
            s.theta[b],
            v,
            S,
            s.a[b],
            s.b[b],
            s.C[b],
            s.K1z[b],
            s.f[b],
            tmp,
        )
        if par.form.rest:
            with_rest(C3, s.a[b], par.form.h1[b], v, s.rest[b], par.G1[b], s.f[b], tmp)
        if use_held:  # sample and hold: the last start's measurements stay
            s.Z1[b] = inputs_point(b, par.form, par.rho[b], s.Y1[b].copy(), s.Y2[b].copy(), vm, Sm, phim, s.u[b])
        else:
            s.Z1[b] = _measure(
                par.A2[b],
                par.G2[b],
                par.form,
                par.rho[b],
                b,
                sens,
                t,
                s.theta[b],
                v,
                S,
                s.b[b],
                s.f[b],
                U_rate,
                np.empty(nz),
                np.empty(nz),
                phim,
                s.Y1[b],
                s.Y2[b],
                vm,
                Sm,
                s.u[b],
                tmp,
                np.empty(nz),
            )
    if par.form.rest:
        contributions_both(Th.W1[b], Th.mask[b], Th.W3[b], Th.mask3[b], st.z_hat[b], s.C_hat[b], C3)
    else:
        contributions(Th.W1[b], Th.mask[b], st.z_hat[b], s.C_hat[b])
    observer_point(
        par.G2[b], par.L1[b], vm, Sm, s.U[b], st.theta_hat[b], s.a_hat[b], s.C_hat[b], s.K1z_hat[b], s.g_rest[b], tmp
    )
    if par.form.rest:
        with_rest(C3, s.a_hat[b], par.form.h1[b], vm, s.rest_hat[b], par.G1[b], s.g_rest[b], tmp)
    s.has_pose_rate[b] = False


@njit(cache=True)
def theta_moved(values, row, theta):
    """Whether the schedule's row ``row`` differs from θ (B, nz) of any member (the test of
    ``Simulation._begin``, asked before every record is passed to it)."""
    for b in range(theta.shape[0]):
        for i in range(theta.shape[1]):
            if values[b, row, i] != theta[b, i]:
                return True
    return False


def _begin(t, st, start, sens, par, sched, sp, log):
    """``Simulation._begin``: recompute every member's start point (``_point``) when the true
    θ of any member changed at t. Called from Python, by ``advance_batch``, once a chunk
    (``members_chunk`` checks each member's schedule row in its steps): a compiled
    ``_begin`` cost ~10 s more of the first compilation (its compiled form copies all
    of ``_point``'s)."""
    changed = theta_moved(sched.values, schedule_row(sched.times, t), start.theta)
    if changed:
        use_held = bool(sens.rate > 0)
        for b in range(start.theta.shape[0]):
            _point(b, t, st, start, sens, par, sched, sp, log, use_held)
    return changed


@njit(cache=True)
def scratch(nX, nz, nU, n, nh):
    """One member's workspace in a substep (``records.Scratch``); n, nh: the profiles' lengths."""
    e = np.empty
    return Scratch(
        e(nU),
        e(nU),
        e(nX),
        e(nX),
        e(nX),
        e(nX),
        e(nX),
        e(nX),
        e(nX + nz),
        e(nX + nz),
        e(nz),
        e(nz),
        e(nz),
        e(nz),
        e(nz),
        e(nz),
        e(nz),
        e(nz),
        e(nz),
        e(nz),
        e(nz),
        e(nz),
        e(nz),
        e(nz),
        e(nz),
        e(2 + nz),
        e((nz, nz)),
        e((nz, nz)),
        e((nz, nz)),
        e(2 * nz * nz + 4 * nz),
        e(3),
        e(3),
        e(3),
        e((nz, n)),
        e((nz, nh)),
        e(nz),
        e(nz),
        e((nz, nz)),
    )


@njit(cache=True)
def _plant_substep(b, k, level, h, hk, t1, st, s, sens, A1, A2, G1, G2, form, rho, matrices, T, ws):
    """``Simulation._plant_substep``: the plant and its measurements over one substep of
    Δt/k = hk, from the step's start point, into ws (X1, z1, the plant point v, S, a, b,
    C1, K1z, f1, the measured Y1m, Y2m and the estimator's inputs vm, Sm, u1). Returns Z1.
    st, s: ``records.State``, ``records.Start``; of the parameters (``records.Params``) only
    what it reads, by name (A1 … rho: its fields, matrices: ``records.Theta``, T: the
    plant's ``records.Grid``): every array a kernel takes costs a reference count in and
    out per call, and this one is called every substep."""
    X, z = st.X[b], st.z[b]
    A2, G1, G2 = A2[b], G1[b], G2[b]
    theta = s.theta[b]
    nX, nz = X.size, z.shape[0]
    Xe, X1, tmp, tmp2 = ws.X_euler, ws.X1, ws.tmp, ws.tmp2
    v, S, a, bb = ws.v, ws.S, ws.a, ws.b
    for i in range(nX):
        Xe[i] = X[i] + hk * s.f[b, i]
    if T.order == 2:
        # predictor: v, a, b at the Euler point; the patch exactly; X by the trapezoidal
        # rule with the fitted quadrature of the forces
        matvec(A2, Xe, v)
        matvec(G2, ws.U1, tmp)
        for i in range(nz):
            v[i] += tmp[i]
        sigma(form, b, v, S)
        source(theta, S, a)
        for i in range(nz):
            bb[i] = form.c * v[i]
        characteristics_step(z, ws.z1, s.a[b], s.b[b], a, bb, k, T.m, T.tau, T.frac)
    else:
        upwind_step(z, ws.z1, s.a[b], s.b[b], T.lam[b], h, k)
    if form.rest:  # the contributions of z1 to 𝒦1 and 𝒦2, for the predictor and the end point
        contributions_both(T.W1[b], T.mask[b], T.W3[b], T.mask3[b], ws.z1, ws.C1, ws.C3)
    else:
        contributions(T.W1[b], T.mask[b], ws.z1, ws.C1)
    if T.order == 2:
        fitted_integral(hk, s.a[b], a, s.C[b], ws.C1, ws.forces)
        if form.rest:  # the rest of the drive by the trapezoidal rule, its end at the predictor
            drive_rest(ws.C3, a, form.h1[b], v, ws.rest)  # (ws.rest: the end point's below)
            for i in range(nz):
                ws.forces[i] += 0.5 * hk * (s.rest[b, i] + ws.rest[i])
        matvec(matrices.plant_fwd[b, level], X, tmp)
        matvec(G1, ws.forces, tmp2)
        for i in range(nX):
            tmp[i] += tmp2[i]
        matvec(matrices.plant_inv[b, level], tmp, X1)
        dmax = 0.0
        xmax = 0.0
        for i in range(nX):
            dmax = max(dmax, abs(X1[i] - Xe[i]))
            xmax = max(xmax, abs(X1[i]))
        st.err[b] = dmax / (1.0 + xmax)
    else:
        X1[:] = Xe
    plant_point(b, A1[b], A2, G1, G2, form, X1, ws.U1, theta, v, S, a, bb, ws.C1, ws.K1z, ws.f1, tmp)
    if form.rest:
        with_rest(ws.C3, a, form.h1[b], v, ws.rest, G1, ws.f1, tmp)
    return _measure(
        A2,
        G2,
        form,
        rho[b],
        b,
        sens,
        t1,
        theta,
        v,
        S,
        bb,
        ws.f1,
        ws.U1_rate,
        ws.Y1,
        ws.Y2,
        ws.phi,
        ws.Y1m,
        ws.Y2m,
        ws.vm,
        ws.Sm,
        ws.u1,
        tmp,
        tmp2,
    )


@njit(cache=True)
def _observer_substep(
    b,
    k,
    level,
    h,
    hk,
    t1,
    Z1_1,
    logged,
    st,
    s,
    G1,
    G2,
    L1,
    rho,
    psi,
    Gamma,
    vartheta,
    matrices,
    Th,
    pose_body,
    has_pose,
    rest,
    h1,
    ws,
):
    """``Simulation._observer_substep``: the estimator and the observer over one substep
    on the measurements in ws (from the plant or a log), and the step's state committed
    (the plant's only where there is one). Returns t1 if a value is not finite, else −1.
    Of the parameters only what it reads, by name, as ``_plant_substep`` (Th: the
    observer's ``records.Grid``; rest, h1: ``records.Form``'s)."""
    nX, nz = st.X.shape[1], st.z.shape[1]
    th = st.theta_hat[b]
    G1 = G1[b]
    tmp, ah1 = ws.tmp, ws.a_hat1
    ws.P0[:, :] = st.P[b]
    estimator_step(
        hk,
        vartheta,
        rho[b],
        psi[b],
        Gamma[b],
        st.filters[b],
        st.RQ[b],
        th,
        st.P[b],
        st.p[b],
        s.u[b],
        ws.u1,
        s.Z1[b],
        Z1_1,
        ws.w,
    )
    source(th, ws.Sm, ah1)
    if Th.order == 2:
        characteristics_step(st.z_hat[b], ws.z_hat1, s.a_hat[b], s.Y1[b], ah1, ws.Y1m, k, Th.m, Th.tau, Th.frac)
    else:
        upwind_step(st.z_hat[b], ws.z_hat1, s.a_hat[b], s.Y1[b], Th.lam[b], h, k)
    if rest:
        contributions_both(Th.W1[b], Th.mask[b], Th.W3[b], Th.mask3[b], ws.z_hat1, ws.C_hat1, ws.C3)
    else:
        contributions(Th.W1[b], Th.mask[b], ws.z_hat1, ws.C_hat1)
    observer_point(G2[b], L1[b], ws.vm, ws.Sm, ws.U1, th, ah1, ws.C_hat1, ws.K1z_hat1, ws.g_rest1, tmp)
    if rest:
        with_rest(ws.C3, ah1, h1[b], ws.vm, ws.rest_hat1, G1, ws.g_rest1, tmp)
    gint = ws.g_int
    if vartheta == 0.0:
        matvec(G1, s.K1z_hat[b], tmp)
        for i in range(nX):
            gint[i] = hk * (tmp[i] + s.g_rest[b, i])
    else:
        fitted_integral(hk, s.a_hat[b], ah1, s.C_hat[b], ws.C_hat1, ws.forces)
        matvec(G1, ws.forces, tmp)
        for i in range(nX):
            gint[i] = tmp[i] + 0.5 * hk * (s.g_rest[b, i] + ws.g_rest1[i])
    Xh1, X1 = ws.X_hat1, ws.X1
    matvec(matrices.obs_Mx[b, level], st.X_hat[b], Xh1)
    matvec(matrices.obs_M[b, level], gint, tmp)
    total = 0.0
    for i in range(nX):
        Xh1[i] += tmp[i]
        total += X1[i] + Xh1[i]
    for i in range(nz):
        total += th[i]
    if not math.isfinite(total):
        return t1
    if has_pose:  # Heun, display only; the end rate is reused as the next start
        pose, d0, d1, Pmid = st.pose[b], ws.d0, ws.d1, ws.pose_mid
        if s.has_pose_rate[b]:
            d0[:] = s.pose_rate[b]
        else:
            pose_rate(pose_body[b], st.X[b], pose, d0)
        for i in range(3):
            Pmid[i] = pose[i] + hk * d0[i]
        pose_rate(pose_body[b], X1, Pmid, d1)
        for i in range(3):
            pose[i] = pose[i] + 0.5 * hk * (d0[i] + d1[i])
            s.pose_rate[b, i] = d1[i]
        s.has_pose_rate[b] = True
    Sg, P0, Pm = st.gram[b], ws.P0, st.P[b]
    for i in range(nz):
        for q in range(nz):
            Sg[i, q] = Sg[i, q] + 0.5 * hk * (P0[i, q] + Pm[i, q])
    # commit: the end point becomes the next start
    if not logged:
        st.X[b, :] = X1
        st.z[b, :, :] = ws.z1
        s.a[b, :] = ws.a
        s.b[b, :] = ws.b
        s.C[b, :, :] = ws.C1
        s.f[b, :] = ws.f1
        s.K1z[b, :] = ws.K1z
        if rest:
            s.rest[b, :] = ws.rest
    st.z_hat[b, :, :] = ws.z_hat1
    st.X_hat[b, :] = Xh1
    s.U[b, :] = ws.U1
    s.u[b, :] = ws.u1
    s.Z1[b] = Z1_1
    s.Y1[b, :] = ws.Y1m
    s.Y2[b, :] = ws.Y2m
    s.a_hat[b, :] = ah1
    s.C_hat[b, :, :] = ws.C_hat1
    s.K1z_hat[b, :] = ws.K1z_hat1
    s.g_rest[b, :] = ws.g_rest1
    if rest:
        s.rest_hat[b, :] = ws.rest_hat1
    return -1.0


@njit(cache=True)
def substep_count(err, has_err, klast, tol, kmax):
    """``stepping.substep_counts`` of one member."""
    if kmax == 1 or tol == math.inf:
        return 1
    if not has_err:
        return kmax
    need = err * (klast**2 / tol)
    return min(int(2.0 ** math.ceil(0.5 * math.log2(max(need, 1.0)))), kmax)


@njit(cache=True)
def derive(b, row, step, h, W, st, og, want, outs):
    """``Outputs.derive`` of member b into row ``row`` of ``outs``: the profiles at the
    output points, and norm_true, norm_hat, norm_err, pe_level, lyapunov_V."""
    X, Xh, z, zh = st.X[b], st.X_hat[b], st.z[b], st.z_hat[b]
    Sg, ring = st.gram[b], st.ring
    oz, ozh = outs.z[row, b], outs.z_hat[row, b]
    nz, nx = oz.shape
    if want.profiles:
        for i in range(nz):
            for q in range(nx):
                oz[i, q] = interp(og.out_idx[b, i], og.out_w[b, i], z[i], q)
                ozh[i, q] = interp(og.outh_idx[b, i], og.outh_w[b, i], zh[i], q)
    if not want.scalars:  # none of the norms, V, pe_level
        return
    # z̃ = z − ẑ on the plant's grid (ẑ carried over where the observer's grid differs),
    # its plain and e^{−αξ}-weighted quadratic forms in one pass
    D, O, Dl, Ol, on_idx, on_w, same = og.D[b], og.O[b], og.Dl[b], og.Ol[b], og.onto_idx[b], og.onto_w[b], og.same
    n = z.shape[1]
    q_err = 0.0
    q_lyap = 0.0
    for i in range(nz):
        e_next = z[i, 0] - (zh[i, 0] if same else interp(on_idx[i], on_w[i], zh[i], 0))
        for q in range(n):
            e = e_next
            if q + 1 < n:
                e_next = z[i, q + 1] - (zh[i, q + 1] if same else interp(on_idx[i], on_w[i], zh[i], q + 1))
                q_err += D[i, q] * e * e + O[i, q] * e * e_next
                q_lyap += Dl[i, q] * e * e + Ol[i, q] * e * e_next
            else:
                q_err += D[i, q] * e * e
                q_lyap += Dl[i, q] * e * e
    x2 = 0.0
    xh2 = 0.0
    xe2 = 0.0
    pxx = 0.0
    P = og.P[b]
    for i in range(X.size):
        x2 += X[i] * X[i]
        xh2 += Xh[i] * Xh[i]
        xe2 += (X[i] - Xh[i]) ** 2
        for j in range(X.size):
            pxx += (X[i] - Xh[i]) * P[i, j] * (X[j] - Xh[j])
    outs.norm_true[row, b] = math.sqrt(x2 + quadratic(D, O, z))
    outs.norm_hat[row, b] = math.sqrt(xh2 + quadratic(og.Dh[b], og.Oh[b], zh))
    outs.norm_err[row, b] = math.sqrt(xe2 + q_err)
    outs.lyapunov_V[row, b] = 0.5 * pxx + 0.5 * og.gamma * q_lyap
    # pe_level: λ_min of the mean of phi_f phi_fᵀ / (1 + |phi_f|²) over the window
    old = (step - W) % (W + 1)
    g00 = (Sg[0, 0] - (ring[old, b, 0, 0] if step >= W else 0.0)) / (W * h)
    if nz == 1:
        outs.pe_level[row, b] = g00
    else:  # nz == 2 (Problem.not_compiled refuses more); the lower triangle, as eigvalsh
        g11 = (Sg[1, 1] - (ring[old, b, 1, 1] if step >= W else 0.0)) / (W * h)
        g10 = (Sg[1, 0] - (ring[old, b, 1, 0] if step >= W else 0.0)) / (W * h)
        m = 0.5 * (g00 + g11)
        d = 0.5 * (g00 - g11)
        outs.pe_level[row, b] = m - math.sqrt(d * d + g10 * g10)


@njit(cache=True)
def theta_changed(values, row, last):
    """Whether any member's θ differs between schedule rows ``last`` and ``row`` (the
    condition of ``Simulation._begin`` for the whole batch, from the schedule alone)."""
    if row == last:
        return False
    for b in range(values.shape[0]):
        for i in range(values.shape[2]):
            if values[b, row, i] != values[b, last, i]:
                return True
    return False


@njit(cache=True)
def _predicted(b, t, st, start, A1, A2, G1, G2, form, T_hat, sp, log, Y1h, Y2h):
    """``Simulation._predicted`` of member b: Ŷ1, Ŷ2, the measurements of a plant in the
    observer's state X̂, ẑ with θ = θ̂, into Y1h, Y2h. Of the parameters only what it
    reads (A1 … form: fields of ``records.Params``, T_hat the observer's ``records.Grid``),
    as the substeps."""
    Xh, zh, th = st.X_hat[b], st.z_hat[b], st.theta_hat[b]
    A2, G2 = A2[b], G2[b]
    nX, nz, nU = Xh.size, zh.shape[0], start.U.shape[1]
    U, U_rate = np.empty(nU), np.empty(nU)
    inputs(sp, log, b, t, U, U_rate)
    C = np.empty((nz, nz))
    v, S, a, bb = np.empty(nz), np.empty(nz), np.empty(nz), np.empty(nz)
    K1z, phi, tmp2 = np.empty(nz), np.empty(nz), np.empty(nz)
    f = np.empty(nX)
    tmp = np.empty(max(nz, nX))
    rest, C3 = np.empty(nz), np.empty((nz, nz))
    if form.rest:
        contributions_both(T_hat.W1[b], T_hat.mask[b], T_hat.W3[b], T_hat.mask3[b], zh, C, C3)
    else:
        contributions(T_hat.W1[b], T_hat.mask[b], zh, C)
    plant_point(b, A1[b], A2, G1[b], G2, form, Xh, start.U[b], th, v, S, a, bb, C, K1z, f, tmp)
    if form.rest:
        with_rest(C3, a, form.h1[b], v, rest, G1[b], f, tmp)
    measurements(A2, G2, form.c, th, v, S, bb, f, U_rate, Y1h, Y2h, phi, tmp, tmp2)


@njit(cache=True)
def sample_member(b, row, n, h, W, st, start, og, want, outs, rest):
    """``Simulation.sample`` of member b into row ``row`` of ``outs`` (on a measured log the
    caller puts the predicted measurements in first, ``_predicted``: this one takes no
    parameters or inputs, a reference count of each array fewer per sample). ``rest``:
    the forces K1z, K1z_hat are the whole drive, 𝒦1 and the rest (``records.Form.rest``)."""
    outs.X[row, b, :] = st.X[b]
    outs.X_hat[row, b, :] = st.X_hat[b]
    outs.U[row, b, :] = start.U[b]
    outs.theta[row, b, :] = start.theta[b]
    outs.theta_hat[row, b, :] = st.theta_hat[b]
    outs.phi_f[row, b, :] = st.filters[b, 2:]
    outs.K1z[row, b, :] = start.K1z[b]
    outs.K1z_hat[row, b, :] = start.K1z_hat[b]
    if rest:  # simulation._drive
        for i in range(start.K1z.shape[1]):
            outs.K1z[row, b, i] += start.rest[b, i]
            outs.K1z_hat[row, b, i] += start.rest_hat[b, i]
    outs.Y1[row, b, :] = start.Y1[b]
    outs.Y2[row, b, :] = start.Y2[b]
    outs.pose[row, b, :] = st.pose[b]
    derive(b, row, n, h, W, st, og, want, outs)


@njit(cache=True, nogil=True)
def members_chunk(
    lo, hi, nsteps, n0, h, every, st, start, sens, par, sched, sp, log, og, want, outs, row0, has_err, fail_step, fail_t
):
    """Members lo … hi−1, each through the whole chunk (``Simulation._step`` each step,
    ``Simulation.sample`` after every step that ends on a multiple of ``every``), without
    the GIL: a single run calls it for its one member, ``advance_batch`` for a batch, one
    thread a share of the members with a workspace of its own. A member that diverges
    stops at its step (fail_step, fail_t). One function for both, and no function
    between it and a member's step: a numba function's compilation re-optimises its
    callees' code, so each level costs as much as the code below it."""
    ws = scratch(st.X.shape[1], st.z.shape[1], start.U.shape[1], st.z.shape[2], st.z_hat.shape[2])
    W = st.ring.shape[0] - 1
    white = sens.noisy and sens.rate == 0
    use_held = sens.rate > 0
    # the parameters the substeps read, bound once (each array a kernel takes costs a
    # reference count in and out per call: the substeps take these, not the whole record)
    A1, A2, G1, G2, L1, form, rho, psi, Gamma = (
        par.A1,
        par.A2,
        par.G1,
        par.G2,
        par.L1,
        par.form,
        par.rho,
        par.psi,
        par.Gamma,
    )
    vartheta, matrices, T, T_hat, pose_body, has_pose = (
        par.vartheta,
        par.matrices,
        par.T,
        par.T_hat,
        par.pose_body,
        par.has_pose,
    )
    logged = log.on
    for b in range(lo, hi):
        last = row0
        row = np.int64(0)  # not the literal 0: numba would compile its callees for it too
        known = has_err  # this member's substep error is known (stepping.substep_counts)
        failed = False
        for s in range(nsteps):
            n = n0 + s
            r = schedule_row(sched.times, n * h)
            if theta_changed(sched.values, r, last):  # Simulation._begin
                _point(b, n * h, st, start, sens, par, sched, sp, log, use_held)
            last = r
            if white:  # Sensor.tick
                draw(sens, b)
            k = substep_count(st.err[b], known, st.k_last[b], par.tol, par.kmax)
            level = int(round(math.log2(k)))  # Simulation._advance: k substeps of Δt/k
            hk = h / k
            for j in range(k):  # Simulation._substep
                t1 = n * h + (j + 1) * hk
                if not logged:  # the inputs, the plant's half of the substep and the sensors
                    steer(sp, b, t1, ws.U1, ws.U1_rate)
                    Z1_1 = _plant_substep(
                        b, k, level, h, hk, t1, st, start, sens, A1, A2, G1, G2, form, rho, matrices, T, ws
                    )
                else:  # a measured log: no plant (it stays as it is: not committed), inputs and measurements read
                    log_read(log.t, log.U, log.U_rate, t1, ws.U1, ws.U1_rate)
                    log_read(log.t, log.Y1, log.Y2, t1, ws.Y1m, ws.Y2m)
                    Z1_1 = inputs_point(b, form, rho[b], ws.Y1m, ws.Y2m, ws.vm, ws.Sm, ws.phi, ws.u1)
                    ws.X1[:] = st.X[b]
                t_fail = _observer_substep(
                    b,
                    k,
                    level,
                    h,
                    hk,
                    t1,
                    Z1_1,
                    logged,
                    st,
                    start,
                    G1,
                    G2,
                    L1,
                    rho,
                    psi,
                    Gamma,
                    vartheta,
                    matrices,
                    T_hat,
                    pose_body,
                    has_pose,
                    form.rest,
                    form.h1,
                    ws,
                )
                if t_fail >= 0:
                    fail_step[b] = s
                    fail_t[b] = t_fail
                    failed = True
                    break
            if failed:
                break
            st.k_last[b] = k
            known = known or par.T.order == 2
            st.ring[(n + 1) % (W + 1), b] = st.gram[b]
            if every > 0 and (n + 1) % every == 0:
                r = schedule_row(sched.times, (n + 1) * h)
                if theta_changed(sched.values, r, last):
                    _point(b, (n + 1) * h, st, start, sens, par, sched, sp, log, use_held)
                last = r
                if logged:
                    _predicted(
                        b,
                        (n + 1) * h,
                        st,
                        start,
                        A1,
                        A2,
                        G1,
                        G2,
                        form,
                        T_hat,
                        sp,
                        log,
                        outs.Y1_hat[row, b],
                        outs.Y2_hat[row, b],
                    )
                sample_member(b, row, n + 1, h, W, st, start, og, want, outs, form.rest)
                row += 1
        if failed:
            continue
        r = schedule_row(sched.times, (n0 + nsteps) * h)  # the start point of the next step
        if theta_changed(sched.values, r, last):
            _point(b, (n0 + nsteps) * h, st, start, sens, par, sched, sp, log, use_held)


@functools.cache
def _pool(threads: int) -> ThreadPoolExecutor:
    """The threads of ``advance_batch``, made on first use."""
    return ThreadPoolExecutor(threads, thread_name_prefix="rollobs-batch")


def advance_batch(nsteps, n0, h, every, st, start, sens, par, sched, sp, log, og, want, outs, threads):
    """``nsteps`` steps from step n0 (``Simulation._step`` each), a sample into ``outs``
    (``records.Outputs``, ``Simulation.sample``) after every step that ends on a multiple
    of ``every`` (0: none; −1: one sample of the current state, before any step).
    Returns (steps done, time of divergence or −1).

    Each member goes through the whole chunk (``members_chunk``); a batch's members are
    shared among ``threads`` threads (a contiguous share each, as ``members_chunk``
    releases the GIL): a member's state stays in its core's cache from step to step,
    where stepping all members in lockstep passes over every member's profiles each
    step. The members meet only here: a θ change of any member recomputes every
    member's start point (``_begin``, decided from the schedule, which needs no other
    member's state). A diverging member stops the batch at its step; the others have
    gone on to the end of the chunk (their samples past that step are dropped). Python
    threads, not numba's ``prange``: a parallel function took ~50 s more to compile. A
    single run is a batch of one, in this thread: one step loop to compile, for both."""
    if every < 0:  # Simulation.sample of the current state
        _begin(n0 * h, st, start, sens, par, sched, sp, log)
        W = st.ring.shape[0] - 1
        for b in range(st.k_last.size):
            if log.on:
                Y1h, Y2h = outs.Y1_hat[0, b], outs.Y2_hat[0, b]
                _predicted(b, n0 * h, st, start, par.A1, par.A2, par.G1, par.G2, par.form, par.T_hat, sp, log, Y1h, Y2h)
            sample_member(b, 0, n0, h, W, st, start, og, want, outs, par.form.rest)
        return 0, -1.0
    B = st.k_last.size
    _begin(n0 * h, st, start, sens, par, sched, sp, log)
    row0 = schedule_row(sched.times, n0 * h)
    fail_step = np.full(B, nsteps, dtype=np.int64)
    fail_t = np.full(B, -1.0)
    args = (
        nsteps,
        n0,
        h,
        every,
        st,
        start,
        sens,
        par,
        sched,
        sp,
        log,
        og,
        want,
        outs,
        row0,
        bool(st.has_err[0]),
        fail_step,
        fail_t,
    )
    if threads == 1:
        members_chunk(0, B, *args)
    else:
        cuts = [B * j // threads for j in range(threads + 1)]
        for job in [_pool(threads).submit(members_chunk, lo, hi, *args) for lo, hi in zip(cuts, cuts[1:]) if hi > lo]:
            job.result()
    if par.T.order == 2 and nsteps > 0:
        st.has_err[0] = True
    first = int(np.argmin(fail_step))
    if fail_step[first] < nsteps:
        return fail_step[first], fail_t[first]
    return nsteps, -1.0
