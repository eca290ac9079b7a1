"""Bodies: the state of many PyBullet bodies read, and their wrenches applied, in one call each.

PyBullet's Python API reads one body per call (its pose in one, its velocity in another) and
applies one force or one torque per call. A quadrotor fleet makes four such calls per drone
at every physics step: at 1024 drones 49 152 calls a control tick, ~45 ms of the tick
(``bench/tick_parts.py``), most of it building and parsing the Python objects around calls
whose work in Bullet is a few hundred nanoseconds.

The pybullet module is itself built on Bullet's client C API (``b3RequestActualStateCommandInit``,
``b3ApplyExternalForce``, ...) and exports those functions. bodies.c calls them in a loop over
the bodies, one request per body and state (pose and velocity from the same request), from
one ctypes call: the same requests, in the same order and on the same doubles, so the
trajectory is the same to the last bit. ``bench/physics_floor.py`` measures both paths.

What the C API needs that the Python API does not give is the client's handle: pybullet keeps
its clients' handles in a table private to the module (``sPhysicsClients1``, indexed by the
client id). Its place is read from the module's ELF symbol table, which the Linux wheels ship;
:func:`locate` checks the symbol table against the loaded module (two exported functions must
sit where the table says) before it reads anything, and :class:`Bodies` checks every new
handle by reading all its bodies both ways and comparing. Where any of that fails (no ELF
symbol table: macOS, Windows, a stripped build; no C compiler; a mismatch) the Python calls
run, the same numbers, slower: silently off Linux, else with one warning per process.
"""

from __future__ import annotations

import ctypes
import mmap
import struct
import sys
import warnings
from importlib import resources
from itertools import chain
from pathlib import Path
from typing import NamedTuple

import numpy as np

from bullet_swarm.compiled import CompiledOnce, address, build_library, loaded
from bullet_swarm.models.base import STATE_SIZE
from bullet_swarm.physics.bullet import pybullet as p

__all__ = ["Bodies", "CApi", "elf_symbols", "locate"]
#: pybullet's table of client handles, and two functions it exports (for the check).
_TABLE = "sPhysicsClients1"
_EXPORTED = ("PyInit_pybullet", "b3ApplyExternalForce")
#: Bullet's C API functions bodies.c calls, in the order of its Api table.
_API = ("b3RequestActualStateCommandInit", "b3SubmitClientCommandAndWaitStatus",
        "b3GetStatusActualState", "b3ApplyExternalForceCommandInit", "b3ApplyExternalForce",
        "b3ApplyExternalTorque")
_SYMBOL = np.dtype([("name", "<u4"), ("info", "u1"), ("other", "u1"), ("section", "<u2"),
                    ("value", "<u8"), ("size", "<u8")])
_SHT_SYMTAB = 2
_flatten = chain.from_iterable


def elf_symbols(path: Path, names: tuple[str, ...]) -> dict[str, tuple[int, int]]:
    """(value, size) of each of ``names`` defined once in the ELF64 little-endian file's full
    symbol table (``.symtab``, static symbols included), read without loading the file.
    RuntimeError if it is not such a file, has no symbol table, or lacks a name."""
    with open(path, "rb") as file, mmap.mmap(file.fileno(), 0, access=mmap.ACCESS_READ) as m:
        if m[:4] != b"\x7fELF" or m[4] != 2 or m[5] != 1:
            raise RuntimeError(f"{path.name} is not a 64-bit little-endian ELF file")
        (offset,) = struct.unpack_from("<Q", m, 0x28)
        entry, count = struct.unpack_from("<HH", m, 0x3A)
        sections = [struct.unpack_from("<IIQQQQIIQQ", m, offset + k * entry)
                    for k in range(count)]
        tables = [s for s in sections if s[1] == _SHT_SYMTAB]
        if len(tables) != 1:
            raise RuntimeError(f"{path.name} has no symbol table (a stripped build)")
        table = tables[0]
        strings = sections[table[6]]
        names_at = m[strings[4]:strings[4] + strings[5]]
        symbols = np.frombuffer(m[table[4]:table[4] + table[5]], dtype=_SYMBOL)
        found = {}
        for name in names:
            at = names_at.find(b"\0" + name.encode() + b"\0")
            rows = symbols[symbols["name"] == at + 1] if at >= 0 else symbols[:0]
            defined = rows[rows["section"] != 0]
            if len(defined) != 1:
                raise RuntimeError(f"{path.name}: {name} is defined {len(defined)} times")
            found[name] = (int(defined["value"][0]), int(defined["size"][0]))
    return found


class _Api(ctypes.Structure):
    _fields_ = [(name, ctypes.c_void_p) for name in _API]


class CApi(NamedTuple):
    """Bullet's client C API in the loaded pybullet module, and bodies.c to call it."""

    table_address: int
    table_length: int
    functions: _Api
    library: ctypes.PyDLL

    def slot(self, client: int) -> int | None:
        """The address of PyBullet client ``client``'s entry in the table (None: out of it)."""
        if not 0 <= client < self.table_length:
            return None
        return self.table_address + ctypes.sizeof(ctypes.c_void_p) * client

    def handle(self, client: int) -> int | None:
        """The handle of PyBullet client ``client`` (None: no such client)."""
        slot = self.slot(client)
        return None if slot is None else ctypes.c_void_p.from_address(slot).value or None


def _build() -> CApi:
    """Locate the API (see the module docstring) and build bodies.c; RuntimeError or OSError
    when either cannot be done here."""
    path = Path(p.__file__)
    symbols = elf_symbols(path, (_TABLE, *_EXPORTED))
    module = ctypes.CDLL(str(path))
    placed = [ctypes.cast(getattr(module, name), ctypes.c_void_p).value or 0
              for name in _EXPORTED]
    base = placed[0] - symbols[_EXPORTED[0]][0]
    if any(at != base + symbols[name][0] for at, name in zip(placed, _EXPORTED)):
        raise RuntimeError(f"{path.name}'s symbol table does not match the loaded module")
    table, size = symbols[_TABLE]
    functions = _Api(*[ctypes.cast(getattr(module, name), ctypes.c_void_p) for name in _API])
    source = resources.files("bullet_swarm.physics").joinpath("bodies.c").read_text()
    library = loaded(lambda rebuild: build_library("pybullet_bodies", source,
                                                   ["-O2", f"-DSTATE_SIZE={STATE_SIZE}"],
                                                   rebuild=rebuild),
                     lambda built: ctypes.PyDLL(str(built)))
    ptr, i64, i32 = ctypes.c_void_p, ctypes.c_long, ctypes.c_int
    library.read_states.argtypes = [ptr, ptr, ptr, ptr, i64, ptr]
    library.read_states.restype = i64
    library.apply_wrenches.argtypes = [ptr, ptr, ptr, ptr, i64, ptr, ptr, i32]
    library.apply_wrenches.restype = i32
    return CApi(base + table, size // ctypes.sizeof(ctypes.c_void_p), functions, library)


_C_API = CompiledOnce("PyBullet's C API for many bodies", _build,
                      "PyBullet's per-body Python calls (slower; the same numbers)")


def locate() -> CApi | None:
    """The C API (built and checked once per process), or None where it cannot be reached
    here: silently off Linux (pybullet's other wheels are not ELF files), else with one
    RuntimeWarning that says why (a stripped build, no C compiler)."""
    if not sys.platform.startswith("linux"):
        return None
    return _C_API.get()


class Bodies:
    """The bodies ``body_ids`` of PyBullet client ``client``: :meth:`read` their states and
    :meth:`apply` their wrenches, through the C API where :func:`locate` reaches it and the
    check on this client passes, else through PyBullet's Python calls (``compiled`` says
    which; the same numbers either way)."""

    def __init__(self, client: int, body_ids, compiled: bool = True) -> None:
        self.client = client
        self.body_ids = [int(b) for b in body_ids]
        self.n = len(self.body_ids)
        self._uids = np.asarray(self.body_ids, dtype=np.int32)
        self._api: CApi | None = None
        if not (compiled and self.n):
            return
        api = locate()
        slot = None if api is None else api.slot(client)
        handle = None if api is None or slot is None else api.handle(client)
        if api is None or slot is None or handle is None:
            return
        # the C calls' constant leading arguments: the API table, the client's entry in
        # pybullet's table and its handle, the bodies
        self._head = (ctypes.addressof(api.functions), slot, handle, address(self._uids),
                      self.n)
        self._read_states = api.library.read_states
        self._apply_wrenches = api.library.apply_wrenches
        out = np.empty((self.n, STATE_SIZE))
        if (self._read_states(*self._head, address(out)) == -1
                and np.array_equal(out, self._read_python())):
            self._api = api
        else:
            warnings.warn(f"PyBullet client {client}: the C API's reading of its bodies "
                          "differs from PyBullet's; using the per-body Python calls",
                          RuntimeWarning, stacklevel=2)

    @property
    def compiled(self) -> bool:
        """Whether the C API runs (else PyBullet's per-body Python calls)."""
        return self._api is not None

    def read(self) -> np.ndarray:
        """(n, 13) states, world frame: position, quaternion xyzw, linear velocity, angular
        velocity (a new array)."""
        if self._api is None:
            return self._read_python()
        out = np.empty((self.n, STATE_SIZE))
        failed = self._read_states(*self._head, address(out))
        if failed != -1:
            self._refuse(failed)
        return out

    def _refuse(self, failed: int) -> None:
        if failed == -2:
            raise RuntimeError(f"PyBullet client {self.client} is not connected")
        raise RuntimeError(f"PyBullet client {self.client} could not read body "
                           f"{self.body_ids[failed]}")

    def _read_python(self) -> np.ndarray:
        cid = self.client
        get_pose, get_velocity = p.getBasePositionAndOrientation, p.getBaseVelocity
        values = _flatten(_flatten(get_pose(b, cid) + get_velocity(b, cid)
                                   for b in self.body_ids))
        return np.fromiter(values, float, STATE_SIZE * self.n).reshape(self.n, STATE_SIZE)

    def apply(self, forces_N: np.ndarray, torques_Nm: np.ndarray) -> None:
        """Each body's force (n, 3) N at its base origin and torque (n, 3) N·m, both in its
        link (body) frame, for the next ``stepSimulation`` (which clears them): force first,
        as PyBullet's applyExternalForce then applyExternalTorque per body."""
        if self._api is None:
            cid, link_frame = self.client, p.LINK_FRAME
            apply_force, apply_torque = p.applyExternalForce, p.applyExternalTorque
            origin = (0.0, 0.0, 0.0)
            for bid, f_i, tau_i in zip(self.body_ids, forces_N.tolist(), torques_Nm.tolist()):
                apply_force(bid, -1, f_i, origin, link_frame, cid)
                apply_torque(bid, -1, tau_i, link_frame, cid)
            return
        forces_N = np.ascontiguousarray(forces_N, dtype=float)
        torques_Nm = np.ascontiguousarray(torques_Nm, dtype=float)
        if forces_N.shape != (self.n, 3) or torques_Nm.shape != (self.n, 3):
            raise ValueError(f"forces and torques must have shape ({self.n}, 3), got "
                             f"{forces_N.shape} and {torques_Nm.shape}")
        if self._apply_wrenches(*self._head, address(forces_N), address(torques_Nm),
                                p.LINK_FRAME):
            self._refuse(-2)
