"""The particle system's hot paths compiled from C with the system compiler, called through
ctypes, with the numpy code they stand for kept as the reference (and the fallback). As
quadrotor/kernel.py does for the inner loop; why, how the loops are laid out, and how close to
numpy's numbers they come on which CPUs: docs/implementation.md.

Owns the build of the C, kernels.c (a file of this package, shipped in the wheel and read with
importlib.resources), once per source, flags and compiler, cached on disk where compiled.py
keeps the CasADi kernels; the particle field layout reaches the C as -D flags made from
particles.py's constants, its one definition; and :class:`Kernels`, the compiled twins for one
``Particles`` state:

* ``window``: :func:`cull.window` (scan, look, reschedule, the window's exact test);
* ``disc_and_directions``, ``particle_columns``: the steps of :func:`particles.emit` before and
  after the attitude product, which stays numpy's (the random draws are numpy's too); ``emit``:
  the three, the columns written where ``Particles.reserve`` stored them (what the system
  calls);
* ``compact``: ``Particles.compact``, the survivors moved in the same order;
* ``absorb``: the rays' outcome as system.py computes it with hits.absorbed_impulse_Ns and
  hits.per_drone (absorption, the impulses summed per drone in storage order).

:func:`compiled_kernels` returns None (after one warning) when no C compiler works; the system
then runs the numpy code. The C does the numpy operations in the same order, without fused
multiply-adds (``-ffp-contract=off``) or value-changing optimisations, and calls libm:
tests/test_downwash.py checks the two against each other, to tolerances that say why.
"""

from __future__ import annotations

import ctypes
import platform
from importlib import resources
from typing import NamedTuple

import numpy as np

from bullet_swarm.compiled import CompiledOnce, build_library, loaded
from bullet_swarm.compiled import address as _address
from bullet_swarm.machine import FreeCores, usable_cpus
from bullet_swarm.physics.downwash import particles as pt
from bullet_swarm.physics.downwash import cull
from bullet_swarm.physics.downwash.cull import Culled, Rays
from bullet_swarm.physics.downwash.params import KERNEL_THREADS_MAX
from bullet_swarm.physics.downwash.particles import Particles

_FLAGS = ["-O3", "-fno-math-errno", "-fno-trapping-math", "-ffp-contract=off", "-pthread"]
if platform.machine().lower() in ("x86_64", "amd64"):
    _FLAGS.append("-mprefer-vector-width=512")    # (the AVX-512 build of kernels.c's pairs)

#: Scratch rows of the cull's work array after the gathered fields 0..DEATH_T: per particle
#: due, in storage order (S0 ... WIDEN; LO, HI: 3 rows each, its query box), then the rows the
#: drone pairs read and write, grouped by grid bucket (Z...).
_SCRATCH = ("S0", "S1", "U1", "H2", "W2", "G2", "K1", "WAKE", "LEN", "LA2", "WIDEN", "LO",
            "LO_Y", "LO_Z", "HI", "HI_Y", "HI_Z", "ZOX", "ZOY", "ZOZ", "ZDX", "ZDY", "ZDZ", "ZEM",
            "ZS0", "ZS1", "ZLEN", "ZLA2", "ZH2", "ZW2", "ZG2", "ZK1")
_SCRATCH_ROWS = {name: pt.DEATH_T + 1 + k for k, name in enumerate(_SCRATCH)}
_WORK_ROWS = pt.DEATH_T + 1 + len(_SCRATCH)
#: Particles due looked at per block: the work array holds one block (400 kB: it stays in
#: the core's cache; 1024 drones on the coil, 79 000 looks: 16 ms per window, 25 ms with
#: blocks of 16 384, before the loops were vectorised and the rows offset; now ~5.5 ms on a
#: Zen 4 core, within the noise from 512 to 4096).
_BLOCK = 1024
#: Side (m) of the horizontal cells of the cull's grid of drones.
CELL_M = 1.0
#: Doubles added to a row of the cull's work array so that its rows do not all start at the
#: same address modulo 4 kB: a loop reading or writing more rows than the L1 cache has ways
#: (8) at one offset in each would map them all to one set and miss on every access (the
#: drone pairs read 11 rows and write 4). 8 doubles: consecutive rows one 64-byte line apart.
ROW_PAD = 8
#: The kernels' work is cut into chunks (kernels.c, team_run) by its size alone, never by the
#: threads, so the numbers do not depend on how many run: a chunk per this many particles
#: stored (the cull) or emitted (the emission), rounded down, at most MAX_CHUNKS. Below twice
#: that, one chunk and no thread started (the few-drone scenarios: a thread's start costs tens
#: of µs); above, a chunk is at least ~1 ms of work, and 8 chunks let two threads share it
#: unevenly when one of them is slowed.
PER_CHUNK_STORED = 16384
PER_CHUNK_EMITTED = 8192
MAX_CHUNKS = 8
#: Threads the kernels may use at most (given to kernels.c as its MAX_THREADS).
MAX_THREADS = KERNEL_THREADS_MAX

#: What kernels.c takes from particles.py, the layout's one definition: the field rows, their
#: count and the fates.
_LAYOUT_NAMES = ("OX", "OY", "OZ", "DX", "DY", "DZ", "OD", "OO", "ONE", "U0", "CORE", "Q",
                 "CORE2", "CORE_T", "EMITTER", "BIRTH_T", "DEATH_T", "CHECK_T", "FATE",
                 "MOMENTUM", "BIRTH_STEP", "N_FIELDS", "EXPIRES", "GROUNDS", "ABSORBED")


def _layout_flags() -> list[str]:
    """The particle field layout and the work array's scratch rows as -D flags for kernels.c
    (e.g. ``-DOX=0``, ``-DEXPIRES=0.0``): the C never restates them, so it cannot drift from
    particles.py."""
    values = {name: getattr(pt, name) for name in _LAYOUT_NAMES}
    values.update(_SCRATCH_ROWS, WORK_ROWS=_WORK_ROWS, WAKE_TIE_S=cull.WAKE_TIE_S,
                  MAX_THREADS=MAX_THREADS)
    return [f"-D{name}={value!r}" for name, value in values.items()]


def _source() -> str:
    """kernels.c, read as package data (from the source tree or an installed wheel alike)."""
    return resources.files("bullet_swarm.physics.downwash").joinpath("kernels.c").read_text()


def _build() -> ctypes.CDLL:
    """Compile kernels.c (once per source, flags, layout and compiler: cached where
    compiled.py keeps the CasADi kernels) and load the library; OSError or RuntimeError when
    it cannot be done."""
    source, flags = _source(), _FLAGS + _layout_flags()
    lib = loaded(lambda rebuild: build_library("downwash_native", source, flags,
                                               libraries=("m", "pthread"), rebuild=rebuild),
                 lambda library: ctypes.CDLL(str(library)))
    i64, f64, ptr = ctypes.c_int64, ctypes.c_double, ctypes.c_void_p
    lib.cull_window.argtypes = [ptr, i64, i64, ptr, i64, i64, f64, f64, f64, f64, f64, f64, f64,
                                i64, i64, i64, i64, ptr, ptr, ptr, ptr, ptr, ptr, ptr, ptr,
                                i64, i64]
    lib.cull_window.restype = i64
    lib.emit_disc.argtypes = [i64, i64, ptr, f64, f64, f64, f64, ptr, ptr, i64, i64]
    lib.emit_disc.restype = None
    lib.emit_columns.argtypes = [i64, i64, ptr, ptr, ptr, ptr, ptr, ptr, ptr, f64, f64, f64,
                                 f64, f64, f64, f64, f64, ptr, i64, i64, i64]
    lib.emit_columns.restype = None
    lib.compact.argtypes = [ptr, i64, i64, f64, ptr, ptr, ptr]
    lib.compact.restype = i64
    lib.emit_rotors.argtypes = [i64, i64, ptr, ptr, ptr, i64, ptr, ptr, ptr, ptr, f64, f64, f64,
                                f64, f64, f64, f64, f64, f64, f64, f64, f64, f64, f64, ptr,
                                ptr, i64, i64, i64]
    lib.emit_rotors.restype = None
    lib.absorb.argtypes = [i64, ptr, ptr, ptr, ptr, ptr, ptr, i64, i64, ptr, i64, i64, ptr,
                           i64, ptr, i64, ptr, ptr, ptr, ptr, i64, ptr, ptr, ptr, ptr, f64]
    lib.absorb.restype = None
    return lib


KERNELS = CompiledOnce("downwash kernels", lambda: _build(), "numpy (slower)")
"""The compiled library, built on first use (None where it cannot be: the numpy code runs)."""


def _library() -> ctypes.CDLL | None:
    return KERNELS.get()


def _rows(array: np.ndarray) -> np.ndarray:
    """``array`` (n, 3) as a C-contiguous float64 array (itself, or a copy of a view)."""
    return np.ascontiguousarray(array, dtype=np.float64)


class _Kept:
    """A caller's constant array as the C reads it: its contiguous copy of ``dtype`` and that
    copy's address, made again only when another object comes (``address``). The copy is
    referenced here, so the address stays valid while it is kept."""

    def __init__(self, dtype: type) -> None:
        self._dtype = dtype
        self._of: np.ndarray | None = None
        self._copy: np.ndarray | None = None
        self._at = 0

    def address(self, array: np.ndarray) -> int:
        if array is not self._of:
            self._of = array
            self._copy = np.ascontiguousarray(array, dtype=self._dtype)
            self._at = _address(self._copy)
        return self._at


class RotorModel(NamedTuple):
    """What :meth:`Kernels.absorb` makes the drones' rotor discs from, with the window's
    state and thrusts (as ``ParticleSystem._discs`` makes hits.RotorDiscs): each rotor's
    body-frame position (n, 4, 3) m, 1/(2ρA) (n,) 1/(kg/m) and the disc radius squared (n,)
    m² of each drone's propeller, and 2κ (params.rotor_inflow_gain)."""

    body_m: np.ndarray
    inv_2rhoA: np.ndarray
    radius2_m2: np.ndarray
    gain: float


class Kernels:
    """The compiled twins of the numpy code, for the particles ``parts``: :meth:`window`
    (``cull.window``), :meth:`disc_and_directions` and :meth:`particle_columns` (the steps of
    ``particles.emit``; :meth:`emit` all of it from the fleet's state, in place),
    :meth:`absorb` (the rays' outcome in ``ParticleSystem._hit``) and :meth:`compact`
    (``Particles.compact``); the same results. The scratch buffers are sized by the capacity,
    and the state's address and row stride are kept (``Particles`` never reallocates
    ``data``).

    ``threads``: how many threads the cull and the emission may run on (their work cut into
    chunks by its size alone: the same numbers on any number); 0, the default: this one plus
    one per core the other processes leave free, measured as it runs (machine.FreeCores).
    It may be changed between calls (up to the number given, or the usable CPUs for 0).
    :attr:`threads_used` counts the calls by the threads they ran on."""

    def __init__(self, library: ctypes.CDLL, parts: Particles, threads: int = 0) -> None:
        if threads < 0:
            raise ValueError(f"threads must be 0 (as the free cores allow) or more, got "
                             f"{threads}")
        self._lib = library
        self._parts = parts
        self.threads = threads
        self._most = min(MAX_THREADS, threads if threads > 0 else usable_cpus())
        self._free: FreeCores | None = None            # (made on first use, for threads 0)
        self.threads_used: dict[int, int] = {}
        cap = parts.capacity
        block = min(_BLOCK, max(cap, 1))
        self._block = block
        most = self._most                    # (scratch: one slot per thread)
        self._due = np.empty((most, block), dtype=np.int64)
        self._perm = np.empty((most, block), dtype=np.int64)
        self._key = np.empty((most, block), dtype=np.int64)
        self._groups = 16                    # a block's particles by cell: block / 2 groups
        while self._groups < block // 2:
            self._groups *= 2
        self._count = np.empty((most, self._groups + 1), dtype=np.int64)
        self._work = np.empty((most, _WORK_ROWS, block + ROW_PAD))
        self._stride = parts.data.shape[1]       # doubles per row (pt.row_length: > capacity)
        # the rays: at most every particle stored (pages are only touched as rays are written)
        self._out_i = np.empty((2, self._stride), dtype=np.int64)
        self._out_f = np.empty((8, self._stride))
        self._src = np.empty(cap, dtype=np.int64)
        self._dead = np.empty(cap, dtype=np.int64)
        self._counts = np.zeros(3, dtype=np.int64)
        self._pointers = tuple(_address(a) for a in (self._due, self._perm, self._key,
                                                     self._count, self._work, self._out_i,
                                                     self._out_f))
        self._compact_pointers = (_address(self._dead), _address(self._src),
                                  _address(self._counts))
        self._data = _address(parts.data)
        self._grid_n = -1
        self._absorbed_n = -1
        # the callers' constants: which body is which drone, the rotors' body positions and
        # the rotor model's arrays
        self._drone_of = _Kept(np.int64)
        self._rotor_body, self._rotor_inv_2rhoA, self._rotor_r2 = (_Kept(np.float64)
                                                                  for _ in range(3))
        self._emission_size = self._emission_rotors = -1
        self._emission_buffers(1, 1)

    def _run_on(self, count: int, per_chunk: int) -> tuple[int, int]:
        """(chunks, threads) for a kernel's work of ``count`` items: the chunks from the count
        alone (PER_CHUNK_*), the threads as :attr:`threads` says, no more than the chunks."""
        chunks = max(1, min(MAX_CHUNKS, count // per_chunk))
        if chunks == 1 or self._most == 1:
            threads = 1
        elif self.threads > 0:
            threads = min(self.threads, self._most)
        else:
            if self._free is None:
                self._free = FreeCores()
            threads = 1 + self._free.helpers(self._most - 1)
        threads = min(threads, chunks)
        self.threads_used[threads] = self.threads_used.get(threads, 0) + 1
        return chunks, threads

    def _grid(self, n_drones: int) -> tuple[int, int, int]:
        """(bucket mask, address of the grid's int64 arrays, the bucket counts first, address
        of the centres' copy (n, 3)) for n drones: 2n buckets or more (a power of two, at
        least 64), allocated once per fleet size (each thread's stamps and candidates after
        the order)."""
        if n_drones != self._grid_n:
            buckets = 64
            while buckets < 2 * n_drones:
                buckets *= 2
            self._grid_i = np.empty(buckets + 1 + (1 + 2 * self._most) * n_drones,
                                    dtype=np.int64)
            self._centres = np.empty((n_drones, 3))
            self._grid_args = (buckets - 1, _address(self._grid_i), _address(self._centres))
            self._grid_n = n_drones
        return self._grid_args

    def window(self, centres_m: np.ndarray, t_start_s: float, t_end_s: float,
               drone_speed_mps: float, radius_m: float,
               lookahead_m: float = cull.LOOKAHEAD_M) -> Culled:
        """:func:`cull.window` (the centres (n, 3) may be a view, as the fleet's step state's)."""
        parts = self._parts
        n_drones = len(centres_m)
        mask, grid, centres = self._grid(n_drones)
        self._centres[...] = centres_m          # (a view's rows copied into the kept buffer)
        due, perm, key, count, work, out_i, out_f = self._pointers
        rays = self._lib.cull_window(
            self._data, self._stride, parts.n, centres, 3, n_drones, t_start_s, t_end_s,
            drone_speed_mps,
            radius_m + drone_speed_mps * (t_end_s - t_start_s), radius_m, lookahead_m, CELL_M,
            mask, self._groups - 1, self._block, self._work.shape[2], due, perm, key, count,
            work, grid, out_i, out_f, *self._run_on(parts.n, PER_CHUNK_STORED))
        if rays == 0:
            return None
        rows, emitter = self._out_i[:, :rays].copy()
        f = self._out_f[:, :rays].copy()
        return Rays(rows, emitter, f[0], f[1], f[2:5], f[5:8])

    def disc_and_directions(self, u: np.ndarray,
                            c: pt.EmissionConstants) -> tuple[np.ndarray, np.ndarray]:
        """``particles.disc_and_directions``."""
        k, per = u.shape[1:]
        u = np.ascontiguousarray(u, dtype=np.float64)
        body, inv_cos = np.empty((k, 3, 2, per)), np.empty((k, per))
        self._lib.emit_disc(k, per, _address(u), c.prop_radius_m, c.sigma, c.neg_tail, c.two_pi,
                            _address(body), _address(inv_cos),
                            *self._run_on(k * per, PER_CHUNK_EMITTED))
        return body, inv_cos

    def particle_columns(self, world: np.ndarray, inv_cos: np.ndarray, rotor_hubs_m: np.ndarray,
                         rotor_thrust_N: np.ndarray, drone_index: np.ndarray,
                         drone_thrust_N: np.ndarray, birth_time_s: np.ndarray, birth_step: int,
                         c: pt.EmissionConstants) -> np.ndarray:
        """``particles.particle_columns``."""
        k, per = inv_cos.shape
        arrays = [np.ascontiguousarray(a, dtype=np.float64)
                  for a in (world, inv_cos, rotor_hubs_m, rotor_thrust_N, drone_index,
                            drone_thrust_N, birth_time_s)]
        new = np.empty((pt.N_FIELDS, k * per))
        self._lib.emit_columns(k, per, *(_address(a) for a in arrays), float(birth_step),
                               c.speed_factor, c.inv_2rhoA, c.decay, c.core_factor,
                               c.inv_rate_s, c.lifetime_s, c.profile, _address(new), k * per,
                               *self._run_on(k * per, PER_CHUNK_EMITTED))
        return new

    def emit(self, first: int, drone: np.ndarray, rotor: np.ndarray, state: np.ndarray,
             rotor_body_m: np.ndarray, thrust_N: np.ndarray, per_rotor: int, t_start_s: float,
             period_s: float, birth_step: int, c: pt.EmissionConstants,
             rng: np.random.Generator) -> np.ndarray:
        """``particles.emit`` from rotors ``rotor`` (k,) of drones ``drone`` (k,),
        ``per_rotor`` each, born at t_start + period·U(0, 1): each rotor's hub and attitude
        from its drone's row of the fleet's ``state`` (n, 13) (models.base.StepState's layout),
        its body-frame position ``rotor_body_m`` (n, 4, 3) and thrust ``thrust_N`` (n, 4) (the
        drone's jet, the sum of its four), as ParticleSystem._emit gives them to the numpy
        code, in one call. The same draws from ``rng`` (the birth times, then the disc and
        the directions) and the same numbers to rounding (the attitude as the quaternion's
        polynomial, its products in C), written straight into the state from column
        ``first`` (stored already: ``Particles.reserve``), through buffers kept between calls
        (a fresh array is new memory each time, whose pages the kernel zeroes). Returns the
        columns written, (N_FIELDS, k·per_rotor), a view of the state. ``rotor_body_m`` is
        the caller's constant: its address is kept while the same array comes back."""
        k, per = len(drone), per_rotor
        if first < 0 or first + k * per > self._parts.n:
            raise ValueError("the columns to fill must be stored (Particles.reserve)")
        birth, u = self._emission_buffers(k, per)
        rng.random(out=birth)
        rng.random(out=u)
        state = np.ascontiguousarray(state, dtype=np.float64)
        drone = np.ascontiguousarray(drone, dtype=np.int64)
        rotor = np.ascontiguousarray(rotor, dtype=np.int64)
        thrust = np.ascontiguousarray(thrust_N, dtype=np.float64)
        birth_at, u_at, work_at = self._emission_addresses
        body_at = self._rotor_body.address(rotor_body_m)
        self._lib.emit_rotors(k, per, _address(drone), _address(rotor), _address(state),
                              state.shape[1], body_at, _address(thrust), u_at,
                              birth_at, t_start_s, period_s, float(birth_step), c.speed_factor,
                              c.inv_2rhoA, c.decay, c.core_factor, c.prop_radius_m, c.sigma,
                              c.neg_tail, c.two_pi, c.inv_rate_s, c.lifetime_s, c.profile,
                              work_at, self._data + 8 * first, self._stride,
                              *self._run_on(k * per, PER_CHUNK_EMITTED))
        return self._parts.data[:, first:first + k * per]

    def _emission_buffers(self, k: int, per: int) -> tuple[np.ndarray, np.ndarray]:
        """The birth draws (k·per,) and the disc's and directions' draws (4·k·per,) of an
        emission: views of buffers grown to the largest emission so far, whose addresses (and
        the C's scratch's: 13·k·per + 6·k) are kept in ``_emission_addresses``."""
        if per < 1:
            raise ValueError(f"per_rotor must be at least 1, got {per}")
        size = k * per
        if size > self._emission_size or k > self._emission_rotors:
            size_kept, k_kept = max(size, self._emission_size), max(k, self._emission_rotors)
            self._emission_flat = (np.empty(size_kept), np.empty(4 * size_kept),
                                   np.empty(13 * size_kept + 6 * k_kept))
            self._emission_addresses = tuple(_address(a) for a in self._emission_flat)
            self._emission_size, self._emission_rotors = size_kept, k_kept
        birth, u, _ = self._emission_flat
        return birth[:size], u[:4 * size]

    def absorb(self, uid: np.ndarray, hit_m: np.ndarray, rays: Rays, drone_of: np.ndarray,
               ground_uid: int, state: np.ndarray, vel_mps: np.ndarray | None = None,
               rotors: RotorModel | None = None, thrust_N: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The rays' outcome (body ``uid`` (k,), −1 for none, at ``hit_m`` (3, k)): marks the
        particles that struck a body absorbed and returns their impulses summed per drone
        (impulse (n, 3), moment (n, 3), hits (n,)) and how many struck a drone, the ground
        and other bodies (3,), as system.py computes them in numpy: arrays this object keeps,
        rewritten by the next call. ``drone_of`` maps a body uid to its drone (−1: not a
        drone); the drones' centres, attitudes and angular velocities are rows of the
        fleet's ``state`` (n, 13) (models.base.StepState's layout), their velocities
        ``vel_mps`` (n, 3) (None: the state's). ``rotors``: what the rotor discs are made of
        (:class:`RotorModel`), with the rotors' thrusts ``thrust_N`` (n, 4) now, whose hits
        give the rotor's thrust change; None: every hit is absorbed as by a plate.
        ``drone_of`` and ``rotors`` are the caller's constants: their addresses are kept
        while the same objects come back."""
        k = len(uid)
        state = np.ascontiguousarray(state, dtype=np.float64)
        n = len(state)
        uid = np.ascontiguousarray(uid, dtype=np.int64)
        hit_rows = np.ascontiguousarray(hit_m.T, dtype=np.float64)
        state_at = _address(state)
        if vel_mps is None:          # the state's own rows, from column 7
            vel_at, vel_stride = state_at + 8 * 7, state.shape[1]
        else:
            vel_mps = _rows(vel_mps)
            vel_at, vel_stride = _address(vel_mps), 3
        if n != self._absorbed_n:
            self._absorbed = (np.empty((n, 3)), np.empty((n, 3)), np.empty(n, dtype=np.int64),
                              np.empty(3, dtype=np.int64))
            self._absorbed_at = tuple(_address(a) for a in self._absorbed)
            self._absorbed_n = n
        rows, end, s_end = (np.ascontiguousarray(a) for a in (rays.rows, rays.end_m,
                                                              rays.s_end_m))
        if rotors is None:
            disc_args: tuple = (0, None, None, None, None, 0.0)
        else:
            if thrust_N is None:
                raise ValueError("the rotor model needs the rotors' thrusts")
            thrust = np.ascontiguousarray(thrust_N, dtype=np.float64)
            disc_args = (1, self._rotor_body.address(rotors.body_m), _address(thrust),
                         self._rotor_inv_2rhoA.address(rotors.inv_2rhoA),
                         self._rotor_r2.address(rotors.radius2_m2), rotors.gain)
        # (the arrays stay referenced here for the call's duration)
        self._lib.absorb(k, _address(uid), _address(hit_rows), _address(rows), _address(end),
                         _address(s_end), self._drone_of.address(drone_of), len(drone_of),
                         ground_uid, self._data, self._stride, n, state_at, state.shape[1], vel_at,
                         vel_stride, *self._absorbed_at, *disc_args)
        return self._absorbed

    def compact(self) -> tuple[int, int]:
        """``Particles.compact``."""
        parts = self._parts
        dead, src, counts = self._compact_pointers
        self._counts[:] = 0
        parts.n = self._lib.compact(self._data, self._stride, parts.n, parts.time_s, dead, src,
                                    counts)
        return int(self._counts[0]), int(self._counts[1])


def compiled_kernels(parts: Particles, threads: int = 0) -> Kernels | None:
    """The compiled kernels for ``parts`` (on ``threads``: see :class:`Kernels`), or None if
    they cannot be built here."""
    library = _library()
    return None if library is None else Kernels(library, parts, threads)
