"""Compiled CasADi functions, cached on disk, callable from Python in microseconds.

CasADi's virtual machine costs tens of microseconds per call from Python, and JIT-compiling
inside CasADi costs the compile on every run. Here a Function is turned into C once, compiled
with the system C compiler into a shared library named after a hash of the generated code,
and kept in the cache directory (``$ONWING_CACHE`` or ``~/.cache/onwing``). Later runs load
the library at once. :class:`Compiled` calls it through ctypes with preallocated buffers;
:func:`compiled_function` also returns it as a CasADi ``external`` for use inside solvers.

Where no compiler is available, callers fall back to the CasADi Function itself (same
results, slower), so nothing depends on a compiler being present.
"""

from __future__ import annotations

import ctypes
import fcntl
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

__all__ = ["Compiled", "cache_dir", "compile_function", "compiled_or_none"]

_INT = ctypes.c_longlong  # casadi_int in the generated code


def cache_dir() -> Path:
    """Directory of compiled code (created on first use)."""
    d = Path(os.environ.get("ONWING_CACHE", Path.home() / ".cache" / "onwing"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def _dense(f: ca.Function) -> ca.Function:
    if all(f.sparsity_out(i).is_dense() for i in range(f.n_out())) and all(f.sparsity_in(i).is_dense() for i in range(f.n_in())):
        return f
    ins = [ca.SX.sym(f.name_in(i), f.size_in(i)) for i in range(f.n_in())]
    outs = [ca.densify(o) for o in f.call(ins)]
    return ca.Function(f.name(), ins, outs, f.name_in(), f.name_out())


#: generated sources above this size compile with -O1: gcc's -O2 on large straight-line
#: code costs minutes and gigabytes for little speed.
LARGE_SOURCE_BYTES = 400_000


def compile_function(f: ca.Function, opt: str = "auto") -> Path:
    """Generate C for ``f``, compile it (once) and return the library's path.

    Processes that need the same library at once wait for the first one's compile (a file
    lock next to the library) instead of all compiling it.

    Args:
        f: the function (made dense).
        opt: gcc optimisation flag, or ``auto`` (-O2, or -O1 for large sources).

    Raises:
        RuntimeError: no C compiler, or the compile failed.
    """
    f = _dense(f)
    name = f.name()
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False, "casadi_int": "long long int"})
        cg.add(f)
        src = Path(tmp) / f"{name}.c"
        cg.generate(str(Path(tmp)) + os.sep)
        code = src.read_text()
    if opt == "auto":
        opt = "-O1" if len(code) > LARGE_SOURCE_BYTES else "-O2"
    digest = hashlib.sha256((code + opt + ca.CasadiMeta.version()).encode()).hexdigest()[:16]
    lib = cache_dir() / f"{name}_{digest}.so"
    if lib.exists():
        return lib
    cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if cc is None:
        raise RuntimeError("no C compiler found (set CC)")
    with open(lib.with_suffix(".lock"), "a+") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        if lib.exists():  # another process compiled it while we waited
            return lib
        _compile(cc, opt, name, code, lib)
    return lib


def _compile(cc: str, opt: str, name: str, code: str, lib: Path) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / f"{name}.c"
        src.write_text(code)
        out = Path(tmp) / lib.name
        proc = subprocess.run([cc, opt, "-shared", "-fPIC", "-o", str(out), str(src), "-lm"], capture_output=True, text=True, timeout=600)
        if proc.returncode != 0:
            raise RuntimeError(f"compiling {name} failed: {proc.stderr[-2000:]}")
        # atomic publish: concurrent processes may compile the same function
        tmp_lib = lib.with_suffix(f".{os.getpid()}.tmp")
        shutil.copyfile(out, tmp_lib)
        os.replace(tmp_lib, lib)


class Compiled:
    """A compiled dense CasADi function called through ctypes.

    Inputs are flattened column-major (CasADi's order); outputs come back as numpy arrays of
    the Function's output shapes (column-major filled). The returned arrays are fresh copies.
    """

    def __init__(self, f: ca.Function, lib_path: Path) -> None:
        f = _dense(f)
        self.function = f
        self.path = lib_path
        self._lib = ctypes.CDLL(str(lib_path))
        name = f.name()
        self._fn = getattr(self._lib, name)
        self._fn.restype = ctypes.c_int
        work = getattr(self._lib, f"{name}_work")
        sz = [_INT() for _ in range(4)]
        work(*[ctypes.byref(s) for s in sz])
        n_arg, n_res, n_iw, n_w = (int(s.value) for s in sz)
        self._in_shapes = [f.size_in(i) for i in range(f.n_in())]
        self._out_shapes = [f.size_out(i) for i in range(f.n_out())]
        self._ins = [np.zeros(r * c) for r, c in self._in_shapes]
        self._outs = [np.zeros(r * c) for r, c in self._out_shapes]
        self._arg = (ctypes.c_void_p * max(n_arg, len(self._ins)))()
        self._res = (ctypes.c_void_p * max(n_res, len(self._outs)))()
        for i, a in enumerate(self._ins):
            self._arg[i] = a.ctypes.data
        for i, a in enumerate(self._outs):
            self._res[i] = a.ctypes.data
        self._iw = (_INT * max(n_iw, 1))()
        self._w = (ctypes.c_double * max(n_w, 1))()
        self._fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]

    def __call__(self, *args: np.ndarray) -> list[np.ndarray]:
        for buf, a, (r, c) in zip(self._ins, args, self._in_shapes, strict=True):
            arr = np.asarray(a, dtype=float)
            if c == 1 or r == 1:
                buf[:] = arr.reshape(-1)
            else:
                buf[:] = arr.reshape(r, c).reshape(-1, order="F")
        rc = self._fn(self._arg, self._res, self._iw, self._w, 0)
        if rc != 0:
            raise RuntimeError(f"{self.function.name()} returned {rc}")
        return [o.reshape(r, c, order="F").copy() for o, (r, c) in zip(self._outs, self._out_shapes, strict=True)]


def compiled_or_none(f: ca.Function) -> Compiled | None:
    """Compile ``f`` (cached) and load it, or return None where that is not possible."""
    if os.environ.get("ONWING_NO_COMPILE"):
        return None
    try:
        return Compiled(f, compile_function(f))
    except (RuntimeError, OSError, subprocess.TimeoutExpired):
        return None
