"""The compiled engine's kernels: ``Simulation._step`` of the NumPy engine, written
out member by member and compiled with numba (docs/model.md, "Engines").

Every function here repeats, loop by loop, an operation of ``simulation``,
``observer``, ``estimator``, ``transport``, ``stepping`` or ``signals``, and says which.
The arithmetic is the same; only the order of some sums differs, so the two engines
agree to rounding (``tests/test_compiled.py`` holds them to 1e-10 of each series'
size). Arrays keep the NumPy engine's layout: member b first, then components.

``advance`` steps a batch of members in lockstep, one step of every member after
another, so that a batch stops at the step where any member diverges, as the NumPy
engine's does. ``advance_batch`` shares the members among threads and takes each
through a whole chunk. Compiled once into numba's on-disk cache (``cache=True``); every
callee is compiled for one signature only (no literal or unsigned arguments), which
keeps the first compilation short.
"""

from __future__ import annotations

import functools
import math
from concurrent.futures import ThreadPoolExecutor

import numba  # noqa: F401 - compiled.Compiled asks it for the thread count (NUMBA_NUM_THREADS)
import numpy as np
from numba import njit

HALF_PI = np.pi / 2


# --- signals.SteeringBank ------------------------------------------------------------------
@njit(cache=True)
def steer(sp, b, t, U, rate):
    """U(t), dU/dt of member b into U, rate (nU,): the sines, then each other kind present,
    then the ramp of a steering edit in progress (signals._ramp); on a measured log, the
    log's (``log_read``)."""
    A2, w2, p2, c2, lane, chirp, tT, tV, tS, kinds, blend, log = sp
    if log[5][0]:
        log_read(log[0], log[1], log[2], t, U, rate)
        return
    nU, K = A2.shape[1], A2.shape[3]
    for i in range(nU):
        u = 0.0
        r = 0.0
        for k in range(K):
            u += A2[b, i, 0, k] * math.sin(w2[b, i, 0, k] * t + p2[b, i, 0, k])
            r += A2[b, i, 1, k] * math.sin(w2[b, i, 1, k] * t + p2[b, i, 1, k])
        u += c2[b, i, 0]
        r += c2[b, i, 1]
        if kinds[0]:  # lane change: A1, A2, t0, T1, Th, T2, w1, w2
            L = lane[b, i]
            A1, Ab, t0, T1, Th, T2, om1, om2 = L[0], L[1], L[2], L[3], L[4], L[5], L[6], L[7]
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
        if kinds[1]:  # chirp: A, t0, f0, f1, T, log, k, c, phi_end
            c = chirp[b, i]
            A, t0, f0, f1, T, lg, kk, cc, phi_end = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8]
            tau = t - t0
            inside = min(max(tau, 0.0), T)
            if lg > 0:
                f = f0 * math.exp(inside / cc)
                ph = 2 * np.pi * (f0 * cc * math.expm1(inside / cc))
            else:
                f = f0 + kk * inside
                ph = 2 * np.pi * (f0 * inside + 0.5 * kk * inside**2)
            if tau > T:
                ph = phi_end + 2 * np.pi * f1 * (tau - T)
            if tau >= 0:
                u += A * math.sin(ph)
                r += 2 * np.pi * f * A * math.cos(ph)
        if kinds[2]:  # table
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
        E = blend[b, i]  # t_e, T, ΔU, ΔU'
        tau = t - E[0]
        if E[1] > 0 and tau >= 0 and tau < E[1]:
            Ts = E[1]
            x = tau / Ts
            om = 1.0 - x
            u += E[2] * om * om * (1.0 + 2.0 * x) + E[3] * Ts * x * om * om
            r += -6.0 * E[2] * x * om / Ts + E[3] * om * (1.0 - 3.0 * x)
        U[i] = u
        rate[i] = r


# --- measured.Measured ---------------------------------------------------------------------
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
def sigma(cf, b, v, out):
    """Σ(v) of ``CompiledForm``; cf (4, B, nz): s, μc, μs, vs."""
    for i in range(v.size):
        mu = cf[1, b, i] + (cf[2, b, i] - cf[1, b, i]) * math.exp(-abs(v[i] / cf[3, b, i]))
        out[i] = -cf[0, b, i] * abs(v[i]) / mu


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


# --- the vehicle's display pose (vehicle.model.vehicle_system's pose) ---------------------------
@njit(cache=True)
def pose_rate(speed, X, P, out):
    c0 = math.cos(P[0])
    c1 = math.cos(P[0] - HALF_PI)
    out[0] = X[1]
    out[1] = speed * c0 + X[0] * c1 * -1.0
    out[2] = speed * c1 + X[0] * c0


# --- the point at a step's end or start (observer.plant, exact_measurements, observer) ---------
@njit(cache=True)
def plant_point(b, A1, A2, G1, G2, cf, c_gain, X, U, theta, v, S, a, bb, C, K1z, f, tmp):
    """``observer.plant``, given C: the contributions of z (``contributions``)."""
    nz = v.size
    matvec(A2, X, v)
    matvec(G2, U, tmp)
    for i in range(nz):
        v[i] += tmp[i]
    sigma(cf, b, v, S)
    for i in range(nz):
        a[i] = theta[i] * S[i]
        bb[i] = c_gain * v[i]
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


@njit(cache=True)
def draw(sens, b):
    """``Sensor._draw`` for member b: two rows of its pool."""
    std, noise, held, sample_k, has_held, pool, pos, flags = sens
    r = pos[b]
    for i in range(noise.shape[2]):
        noise[b, 0, i] = std[b, 0, i] * pool[b, r, i]
        noise[b, 1, i] = std[b, 1, i] * pool[b, r + 1, i]
    pos[b] = r + 2


@njit(cache=True)
def read_sensor(sens, b, t, Y1, Y2, Y1m, Y2m):
    """``Sensor.read``: the measured Y1, Y2 into Y1m, Y2m; False when they are the exact ones."""
    std, noise, held, sample_k, has_held, pool, pos, flags = sens
    rate, noisy = flags[0], flags[1] > 0
    nz = Y1.size
    if rate > 0:
        kk = math.floor(t * rate + 1e-9)
        if kk > sample_k[b] or not has_held[b]:
            sample_k[b] = kk
            if noisy:
                draw(sens, b)
            for i in range(nz):
                held[b, 0, i] = Y1[i] + noise[b, 0, i]
                held[b, 1, i] = Y2[i] + noise[b, 1, i]
            has_held[b] = True
        for i in range(nz):
            Y1m[i] = held[b, 0, i]
            Y2m[i] = held[b, 1, i]
        return True
    if noisy:
        for i in range(nz):
            Y1m[i] = Y1[i] + noise[b, 0, i]
            Y2m[i] = Y2[i] + noise[b, 1, i]
        return True
    return False


@njit(cache=True)
def inputs_point(b, cf, c_inv, rho, Y1m, Y2m, vm, Sm, phim, u):
    """``estimator_inputs`` from measured Y1, Y2: vm = h2⁻¹(Y1), Σ(vm), phi, the filter inputs.
    Returns Z1 = 1ᵀY1."""
    for i in range(Y1m.size):
        vm[i] = c_inv * Y1m[i]
    sigma(cf, b, vm, Sm)
    for i in range(Y1m.size):
        phim[i] = -Sm[i] * Y1m[i]
    return exact_inputs(rho, Y1m, Y2m, phim, u)


@njit(cache=True)
def observer_point(G2, L1, Wh, maskh, vm, Sm, U, theta_hat, zh, a_hat, Ch, K1zh, g_rest, tmp):
    """``observer``: â = Θ̂ Σ(vm), 𝒦1[ẑ] by component, g_rest = −L1 (vm − G2 U)."""
    nz = vm.size
    for i in range(nz):
        a_hat[i] = theta_hat[i] * Sm[i]
    contributions(Wh, maskh, zh, Ch)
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


# --- simulation.Simulation: the start point, a step, a batch of steps -----------------------
@njit(cache=True)
def begin_member(b, t, st, start, sens, par, sched, sp, use_held):
    """``Simulation._point``: the plant, measurements and observer at time t for member b."""
    X, Xh, z, zh, filt, RQ, th, Pm, pv, pose, Sg, err, klast = st
    theta0, U0, a0, b0, C0, f0, K1z0, u0, Z1_0, Y1_0, Y2_0, ah0, Ch0, K1zh0, gr0, prate, has_prate = start
    A1, A2, G1, G2, cf, c_gain, c_inv, L1, rho = (
        par[0][b],
        par[1][b],
        par[2][b],
        par[3][b],
        par[4],
        par[5],
        par[6],
        par[7],
        par[8],
    )
    W1, mask1, Wh, maskh = par[12], par[13], par[14], par[15]
    times, values = sched
    nz = theta0.shape[1]
    row = schedule_row(times, t)
    for i in range(nz):
        theta0[b, i] = values[b, row, i]
    U_rate = np.empty(U0.shape[1])
    steer(sp, b, t, U0[b], U_rate)
    v = np.empty(nz)
    S = np.empty(nz)
    tmp = np.empty(max(nz, X.shape[1]))
    vm = np.empty(nz)
    Sm = np.empty(nz)
    phim = np.empty(nz)
    log = sp[11]
    if log[5][0]:  # a measured log: no plant, the measurements are read
        log_read(log[0], log[3], log[4], t, Y1_0[b], Y2_0[b])
        Z1_0[b] = inputs_point(b, cf, c_inv, rho[b], Y1_0[b], Y2_0[b], vm, Sm, phim, u0[b])
        observer_point(G2, L1[b], Wh[b], maskh[b], vm, Sm, U0[b], th[b], zh[b], ah0[b], Ch0[b], K1zh0[b], gr0[b], tmp)
        has_prate[b] = False
        return
    contributions(W1[b], mask1[b], z[b], C0[b])
    plant_point(b, A1, A2, G1, G2, cf, c_gain, X[b], U0[b], theta0[b], v, S, a0[b], b0[b], C0[b], K1z0[b], f0[b], tmp)
    if use_held:  # sample and hold: the last start's measurements stay
        Z1_0[b] = inputs_point(b, cf, c_inv, rho[b], Y1_0[b].copy(), Y2_0[b].copy(), vm, Sm, phim, u0[b])
    else:
        Y1 = np.empty(nz)
        Y2 = np.empty(nz)
        measurements(A2, G2, c_gain, theta0[b], v, S, b0[b], f0[b], U_rate, Y1, Y2, phim, tmp, np.empty(nz))
        if read_sensor(sens, b, t, Y1, Y2, Y1_0[b], Y2_0[b]):
            Z1_0[b] = inputs_point(b, cf, c_inv, rho[b], Y1_0[b], Y2_0[b], vm, Sm, phim, u0[b])
        else:
            Y1_0[b, :] = Y1
            Y2_0[b, :] = Y2
            Z1_0[b] = exact_inputs(rho[b], Y1, Y2, phim, u0[b])
            vm[:] = v
            Sm[:] = S
    observer_point(G2, L1[b], Wh[b], maskh[b], vm, Sm, U0[b], th[b], zh[b], ah0[b], Ch0[b], K1zh0[b], gr0[b], tmp)
    has_prate[b] = False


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


@njit(cache=True)
def begin(t, st, start, sens, par, sched, sp, fresh):
    """``Simulation._begin``: recompute every member's start point when the true θ of any
    member changed at t (or ``fresh``: none is known yet)."""
    theta0 = start[0]
    times, values = sched
    B, nz = theta0.shape
    row = schedule_row(times, t)
    changed = fresh
    for b in range(B):
        for i in range(nz):
            if values[b, row, i] != theta0[b, i]:
                changed = True
    if changed:
        use_held = sens[7][0] > 0 and not fresh
        for b in range(B):
            begin_member(b, t, st, start, sens, par, sched, sp, use_held)
    return changed


@njit(cache=True)
def scratch_size(nX, nz, nU, n, nh):
    """Floats of one member's workspace in ``member_advance``."""
    return 2 * nU + 8 * nX + 23 * nz + 2 + 5 * nz * nz + 9 + nz * (n + nh)


@njit(cache=True)
def member_advance(b, k, n, h, st, start, sens, par, sp, ws):
    """``Simulation._advance``: k substeps of Δt/k for member b. Returns the time of the
    first non-finite substep, or −1."""
    X, Xh, z, zh, filt, RQ, th, Pm, pv, pose, Sg, err, klast = st
    theta0, U0, a0, b0, C0, f0, K1z0, u0, Z1_0, Y1_0, Y2_0, ah0, Ch0, K1zh0, gr0, prate, has_prate = start
    (
        A1,
        A2,
        G1,
        G2,
        cf,
        c_gain,
        c_inv,
        L1,
        rho,
        psi,
        Gamma,
        vt,
        W1,
        mask1,
        Wh,
        maskh,
        order,
        m,
        tau,
        frac2,
        lam,
        lamh,
        obsMx,
        obsM,
        plantInv,
        plantFwd,
        pose_speed,
        has_pose,
    ) = par
    A1, A2, G1, G2 = A1[b], A2[b], G1[b], G2[b]
    nX, nz, nU = X.shape[1], z.shape[1], U0.shape[1]
    level = int(round(math.log2(k)))
    Mx, M = obsMx[b, level], obsM[b, level]
    inv, fwd = plantInv[b, level], plantFwd[b, level]
    hk = h / k
    theta = theta0[b]
    # scratch: views of this member's row of the workspace (``scratch_size``)
    o = 0
    U1, o = ws[o : o + nU], o + nU
    U1r, o = ws[o : o + nU], o + nU
    Xe, o = ws[o : o + nX], o + nX
    X1, o = ws[o : o + nX], o + nX
    f1, o = ws[o : o + nX], o + nX
    gr1, o = ws[o : o + nX], o + nX
    gint, o = ws[o : o + nX], o + nX
    Xh1, o = ws[o : o + nX], o + nX
    tmp, o = ws[o : o + nX + nz], o + nX + nz
    tmp2, o = ws[o : o + nX + nz], o + nX + nz
    v, o = ws[o : o + nz], o + nz
    S, o = ws[o : o + nz], o + nz
    a, o = ws[o : o + nz], o + nz
    bb, o = ws[o : o + nz], o + nz
    K1z, o = ws[o : o + nz], o + nz
    forces, o = ws[o : o + nz], o + nz
    Y1, o = ws[o : o + nz], o + nz
    Y2, o = ws[o : o + nz], o + nz
    Y1m, o = ws[o : o + nz], o + nz
    Y2m, o = ws[o : o + nz], o + nz
    phi, o = ws[o : o + nz], o + nz
    vm, o = ws[o : o + nz], o + nz
    Sm, o = ws[o : o + nz], o + nz
    ah1, o = ws[o : o + nz], o + nz
    K1zh1, o = ws[o : o + nz], o + nz
    u1, o = ws[o : o + 2 + nz], o + 2 + nz
    C1, o = ws[o : o + nz * nz].reshape((nz, nz)), o + nz * nz
    Ch1, o = ws[o : o + nz * nz].reshape((nz, nz)), o + nz * nz
    P0, o = ws[o : o + nz * nz].reshape((nz, nz)), o + nz * nz
    w, o = ws[o : o + 2 * nz * nz + 4 * nz], o + 2 * nz * nz + 4 * nz
    d0, o = ws[o : o + 3], o + 3
    d1, o = ws[o : o + 3], o + 3
    Pmid, o = ws[o : o + 3], o + 3
    n1, nh = z.shape[2], zh.shape[2]
    z1, o = ws[o : o + nz * n1].reshape((nz, n1)), o + nz * n1
    zh1, o = ws[o : o + nz * nh].reshape((nz, nh)), o + nz * nh
    log = sp[11]
    logged = log[5][0]
    for j in range(k):
        t1 = n * h + (j + 1) * hk
        steer(sp, b, t1, U1, U1r)
        if not logged:  # the plant's half of the substep, and the sensors
            for i in range(nX):
                Xe[i] = X[b, i] + hk * f0[b, i]
            if order == 2:
                # predictor: v, a, b at the Euler point; the patch exactly; X by the trapezoidal
                # rule with the fitted quadrature of the forces
                matvec(A2, Xe, v)
                matvec(G2, U1, tmp)
                for i in range(nz):
                    v[i] += tmp[i]
                sigma(cf, b, v, S)
                for i in range(nz):
                    a[i] = theta[i] * S[i]
                    bb[i] = c_gain * v[i]
                characteristics_step(z[b], z1, a0[b], b0[b], a, bb, k, m, tau, frac2)
                contributions(W1[b], mask1[b], z1, C1)
                fitted_integral(hk, a0[b], a, C0[b], C1, forces)
                matvec(fwd, X[b], tmp)
                matvec(G1, forces, tmp2)
                for i in range(nX):
                    tmp[i] += tmp2[i]
                matvec(inv, tmp, X1)
                dmax = 0.0
                xmax = 0.0
                for i in range(nX):
                    dmax = max(dmax, abs(X1[i] - Xe[i]))
                    xmax = max(xmax, abs(X1[i]))
                err[b] = dmax / (1.0 + xmax)
            else:
                upwind_step(z[b], z1, a0[b], b0[b], lam[b], h, k)
                contributions(W1[b], mask1[b], z1, C1)  # (the predictor-corrector has C1 already)
                X1[:] = Xe
            plant_point(b, A1, A2, G1, G2, cf, c_gain, X1, U1, theta, v, S, a, bb, C1, K1z, f1, tmp)
            measurements(A2, G2, c_gain, theta, v, S, bb, f1, U1r, Y1, Y2, phi, tmp, tmp2)
            if read_sensor(sens, b, t1, Y1, Y2, Y1m, Y2m):
                Z1_1 = inputs_point(b, cf, c_inv, rho[b], Y1m, Y2m, vm, Sm, phi, u1)
            else:
                Y1m[:] = Y1
                Y2m[:] = Y2
                Z1_1 = exact_inputs(rho[b], Y1, Y2, phi, u1)
                vm[:] = v
                Sm[:] = S
        else:  # a measured log: no plant (it stays as it is: not committed below), the measurements are read
            log_read(log[0], log[3], log[4], t1, Y1m, Y2m)
            Z1_1 = inputs_point(b, cf, c_inv, rho[b], Y1m, Y2m, vm, Sm, phi, u1)
            X1[:] = X[b]
        P0[:, :] = Pm[b]
        estimator_step(
            hk, vt, rho[b], psi[b], Gamma[b], filt[b], RQ[b], th[b], Pm[b], pv[b], u0[b], u1, Z1_0[b], Z1_1, w
        )
        for i in range(nz):
            ah1[i] = th[b, i] * Sm[i]
        if order == 2:
            characteristics_step(zh[b], zh1, ah0[b], Y1_0[b], ah1, Y1m, k, m, tau, frac2)
        else:
            upwind_step(zh[b], zh1, ah0[b], Y1_0[b], lamh[b], h, k)
        observer_point(G2, L1[b], Wh[b], maskh[b], vm, Sm, U1, th[b], zh1, ah1, Ch1, K1zh1, gr1, tmp)
        if vt == 0.0:
            matvec(G1, K1zh0[b], tmp)
            for i in range(nX):
                gint[i] = hk * (tmp[i] + gr0[b, i])
        else:
            fitted_integral(hk, ah0[b], ah1, Ch0[b], Ch1, forces)
            matvec(G1, forces, tmp)
            for i in range(nX):
                gint[i] = tmp[i] + 0.5 * hk * (gr0[b, i] + gr1[i])
        matvec(Mx, Xh[b], Xh1)
        matvec(M, gint, tmp)
        total = 0.0
        for i in range(nX):
            Xh1[i] += tmp[i]
            total += X1[i] + Xh1[i]
        for i in range(nz):
            total += th[b, i]
        if not math.isfinite(total):
            return t1
        if has_pose:  # Heun, display only; the end rate is reused as the next start
            if has_prate[b]:
                d0[:] = prate[b]
            else:
                pose_rate(pose_speed[b], X[b], pose[b], d0)
            for i in range(3):
                Pmid[i] = pose[b, i] + hk * d0[i]
            pose_rate(pose_speed[b], X1, Pmid, d1)
            for i in range(3):
                pose[b, i] = pose[b, i] + 0.5 * hk * (d0[i] + d1[i])
                prate[b, i] = d1[i]
            has_prate[b] = True
        for i in range(nz):
            for q in range(nz):
                Sg[b, i, q] = Sg[b, i, q] + 0.5 * hk * (P0[i, q] + Pm[b, i, q])
        # commit: the end point becomes the next start
        if not logged:
            X[b, :] = X1
            z[b, :, :] = z1
            a0[b, :] = a
            b0[b, :] = bb
            C0[b, :, :] = C1
            f0[b, :] = f1
            K1z0[b, :] = K1z
        zh[b, :, :] = zh1
        Xh[b, :] = Xh1
        U0[b, :] = U1
        u0[b, :] = u1
        Z1_0[b] = Z1_1
        Y1_0[b, :] = Y1m
        Y2_0[b, :] = Y2m
        ah0[b, :] = ah1
        Ch0[b, :, :] = Ch1
        K1zh0[b, :] = K1zh1
        gr0[b, :] = gr1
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
def substeps(err, has_err, klast, tol, kmax, ks):
    """``stepping.substep_counts`` into ks."""
    for b in range(ks.size):
        ks[b] = substep_count(err[b], has_err, klast[b], tol, kmax)


@njit(cache=True)
def advance(nsteps, n0, h, st, start, sens, par, sched, sp, ring, meta, every, outs, og):
    """``nsteps`` steps from step n0 (``Simulation._step`` each), a sample into ``outs``
    (``Simulation.sample``) after every step that ends on a multiple of ``every`` (0: none;
    −1: one sample of the current state, before any step).
    meta: [has_err, kmax, tol, fresh]. Returns (steps done, time of divergence or −1).
    ``advance_batch`` calls it for a sample before any step."""
    X, z, zh, Sg, err, klast = st[0], st[2], st[3], st[10], st[11], st[12]
    B = klast.size
    ks = np.empty(B, dtype=np.int64)
    fail = np.empty(B)
    ws = np.empty((B, scratch_size(X.shape[1], z.shape[1], start[1].shape[1], z.shape[2], zh.shape[2])))
    row = np.int64(0)  # not the literal 0: numba would compile its callees for it too
    W = ring.shape[0] - 1
    white = sens[7][1] > 0 and sens[7][0] == 0
    for s in range(nsteps + 1):
        n = n0 + s
        begin(n * h, st, start, sens, par, sched, sp, meta[3] > 0)  # Simulation._begin
        meta[3] = 0.0
        if (s > 0 and every > 0 and n % every == 0) or (s == 0 and every < 0):  # Simulation.sample
            for b in range(B):
                sample_member(b, row, n, h, W, st, start, ring, og, outs, par, sp)
            row += 1
        if s == nsteps:
            break
        if white:  # Sensor.tick
            for b in range(B):
                draw(sens, b)
        substeps(err, meta[0] > 0, klast, meta[2], int(meta[1]), ks)
        for b in range(B):
            fail[b] = member_advance(b, ks[b], n, h, st, start, sens, par, sp, ws[b])
        first = -1.0
        for b in range(B):
            if fail[b] >= 0 and (first < 0 or fail[b] < first):
                first = fail[b]
        if first >= 0:
            return s, first
        if par[16] == 2:
            meta[0] = 1.0
        for b in range(B):
            klast[b] = ks[b]
        ring[(n + 1) % (W + 1)] = Sg
    return nsteps, -1.0


@njit(cache=True)
def derive(b, step, h, W, st, ring, og, oz, ozh, onorm):
    """``Outputs.derive`` of member b: the profiles at the output points, and
    norm_true, norm_hat, norm_err, pe_level, lyapunov_V into onorm."""
    X, Xh, z, zh = st[0][b], st[1][b], st[2][b], st[3][b]
    Sg = st[10][b]
    D, O, Dh, Oh, Dl, Ol, on_idx, on_w, out_idx, out_w, outh_idx, outh_w, P, gamma, same, want = og
    nz, nx = oz.shape
    if want[0]:  # the profiles
        for i in range(nz):
            for q in range(nx):
                oz[i, q] = interp(out_idx[b, i], out_w[b, i], z[i], q)
                ozh[i, q] = interp(outh_idx[b, i], outh_w[b, i], zh[i], q)
    if not want[1]:  # none of the norms, V, pe_level
        return
    # z̃ = z − ẑ on the plant's grid (ẑ carried over where the observer's grid differs),
    # its plain and e^{−αξ}-weighted quadratic forms in one pass
    n = z.shape[1]
    q_err = 0.0
    q_lyap = 0.0
    for i in range(nz):
        e_next = z[i, 0] - (zh[i, 0] if same else interp(on_idx[b, i], on_w[b, i], zh[i], 0))
        for q in range(n):
            e = e_next
            if q + 1 < n:
                e_next = z[i, q + 1] - (zh[i, q + 1] if same else interp(on_idx[b, i], on_w[b, i], zh[i], q + 1))
                q_err += D[b, i, q] * e * e + O[b, i, q] * e * e_next
                q_lyap += Dl[b, i, q] * e * e + Ol[b, i, q] * e * e_next
            else:
                q_err += D[b, i, q] * e * e
                q_lyap += Dl[b, i, q] * e * e
    x2 = 0.0
    xh2 = 0.0
    xe2 = 0.0
    pxx = 0.0
    for i in range(X.size):
        x2 += X[i] * X[i]
        xh2 += Xh[i] * Xh[i]
        xe2 += (X[i] - Xh[i]) ** 2
        for j in range(X.size):
            pxx += (X[i] - Xh[i]) * P[b, i, j] * (X[j] - Xh[j])
    onorm[0] = math.sqrt(x2 + quadratic(D[b], O[b], z))
    onorm[1] = math.sqrt(xh2 + quadratic(Dh[b], Oh[b], zh))
    onorm[2] = math.sqrt(xe2 + q_err)
    onorm[4] = 0.5 * pxx + 0.5 * gamma * q_lyap
    # pe_level: λ_min of the mean of phi_f phi_fᵀ / (1 + |phi_f|²) over the window
    old = (step - W) % (W + 1)
    g00 = (Sg[0, 0] - (ring[old, b, 0, 0] if step >= W else 0.0)) / (W * h)
    if nz == 1:
        onorm[3] = g00
    else:  # nz == 2 (Problem.not_compiled refuses more); the lower triangle, as eigvalsh
        g11 = (Sg[1, 1] - (ring[old, b, 1, 1] if step >= W else 0.0)) / (W * h)
        g10 = (Sg[1, 0] - (ring[old, b, 1, 0] if step >= W else 0.0)) / (W * h)
        m = 0.5 * (g00 + g11)
        d = 0.5 * (g00 - g11)
        onorm[3] = m - math.sqrt(d * d + g10 * g10)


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
def predicted(b, t, st, start, par, sp, Y1h, Y2h):
    """``Simulation._predicted`` of member b: Ŷ1, Ŷ2, the measurements of a plant in the
    observer's state X̂, ẑ with θ = θ̂, into Y1h, Y2h."""
    Xh, zh, th = st[1][b], st[3][b], st[6][b]
    A1, A2, G1, G2, cf, c_gain = par[0][b], par[1][b], par[2][b], par[3][b], par[4], par[5]
    nX, nz, nU = Xh.size, zh.shape[0], start[1].shape[1]
    U, U_rate = np.empty(nU), np.empty(nU)
    steer(sp, b, t, U, U_rate)
    C = np.empty((nz, nz))
    v, S, a, bb = np.empty(nz), np.empty(nz), np.empty(nz), np.empty(nz)
    K1z, phi, tmp2 = np.empty(nz), np.empty(nz), np.empty(nz)
    f = np.empty(nX)
    tmp = np.empty(max(nz, nX))
    contributions(par[14][b], par[15][b], zh, C)
    plant_point(b, A1, A2, G1, G2, cf, c_gain, Xh, start[1][b], th, v, S, a, bb, C, K1z, f, tmp)
    measurements(A2, G2, c_gain, th, v, S, bb, f, U_rate, Y1h, Y2h, phi, tmp, tmp2)


@njit(cache=True)
def sample_member(b, row, n, h, W, st, start, ring, og, outs, par, sp):
    """``Simulation.sample`` of member b into row ``row`` of ``outs`` (on a measured log
    with the predicted measurements)."""
    X, Xh, z, zh, filt, RQ, th, Pm, pv, pose, Sg, err, klast = st
    oX, oXh, oU, otheta, oth, ophi, oK1z, oK1zh, oY1, oY2, opose, oz, ozh, onorm, oY1h, oY2h = outs
    if sp[11][5][0]:
        predicted(b, n * h, st, start, par, sp, oY1h[row, b], oY2h[row, b])
    oX[row, b, :] = X[b]
    oXh[row, b, :] = Xh[b]
    oU[row, b, :] = start[1][b]
    otheta[row, b, :] = start[0][b]
    oth[row, b, :] = th[b]
    ophi[row, b, :] = filt[b, 2:]
    oK1z[row, b, :] = start[6][b]
    oK1zh[row, b, :] = start[13][b]
    oY1[row, b, :] = start[9][b]
    oY2[row, b, :] = start[10][b]
    opose[row, b, :] = pose[b]
    derive(b, n, h, W, st, ring, og, oz[row, b], ozh[row, b], onorm[row, b])


@njit(cache=True)
def member_chunk(
    b,
    nsteps,
    n0,
    h,
    st,
    start,
    sens,
    par,
    sched,
    sp,
    ring,
    every,
    outs,
    og,
    ws,
    row0,
    has_err,
    kmax,
    tol,
    fail_step,
    fail_t,
):
    """Member b through the whole chunk (``advance_batch``)."""
    err, klast, Sg = st[11], st[12], st[10]
    times, values = sched
    W = ring.shape[0] - 1
    white = sens[7][1] > 0 and sens[7][0] == 0
    use_held = sens[7][0] > 0
    last = row0
    row = np.int64(0)  # not the literal 0: numba would compile its callees for it too
    for s in range(nsteps):
        n = n0 + s
        r = schedule_row(times, n * h)
        if theta_changed(values, r, last):  # Simulation._begin
            begin_member(b, n * h, st, start, sens, par, sched, sp, use_held)
        last = r
        if white:  # Sensor.tick
            draw(sens, b)
        k = substep_count(err[b], has_err, klast[b], tol, kmax)
        t_fail = member_advance(b, k, n, h, st, start, sens, par, sp, ws)
        if t_fail >= 0:
            fail_step[b] = s
            fail_t[b] = t_fail
            return
        klast[b] = k
        has_err = has_err or par[16] == 2
        ring[(n + 1) % (W + 1), b] = Sg[b]
        if every > 0 and (n + 1) % every == 0:
            r = schedule_row(times, (n + 1) * h)
            if theta_changed(values, r, last):
                begin_member(b, (n + 1) * h, st, start, sens, par, sched, sp, use_held)
            last = r
            sample_member(b, row, n + 1, h, W, st, start, ring, og, outs, par, sp)
            row += 1
    r = schedule_row(times, (n0 + nsteps) * h)  # the start point of the next step
    if theta_changed(values, r, last):
        begin_member(b, (n0 + nsteps) * h, st, start, sens, par, sched, sp, use_held)


@njit(cache=True, nogil=True)
def members_chunk(
    lo,
    hi,
    nsteps,
    n0,
    h,
    st,
    start,
    sens,
    par,
    sched,
    sp,
    ring,
    every,
    outs,
    og,
    ws,
    row0,
    has_err,
    kmax,
    tol,
    fail_step,
    fail_t,
):
    """``member_chunk`` of members lo … hi−1, without the GIL (one thread of
    ``advance_batch`` each)."""
    for b in range(lo, hi):
        member_chunk(
            b,
            nsteps,
            n0,
            h,
            st,
            start,
            sens,
            par,
            sched,
            sp,
            ring,
            every,
            outs,
            og,
            ws[b],
            row0,
            has_err,
            kmax,
            tol,
            fail_step,
            fail_t,
        )


@functools.cache
def _pool(threads: int) -> ThreadPoolExecutor:
    """The threads of ``advance_batch``, made on first use."""
    return ThreadPoolExecutor(threads, thread_name_prefix="rollobs-batch")


def advance_batch(nsteps, n0, h, st, start, sens, par, sched, sp, ring, meta, every, outs, og, threads):
    """``advance`` for a batch, each member through the whole chunk on one of ``threads``
    threads (a contiguous share of the members each, as ``members_chunk`` releases the
    GIL): a member's state stays in its core's cache from step to step, where stepping
    all members in lockstep passes over every member's profiles each step. The members
    meet only where ``advance`` makes them: a θ change of any member recomputes every
    member's start point (decided from the schedule, which needs no other member's
    state). A diverging member stops the batch at its step; the others have gone on to
    the end of the chunk (their samples past that step are dropped). Python threads,
    not numba's ``prange``: a parallel function took ~50 s more to compile."""
    if every < 0:
        return advance(nsteps, n0, h, st, start, sens, par, sched, sp, ring, meta, every, outs, og)
    B = st[12].size
    begin(n0 * h, st, start, sens, par, sched, sp, meta[3] > 0)
    meta[3] = 0.0
    row0 = schedule_row(sched[0], n0 * h)
    fail_step = np.full(B, nsteps, dtype=np.int64)
    fail_t = np.full(B, -1.0)
    ws = np.empty((B, scratch_size(st[0].shape[1], st[2].shape[1], start[1].shape[1], st[2].shape[2], st[3].shape[2])))
    args = (
        nsteps,
        n0,
        h,
        st,
        start,
        sens,
        par,
        sched,
        sp,
        ring,
        every,
        outs,
        og,
        ws,
        row0,
        meta[0] > 0,
        int(meta[1]),
        meta[2],
        fail_step,
        fail_t,
    )
    cuts = [B * j // threads for j in range(threads + 1)]
    for job in [_pool(threads).submit(members_chunk, lo, hi, *args) for lo, hi in zip(cuts, cuts[1:]) if hi > lo]:
        job.result()
    if par[16] == 2 and nsteps > 0:
        meta[0] = 1.0
    first = int(np.argmin(fail_step))
    if fail_step[first] < nsteps:
        return fail_step[first], fail_t[first]
    return nsteps, -1.0
