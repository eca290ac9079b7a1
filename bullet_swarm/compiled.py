"""Fast evaluation of CasADi functions: JIT compilation with a fallback, zero-copy buffers.

This module owns how the hot paths (field reference, ORCA rows, quadrotor inner loop) turn
their CasADi SX expressions into something cheap to call from the control loop:

* :func:`jit` compiles an SX function to machine code with the system C compiler (CasADi's
  ``shell`` JIT, a fraction of a second once per process). Where that fails (no compiler, no
  writable temporary directory) one RuntimeWarning per function name says so and CasADi's SX
  virtual machine evaluates the same expressions: same numbers, about 5-10x slower. FMA
  contraction is off, so compiled code rounds like the virtual machine.
* :func:`bind` returns an evaluator that reads numpy arrays and writes numpy arrays in place
  through a function buffer: no numpy -> DM conversion, which would cost more than the
  arithmetic for these sizes. CasADi stores matrices column-major, so a (k, n) CasADi matrix is
  a C-ordered (n, k) numpy array.
"""

from __future__ import annotations

import tempfile
import warnings

import casadi as ca

_warned: set[str] = set()


def jit(function: ca.Function, enabled: bool = True, opt_level: int = 2) -> ca.Function:
    """``function`` (an SX Function) compiled to machine code, or itself if that fails.

    ``opt_level`` is the compiler's -O level: 2 for small functions called very often; 1
    halves the compile time of large ones for ~10 % slower code."""
    if not enabled:
        return function
    try:
        return ca.Function(function.name(), function.sx_in(), function.call(function.sx_in()),
                           function.name_in(), function.name_out(),
                           {"jit": True, "compiler": "shell",
                            "jit_options": {"flags": [f"-O{opt_level}", "-ffp-contract=off"],
                                            "verbose": False,
                                            "directory": tempfile.gettempdir()}})
    except RuntimeError as err:
        if function.name() not in _warned:
            _warned.add(function.name())
            warnings.warn(f"{function.name()}: not compiled (no working C compiler?), using "
                          f"CasADi's SX virtual machine, slower: {err}", RuntimeWarning,
                          stacklevel=2)
        return function


def bind(function: ca.Function, inputs, outputs):
    """(buffer, evaluate): calling ``evaluate()`` reads ``inputs`` and writes ``outputs``.

    Keep ``buffer`` (and ``function``) alive as long as ``evaluate`` is used. Outputs must not
    alias inputs (CasADi may interleave reads and writes)."""
    buffer, evaluate = function.buffer()
    for i, array in enumerate(inputs):
        buffer.set_arg(i, memoryview(array))
    for i, array in enumerate(outputs):
        buffer.set_res(i, memoryview(array))
    return buffer, evaluate
