"""The Beta planner's compiled fast path: CasADi-generated C, compiled once per model.

CasADi's code generator writes C for the planner's residual ``(q_max, T) -> (q_f(T),
q_f'(T), d q_f(T)/d q_max)`` (the same Gauss-Legendre quadrature :func:`residual_function
<pdfbench.planning.beta.residual_function>` evaluates) and for one RK4 step and the
physical input of the independent check (:func:`~pdfbench.planning.check.rk4_parts`, the
functions :func:`~pdfbench.planning.check.checker` maps). A small hand-written C driver,
appended to the generated file, runs the whole plan in one call: the bracket from the
response table, the Hermite start, the Newton step with its acceptance rule, the
safeguarded Newton iteration of :func:`~pdfbench.planning.beta.plan_beta` (same operations
in the same order), then the independent forward simulation of the full model (6) under the
planned input, 250 RK4 steps, with the same pass rule. A batch entry point loops over
shifts in C on two threads.

The file is compiled with the system C compiler (``$PDFBENCH_CC``, ``$CC``, ``cc``,
``gcc`` or ``clang``) into a shared library in the user cache
(:func:`pdfbench.cache.private_cache_dir`), named by :func:`cache_key` (a hash of the C
source, the compiler, its command and flags, the CasADi version and the platform), so a
later process loads it in about a millisecond. It is called through ctypes with
preallocated numpy buffers: a plan costs one foreign call and no CasADi call.

Trust model: loading a library runs its code, so only a library this user built is
loaded. The cache folder is created 0700 whatever the umask; a folder, library or sidecar
owned by another user or writable by group or others is refused (a one-line
RuntimeWarning, and the CasADi path runs), as is a folder above the cache in which
another user could rename it. Each library ``beta-KEY.so`` is built in a private
temporary folder, made owner-only explicitly, hashed, loaded from there, and renamed into
place beside its sidecar ``beta-KEY.json`` (its key, size and SHA-256, written 0600 and
renamed atomically). A later process reads the library once through one descriptor,
hashes those bytes and loads the file only if the sidecar names the same key and hash
and the path still names the same inode, size and mtime; a missing or unreadable
sidecar, a different hash (a truncated, damaged or swapped library) or a changed file
means a fresh build that replaces it, never a load. Not covered: code running as this
same user (it can change anything this user can), and a library damaged in place while
a process has it loaded.

The cache is bounded: after a process installs a library, the libraries beyond
``$PDFBENCH_CACHE_MAX_MB`` megabytes (of 2**20 bytes; default 256) are removed least
recently used first, never the one just installed. "Used" is the sidecar's mtime, set when
a process installs or loads the library. Eviction holds an exclusive ``flock`` on the
folder's ``.lock`` and removes a sidecar before its library, so a half-removed entry is a
missing sidecar: a rebuild, never a load. A process that has a library loaded keeps its
mapping when the file is removed; one that finds it gone between the check and the load
builds it afresh. Two processes that need the same missing library build it once: the
second waits on the first's lock ``.lock-KEY`` (removed by its holder on release) and
then loads what the first installed. ``pdfbench cache info`` and ``pdfbench cache clear``
show and empty the folder (:func:`cache_info`, :func:`clear_cache`).

Whatever the driver does not finish itself (an unreachable shift, a failed check, a
Newton iteration that needs Brent's method, options other than the defaults) it hands back,
and the planner runs its reference CasADi path, so every message and retry is the reference
one. Where no compiler exists, or ``PDFBENCH_NO_COMPILE=1``, or compilation fails, the
reference path runs for every plan; :func:`pdfbench.planning.beta.fast_backend` says
which path a model gets and why.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import functools
import hashlib
import json
import math
import os
import platform
import re
import shutil
import stat
import subprocess
import sys
import tempfile
import threading
import time
import warnings
import weakref
from collections import OrderedDict
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

try:
    import fcntl
except ImportError:  # pragma: no cover - no flock (Windows): builds and eviction unlocked
    fcntl = None

import casadi as ca
import numpy as np

from ..cache import UntrustedCacheError, cache_dir, owner_only, private_cache_dir, shortcut
from ..models import Bound, PDFModel, System
from .check import rk4_parts
from .shape import BetaInput

__all__ = [
    "FastBeta",
    "build",
    "cache_info",
    "cache_key",
    "cache_limit",
    "clear_cache",
    "evict",
    "CACHE_MAX_MB",
    "compiler",
    "FAST_NODES",
    "Library",
    "FAST_STEPS",
    "OUT_SIZE",
]

#: Quadrature nodes and RK4 check steps the compiled path is generated for (the defaults
#: of plan_beta); other values run the reference path.
FAST_NODES = 32
FAST_STEPS = 250

#: Doubles the driver writes per plan: status, q_max, iterations, residual (4), qb_peak,
#: input_peak, solve time, check time.
OUT_SIZE = 11

#: Compiler flags. No contraction into fused multiply-adds, so that the C does the same
#: roundings as the CasADi virtual machine and the Python driver it replaces.
CFLAGS = ("-O2", "-fPIC", "-shared", "-pthread", "-fno-math-errno", "-ffp-contract=off")
#: Libraries linked after the source.
LIBS = ("-lm",)
#: Layout of the cache (library plus sidecar), part of the key: libraries of an older
#: layout, which have no sidecar, are never looked at.
CACHE_FORMAT = "pdfbench-beta-2"
#: Default bound on the libraries in the cache [MB of 2**20 bytes]; ``$PDFBENCH_CACHE_MAX_MB``
#: sets another.
CACHE_MAX_MB = 256.0
#: Seconds a process waits for another's build of the same library (the compiler itself may
#: take 600 s) and for the cache lock, before it goes ahead without them.
BUILD_WAIT_S = 900.0
LOCK_WAIT_S = 60.0

_DRIVER = r"""
/* ---- pdfbench driver: bracket, Newton on q_max and the independent RK4 check ---- */
#include <math.h>
#include <time.h>
#include <pthread.h>

#define PDF_STEPS @STEPS@
static const double PDF_GRID[PDF_STEPS + 1] = {@GRID@};

static double pdf_now(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return (double) t.tv_sec + 1e-9 * (double) t.tv_nsec;
}

static void pdf_res(double q, double T, const double* mp, double* o) {
  const casadi_real* arg[@RES_ARG@];
  casadi_real* res[@RES_RES@];
  casadi_int iw[@RES_IW@ + 1];
  casadi_real w[@RES_W@ + 1];
  arg[0] = &q; arg[1] = &T; arg[2] = mp;
  res[0] = o; res[1] = o + 1; res[2] = o + 2;
  beta_residual(arg, res, iw, w, 0);
}

static double pdf_tau(const double* x, double s, const double* p, const double* mp) {
  const casadi_real* arg[@TAU_ARG@];
  casadi_real* res[@TAU_RES@];
  casadi_int iw[@TAU_IW@ + 1];
  casadi_real w[@TAU_W@ + 1];
  double o;
  arg[0] = x; arg[1] = &s; arg[2] = p; arg[3] = mp;
  res[0] = &o;
  phys_tau(arg, res, iw, w, 0);
  return o;
}

/* x(T), max |q_b| and max |input| on the grid, as checker() computes them. */
static void pdf_check(double q, double T, const double* mp, double* x, double* qb_peak,
                      double* in_peak) {
  const casadi_real* arg[@STEP_ARG@];
  casadi_real* res[@STEP_RES@];
  casadi_int iw[@STEP_IW@ + 1];
  casadi_real w[@STEP_W@ + 1];
  double p[2], xn[4], s, qb = 0.0, tin = 0.0, tk;
  int k, i;
  p[0] = q; p[1] = T;
  for (i = 0; i < 4; ++i) x[i] = 0.0;
  for (k = 0; k < PDF_STEPS; ++k) {
    s = PDF_GRID[k];
    arg[0] = x; arg[1] = &s; arg[2] = p; arg[3] = &T; arg[4] = mp;
    res[0] = xn; res[1] = &tk;
    rk4_step(arg, res, iw, w, 0); /* x at node k + 1 and the input at node k */
    tin = k == 0 ? fabs(tk) : fmax(tin, fabs(tk));
    for (i = 0; i < 4; ++i) x[i] = xn[i];
    qb = fmax(qb, fabs(x[2]));
  }
  tin = fmax(tin, fabs(pdf_tau(x, PDF_GRID[PDF_STEPS], p, mp)));
  *qb_peak = qb;
  *in_peak = tin;
}

/* Python's min(a, b) and max(a, b): the first argument unless the second is smaller/larger. */
static double py_min(double a, double b) { return b < a ? b : a; }
static double py_max(double a, double b) { return b > a ? b : a; }

static double pdf_hermite(double lo, double hi, double wl, double wh, double dl, double dh,
                          double target) {
  double h = hi - lo, secant, x, x2, x3, f, df;
  int k;
  secant = wh != wl ? py_min(py_max((target - wl) / (wh - wl), 0.0), 1.0) : 1.0;
  x = secant;
  for (k = 0; k < 3; ++k) {
    x2 = x * x; x3 = x * x * x;
    f = (2 * x3 - 3 * x2 + 1) * wl + (x3 - 2 * x2 + x) * h * dl + (-2 * x3 + 3 * x2) * wh
        + (x3 - x2) * h * dh - target;
    df = (6 * x2 - 6 * x) * (wl - wh) + (3 * x2 - 4 * x + 1) * h * dl
         + (3 * x2 - 2 * x) * h * dh;
    if (df == 0.0 || !isfinite(f / df)) return lo + h * secant;
    x = py_min(py_max(x - f / df, 0.0), 1.0);
  }
  return lo + h * x;
}

/* _hybrid_newton of beta.py. Returns 1 if converged. */
static int pdf_hybrid(double shift, double T, const double* mp, double lo, double hi,
                      double q, double tol, int maxit, double* q_out, int* it_out) {
  double s0 = -copysign(1.0, shift), step_old = fabs(hi - lo), o[3], r, dr, a, b, qn;
  int it;
  const double eps = 2.220446049250313e-16;
  for (it = 1; it <= maxit; ++it) {
    pdf_res(q, T, mp, o);
    r = o[0] - shift; dr = o[2];
    if (fabs(r) <= tol) { *q_out = q; *it_out = it; return 1; }
    if (!isfinite(r)) hi = q;
    else if (copysign(1.0, r) == s0) lo = q;
    else hi = q;
    a = py_min(lo, hi); b = py_max(lo, hi);
    if (b - a <= 4.0 * eps * py_max(py_max(fabs(a), fabs(b)), 1e-300)) {
      *q_out = q; *it_out = it; return isfinite(r);
    }
    qn = (dr != 0.0 && isfinite(r)) ? q - r / dr : NAN;
    if (!(isfinite(qn) && a < qn && qn < b) || fabs(qn - q) > 0.5 * step_old) qn = 0.5 * (a + b);
    step_old = fabs(qn - q);
    if (qn == q) { *q_out = q; *it_out = it; return isfinite(r); }
    q = qn;
  }
  *q_out = q; *it_out = maxit;
  return 0;
}

/* _solve_q_max of beta.py on a packed response table of m points per row:
   g, vpos, vneg, dpos, dneg, then the running maxima for (side, shift sign) =
   (+,+), (+,-), (-,+), (-,-). Returns 0 with q_max, or 1: the reference path decides. */
static int pdf_solve(double shift, double T, const double* mp, const double* tab, int m,
                     double* q_out, int* it_out) {
  const double *g = tab, *vpos = tab + m, *vneg = tab + 2 * m, *dpos = tab + 3 * m,
               *dneg = tab + 4 * m, *rm, *vals, *ders;
  double slope, sgn, ssg, as, lo, hi, wl, wh, dl, dh, a, tol, o[3], r, dr, step, q1, curv, q0;
  int j, lo_i, hi_i, mid, it, ok, inside;
  if (shift == 0.0) { *q_out = 0.0; *it_out = 0; return 0; }
  slope = vpos[1];
  if (!isfinite(slope) || slope == 0.0) return 1;
  sgn = slope * shift > 0 ? 1.0 : -1.0;
  ssg = shift > 0 ? 1.0 : -1.0;
  rm = tab + (5 + (sgn > 0 ? 0 : 2) + (ssg > 0 ? 0 : 1)) * m;
  as = fabs(shift);
  lo_i = 0; hi_i = m; /* numpy searchsorted, side="left" */
  while (lo_i < hi_i) {
    mid = lo_i + (hi_i - lo_i) / 2;
    if (rm[mid] < as) lo_i = mid + 1; else hi_i = mid;
  }
  j = lo_i;
  if (j >= m) return 1;
  if (j < 1) j = 1;
  vals = sgn > 0 ? vpos : vneg;
  ders = sgn > 0 ? dpos : dneg;
  lo = g[j - 1]; hi = g[j];
  wl = vals[j - 1]; wh = vals[j]; dl = ders[j - 1]; dh = ders[j];
  a = pdf_hermite(lo, hi, wl, wh, dl, dh, shift);
  tol = 1e-11 * py_max(1.0, fabs(shift));
  pdf_res(sgn * a, T, mp, o);
  r = o[0] - shift; dr = o[2];
  if (fabs(r) <= tol) { *q_out = sgn * a; *it_out = 1; return 0; }
  step = dr != 0.0 ? -r / dr : NAN;
  q1 = sgn * a + step;
  curv = fabs(dh - dl) / (hi - lo) * 4.0 + 1e-300;
  inside = isfinite(step) && lo <= sgn * q1 && sgn * q1 <= hi;
  if (inside && 0.5 * curv * step * step <= tol) { *q_out = q1; *it_out = 1; return 0; }
  q0 = inside ? q1 : sgn * a;
  ok = pdf_hybrid(shift, T, mp, sgn * lo, sgn * hi, q0, tol, 100, q_out, &it);
  if (!ok) return 1;
  *it_out = it + 1;
  return 0;
}

static int pdf_one(double shift, double T, const double* mp, const double* tab, int m, int verify,
                   double check_tol, int timed, double* out) {
  double t0 = timed ? pdf_now() : 0.0, t1, q, x[4], tol, worst = 0.0, d;
  int it = 0, i, good = 1;
  if (pdf_solve(shift, T, mp, tab, m, &q, &it)) { out[0] = 1.0; return 1; }
  t1 = timed ? pdf_now() : 0.0;
  out[1] = q; out[2] = (double) it;
  out[9] = t1 - t0;
  out[10] = 0.0;
  if (!verify) { out[0] = 0.0; return 0; }
  pdf_check(q, T, mp, x, out + 7, out + 8);
  out[3] = x[0] - shift; out[4] = x[1] - 0.0; out[5] = x[2] - 0.0; out[6] = x[3] - 0.0;
  tol = check_tol * py_max(1.0, fabs(shift));
  for (i = 0; i < 4; ++i) {
    d = fabs(out[3 + i]);
    if (!isfinite(d)) good = 0;
    else worst = py_max(worst, d);
  }
  if (!(good && worst <= tol)) { out[0] = 1.0; return 1; }
  out[10] = timed ? pdf_now() - t1 : 0.0;
  out[0] = 0.0;
  return 0;
}

CASADI_SYMBOL_EXPORT int pdf_plan(double shift, double T, const double* tab, int m,
                                  int verify, double check_tol, double* out,
                                  const double* mp) {
  return pdf_one(shift, T, mp, tab, m, verify, check_tol, 1, out);
}

/* The same through a context (int64: table address, points per row, output address):
   fewer arguments for ctypes to convert, so less Python around each plan. */
CASADI_SYMBOL_EXPORT int pdf_plan_v(double shift, double T, double check_tol,
                                    const long long* ctx) {
  return pdf_one(shift, T, (const double*) (size_t) ctx[3], (const double*) (size_t) ctx[0],
                 (int) ctx[1], 1, check_tol, 1,
                 (double*) (size_t) ctx[2]);
}

CASADI_SYMBOL_EXPORT int pdf_plan_u(double shift, double T, const long long* ctx) {
  return pdf_one(shift, T, (const double*) (size_t) ctx[3], (const double*) (size_t) ctx[0],
                 (int) ctx[1], 0, 0.0, 1,
                 (double*) (size_t) ctx[2]);
}

CASADI_SYMBOL_EXPORT void pdf_scan(int n, const double* qs, double T, double* vals,
                                   double* ders, const double* mp) {
  double o[3];
  int i;
  for (i = 0; i < n; ++i) {
    pdf_res(qs[i], T, mp, o);
    vals[i] = o[0]; ders[i] = o[2];
  }
}

typedef struct {
  int lo, hi, m, verify;
  const double *shifts, *tab, *mp;
  double T, check_tol, *out;
} pdf_job;

/* The checks of up to PDF_LANES plans, step by step in lockstep: one plan's RK4 steps form
   a chain of dependent operations (its time is latency), so independent plans side by side
   keep the core busy. Each plan's arithmetic is exactly pdf_check's. */
#define PDF_LANES 4
static void pdf_check_lanes(int nl, const double* q, double T, const double* mp, double* x,
                            double* qbpk, double* inpk) {
  const casadi_real* arg[@STEP_ARG@];
  casadi_real* res[@STEP_RES@];
  casadi_int iw[@STEP_IW@ + 1];
  casadi_real w[@STEP_W@ + 1];
  double p[PDF_LANES][2], xn[4], s, qb[PDF_LANES], tin[PDF_LANES], tk;
  int k, i, l;
  for (l = 0; l < nl; ++l) {
    p[l][0] = q[l]; p[l][1] = T; qb[l] = 0.0; tin[l] = 0.0;
    for (i = 0; i < 4; ++i) x[4 * l + i] = 0.0;
  }
  for (k = 0; k < PDF_STEPS; ++k) {
    s = PDF_GRID[k];
    for (l = 0; l < nl; ++l) {
      arg[0] = x + 4 * l; arg[1] = &s; arg[2] = p[l]; arg[3] = &T; arg[4] = mp;
      res[0] = xn; res[1] = &tk;
      rk4_step(arg, res, iw, w, 0);
      tin[l] = k == 0 ? fabs(tk) : fmax(tin[l], fabs(tk));
      for (i = 0; i < 4; ++i) x[4 * l + i] = xn[i];
      qb[l] = fmax(qb[l], fabs(xn[2]));
    }
  }
  for (l = 0; l < nl; ++l) {
    qbpk[l] = qb[l];
    inpk[l] = fmax(tin[l], fabs(pdf_tau(x + 4 * l, PDF_GRID[PDF_STEPS], p[l], mp)));
  }
}

static void* pdf_run(void* arg) {
  pdf_job* J = (pdf_job*) arg;
  int i, l, nl, idx[PDF_LANES], it, good, c;
  double q[PDF_LANES], x[4 * PDF_LANES], qbpk[PDF_LANES], inpk[PDF_LANES], *o, tol, worst, d;
  double t0, t1, dt;
  if (!J->verify) {
    for (i = J->lo; i < J->hi; ++i)
      pdf_one(J->shifts[i], J->T, J->mp, J->tab, J->m, 0, J->check_tol, 1, J->out + @OUT@ * i);
    return 0;
  }
  for (i = J->lo; i < J->hi;) {
    nl = 0;
    t0 = pdf_now();
    while (nl < PDF_LANES && i < J->hi) {  /* solve the next plans, keep those to check */
      o = J->out + @OUT@ * i;
      if (pdf_solve(J->shifts[i], J->T, J->mp, J->tab, J->m, &q[nl], &it)) {
        o[0] = 1.0; ++i; continue;
      }
      o[1] = q[nl]; o[2] = (double) it; o[9] = 0.0; o[10] = 0.0;
      idx[nl++] = i++;
    }
    if (nl == 0) continue;
    t1 = pdf_now();
    pdf_check_lanes(nl, q, J->T, J->mp, x, qbpk, inpk);
    dt = pdf_now() - t1;
    for (l = 0; l < nl; ++l) {
      o = J->out + @OUT@ * idx[l];
      o[9] = (t1 - t0) / nl; o[10] = dt / nl;
      o[7] = qbpk[l]; o[8] = inpk[l];
      o[3] = x[4 * l] - J->shifts[idx[l]];
      for (c = 1; c < 4; ++c) o[3 + c] = x[4 * l + c] - 0.0;
      tol = J->check_tol * py_max(1.0, fabs(J->shifts[idx[l]]));
      good = 1; worst = 0.0;
      for (c = 0; c < 4; ++c) {
        d = fabs(o[3 + c]);
        if (!isfinite(d)) good = 0;
        else worst = py_max(worst, d);
      }
      o[0] = (good && worst <= tol) ? 0.0 : 1.0;
    }
  }
  return 0;
}

/* Every shift through pdf_one on up to 8 threads; out holds @OUT@ doubles per shift. */
CASADI_SYMBOL_EXPORT void pdf_batch(int n, const double* shifts, double T, const double* tab,
                                    int m, int verify, double check_tol, double* out,
                                    int threads, const double* mp) {
  pthread_t th[8];
  pdf_job jobs[8];
  int k, started[8];
  if (threads < 1) threads = 1;
  if (threads > 8) threads = 8;
  for (k = 0; k < threads; ++k) {
    jobs[k].lo = (int) ((long long) n * k / threads);
    jobs[k].hi = (int) ((long long) n * (k + 1) / threads);
    jobs[k].m = m; jobs[k].verify = verify; jobs[k].shifts = shifts; jobs[k].tab = tab;
    jobs[k].T = T; jobs[k].check_tol = check_tol; jobs[k].out = out; jobs[k].mp = mp;
    started[k] = k > 0 && pthread_create(&th[k], 0, pdf_run, &jobs[k]) == 0;
  }
  pdf_run(&jobs[0]);
  for (k = 1; k < threads; ++k) {
    if (started[k]) pthread_join(th[k], 0);
    else pdf_run(&jobs[k]);
  }
}
"""


def _work(fn: ca.Function, prefix: str) -> dict[str, str]:
    return {
        f"{prefix}_ARG": str(max(fn.sz_arg(), 1)),
        f"{prefix}_RES": str(max(fn.sz_res(), 1)),
        f"{prefix}_IW": str(fn.sz_iw()),
        f"{prefix}_W": str(fn.sz_w()),
    }


def source(model: PDFModel, residual: Bound | ca.Function) -> str:
    """The C source of the fast path for a system: generated functions, then the driver.

    Parameters
    ----------
    model : PDFModel
        Any model of the system. The generated functions take the parameter vector as their
        last input, so the source (and the library) is the same for every parameter set.
    residual : pdfbench.models.Bound or casadi.Function
        The planner's residual with :data:`FAST_NODES` nodes (named ``beta_residual``), or
        the system's function ``(q_max, T, p)`` behind it.

    Returns
    -------
    str
        One translation unit.
    """
    model = model.system.symbolic()
    residual = getattr(residual, "fn", residual)
    step1, tau = rk4_parts(model, BetaInput(), FAST_STEPS)
    # One step and the input at its start node in one function: they share the trigonometry
    # of the state at that node. The check's time is mostly libm's sincos, one call per RK4
    # stage; the stages' angles do not depend on earlier sincos results, so the calls
    # overlap and their throughput, not their latency, sets the time. (Inline fdlibm
    # kernels instead of libm were slower here: 27.4 against 24.9 us on the cart-pole.)
    x, s, p, T = (ca.SX.sym(n, k) for n, k in (("x", 4), ("s", 1), ("p", 2), ("T", 1)))
    mp = ca.SX.sym("mp", model.pvec.numel())
    # Common subexpressions merged (ca.cse): the same operations on the same values, done
    # once, so the results do not change (the upright ballbot's generated step has 8 sin/cos
    # calls instead of 35; gcc merged most of them itself, so this shrinks the source more
    # than the time).
    step = ca.Function(
        "rk4_step", [x, s, p, T, mp], ca.cse([step1(x, s, p, T, mp), tau(x, s, p, mp)])
    )
    ins = residual.sx_in()
    residual = ca.Function(
        "beta_residual", ins, ca.cse(residual.call(ins)), residual.name_in(), residual.name_out()
    )
    cg = ca.CodeGenerator("pdfbench_beta.c", {"with_header": False})
    for fn in (residual, step, tau):
        cg.add(fn)
    grid = np.linspace(0.0, 1.0, FAST_STEPS + 1)
    subs = {
        "STEPS": str(FAST_STEPS),
        "GRID": ", ".join(repr(float(v)) for v in grid),
        "OUT": str(OUT_SIZE),
        **_work(residual, "RES"),
        **_work(step, "STEP"),
        **_work(tau, "TAU"),
    }
    driver = _DRIVER
    for k, v in subs.items():
        driver = driver.replace(f"@{k}@", v)
    return cg.dump() + driver


def compiler() -> tuple[str | None, str]:
    """The C compiler the fast path uses, or None and the reason there is none.

    Returns
    -------
    path : str or None
        The compiler executable.
    reason : str
        Why there is none (empty when there is one).
    """
    env = os.environ
    names = ("PDFBENCH_NO_COMPILE", "PDFBENCH_CC", "CC", "PATH")
    return _compiler(*(env.get(k) for k in names))


@functools.lru_cache(maxsize=8)
def _compiler(no_compile, pdfbench_cc, cc, path_env) -> tuple[str | None, str]:
    # Looked up once per environment: each new parameter set asks, and PATH lookups cost
    # a fifth of a millisecond.
    if (no_compile or "").strip() not in ("", "0"):
        return None, "PDFBENCH_NO_COMPILE is set"
    for cand in (pdfbench_cc, cc, "cc", "gcc", "clang"):
        if cand:
            path = shutil.which(cand, path=path_env)
            if path:
                return path, ""
    return None, "no C compiler found (set PDFBENCH_CC or CC)"


def cache_key(src: str, cc: str) -> str:
    """The name key of the library compiled from ``src`` by ``cc``.

    Parameters
    ----------
    src : str
        The C source (:func:`source`).
    cc : str
        The compiler executable (:func:`compiler`).

    Returns
    -------
    str
        24 hex digits of the SHA-256 of the cache layout, the source, the CasADi version,
        the compiler (its path, the file it resolves to with its size and mtime, so an
        upgraded compiler builds afresh), the flags and libraries, and the platform.
    """
    real = os.path.realpath(cc)
    try:
        st = os.stat(real)
        ident = f"{real}:{st.st_size}:{st.st_mtime_ns}"
    except OSError:
        ident = real
    parts = [CACHE_FORMAT, src, ca.__version__, cc, ident, " ".join(CFLAGS), " ".join(LIBS)]
    parts += [sys.platform, platform.machine()]
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:24]


def _identity(st: os.stat_result) -> tuple[int, int, int, int]:
    return st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns


_OPEN_FLAGS = (
    os.O_RDONLY
    | getattr(os, "O_NOFOLLOW", 0)  # a symbolic link is refused, not followed
    | getattr(os, "O_NONBLOCK", 0)  # a FIFO planted under the name cannot block the open
    | getattr(os, "O_CLOEXEC", 0)
)


def _read_owned(path: Path) -> tuple[bytes, os.stat_result] | None:
    """A cache file's bytes and status, both from one descriptor; None if it cannot be read.

    Parameters
    ----------
    path : pathlib.Path
        The library or sidecar.

    Returns
    -------
    (bytes, os.stat_result) or None
        None when the file is missing, unreadable or changed while read (the caller
        rebuilds).

    Raises
    ------
    UntrustedCacheError
        A symbolic link, not a regular file, another user's or writable by others.
    """
    try:
        fd = os.open(path, _OPEN_FLAGS)
    except FileNotFoundError:
        return None
    except OSError as e:
        if e.errno in (errno.ELOOP, errno.EMLINK):  # what O_NOFOLLOW reports on a link
            raise UntrustedCacheError(f"{path} is a symbolic link") from None
        return None
    try:
        st = os.fstat(fd)  # the checks are on the file read, not on whatever the name holds
        if not stat.S_ISREG(st.st_mode):
            raise UntrustedCacheError(f"{path} is not a regular file")
        owner_only(st, path)
        chunks = []
        while chunk := os.read(fd, 1 << 20):
            chunks.append(chunk)
        after = os.fstat(fd)
    except OSError:
        return None
    finally:
        os.close(fd)
    data = b"".join(chunks)
    if len(data) != st.st_size or _identity(after) != _identity(st):
        return None  # written to while read: not the file that was checked
    return data, st


def _verified(lib: Path, meta: Path, key: str) -> bool:
    """Whether ``lib`` is the library its sidecar ``meta`` recorded for ``key``.

    The library is read once and its bytes hashed; it counts only if the path still names
    the same inode, size and mtime afterwards, so the file the loader opens is the one
    hashed (only this user can write the folder, see :func:`~pdfbench.cache.private_cache_dir`).

    Parameters
    ----------
    lib, meta : pathlib.Path
        ``beta-KEY.so`` and ``beta-KEY.json``.
    key : str
        The expected key.

    Returns
    -------
    bool
        False: missing, unreadable, or not what the sidecar recorded (rebuild).

    Raises
    ------
    UntrustedCacheError
        Either file belongs to another user or is writable by others.
    """
    got, side = _read_owned(lib), _read_owned(meta)
    if got is None or side is None:
        return False
    try:
        rec = json.loads(side[0])
    except ValueError:
        return False
    data, st = got
    expected = {"format": CACHE_FORMAT, "key": key, "size": len(data)}
    if not isinstance(rec, dict) or any(rec.get(k) != v for k, v in expected.items()):
        return False
    if rec.get("sha256") != hashlib.sha256(data).hexdigest():
        return False
    try:
        return _identity(os.stat(lib, follow_symlinks=False)) == _identity(st)
    except OSError:
        return False


@contextlib.contextmanager
def _fresh_build(src: str, cc: str, folder: Path, name: str) -> Iterator[tuple[Path, str, int]]:
    """Compile ``src`` in a private temporary folder of ``folder``, made owner-only.

    Parameters
    ----------
    src : str
        The C source.
    cc : str
        The compiler.
    folder : pathlib.Path
        The checked cache folder (the temporary folder is inside it, so the rename into
        place is atomic).
    name : str
        The library's file name.

    Yields
    ------
    (pathlib.Path, str, int)
        The library (removed with the folder unless renamed away), its SHA-256 and size.
    """
    with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as tmp:
        os.chmod(tmp, 0o700)  # mkdtemp's mode already, stated rather than relied on
        Path(tmp, "pdfbench_beta.c").write_text(src)
        # relative names, run inside the folder: no temporary path reaches the output
        proc = subprocess.run(
            [cc, *CFLAGS, "-o", name, "pdfbench_beta.c", *LIBS],
            cwd=tmp,
            capture_output=True,
            text=True,
            timeout=600,
        )
        if proc.returncode != 0:
            raise RuntimeError(
                f"{cc} failed ({proc.returncode}): {proc.stderr.strip()[-2000:] or proc.stdout}"
            )
        so = Path(tmp, name)
        os.chmod(so, 0o700)  # the compiler's mode follows the umask (0777 under umask 0)
        got = _read_owned(so)
        if got is None:
            raise RuntimeError(f"{cc} wrote no readable library")
        yield so, hashlib.sha256(got[0]).hexdigest(), len(got[0])


def _install(so: Path, digest: str, size: int, key: str, lib: Path, meta: Path) -> None:
    """Write the sidecar (0600, exclusive) and rename library and sidecar into place.

    Each rename is atomic, so another process sees no file or a whole one; between the
    two it may see a new library with an old sidecar, which fails the hash and rebuilds.

    Parameters
    ----------
    so : pathlib.Path
        The library just built, in its private build folder.
    digest : str
        Its SHA-256 (hex).
    size : int
        Its size [bytes].
    key : str
        Its :func:`cache_key`.
    lib, meta : pathlib.Path
        Where the library and its sidecar go.
    """
    record = {"format": CACHE_FORMAT, "key": key, "sha256": digest, "size": size}
    tmp_meta = so.with_suffix(".json")
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
    fd = os.open(tmp_meta, flags, 0o600)
    try:
        os.fchmod(fd, 0o600)  # whatever the umask
        with os.fdopen(fd, "w", closefd=False) as f:
            json.dump(record, f, sort_keys=True)
    finally:
        os.close(fd)
    os.replace(so, lib)
    os.replace(tmp_meta, meta)


@dataclass
class Library:
    """The loaded library of one system (shared by every parameter set of it).

    Attributes
    ----------
    path : pathlib.Path
        The shared library.
    compiled_now : bool
        Whether this process compiled it (False: loaded from the cache).
    build_time_s : float
        Source generation, compilation (if any) and loading [s].
    loaded_from : pathlib.Path or None
        The file actually loaded when it is not :attr:`path`: a library compiled now is
        loaded from its private build folder before it is renamed to :attr:`path`.
    """

    path: Path
    compiled_now: bool
    build_time_s: float
    loaded_from: Path | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        lib = ctypes.CDLL(str(self.loaded_from or self.path))
        self._lib = lib
        d, i, vp = ctypes.c_double, ctypes.c_int, ctypes.c_void_p
        #: (shift, T, table, m, verify, check_tol, out, params) -> 0 done / 1 not.
        self.cplan = lib.pdf_plan
        self.cplan.argtypes = [d, d, vp, i, i, d, vp, vp]
        self.cplan.restype = i
        #: (shift, T, check_tol, ctx) and (shift, T, ctx): the same with a context
        #: (see :meth:`FastBeta.context`).
        self.cplan_v = lib.pdf_plan_v
        self.cplan_v.argtypes = [d, d, d, vp]
        self.cplan_v.restype = i
        self.cplan_u = lib.pdf_plan_u
        self.cplan_u.argtypes = [d, d, vp]
        self.cplan_u.restype = i
        self.cscan = lib.pdf_scan
        self.cscan.argtypes = [i, vp, d, vp, vp, vp]
        self.cscan.restype = None
        self.cbatch = lib.pdf_batch
        self.cbatch.argtypes = [i, vp, d, vp, i, i, d, vp, i, vp]
        self.cbatch.restype = None


class FastBeta:
    """A system's library bound to one model's parameters, with preallocated buffers.

    Parameters
    ----------
    lib : Library
        The system's loaded library.
    params : ndarray, shape (n_p,)
        The model's parameter vector (``model.pvec``).
    """

    def __init__(self, lib: Library, params: np.ndarray) -> None:
        self.lib = lib
        self.params = np.ascontiguousarray(params, dtype=float).ravel()
        self.params_ptr = self.params.ctypes.data
        self.cplan_v, self.cplan_u = lib.cplan_v, lib.cplan_u
        self.out = np.zeros(OUT_SIZE)
        #: Held around a call of the driver and the read of :attr:`out` (threads share it).
        self.lock = threading.Lock()
        self.out_ptr = self.out.ctypes.data
        self.tables: OrderedDict = OrderedDict()
        self.limit: tuple[float, str] | None = None  # the working limit without a bound
        self.templates: tuple[dict, dict] = ({}, {})  # the planner's shared Plan fields

    path = property(lambda self: self.lib.path, doc="The shared library.")
    compiled_now = property(lambda self: self.lib.compiled_now, doc="Compiled by this process.")
    build_time_s = property(lambda self: self.lib.build_time_s, doc="Build or load time [s].")

    def context(self, packed: np.ndarray) -> np.ndarray:
        """The driver's context for a packed table: its address, size, output and parameters.

        Parameters
        ----------
        packed : ndarray
            A table from :func:`pack_table` (kept alive by the caller).

        Returns
        -------
        ndarray of int64, shape (4,)
            Pass its ``ctypes.data`` to :attr:`cplan_v` or :attr:`cplan_u`.
        """
        return np.array(
            [packed.ctypes.data, packed.size // 9, self.out_ptr, self.params_ptr], dtype=np.int64
        )

    def scan(self, qs: np.ndarray, T: float) -> tuple[np.ndarray, np.ndarray]:
        """``q_f(T; q)`` and ``d q_f(T)/dq`` at every ``q`` of ``qs``, in one C loop.

        Parameters
        ----------
        qs : ndarray, shape (n,)
            Amplitudes [rad].
        T : float
            Duration [s].

        Returns
        -------
        vals, ders : ndarray, shape (n,)
        """
        qs = np.ascontiguousarray(qs, dtype=float)
        vals, ders = np.empty(qs.size), np.empty(qs.size)
        self.lib.cscan(
            qs.size, qs.ctypes.data, T, vals.ctypes.data, ders.ctypes.data, self.params_ptr
        )
        return vals, ders

    def plan(self, shift: float, T: float, tab_ptr: int, m: int, verify: bool, tol: float):
        """One plan in C; the result is in :attr:`out`. Returns 0 done, 1 reference path.

        Parameters
        ----------
        shift, T : float
            The problem.
        tab_ptr : int
            Address of the packed response table (see :func:`pack_table`).
        m : int
            Its points per row.
        verify : bool
            Run the independent check.
        tol : float
            ``check_tol``.

        Returns
        -------
        int
            0 when the plan is complete in :attr:`out`, 1 when the reference path must run.
        """
        return self.lib.cplan(shift, T, tab_ptr, m, verify, tol, self.out_ptr, self.params_ptr)

    def batch(
        self, shifts: np.ndarray, T: float, packed: np.ndarray, verify: bool, tol: float
    ) -> np.ndarray:
        """Every shift through the C driver, on two threads for large batches.

        Parameters
        ----------
        shifts : ndarray, shape (n,)
        T : float
        packed : ndarray
            The packed response table.
        verify : bool
        tol : float

        Returns
        -------
        ndarray, shape (n, OUT_SIZE)
            One driver output row per shift (column 0: 0 done, 1 reference path).
        """
        s = np.ascontiguousarray(shifts, dtype=float)
        out = np.zeros((s.size, OUT_SIZE))
        threads = min(2, os.cpu_count() or 1) if s.size >= 2000 else 1
        m = packed.size // 9
        self.lib.cbatch(
            s.size, s.ctypes.data, T, packed.ctypes.data, m, verify, tol, out.ctypes.data,
            threads, self.params_ptr,
        )  # fmt: skip
        return out


def pack_table(g, vpos, vneg, dpos, dneg, runmax) -> np.ndarray:
    """The response table as the driver reads it: nine rows of ``g.size`` doubles.

    Parameters
    ----------
    g, vpos, vneg, dpos, dneg : ndarray, shape (m,)
        Grid of |q|, values and derivatives on both sides.
    runmax : callable
        ``runmax(side, shift_sign)``: the monotone running maximum the bracket searches.

    Returns
    -------
    ndarray, shape (9 * m,)
    """
    rows = [g, vpos, vneg, dpos, dneg]
    rows += [runmax(a, b) for a in (1.0, -1.0) for b in (1.0, -1.0)]
    return np.ascontiguousarray(np.concatenate(rows), dtype=float)


#: system -> {(cache folder, compiler): its loaded library, or why there is none}: one per
#: system, shared by every parameter set of it.
_LIBS: weakref.WeakKeyDictionary = shortcut(weakref.WeakKeyDictionary())
_LIBS_LOCK = threading.Lock()


def build(model: PDFModel, residual: Bound) -> FastBeta | str:
    """The model's fast path: its system's library, loaded or compiled once; or why not.

    Parameters
    ----------
    model : PDFModel
        The system and its parameters.
    residual : pdfbench.models.Bound
        Its residual with :data:`FAST_NODES` nodes (``residual.fn`` is the system's).

    Returns
    -------
    FastBeta or str
        The library bound to the model's parameters, or the reason the reference CasADi
        path runs instead.
    """
    cc, why = compiler()  # decided per model, as the environment says now
    if cc is None:
        return why
    where = (str(cache_dir()), cc)
    with _LIBS_LOCK:  # threads of one worker load (or compile) a system's library once
        libs = _LIBS.setdefault(model.system, {})
        lib = libs.get(where)
        if lib is None:
            lib = libs[where] = _library(model.system, residual.fn, cc)
    return lib if isinstance(lib, str) else FastBeta(lib, np.asarray(model.pvec, dtype=float))


def _library(system: System, residual: ca.Function, cc: str) -> Library | str:
    """Load the system's library from the cache, or compile it now; or say why not."""
    t0 = time.perf_counter()
    try:
        folder = private_cache_dir()
        src = source(system.symbolic(), residual)
        key = cache_key(src, cc)
        lib, meta = folder / f"beta-{key}.so", folder / f"beta-{key}.json"
        fast = _cached(lib, meta, key)
        if fast is None:
            # missing, damaged or not what the sidecar recorded: compile afresh, never load
            # it; one process at a time per key, the others wait and load what it installed
            with _flock(folder / f".lock-{key}", BUILD_WAIT_S):
                fast = _cached(lib, meta, key)
                if fast is None:
                    fast = _build_and_install(src, cc, folder, key, lib, meta)
            if fast.compiled_now:
                _evict_after_install(folder, key)
        fast.build_time_s = time.perf_counter() - t0
        return fast
    except UntrustedCacheError as e:  # another user could have written it: never executed
        msg = f"refused the compiled-code cache: {e}"
        warnings.warn(f"pdfbench: {msg}; plan_beta uses CasADi", RuntimeWarning, stacklevel=4)
        return msg
    except Exception as e:  # a broken compiler or cache: reported, and the reference path runs
        msg = f"compilation of the fast path failed: {type(e).__name__}: {e}"
        warnings.warn(f"pdfbench: {msg}; plan_beta uses CasADi", RuntimeWarning, stacklevel=4)
        return msg


def _cached(lib: Path, meta: Path, key: str) -> Library | None:
    """The cached library, loaded and marked used; None if it must be built.

    Parameters
    ----------
    lib, meta : pathlib.Path
        ``beta-KEY.so`` and ``beta-KEY.json``.
    key : str
        Its :func:`cache_key`.

    Returns
    -------
    Library or None
        None when :func:`_verified` says no, or when the library was removed (evicted)
        between the check and the load.
    """
    if not _verified(lib, meta, key):
        return None
    try:
        fast = Library(lib, False, 0.0)
    except OSError:
        if os.path.lexists(lib):
            raise
        return None  # evicted between the check and the load: built afresh
    _touch(meta)
    return fast


def _build_and_install(src: str, cc: str, folder: Path, key: str, lib: Path, meta: Path) -> Library:
    """Compile ``src``, load the result from its build folder and install it as ``lib``."""
    with _fresh_build(src, cc, folder, lib.name) as (so, digest, size):
        fast = Library(lib, True, 0.0, loaded_from=so)  # the file just hashed
        _install(so, digest, size, key, lib, meta)
    return fast


def _touch(meta: Path) -> None:
    """Mark a library used now: its sidecar's mtime (the cache's LRU order)."""
    with contextlib.suppress(OSError, NotImplementedError):  # only the order would suffer
        os.utime(meta, follow_symlinks=False)


def cache_limit() -> int:
    """The bound on the cache's libraries: ``$PDFBENCH_CACHE_MAX_MB`` megabytes.

    A megabyte is 2**20 bytes. Unset or empty means :data:`CACHE_MAX_MB`; a value that is
    not a positive finite number warns (one line) and means :data:`CACHE_MAX_MB` too.

    Returns
    -------
    int
        The bound [bytes], at least 1.
    """
    default = int(CACHE_MAX_MB * 2**20)
    text = os.environ.get("PDFBENCH_CACHE_MAX_MB", "").strip()
    if not text:
        return default
    try:
        mb = float(text)
    except ValueError:
        mb = math.nan
    if not (math.isfinite(mb) and mb > 0):
        warnings.warn(
            f"pdfbench: PDFBENCH_CACHE_MAX_MB must be a positive number of megabytes, got "
            f"{text[:40]!r}; using {CACHE_MAX_MB:g}",
            RuntimeWarning,
            stacklevel=2,
        )
        return default
    return max(1, int(mb * 2**20))


@dataclass(frozen=True)
class _Entry:
    """One library of the cache folder: its key, bytes (with its sidecar) and last use."""

    key: str
    size: int
    used_ns: int
    has_library: bool

    @property
    def name(self) -> str:
        return f"beta-{self.key}.so" if self.has_library else f"beta-{self.key}.json"


_ENTRY_NAME = re.compile(r"beta-([0-9a-f]+)\.(so|json)")


def _entries(folder: Path) -> list[_Entry]:
    """The folder's libraries, least recently used first (a library without its sidecar,
    or a sidecar without its library, is one too: it goes first when it is older)."""
    found: dict[str, dict[str, os.stat_result]] = {}
    try:
        listing = os.scandir(folder)
    except FileNotFoundError:
        return []
    with listing:
        for item in listing:
            m = _ENTRY_NAME.fullmatch(item.name)
            if m is None:
                continue
            try:
                found.setdefault(m[1], {})[m[2]] = item.stat(follow_symlinks=False)
            except OSError:  # removed meanwhile
                continue
    out = []
    for key, sts in found.items():
        used = sts.get("json", sts.get("so")).st_mtime_ns
        size = sum(st.st_size for st in sts.values())
        out.append(_Entry(key, size, used, "so" in sts))
    return sorted(out, key=lambda e: (e.used_ns, e.key))


def _remove(folder: Path, key: str) -> None:
    """Remove a library: its sidecar first, so that a half-removed one is never loaded."""
    for suffix in (".json", ".so"):
        with contextlib.suppress(FileNotFoundError):
            os.unlink(folder / f"beta-{key}{suffix}")


_LOCK_FLAGS = (
    os.O_RDWR
    | os.O_CREAT
    | getattr(os, "O_NOFOLLOW", 0)
    | getattr(os, "O_NONBLOCK", 0)
    | getattr(os, "O_CLOEXEC", 0)
)


def _try_lock(path: Path) -> int | None:
    """Open (create 0600) ``path`` and take its exclusive flock without waiting.

    Returns
    -------
    int or None
        The locked descriptor, or None if another process holds the lock or removed the
        file meanwhile (try again).

    Raises
    ------
    UntrustedCacheError
        The name is a symbolic link or not a regular file.
    """
    try:
        fd = os.open(path, _LOCK_FLAGS, 0o600)  # 0600 & ~umask: never more than 0600
    except OSError as e:
        if e.errno in (errno.ELOOP, errno.EMLINK):
            raise UntrustedCacheError(f"{path} is a symbolic link") from None
        raise
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise UntrustedCacheError(f"{path} is not a regular file")
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            locked = True
        except BlockingIOError:
            locked = False
        # The holder removes the file on release, so the lock counts only on the file the
        # name still gives; and a removed file is never waited on (a child forked while
        # its parent held the lock can hold it on for as long as it lives).
        try:
            now = os.stat(path, follow_symlinks=False)
            same = (now.st_dev, now.st_ino) == (st.st_dev, st.st_ino)
        except FileNotFoundError:
            same = False
    except BaseException:
        os.close(fd)
        raise
    if not (locked and same):
        os.close(fd)
        return None
    return fd


@contextlib.contextmanager
def _flock(path: Path, wait_s: float) -> Iterator[bool]:
    """Hold the exclusive flock of the lock file ``path``, waiting up to ``wait_s`` seconds.

    The holder removes the file before it releases the lock, so no lock file outlives its
    use; a waiter that then holds the removed file's lock sees that and takes the new one.

    Parameters
    ----------
    path : pathlib.Path
        The lock file (in the checked cache folder).
    wait_s : float
        How long to wait for another holder.

    Yields
    ------
    bool
        Whether the lock is held. After ``wait_s`` (a hung process), or where there is no
        ``flock``, the body runs unlocked: every step it guards is safe without the lock,
        only no longer exclusive.
    """
    if fcntl is None:  # pragma: no cover - no flock here
        yield False
        return
    deadline, delay = time.monotonic() + wait_s, 0.005
    fd = None
    while True:
        try:
            fd = _try_lock(path)
        except OSError:  # no locks on this filesystem (some NFS), a read-only folder: unlocked
            break
        if fd is not None or time.monotonic() >= deadline:
            break
        time.sleep(delay)
        delay = min(2 * delay, 0.1)
    try:
        yield fd is not None
    finally:
        if fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(path)  # still ours: nobody else creates it while it exists
            os.close(fd)


def evict(folder: Path, keep: str | None = None, limit: int | None = None) -> list[str]:
    """Remove the least recently used libraries until the folder is within the limit.

    Runs after a process installs a library (never on a load). Nothing is locked or
    removed while the folder is within the limit; otherwise under the exclusive lock of
    ``folder/.lock``, the folder is listed again and libraries go oldest first, each
    sidecar before its library.

    Parameters
    ----------
    folder : pathlib.Path
        The checked cache folder (:func:`pdfbench.cache.private_cache_dir`).
    keep : str, optional
        The key of a library never removed (the one just installed).
    limit : int, optional
        The bound [bytes]; default :func:`cache_limit`.

    Returns
    -------
    list of str
        The names of the libraries removed, oldest first.
    """
    limit = cache_limit() if limit is None else limit
    if sum(e.size for e in _entries(folder)) <= limit:
        return []
    removed = []
    with _flock(folder / ".lock", LOCK_WAIT_S):
        entries = _entries(folder)
        total = sum(e.size for e in entries)
        for e in entries:
            if total <= limit:
                break
            if e.key == keep:
                continue
            _remove(folder, e.key)
            total -= e.size
            removed.append(e.name)
    return removed


def _evict_after_install(folder: Path, key: str) -> None:
    """:func:`evict`, keeping ``key``; a failure warns and leaves the cache as it is."""
    try:
        evict(folder, keep=key)
    except (OSError, UntrustedCacheError) as e:
        warnings.warn(f"pdfbench: cache eviction failed: {e}", RuntimeWarning, stacklevel=5)


def _existing_cache() -> tuple[Path, bool]:
    """The cache folder and whether it exists, checked as :func:`private_cache_dir` does
    when it does (never created here)."""
    folder = cache_dir().absolute()
    if not folder.exists():
        return folder, False
    return private_cache_dir(), True


def _utc(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, tz=UTC).isoformat(timespec="seconds")


def cache_info() -> dict:
    """What the compiled-code cache holds, most recently used first.

    A folder that does not exist yet holds nothing (it is not created).

    Returns
    -------
    dict
        ``folder`` (str), ``libraries`` (how many), ``bytes`` (their total size, sidecars
        included), ``limit_bytes`` (:func:`cache_limit`) and ``entries``: one dict per
        library with ``name``, ``bytes`` and ``last_used`` (ISO 8601, UTC).

    Raises
    ------
    UntrustedCacheError
        The folder, or one above it, fails the checks of
        :func:`~pdfbench.cache.private_cache_dir`.
    """
    folder, exists = _existing_cache()
    entries = _entries(folder) if exists else []
    return {
        "folder": str(folder),
        "libraries": len(entries),
        "bytes": sum(e.size for e in entries),
        "limit_bytes": cache_limit(),
        "entries": [
            {"name": e.name, "bytes": e.size, "last_used": _utc(e.used_ns)}
            for e in reversed(entries)
        ],
    }


def clear_cache() -> dict:
    """Remove every library and sidecar of the cache, under its lock.

    Lock files left by a process that died are removed too (those held are not); build
    folders of running compilations are left alone. A folder that does not exist yet
    holds nothing to remove (it is not created).

    Returns
    -------
    dict
        ``folder`` (str), ``removed`` (how many libraries) and ``bytes`` (their size,
        sidecars included).

    Raises
    ------
    UntrustedCacheError
        The folder, or one above it, fails the checks of
        :func:`~pdfbench.cache.private_cache_dir`.
    """
    folder, exists = _existing_cache()
    entries = []
    if exists:
        with _flock(folder / ".lock", LOCK_WAIT_S):
            entries = _entries(folder)
            for e in entries:
                _remove(folder, e.key)
            for stale in folder.glob(".lock-*"):
                with _flock(stale, 0.0):  # removed if nobody holds it
                    pass
    return {"folder": str(folder), "removed": len(entries), "bytes": sum(e.size for e in entries)}
