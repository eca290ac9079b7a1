"""The window's cull (cull.py) compiled from C with the system compiler, called through ctypes.

Owns the C source, its build (once per source and flags, cached in the temporary directory like
CasADi's JIT files for quadrotor/kernel.py) and :class:`CompiledCull`, which does what
:func:`cull.window` does on the same particle state: one call per window instead of ~60 numpy
calls, each ~2 µs on this kind of machine whatever its size. :func:`compiled_cull` returns None
(after one warning) when no C compiler works; the system then uses the numpy version.

Same numbers: the distances travelled (which become the rays' end points) are computed with
the operations of ``particles.distance_at`` in the same order, compiled without contraction
into fused multiply-adds (``-ffp-contract=off``) or value-changing optimisations, so they are
the numpy ones bit for bit. The drones' geometry relative to each line is computed directly
(c − o, then the dot products) where numpy uses a matrix product: wake-up times agree to
rounding, and a rounding difference can only move a particle exactly on the cull sphere in or
out of the ray tests, ~1 cm outside the drone's collision shapes. tests/test_downwash.py
checks both against each other.

The loops run a field at a time over the particles due (gathered first): one stream through
memory each, and the loop over particle–drone pairs is vectorised.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import tempfile
import warnings
from typing import Optional

import numpy as np

from bullet_swarm.downwash import particles as pt
from bullet_swarm.downwash.cull import Culled
from bullet_swarm.downwash.particles import Particles

_FLAGS = ["-O3", "-fno-math-errno", "-fno-trapping-math", "-ffp-contract=off", "-shared",
          "-fPIC"]

#: Scratch rows after the gathered fields 0..DEATH_T.
_S0, _S1, _U1, _H2, _W2, _G2 = range(pt.DEATH_T + 1, pt.DEATH_T + 7)
_WORK_ROWS = pt.DEATH_T + 7

_SOURCE = r"""
#include <math.h>
#include <stdint.h>

enum {OX = %(OX)d, OY = %(OY)d, OZ = %(OZ)d, DX = %(DX)d, DY = %(DY)d, DZ = %(DZ)d,
      U0 = %(U0)d, CORE = %(CORE)d, Q = %(Q)d, CORE2 = %(CORE2)d, CORE_T = %(CORE_T)d,
      EMITTER = %(EMITTER)d, BIRTH_T = %(BIRTH_T)d, DEATH_T = %(DEATH_T)d, CHECK_T = %(CHECK_T)d,
      S0 = %(S0)d, S1 = %(S1)d, U1 = %(U1)d, H2 = %(H2)d, W2 = %(W2)d, G2 = %(G2)d};
static const int GATHERED[] = {OX, OY, OZ, DX, DY, DZ, U0, CORE, Q, CORE2, CORE_T, EMITTER,
                               BIRTH_T, DEATH_T};

/* particles.distance_at, same operations in the same order */
static double distance_at(double age, double u0, double core, double q, double core2,
                          double core_t)
{
    age = age > 0.0 ? age : 0.0;
    double beyond = q * age - core2;
    return u0 * (age < core_t ? age : core_t) + sqrt(beyond > core2 ? beyond : core2) - core;
}

/* the pairs with drone j (at c) of the k particles gathered: running minima over the drones
   of h², |c - x1|² and the squared distance from the window's segment */
static void pairs(int64_t k, double cx, double cy, double cz, double j,
                  const double *restrict ox, const double *restrict oy,
                  const double *restrict oz, const double *restrict dx,
                  const double *restrict dy, const double *restrict dz,
                  const double *restrict emitter, const double *restrict s0,
                  const double *restrict s1, double *restrict h2, double *restrict w2,
                  double *restrict g2)
{
    for (int64_t a = 0; a < k; a++) {
        double wx = cx - ox[a], wy = cy - oy[a], wz = cz - oz[a];
        double along = wx * dx[a] + wy * dy[a] + wz * dz[a];
        double perp2 = wx * wx + wy * wy + wz * wz - along * along;
        perp2 = emitter[a] == j ? INFINITY : perp2;
        double ahead = along - s1[a];
        double to_point = perp2 + ahead * ahead;
        double beside = ahead > 0.0 ? perp2 : to_point;
        double lo = along > s0[a] ? along : s0[a];
        double off = along - (lo < s1[a] ? lo : s1[a]);
        double seg = perp2 + off * off;
        w2[a] = to_point < w2[a] ? to_point : w2[a];
        h2[a] = beside < h2[a] ? beside : h2[a];
        g2[a] = seg < g2[a] ? seg : g2[a];
    }
}

int64_t cull_window(double *restrict data, int64_t stride, int64_t n,
                    const double *restrict centres, int64_t centre_stride, int64_t n_drones,
                    double t0, double t1, double v, double margin, double radius,
                    int64_t *restrict due, double *restrict work, int64_t *restrict rows,
                    double *restrict s_start, double *restrict s_end)
{
    double *restrict check = data + CHECK_T * stride;
    int64_t k = 0;
    for (int64_t i = 0; i < n; i++)
        if (check[i] <= t1) due[k++] = i;
    if (k == 0) return 0;
    for (unsigned f = 0; f < sizeof GATHERED / sizeof GATHERED[0]; f++) {
        const double *restrict src = data + GATHERED[f] * stride;
        double *restrict dst = work + GATHERED[f] * stride;
        for (int64_t a = 0; a < k; a++) dst[a] = src[due[a]];
    }
    double *w[G2 + 1];
    for (int f = 0; f <= G2; f++) w[f] = work + f * stride;
    for (int64_t a = 0; a < k; a++) {
        double u0 = w[U0][a], core = w[CORE][a], q = w[Q][a], c2 = w[CORE2][a];
        double ct = w[CORE_T][a], birth = w[BIRTH_T][a];
        double s = distance_at(t1 - birth, u0, core, q, c2, ct);
        w[S1][a] = s;
        w[S0][a] = distance_at(t0 - birth, u0, core, q, c2, ct);
        double ratio = core / (s > 1e-12 ? s : 1e-12);           /* particles.speed_at */
        w[U1][a] = u0 * (ratio < 1.0 ? ratio : 1.0);
        w[H2][a] = INFINITY;
        w[W2][a] = INFINITY;
        w[G2][a] = INFINITY;
    }
    for (int64_t j = 0; j < n_drones; j++) {
        const double *c = centres + j * centre_stride;
        pairs(k, c[0], c[1], c[2], (double)j, w[OX], w[OY], w[OZ], w[DX], w[DY], w[DZ],
              w[EMITTER], w[S0], w[S1], w[H2], w[W2], w[G2]);
    }
    double inv_v = 1.0 / v, r2 = radius * radius;
    int64_t m = 0;
    for (int64_t a = 0; a < k; a++) {
        double h2 = w[H2][a] > 0.0 ? w[H2][a] : 0.0, w2 = w[W2][a] > 0.0 ? w[W2][a] : 0.0;
        double slow = (sqrt(h2) - margin) * inv_v;
        double fast = (sqrt(w2) - margin) / (w[U1][a] + v);
        double delay = slow > fast ? slow : fast;
        double wake = t1 + (delay > 0.0 ? delay : 0.0);
        double death = w[DEATH_T][a];
        check[due[a]] = wake < death ? wake : INFINITY;
        if (w[G2][a] <= r2 && death > t0) {
            rows[m] = due[a];
            s_start[m] = w[S0][a];
            s_end[m] = w[S1][a];
            m++;
        }
    }
    return m;
}
"""


def _source() -> str:
    names = ("OX", "OY", "OZ", "DX", "DY", "DZ", "U0", "CORE", "Q", "CORE2", "CORE_T",
             "EMITTER", "BIRTH_T", "DEATH_T", "CHECK_T")
    fields = {name: getattr(pt, name) for name in names}
    fields.update(S0=_S0, S1=_S1, U1=_U1, H2=_H2, W2=_W2, G2=_G2)
    return _SOURCE % fields


def _build() -> ctypes.CDLL:
    """Compile (once per source and flags) and load the library; OSError or
    subprocess errors when it cannot be done."""
    source = _source()
    compiler = os.environ.get("CC", "cc")
    tag = hashlib.sha1("\0".join([source, compiler, *_FLAGS]).encode()).hexdigest()[:16]
    directory = tempfile.gettempdir()
    library = os.path.join(directory, f"bullet_swarm_cull_{tag}.so")
    if not os.path.exists(library):
        fd, c_file = tempfile.mkstemp(suffix=".c", dir=directory)
        so_file = c_file[:-2] + ".so"
        try:
            with os.fdopen(fd, "w") as f:
                f.write(source)
            subprocess.run([compiler, *_FLAGS, c_file, "-o", so_file, "-lm"], check=True,
                           capture_output=True, timeout=60)
            os.replace(so_file, library)          # atomic: another process may build it too
        finally:
            for leftover in (c_file, so_file):
                if os.path.exists(leftover):
                    os.remove(leftover)
    lib = ctypes.CDLL(library)
    i64, f64, ptr = ctypes.c_int64, ctypes.c_double, ctypes.c_void_p
    lib.cull_window.argtypes = [ptr, i64, i64, ptr, i64, i64, f64, f64, f64, f64, f64, ptr, ptr,
                                ptr, ptr, ptr]
    lib.cull_window.restype = i64
    return lib


_LIBRARY: Optional[ctypes.CDLL] = None
_FAILED = False


def _library() -> Optional[ctypes.CDLL]:
    global _LIBRARY, _FAILED
    if _LIBRARY is None and not _FAILED:
        try:
            _LIBRARY = _build()
        except (OSError, subprocess.SubprocessError) as err:
            _FAILED = True
            detail = getattr(err, "stderr", b"") or str(err).encode()
            warnings.warn("downwash cull not compiled (" + detail.decode(errors="replace")
                          .strip().splitlines()[0] + "); using numpy (slower)", RuntimeWarning,
                          stacklevel=3)
    return _LIBRARY


def _address(array: np.ndarray) -> int:
    return array.__array_interface__["data"][0]


class CompiledCull:
    """:func:`cull.window` for the particles ``parts``, compiled (see the module docstring)."""

    def __init__(self, library: ctypes.CDLL, parts: Particles) -> None:
        self._call = library.cull_window
        self._parts = parts
        cap = parts.capacity
        self._due = np.empty(cap, dtype=np.int64)
        self._work = np.empty((_WORK_ROWS, cap))
        self._rows = np.empty(cap, dtype=np.int64)
        self._s_start = np.empty(cap)
        self._s_end = np.empty(cap)
        self._pointers = tuple(_address(a) for a in (self._due, self._work, self._rows,
                                                     self._s_start, self._s_end))
        self._data = _address(parts.data)

    def __call__(self, centres_m: np.ndarray, t_start_s: float, t_end_s: float,
                 drone_speed_mps: float, radius_m: float) -> Culled:
        """Same arguments (but the particles) and result as :func:`cull.window`; the centres
        (n, 3) may be a view with any row stride (the fleet's step state)."""
        parts = self._parts
        row_stride, col_stride = centres_m.strides
        if col_stride != 8 or centres_m.dtype != np.float64:
            centres_m = np.ascontiguousarray(centres_m, dtype=np.float64)
            row_stride = centres_m.strides[0]
        due, work, rows, s_start, s_end = self._pointers
        count = self._call(self._data, parts.capacity, parts.n, _address(centres_m),
                           row_stride // 8, len(centres_m), t_start_s, t_end_s, drone_speed_mps,
                           radius_m + drone_speed_mps * (t_end_s - t_start_s), radius_m, due,
                           work, rows, s_start, s_end)
        if count == 0:
            return None
        return self._rows[:count].copy(), self._s_start[:count].copy(), self._s_end[:count].copy()


def compiled_cull(parts: Particles) -> Optional[CompiledCull]:
    """The compiled cull for ``parts``, or None if it cannot be built here."""
    library = _library()
    return None if library is None else CompiledCull(library, parts)
