#!/usr/bin/env python3
"""Independent SymPy + SciPy peer for the kanegen benchmark.

For one scene this script
  1. derives the linearized HDV (hybrid deformation variable) equations of a
     beam clamped to a moving base by Kane's method with SymPy: the velocity of
     a generic point P from the symbolic mode expansion, the partial
     velocities d vP / d qdot_i, the acceleration aP = dA vP/dt + w x vP, the
     linearization in (q, qdot, qddot), and the generalized inertia and active
     (elastic) forces, whose spatial integrals are evaluated by Gauss-Legendre
     quadrature, into  M qdd + G(t) qd + K(t) q = F(t)  with G, K, F sums of
     (lambdified monomials of the motion signals) x (constant matrices);
  2. integrates it as a first-order system  y' = A(t) y + b(t)  with
     scipy.integrate.solve_ivp (Radau, BDF, DOP853, LSODA), analytic
     Jacobian A(t) for the implicit methods.

Usage:
  python3 docs/bench/peer/peer.py --scene spin15            # validate + scan one scene
  python3 docs/bench/peer/peer.py --all                     # every scene, writes results.csv/.md
  python3 docs/bench/peer/peer.py --scene spin15 --validate # only the tight-tolerance check

Scenes: spin15, accel3, accel5, spin240, lateral (see SCENES below and scenes/*.toml).
Timing runs are pinned to one core (os.sched_setaffinity) and BLAS is single-threaded.
"""
import os

for _k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_k] = "1"

import argparse
import csv
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy
import sympy as sp
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]  # /work/main
KANEGEN = ROOT / "target" / "release" / "kanegen"
SCENE_DIR = HERE / "scenes"
REF_DIR = HERE / "ref"

BEAM = dict(L=10.0, rho=1.2, EA=2.8e7, EIzz=1.4e4, EIyy=1.4e4)

# name: modes, motion (kanegen TOML inline tables + python description), t_end, dt, initial tip_u2,
# outputs checked for the error criterion, reference method.
SCENES = {
    "spin15": dict(modes=(3, 3, 0), motion={"w3": ("spin-up", 6.0, 15.0)}, t_end=30.0, dt=0.1,
                   tip_u2=0.0, check=("tip_u2",), ref_method="radau5",
                   title="1. spin-up, Ts = 15 s, 30 s, modes axial 3 / u2 3 / u3 0"),
    "accel3": dict(modes=(3, 3, 0), motion={"v1": ("ramp", 25.0)}, t_end=20.0, dt=0.02,
                   tip_u2=0.1, check=("tip_u2", "tip_u1"), ref_method="exact",
                   title="2a. constant axial acceleration dv1 = 25, 20 s, modes axial 3 / u2 3 / u3 0"),
    "accel5": dict(modes=(5, 5, 0), motion={"v1": ("ramp", 25.0)}, t_end=20.0, dt=0.02,
                   tip_u2=0.1, check=("tip_u2", "tip_u1"), ref_method="exact",
                   title="2b. constant axial acceleration dv1 = 25, 20 s, modes axial 5 / u2 5 / u3 0"),
    "spin240": dict(modes=(5, 5, 0), motion={"w3": ("spin-up", 6.0, 240.0)}, t_end=300.0, dt=0.1,
                    tip_u2=0.0, check=("tip_u2",), ref_method="radau5",
                    title="3. seed spin-up, Ts = 240 s, 300 s, modes axial 5 / u2 5 / u3 0"),
    "lateral": dict(modes=(3, 3, 0), motion={"v2": ("one-minus-cos", 10.0, 1.0)}, t_end=20.0, dt=0.02,
                    tip_u2=0.0, check=("tip_u2",), ref_method="radau5",
                    title="4. lateral translation v2 = 10 (1 - cos t), 20 s, modes axial 3 / u2 3 / u3 0"),
}
METHODS = ("Radau", "BDF", "DOP853", "LSODA")
RTOLS = [10.0 ** (-k) for k in range(3, 13)]
TARGET = 1e-6


# --------------------------------------------------------------------------- modes
def clamped_free_betaL(n):
    """Roots of cos(b) cosh(b) = -1, written cos(b) + 1/cosh(b) = 0 (stable)."""
    out = []
    for k in range(1, n + 1):
        g = (2 * k - 1) * math.pi / 2
        out.append(brentq(lambda b: math.cos(b) + 1.0 / math.cosh(b), g - 0.6, g + 0.6, xtol=1e-15))
    return out


def bending_mode(bL, L, x, der):
    """Clamped-free eigenfunction cosh - cos - sigma (sinh - sin) (tip value +-2) and its
    derivatives, in the exponential form that keeps precision for high modes."""
    b = bL / L
    z = b * x
    sh, chh, s, c = math.sinh(bL), math.cosh(bL), math.sin(bL), math.cos(bL)
    sigma = (chh + c) / (sh + s)
    one_m = (-math.exp(-bL) + s - c) / (sh + s)  # 1 - sigma, without cancellation
    ep = 0.5 * np.exp(z - bL) * (one_m * math.exp(bL))  # 0.5 e^z (1 - sigma)
    em = 0.5 * np.exp(-z) * (1.0 + sigma)
    if der == 0:
        return ep + em - np.cos(z) + sigma * np.sin(z)
    if der == 1:
        return b * (ep - em + np.sin(z) + sigma * np.cos(z))
    if der == 2:
        return b * b * (ep + em + np.cos(z) - sigma * np.sin(z))
    raise ValueError


def axial_mode(k, L, x, der):
    a = (2 * k - 1) * math.pi / (2 * L)
    if der == 0:
        return np.sin(a * x)
    if der == 1:
        return a * np.cos(a * x)
    raise ValueError


# --------------------------------------------------------------------------- derivation
class Derived:
    pass


def derive(modes, nquad=48):
    """Kane's method for the HDV beam; returns numeric M, and dicts monomial -> matrix
    (or vector) for G, K, F, plus the output functionals."""
    sp.core.cache.clear_cache()
    na, n2, n3 = modes
    L, rho, EA, EIzz, EIyy = (BEAM[k] for k in ("L", "rho", "EA", "EIzz", "EIyy"))
    x = sp.Symbol("x")
    w = sp.symbols("w1:4")
    v = sp.symbols("v1:4")
    dw = sp.symbols("dw1:4")
    dv = sp.symbols("dv1:4")
    signals = list(w) + list(v) + list(dw) + list(dv)

    fields = [("s", na), ("u2", n2), ("u3", n3)]
    q, qd, qdd, phi, dphi, ddphi = {}, {}, {}, {}, {}, {}
    C = {}
    for f, n in fields:
        q[f] = list(sp.symbols(f"q_{f}_1:{n + 1}")) if n else []
        qd[f] = list(sp.symbols(f"qd_{f}_1:{n + 1}")) if n else []
        qdd[f] = list(sp.symbols(f"qdd_{f}_1:{n + 1}")) if n else []
        phi[f] = list(sp.symbols(f"phi_{f}_1:{n + 1}")) if n else []
        dphi[f] = list(sp.symbols(f"dphi_{f}_1:{n + 1}")) if n else []
        ddphi[f] = list(sp.symbols(f"ddphi_{f}_1:{n + 1}")) if n else []
        if f != "s":
            # C_jk(x) = int_0^x phi_j' phi_k' dsigma, symmetric
            for j in range(n):
                for k in range(j, n):
                    C[(f, j, k)] = sp.Symbol(f"C_{f}_{j + 1}_{k + 1}")
                    C[(f, k, j)] = C[(f, j, k)]
    Q = q["s"] + q["u2"] + q["u3"]
    QD = qd["s"] + qd["u2"] + qd["u3"]
    QDD = qdd["s"] + qdd["u2"] + qdd["u3"]
    states = Q + QD + QDD
    zero = {z: 0 for z in states}

    # displacement field (HDV): u1 = s - 1/2 int_0^x (u2'^2 + u3'^2)
    s_field = sum((phi["s"][j] * q["s"][j] for j in range(na)), sp.S.Zero)
    u1 = s_field
    for f, n in fields[1:]:
        u1 -= sp.Rational(1, 2) * sum((q[f][j] * q[f][k] * C[(f, j, k)]
                                       for j in range(n) for k in range(n)), sp.S.Zero)
    u2 = sum((phi["u2"][j] * q["u2"][j] for j in range(n2)), sp.S.Zero)
    u3 = sum((phi["u3"][j] * q["u3"][j] for j in range(n3)), sp.S.Zero)
    u = sp.Matrix([u1, u2, u3])
    r = sp.Matrix([x, 0, 0])
    W = sp.Matrix(w)
    V = sp.Matrix(v)

    def dA(e):  # time derivative in frame A (chain rule over q, qd, and the signals)
        out = sp.S.Zero
        for a, b in zip(Q + QD + list(w) + list(v), QD + QDD + list(dw) + list(dv)):
            out += sp.diff(e, a) * b
        return out

    state_set = set(states)

    def lin(e):  # linear part in the elastic state: drop the terms of degree >= 2
        keep = []
        for term in sp.Add.make_args(sp.expand(e)):
            deg = sum(int(p) for b, p in term.as_powers_dict().items() if b in state_set)
            if deg <= 1:
                keep.append(term)
        return sp.Add(*keep)

    vP = V + W.cross(r + u) + u.applyfunc(dA)
    aP = vP.applyfunc(dA) + W.cross(vP)
    aP_lin = aP.applyfunc(lin)  # exact for the linearized equations (pv is of degree <= 1)
    vP_partial = [vP.diff(z) for z in QD]

    # strain energy density (s is the stretch)
    sp_ = sum((dphi["s"][j] * q["s"][j] for j in range(na)), sp.S.Zero)
    u2pp = sum((ddphi["u2"][j] * q["u2"][j] for j in range(n2)), sp.S.Zero)
    u3pp = sum((ddphi["u3"][j] * q["u3"][j] for j in range(n3)), sp.S.Zero)
    Udens = (sp.Rational(1, 2) * sp.Float(EA) * sp_ ** 2 + sp.Rational(1, 2) * sp.Float(EIzz) * u2pp ** 2
             + sp.Rational(1, 2) * sp.Float(EIyy) * u3pp ** 2)

    n = len(Q)
    # Kane: int [rho pv_i . aP + dU/dq_i] dx = 0, linearized
    entries = []  # (kind, i, j, monomial, spatial expr)
    for i in range(n):
        integrand = lin(sp.Float(rho) * vP_partial[i].dot(aP_lin) + sp.diff(Udens, Q[i]))
        const = integrand.subs(zero)
        parts = [("F", None, -const)]
        for j in range(n):
            parts.append(("M", j, integrand.coeff(QDD[j])))
            parts.append(("G", j, integrand.coeff(QD[j])))
            parts.append(("K", j, integrand.coeff(Q[j])))
        for kind, j, c in parts:
            c = sp.expand(c)
            if c == 0:
                continue
            poly = sp.Poly(c, *signals)
            for monom, coeff in poly.terms():
                mono = sp.Mul(*[s ** p for s, p in zip(signals, monom)])
                entries.append((kind, i, j, mono, coeff))

    # quadrature: Gauss-Legendre nodes on [0, L]; C_jk(x_n) by a nested rule on [0, x_n]
    gx, gw = np.polynomial.legendre.leggauss(nquad)
    xn = 0.5 * L * (gx + 1.0)
    wn = 0.5 * L * gw
    betas = clamped_free_betaL(max(n2, n3, 1))
    vals = {x: xn}
    for j in range(na):
        vals[phi["s"][j]] = axial_mode(j + 1, L, xn, 0)
        vals[dphi["s"][j]] = axial_mode(j + 1, L, xn, 1)
    inner_x = (xn[:, None] * 0.5 * (gx[None, :] + 1.0))  # nodes on [0, x_n]
    inner_w = (xn[:, None] * 0.5 * gw[None, :])
    for f, nf in fields[1:]:
        for j in range(nf):
            vals[phi[f][j]] = bending_mode(betas[j], L, xn, 0)
            vals[dphi[f][j]] = bending_mode(betas[j], L, xn, 1)
            vals[ddphi[f][j]] = bending_mode(betas[j], L, xn, 2)
        d1 = [bending_mode(betas[j], L, inner_x, 1) for j in range(nf)]
        for j in range(nf):
            for k in range(j, nf):
                vals[C[(f, j, k)]] = np.sum(inner_w * d1[j] * d1[k], axis=1)
    spatial_syms = list(vals.keys())
    uniq = {}
    for e in entries:
        uniq.setdefault(e[4], len(uniq))
    exprs = list(uniq.keys())
    fn = sp.lambdify(spatial_syms, exprs, "numpy")
    evald = fn(*[vals[s] for s in spatial_syms])
    integrals = [float(np.sum(wn * np.broadcast_to(np.asarray(ev, dtype=float), xn.shape))) for ev in evald]

    D = Derived()
    D.n = n
    D.signals = signals
    D.M = np.zeros((n, n))
    D.G, D.K, D.F = {}, {}, {}
    for kind, i, j, mono, coeff in entries:
        val = integrals[uniq[coeff]]
        if kind == "M":
            if mono != 1:
                raise RuntimeError("mass matrix depends on the motion")
            D.M[i, j] += val
        elif kind == "F":
            D.F.setdefault(mono, np.zeros(n))[i] += val
        else:
            tgt = D.G if kind == "G" else D.K
            tgt.setdefault(mono, np.zeros((n, n)))[i, j] += val
    # outputs: tip values
    D.tip_s = np.array([axial_mode(j + 1, L, L, 0) for j in range(na)])
    D.tip_u2 = np.array([bending_mode(betas[j], L, np.array(L), 0) for j in range(n2)], dtype=float)
    Cl = np.zeros((n2, n2))
    lw = L * 0.5 * gw
    lx = L * 0.5 * (gx + 1.0)
    d1 = [bending_mode(betas[j], L, lx, 1) for j in range(n2)]
    for j in range(n2):
        for k in range(n2):
            Cl[j, k] = np.sum(lw * d1[j] * d1[k])
    D.C_L = Cl  # int_0^L phi_j' phi_k' (tip foreshortening)
    D.na, D.n2, D.n3 = na, n2, n3
    D.nentries = len(entries)
    return D


# --------------------------------------------------------------------------- motion and system
def motion_exprs(motion, t):
    sig = {}
    for name, spec in motion.items():
        kind = spec[0]
        if kind == "spin-up":
            Wf, Ts = spec[1], spec[2]
            e = sp.Piecewise((Wf * (t / Ts - sp.sin(2 * sp.pi * t / Ts) / (2 * sp.pi)), t <= Ts), (Wf, True))
        elif kind == "ramp":
            e = spec[1] * t
        elif kind == "one-minus-cos":
            e = spec[1] * (1 - sp.cos(spec[2] * t))
        else:
            raise ValueError(kind)
        sig[name] = e
    return sig


def breakpoints(motion, t_end):
    b = [0.0]
    for spec in motion.values():
        if spec[0] == "spin-up" and spec[2] < t_end:
            b.append(spec[2])
    return sorted(set(b)) + [t_end]


class System:
    """y' = A(t) y + b(t), A = A0 + sum_m c_m(t) A_m, b = sum_m c_m(t) b_m, c_m lambdified."""

    def __init__(self, D, motion):
        t = sp.Symbol("t")
        sig = motion_exprs(motion, t)
        subs = {}
        for s in D.signals:
            name = s.name
            if name.startswith("d"):
                base = name[1:]
                subs[s] = sp.diff(sig.get(base, sp.S.Zero), t)
            else:
                subs[s] = sig.get(name, sp.S.Zero)
        n = D.n
        Minv = np.linalg.inv(D.M)
        A0 = np.zeros((2 * n, 2 * n))
        A0[:n, n:] = np.eye(n)
        b0 = np.zeros(2 * n)
        monos, Ams, bms = [], [], []
        keys = set(D.G) | set(D.K) | set(D.F)
        for mono in keys:
            Am = np.zeros((2 * n, 2 * n))
            bm = np.zeros(2 * n)
            if mono in D.K:
                Am[n:, :n] = -Minv @ D.K[mono]
            if mono in D.G:
                Am[n:, n:] = -Minv @ D.G[mono]
            if mono in D.F:
                bm[n:] = Minv @ D.F[mono]
            e = sp.simplify(mono.subs(subs)) if mono != 1 else sp.S.One
            if e == 0:
                continue
            if e.is_number:
                A0 += float(e) * Am
                b0 += float(e) * bm
                continue
            monos.append(e)
            Ams.append(Am)
            bms.append(bm)
        self.n = n
        self.A0, self.b0 = A0, b0
        self.Am = np.array(Ams) if Ams else np.zeros((0, 2 * n, 2 * n))
        self.bm = np.array(bms) if bms else np.zeros((0, 2 * n))
        self.cfun = sp.lambdify(t, monos, "math") if monos else (lambda tt: [])
        self.nmono = len(monos)

    def A(self, t):
        c = self.cfun(t)
        if not c:
            return self.A0
        return self.A0 + np.tensordot(np.asarray(c), self.Am, axes=1)

    def b(self, t):
        c = self.cfun(t)
        if not c:
            return self.b0
        return self.b0 + np.asarray(c) @ self.bm

    def AB(self, t):
        c = self.cfun(t)
        if not c:
            return self.A0, self.b0
        c = np.asarray(c)
        return self.A0 + np.tensordot(c, self.Am, axes=1), self.b0 + c @ self.bm


def outputs(D, Y):
    """Y: (2n, nt). tip_u1 (with the HDV foreshortening), tip_u1 linear part, tip_u2."""
    qs = Y[:D.na]
    q2 = Y[D.na:D.na + D.n2]
    tip_s = D.tip_s @ qs if D.na else np.zeros(Y.shape[1])
    tip_u1 = tip_s - 0.5 * np.einsum("jt,jk,kt->t", q2, D.C_L, q2)
    tip_u2 = D.tip_u2 @ q2
    return dict(tip_u1=tip_u1, tip_u1_lin=tip_s, tip_u2=tip_u2)


class Budget(Exception):
    pass


def simulate(D, sc, method, rtol, atol, sysobj=None, budget=None):
    S = sysobj or System(D, sc["motion"])
    deadline = time.perf_counter() + budget if budget else None
    n = D.n
    y0 = np.zeros(2 * n)
    if sc["tip_u2"]:
        y0[D.na] = sc["tip_u2"] / D.tip_u2[0]
    nt = int(round(sc["t_end"] / sc["dt"]))
    tgrid = np.arange(nt + 1) * sc["dt"]

    def rhs(t, y):
        if deadline is not None and time.perf_counter() > deadline:
            raise Budget(f"over the {budget:.0f} s budget")
        A, b = S.AB(t)
        if y.ndim == 1:
            return A @ y + b
        return A @ y + b[:, None]

    def jac(t, y):
        return S.A(t)

    kw = {}
    if method in ("Radau", "BDF", "LSODA"):
        kw["jac"] = jac
    if method in ("Radau", "BDF"):
        kw["vectorized"] = True
    bps = breakpoints(sc["motion"], sc["t_end"])
    Ys, nfev, njev = [], 0, 0
    for a, bnd in zip(bps[:-1], bps[1:]):
        mask = (tgrid >= a - 1e-12) & (tgrid <= bnd + 1e-12)
        if Ys:  # the breakpoint row was produced by the previous segment
            mask &= tgrid > a + 1e-12
        te = tgrid[mask]
        te = np.clip(te, a, bnd)
        sol = solve_ivp(rhs, (a, bnd), y0, method=method, t_eval=te, rtol=rtol, atol=atol, **kw)
        if sol.status != 0:
            raise RuntimeError(f"{method} failed: {sol.message}")
        Ys.append(sol.y)
        nfev += sol.nfev
        njev += getattr(sol, "njev", 0)
        if abs(te[-1] - bnd) > 1e-12:
            raise RuntimeError("segment end not on the output grid")
        y0 = sol.y[:, -1]
    Y = np.concatenate(Ys, axis=1)
    return tgrid, outputs(D, Y), nfev, njev


# --------------------------------------------------------------------------- kanegen
def motion_toml(motion):
    lines = []
    for name, spec in motion.items():
        if spec[0] == "spin-up":
            lines.append(f'{name} = {{ kind = "spin-up", final = {spec[1]!r}, ramp_time = {spec[2]!r} }}')
        elif spec[0] == "ramp":
            lines.append(f'{name} = {{ kind = "ramp", rate = {spec[1]!r} }}')
        elif spec[0] == "one-minus-cos":
            lines.append(f'{name} = {{ kind = "one-minus-cos", amplitude = {spec[1]!r}, frequency = {spec[2]!r} }}')
    return "\n".join(lines)


def scene_toml(name, sc, method=None, rtol=1e-10, atol=1e-12):
    na, n2, n3 = sc["modes"]
    s = f"""# peer benchmark scene `{name}`: {sc['title']}
model = "hdv"
[beam]
length = {BEAM['L']!r}
mass_per_length = {BEAM['rho']!r}
ea = {BEAM['EA']!r}
ei_zz = {BEAM['EIzz']!r}
ei_yy = {BEAM['EIyy']!r}
[modes]
axial = {na}
u2 = {n2}
u3 = {n3}
[motion]
{motion_toml(sc['motion'])}
"""
    if sc["tip_u2"]:
        s += f"[initial]\ntip_u2 = {sc['tip_u2']!r}\n"
    s += "[solve]\n"
    s += f"t_end = {sc['t_end']!r}\n"
    if method:
        s += f'method = "{method}"\n'
    s += f"rtol = {rtol:.1e}\natol = {atol:.3e}\noutput_every = {sc['dt']!r}\n"
    s += 'outputs = ["tip_u1", "tip_u2"]\n'
    return s


def read_csv(path):
    with open(path) as fh:
        rd = csv.reader(fh)
        head = next(rd)
        rows = np.array([[float(v) for v in r] for r in rd])
    return {h: rows[:, i] for i, h in enumerate(head)}


def run_kanegen(toml_path, out_csv):
    t0 = time.perf_counter()
    p = subprocess.run([str(KANEGEN), "simulate", str(toml_path), "-o", str(out_csv)],
                       capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"kanegen failed: {p.stderr}")
    return dt, p.stderr


def reference(name, sc, force=False):
    SCENE_DIR.mkdir(exist_ok=True)
    REF_DIR.mkdir(exist_ok=True)
    (SCENE_DIR / f"{name}.toml").write_text(scene_toml(name, sc))
    meth = sc["ref_method"]
    tpath = SCENE_DIR / f"{name}-ref.toml"
    tpath.write_text(scene_toml(name, sc, method=meth, rtol=1e-12, atol=1e-14))
    out = REF_DIR / f"{name}-ref.csv"
    if force or not out.exists():
        run_kanegen(tpath, out)
    return read_csv(out)


def errors(ref, got, checks):
    e = {}
    for k in ("tip_u1", "tip_u2"):
        pk = np.max(np.abs(ref[k]))
        e[k] = float(np.max(np.abs(got[k] - ref[k])) / pk) if pk > 0 else float("nan")
    e["crit"] = max(e[k] for k in checks)
    return e


def peak_for_atol(ref, checks):
    return min(float(np.max(np.abs(ref[k]))) for k in checks)


# --------------------------------------------------------------------------- driver
def load():
    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")


def exact_solve(D, sc, S):
    """Time-invariant y' = A y + b: y(t) = yp + expm(A t) (y0 - yp), stepped by expm(A dt)."""
    from scipy.linalg import expm
    n = D.n
    y = np.zeros(2 * n)
    if sc["tip_u2"]:
        y[D.na] = sc["tip_u2"] / D.tip_u2[0]
    yp = -np.linalg.solve(S.A0, S.b0)
    E = expm(S.A0 * sc["dt"])
    nt = int(round(sc["t_end"] / sc["dt"]))
    Y = np.empty((2 * n, nt + 1))
    z = y - yp
    for k in range(nt + 1):
        Y[:, k] = z
        z = E @ z
    Y += yp[:, None]
    return outputs(D, Y)


def time_exact(sc, nrep=3):
    tot, sol = [], []
    for _ in range(nrep):
        t0 = time.perf_counter()
        D = derive(sc["modes"])
        S = System(D, sc["motion"])
        t1 = time.perf_counter()
        out = exact_solve(D, sc, S)
        t2 = time.perf_counter()
        tot.append(t2 - t0)
        sol.append(t2 - t1)
    return statistics.median(tot), statistics.median(sol), out


def validate(name, sc, ref, D=None, log=print):
    D = D or derive(sc["modes"])
    res = {}
    S = System(D, sc["motion"])
    if S.nmono == 0:  # time-invariant: exact propagation with the matrix exponential
        out = exact_solve(D, sc, S)
        e = errors(ref, out, sc["check"])
        elin = float(np.max(np.abs(out["tip_u1_lin"] - ref["tip_u1"])) / np.max(np.abs(ref["tip_u1"])))
        res["expm"] = (e, elin)
        log(f"  validate {name} expm (exact): err tip_u2 {e['tip_u2']:.2e}  tip_u1 {e['tip_u1']:.2e} "
            f"(tip_u1 without foreshortening: {elin:.2e})")
        return res
    for m in ("Radau",):
        try:
            tg, out, nfev, _ = simulate(D, sc, m, 1e-12, 1e-15 * peak_for_atol(ref, sc["check"]), budget=150)
        except Budget as ex:
            log(f"  validate {name} {m}: {ex}")
            continue
        assert np.allclose(tg, ref["t"], atol=1e-9)
        e = errors(ref, out, sc["check"])
        elin = float(np.max(np.abs(out["tip_u1_lin"] - ref["tip_u1"])) / np.max(np.abs(ref["tip_u1"])))
        res[m] = (e, elin)
        log(f"  validate {name} {m:7s} rtol 1e-12: err tip_u2 {e['tip_u2']:.2e}  tip_u1 {e['tip_u1']:.2e} "
            f"(tip_u1 without foreshortening: {elin:.2e})  nfev {nfev}")
    return res


def time_peer(name, sc, method, rtol, atol, nrep=3):
    tot, sol = [], []
    out = None
    for _ in range(nrep):
        t0 = time.perf_counter()
        D = derive(sc["modes"])
        S = System(D, sc["motion"])
        t1 = time.perf_counter()
        tg, out, nfev, njev = simulate(D, sc, method, rtol, atol, S)
        t2 = time.perf_counter()
        tot.append(t2 - t0)
        sol.append(t2 - t1)
    return statistics.median(tot), statistics.median(sol), out, nfev


def scan_peer(name, sc, ref, method, log=print, budget=60.0):
    peak = peak_for_atol(ref, sc["check"])
    D = derive(sc["modes"])
    S = System(D, sc["motion"])
    last = None
    start = time.perf_counter()
    for rtol in RTOLS:
        atol = rtol * 1e-3 * peak
        if time.perf_counter() - start > 3 * budget:
            log(f"    {method}: scan stopped, over {3 * budget:.0f} s in all")
            return None, atol, last[2] if last else None, None
        t0 = time.perf_counter()
        try:
            _, out, nfev, _ = simulate(D, sc, method, rtol, atol, S, budget=budget)
        except Budget as ex:
            log(f"    {method} rtol {rtol:.0e}: stopped, {ex}")
            return None, atol, last[2] if last else None, None
        except Exception as ex:  # noqa
            log(f"    {method} rtol {rtol:.0e}: failed ({ex})")
            continue
        el = time.perf_counter() - t0
        e = errors(ref, out, sc["check"])
        log(f"    {method} rtol {rtol:.0e} atol {atol:.1e}: err {e['crit']:.2e} (u2 {e['tip_u2']:.1e}, "
            f"u1 {e['tip_u1']:.1e}) solve {el:.3f}s nfev {nfev}")
        last = (rtol, atol, e)
        if e["crit"] <= TARGET:
            return rtol, atol, e, el
    return None, None, last[2] if last else None, None


def scan_kanegen(name, sc, ref, log=print, nrep=5):
    peak = peak_for_atol(ref, sc["check"])
    tmp = Path(tempfile.mkdtemp(prefix=f"peer-{name}-"))
    for rtol in RTOLS:
        atol = rtol * 1e-3 * peak
        tp = tmp / f"{name}-{rtol:.0e}.toml"
        tp.write_text(scene_toml(name, sc, method=None, rtol=rtol, atol=atol))
        out = tmp / "out.csv"
        dt, err = run_kanegen(tp, out)
        e = errors(ref, read_csv(out), sc["check"])
        log(f"    kanegen rtol {rtol:.0e} atol {atol:.1e}: err {e['crit']:.2e} time {dt:.3f}s "
            f"{err.strip()[:200]}")
        if e["crit"] <= TARGET:
            ts = []
            for _ in range(nrep):
                dt, _ = run_kanegen(tp, out)
                ts.append(dt)
            (SCENE_DIR / f"{name}-kanegen.toml").write_text(tp.read_text())
            return rtol, atol, e, statistics.median(ts), err.strip()
    return None, None, e, float("nan"), ""


def run_scene(name, log=print, methods=METHODS):
    sc = SCENES[name]
    log(f"## {name}: {sc['title']}  (load {load():.2f})")
    ref = reference(name, sc)
    D = derive(sc["modes"])
    log(f"  derived: n = {D.n}, {D.nentries} (entry, monomial) terms")
    val = validate(name, sc, ref, D, log)
    rows = []
    for m in methods:
        rtol, atol, e, el = scan_peer(name, sc, ref, m, log)
        if rtol is None:
            rows.append(dict(scene=name, solver=f"scipy {m}", rtol="", atol="", err=e["crit"] if e else float("nan"),
                             err_u2=e["tip_u2"] if e else "", err_u1=e["tip_u1"] if e else "",
                             derive="", solve="", total="", load=load(), note="1e-6 not reached"))
            continue
        nrep = 3 if el < 20 else 1
        tot, sol, out, nfev = time_peer(name, sc, m, rtol, atol, nrep)
        e2 = errors(ref, out, sc["check"])
        rows.append(dict(scene=name, solver=f"scipy {m}", rtol=rtol, atol=atol, err=e2["crit"],
                         err_u2=e2["tip_u2"], err_u1=e2["tip_u1"], derive=tot - sol, solve=sol,
                         total=tot, load=load(), note=f"nfev {nfev}" + ("" if nrep == 3 else f", 1 run (solve {el:.0f} s)")))
        log(f"  -> scipy {m}: rtol {rtol:.0e} err {e2['crit']:.2e} derive {tot - sol:.3f}s solve {sol:.3f}s "
            f"total {tot:.3f}s")
    if System(D, sc["motion"]).nmono == 0:
        tot, sol, out = time_exact(sc)
        e2 = errors(ref, out, sc["check"])
        rows.append(dict(scene=name, solver="scipy.linalg.expm (exact)", rtol="", atol="", err=e2["crit"],
                         err_u2=e2["tip_u2"], err_u1=e2["tip_u1"], derive=tot - sol, solve=sol, total=tot,
                         load=load(), note="time-invariant system, no solve_ivp"))
        log(f"  -> scipy expm: err {e2['crit']:.2e} derive {tot - sol:.3f}s solve {sol:.3f}s total {tot:.3f}s")
    rtol, atol, e, tk, msg = scan_kanegen(name, sc, ref, log)
    rows.append(dict(scene=name, solver="kanegen (default auto)", rtol=rtol if rtol else "", atol=atol if atol else "",
                     err=e["crit"], err_u2=e["tip_u2"], err_u1=e["tip_u1"], derive="", solve="", total=tk,
                     load=load(), note=msg.replace("\n", " ")[:160]))
    log(f"  -> kanegen: rtol {rtol} err {e['crit']:.2e} total {tk:.3f}s")
    return rows, val


FIELDS = ["scene", "solver", "rtol", "atol", "err", "err_u2", "err_u1", "derive", "solve", "total", "load", "note"]


def fmt(v, spec):
    if v == "" or v is None:
        return "-"
    if isinstance(v, float) and math.isnan(v):
        return "-"
    return format(v, spec)


def write_results(allrows, vals, path_csv, path_md, header=""):
    with open(path_csv, "w", newline="") as fh:
        wr = csv.DictWriter(fh, fieldnames=FIELDS)
        wr.writeheader()
        for r in allrows:
            wr.writerow(r)
    md = ["# SymPy + SciPy peer vs kanegen", "", header, ""]
    for name in SCENES:
        rows = [r for r in allrows if r["scene"] == name]
        if not rows:
            continue
        sc = SCENES[name]
        md += [f"## {sc['title']}", "",
               f"Error = max |tip - ref| / max |ref| over the output grid, on {', '.join(sc['check'])}; "
               f"reference: kanegen `{sc['ref_method']}` rtol 1e-12 atol 1e-14; target <= 1e-6.", ""]
        if name in vals:
            v = vals[name]
            md.append("Validation (peer at rtol 1e-12 vs reference): " + "; ".join(
                f"{m}: tip_u2 {e['tip_u2']:.1e}, tip_u1 {e['tip_u1']:.1e} (tip_u1 w/o foreshortening {el:.1e})"
                for m, (e, el) in v.items()))
            md.append("")
        md += ["| solver | rtol | error | derivation s | solve s | total s | load | note |",
               "|---|---|---|---|---|---|---|---|"]
        for r in rows:
            md.append(f"| {r['solver']} | {fmt(r['rtol'], '.0e')} | {fmt(r['err'], '.2e')} | "
                      f"{fmt(r['derive'], '.3f')} | {fmt(r['solve'], '.3f')} | {fmt(r['total'], '.3f')} | "
                      f"{fmt(r['load'], '.2f')} | {r['note']} |")
        sp_rows = [r for r in rows if r["solver"].startswith("scipy") and r["total"] != ""]
        kg = [r for r in rows if r["solver"].startswith("kanegen")]
        if sp_rows and kg and kg[0]["total"] == kg[0]["total"]:
            ivp = [r for r in sp_rows if not r["solver"].startswith("scipy.linalg")]
            if ivp:
                best = min(ivp, key=lambda r: r["total"])
                md += ["", f"Best SciPy solve_ivp total / kanegen total = {best['total']:.3f} / "
                           f"{kg[0]['total']:.3f} = **{best['total'] / kg[0]['total']:.0f}** ({best['solver']}; "
                           f"solve alone: {best['solve'] / kg[0]['total']:.0f})"]
            ex = [r for r in sp_rows if r["solver"].startswith("scipy.linalg")]
            if ex:
                md += ["", f"SciPy expm total / kanegen total = {ex[0]['total']:.3f} / {kg[0]['total']:.3f} = "
                           f"**{ex[0]['total'] / kg[0]['total']:.0f}**"]
        md.append("")
    Path(path_md).write_text("\n".join(md) + "\n")


def parse_validation(logpath):
    import re
    vals = {}
    pat = re.compile(r"validate (\S+) (\S+)\s.*?err tip_u2 (\S+)\s+tip_u1 (\S+) \(tip_u1 without foreshortening: (\S+)\)")
    for line in Path(logpath).read_text().splitlines():
        m = pat.search(line)
        if m:
            name, meth = m.group(1), m.group(2)
            vals.setdefault(name, {})[meth] = ({"tip_u2": float(m.group(3)), "tip_u1": float(m.group(4))},
                                               float(m.group(5)))
    return vals


def finish():
    rows = []
    with open(HERE / "results.csv") as fh:
        for r in csv.DictReader(fh):
            for k in ("rtol", "atol", "err", "err_u2", "err_u1", "derive", "solve", "total", "load"):
                r[k] = float(r[k]) if r[k] not in ("", None) else ""
            rows.append(r)
    out = []
    for name, sc in SCENES.items():
        rs = [r for r in rows if r["scene"] == name]
        if not rs:
            continue
        D = derive(sc["modes"])
        if System(D, sc["motion"]).nmono == 0 and not any(r["solver"].startswith("scipy.linalg") for r in rs):
            ref = read_csv(REF_DIR / f"{name}-ref.csv")
            tot, sol, o = time_exact(sc)
            e2 = errors(ref, o, sc["check"])
            kg = [r for r in rs if r["solver"].startswith("kanegen")]
            rs = [r for r in rs if not r["solver"].startswith("kanegen")]
            rs.append(dict(scene=name, solver="scipy.linalg.expm (exact)", rtol="", atol="", err=e2["crit"],
                           err_u2=e2["tip_u2"], err_u1=e2["tip_u1"], derive=tot - sol, solve=sol, total=tot,
                           load=load(), note="time-invariant system, no solve_ivp"))
            rs += kg
            print(f"{name}: expm total {tot:.3f}s solve {sol:.4f}s err {e2['crit']:.1e}")
        out += rs
    header = Path(HERE / "results.md").read_text().splitlines()[2]
    write_results(out, parse_validation(HERE / "log.txt"), HERE / "results.csv", HERE / "results.md", header)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", choices=list(SCENES))
    ap.add_argument("--all", action="store_true")
    ap.add_argument("--validate", action="store_true", help="only the tight-tolerance check")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--core", type=int, default=1, help="pin to this core (-1: no pinning)")
    ap.add_argument("--refresh-ref", action="store_true")
    ap.add_argument("--finish", action="store_true",
                    help="add the expm rows of the time-invariant scenes to results.csv and rewrite "
                         "results.md (validation lines taken from log.txt)")
    a = ap.parse_args()
    if a.core >= 0 and hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {a.core})
    if a.finish:
        return finish()
    names = list(SCENES) if a.all else [a.scene]
    if names == [None]:
        ap.error("--scene or --all")
    methods = a.methods.split(",")
    logf = open(HERE / "log.txt", "a")

    def log(s):
        print(s, flush=True)
        logf.write(s + "\n")
        logf.flush()

    header = (f"Python {sys.version.split()[0]}, SymPy {sp.__version__}, SciPy {scipy.__version__}, "
              f"NumPy {np.__version__}; pinned to core {a.core}; load at start {load():.2f} "
              f"(2 shared cores, other builds running). Times: median of 3 (peer, in-process "
              f"perf_counter, derivation from a cleared SymPy cache) and of 5 (kanegen, whole process).")
    log(header)
    allrows, vals = [], {}
    for name in names:
        sc = SCENES[name]
        if a.validate:
            ref = reference(name, sc, a.refresh_ref)
            validate(name, sc, ref, log=log)
            continue
        if a.refresh_ref:
            reference(name, sc, True)
        rows, val = run_scene(name, log, methods)
        allrows += rows
        vals[name] = val
        if a.all:
            write_results(allrows, vals, HERE / "results.csv", HERE / "results.md", header)
    if not a.validate and not a.all:
        write_results(allrows, vals, HERE / f"results-{names[0]}.csv", HERE / f"results-{names[0]}.md", header)


if __name__ == "__main__":
    main()
