"""The records the compiled engine's kernels take (``core.kernels``), declared once by
name (docs/model.md, "Engines").

Each is a named tuple of arrays and numbers, which numba takes in nopython mode and
reads by attribute. The NumPy-side objects pack themselves into them
(``SteeringBank.record``, ``Sensor.record``, ``Characteristics.record``,
``Measured.record``, ``Outputs.record``, ``Simulation.record``, ...) and take back what
the kernels change (``Sensor.take_back``, ``Simulation.take_back``). Arrays keep the
NumPy engine's layout, member b first; every array is a fresh C-ordered one, so that
each kernel is compiled for one signature. No numba here: the packing needs none.
"""

from __future__ import annotations

from collections import namedtuple

import numpy as np

Array = np.ndarray


def floats(a) -> Array:
    """``a`` as a fresh C-ordered float array."""
    return np.array(a, dtype=float, copy=True, order="C")


def batched(x, B: int, tail: tuple[int, ...]) -> Array:
    """``x`` broadcast to (B, *tail), as a fresh C-ordered float array."""
    return floats(np.broadcast_to(np.asarray(x, dtype=float), (B,) + tail))


# --- the inputs ----------------------------------------------------------------------
# SteeringBank (signals): A sin(ω t + p) for U and Aω sin(ω t + p + π/2) for dU/dt, each
# (B, nU, K); the offset c (B, nU)
Sines = namedtuple("Sines", "A Aw w p p_rate c")
# signals._LaneChanges, each (B, nU); ``on``: the kind is in the bank
LaneChanges = namedtuple("LaneChanges", "on A1 A2 t0 T1 Th T2 w1 w2")
# signals._Chirps, each (B, nU); log: a logarithmic sweep
Chirps = namedtuple("Chirps", "on A t0 f0 f1 T log k c phi_end")
# signals._Tables: knots T, values V (B, nU, M), slopes (B, nU, M − 1)
Tables = namedtuple("Tables", "on T V slope")
# the ramp of a steering edit (SteeringBank.blend), each (B, nU): from t0 over T, ΔU, ΔU'
Ramp = namedtuple("Ramp", "t0 T dU drate")
Steering = namedtuple("Steering", "sines lane chirp table ramp")

# Measured (a log in the plant's place): times (n,), U, dU/dt (n, nU), Y1, Y2 (n, nz)
Log = namedtuple("Log", "on t U U_rate Y1 Y2")

# signals.Schedule: θ(t) by rows, times (R,), values (B, R, nz)
Schedule = namedtuple("Schedule", "times values")

# --- the parameters ---------------------------------------------------------------------
# system.CompiledForm: Σ's s, μc, μs, vs and the Stribeck exponent α (B, nz); h2 = c v,
# h2⁻¹ = c_inv y; h1 = h1 v (B, nz); rest: the drive has Θ Σ(v) 𝒦2[z] + h1(v) (System.has_rest)
Form = namedtuple("Form", "s mu_c mu_s v_s alpha c c_inv h1 rest")
# a transport grid (transport.Characteristics or Upwind): order, m, the residence times
# τ (m + 1,) and τ / 2Δt, the upwind rates λ (B, nz), the weights W1 (B, nz, nz, n) of 𝒦1 and
# which of its blocks are not zero (B, nz, nz); the same, W3 and mask3, of 𝒦2 (K3; zeros
# where there is none)
Grid = namedtuple("Grid", "order m tau frac lam W1 mask W3 mask3")
# stepping.VarthetaMatrices by level log2(k): observer Mx, M and plant inv, fwd (B, levels, nX, nX)
Theta = namedtuple("Theta", "obs_Mx obs_M plant_inv plant_fwd")
# everything a step reads and does not change: the System's matrices (B, ...), the form,
# the observer gain L1, the estimator's ϱ, ψ (B,), Γ (B, nz, nz), ϑ, the ϑ-method's
# matrices, both grids, the substeps' kmax and tolerance, the display pose's body matrix
# (B, 3, 1 + nX: system.planar_pose) and whether there is a pose
Params = namedtuple("Params", "A1 A2 G1 G2 form L1 rho psi Gamma vartheta matrices T T_hat kmax tol pose_body has_pose")

# --- the state --------------------------------------------------------------------------
# Sensor (observer): the noise std, the current noise and the held sample of Y1 and of Y2,
# each (B, nz); the held sample's number and whether there is one (B,); the pool of
# normals (B, R, nz) and each member's next row (B,); the sample rate, any noise at all
Sensor = namedtuple("Sensor", "std1 std2 noise1 noise2 held1 held2 sample_k has_held pool pos rate noisy")
# Simulation: the state (each (B, ...)); gram: ∫ phi_f phi_fᵀ / (1 + |phi_f|²) dt and ring
# its values at the last W steps (W + 1, B, nz, nz); err, k_last: the last substeps'
# local error and count; has_err (1,): whether err is known
State = namedtuple("State", "X X_hat z z_hat filters RQ theta_hat P p pose gram ring err k_last has_err")
# Simulation._start: the point at the step's start, (B, ...): θ, U, the plant's a, b, C, f,
# 𝒦1[z], the estimator's inputs u, Z1 and the measured Y1, Y2, the observer's â, Ĉ, 𝒦1[ẑ],
# g_rest; the pose's rate at the start where known (has_pose_rate); the rest of the plant's
# and the observer's drive, Θ Σ 𝒦2 + h1 (rest, rest_hat; zeros where Form.rest is false)
Start = namedtuple(
    "Start", "theta U a b C f K1z u Z1 Y1 Y2 a_hat C_hat K1z_hat g_rest pose_rate has_pose_rate rest rest_hat"
)

# --- the outputs ------------------------------------------------------------------------
# Outputs: the plain Gram of z (D, O) and of ẑ (Dh, Oh) and the e^{−αξ} one of z (Dl, Ol)
# as weights on the stored values (B, nz, n); ẑ onto z's grid (onto_*, unless ``same``),
# both grids onto the output points (out_*, outh_*); V's P (B, nX, nX) and γ
OutputGrids = namedtuple("OutputGrids", "D O Dh Oh Dl Ol onto_idx onto_w out_idx out_w outh_idx outh_w P gamma same")
# which outputs a call wants derived: the profiles, the norms (and V, pe_level)
Want = namedtuple("Want", "profiles scalars")
# the samples, (rows, B, ...) each
Outputs = namedtuple(
    "Outputs",
    "X X_hat U theta theta_hat phi_f K1z K1z_hat Y1 Y2 pose z z_hat norm_true norm_hat "
    "norm_err pe_level lyapunov_V Y1_hat Y2_hat",
)

# --- the kernels' own -------------------------------------------------------------------
# one member's workspace in a substep (kernels.scratch)
Scratch = namedtuple(
    "Scratch",
    "U1 U1_rate X_euler X1 f1 g_rest1 g_int X_hat1 tmp tmp2 v S a b K1z forces Y1 Y2 "
    "Y1m Y2m phi vm Sm a_hat1 K1z_hat1 u1 C1 C_hat1 P0 w d0 d1 pose_mid z1 z_hat1 rest rest_hat1 C3",
)
