"""Compiled CasADi functions, cached on disk, callable from Python in microseconds.

CasADi's virtual machine costs tens of microseconds per call from Python, and JIT-compiling
inside CasADi costs the compile on every run. Here a Function is turned into C once, compiled
with the system C compiler into a shared library named after a hash of the generated code,
and kept in the cache directory (``$ONWING_CACHE`` or ``~/.cache/onwing``). Later runs load
the library at once, found through an index by a hash of the serialised Function (no C is
generated then). :class:`Compiled` calls it through ctypes with preallocated buffers.

:func:`evaluator` is what callers use: an :class:`Evaluator` that runs the compiled library
when it is in the cache and otherwise evaluates the Function on CasADi's virtual machine while
the library compiles in the background, switching to it when it is ready. The two give the
same results bit for bit (the generated C does the virtual machine's operations in its order;
``tests/test_codegen.py``), so a first run on an empty cache starts at once and only runs
slower until its compiles land. ``ONWING_COMPILE`` chooses: ``background`` (the default),
``wait`` (compile before returning: benchmarks) or ``off`` (the virtual machine only, as does
``ONWING_NO_COMPILE=1``); with no C compiler every function stays on the virtual machine.

Compiles run as child processes (:mod:`skills.models.cc_job`), smallest source first, at most
one per core on the machine whichever processes ask (lock files in the cache), and a compile
that has started finishes and is cached even if the process that asked exits (and the ones
still queued when it exits are started then, each child waiting for a slot). :func:`jobs`
lists this process's compiles and :func:`builds_elsewhere` the other processes' (for a
progress display); :func:`wait` waits for this process's.
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import dataclasses
import fcntl
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

__all__ = [
    "Compiled",
    "CompileJob",
    "Evaluator",
    "builds_elsewhere",
    "cache_dir",
    "compile_function",
    "compile_mode",
    "evaluator",
    "jobs",
    "wait",
]

_INT = ctypes.c_longlong  # casadi_int in the generated code

#: generated sources above this size compile with -O1: gcc's -O2 on large straight-line
#: code costs minutes and gigabytes for little speed.
LARGE_SOURCE_BYTES = 400_000

#: the values of ``ONWING_COMPILE``
MODES = ("background", "wait", "off")


def cache_dir() -> Path:
    """Directory of compiled code (created on first use)."""
    d = Path(os.environ.get("ONWING_CACHE", Path.home() / ".cache" / "onwing"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def compile_mode() -> str:
    """How functions missing from the cache are compiled: ``background``, ``wait`` or ``off``.

    Raises:
        ValueError: ``ONWING_COMPILE`` is set to something else.
    """
    if os.environ.get("ONWING_NO_COMPILE"):
        return "off"
    mode = os.environ.get("ONWING_COMPILE", "background").strip().lower() or "background"
    if mode not in MODES:
        raise ValueError(f"ONWING_COMPILE={mode!r} is not one of {', '.join(MODES)} (unset it for the default, background)")
    return mode


def _dense(f: ca.Function) -> ca.Function:
    if all(f.sparsity_out(i).is_dense() for i in range(f.n_out())) and all(f.sparsity_in(i).is_dense() for i in range(f.n_in())):
        return f
    ins = [ca.SX.sym(f.name_in(i), f.size_in(i)) for i in range(f.n_in())]
    outs = [ca.densify(o) for o in f.call(ins)]
    return ca.Function(f.name(), ins, outs, f.name_in(), f.name_out())


def _generate(f: ca.Function) -> str:
    """The C source of the dense function ``f``."""
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{f.name()}.c", {"with_header": False, "casadi_int": "long long int"})
        cg.add(f)
        cg.generate(str(Path(tmp)) + os.sep)
        return (Path(tmp) / f"{f.name()}.c").read_text()


def _library(name: str, code: str, opt: str) -> tuple[Path, str]:
    """The cache path of ``code`` compiled with ``opt`` (``auto``: by size), and the flag."""
    if opt == "auto":
        opt = "-O1" if len(code) > LARGE_SOURCE_BYTES else "-O2"
    digest = hashlib.sha256((code + opt + ca.CasadiMeta.version()).encode()).hexdigest()[:16]
    return cache_dir() / f"{name}_{digest}.so", opt


def _compiler() -> str | None:
    return shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")


def _n_slots() -> int:
    """Compiles at once on this machine (``ONWING_COMPILE_JOBS``, default one per core)."""
    env = os.environ.get("ONWING_COMPILE_JOBS", "").strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def _nice() -> int:
    """The compiles' niceness (``ONWING_COMPILE_NICE``, default 10: below the run that waits for them)."""
    env = os.environ.get("ONWING_COMPILE_NICE", "").strip()
    try:
        return max(0, min(19, int(env))) if env else 10
    except ValueError:
        return 10


def _owner() -> str:
    """This process's program, as a progress display names it (``hw_sim``, ``executive.cli``, ...)."""
    spec = getattr(sys.modules.get("__main__"), "__spec__", None)
    if spec is not None and spec.name:
        return str(spec.name).removesuffix(".__main__")
    return Path(sys.argv[0]).name if sys.argv and sys.argv[0] else "python"


# ---------------------------------------------------------------------------------- compiles
@dataclass
class CompileJob:
    """One function's compile in this process, as :func:`jobs` reports it.

    Attributes:
        name: the CasADi function's name.
        lib: the library it publishes in the cache.
        source_bytes: size of the generated C.
        opt: the optimisation flag.
        state: ``queued`` (behind others of this process), ``waiting`` (for a compile slot
            the machine's other compiles hold), ``compiling``, ``elsewhere`` (another process
            is compiling it; this one waits for its library), ``done`` or ``failed``.
        queued_s, started_s, finished_s: ``time.monotonic()`` when it was asked for, when the
            compiler started (None before), when it ended (None before).
        error: why it failed (the compiler's message).
    """

    name: str
    lib: Path
    source_bytes: int
    opt: str
    state: str = "queued"
    queued_s: float = 0.0
    started_s: float | None = None
    finished_s: float | None = None
    error: str = ""

    @property
    def finished(self) -> bool:
        """True once done or failed."""
        return self.state in ("done", "failed")


class _Scheduler:
    """This process's compile queue: at most one compile per slot at a time, smallest first."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._jobs: dict[Path, CompileJob] = {}
        self._done_cbs: dict[Path, list[Callable[[Path], None]]] = {}
        self._queue: list[tuple[CompileJob, str, str]] = []  # (job, code, cc)
        self._running = 0

    def submit(self, name: str, code: str, opt: str, lib: Path, cc: str, on_done: Callable[[Path], None] | None) -> CompileJob:
        with self._cv:
            job = self._jobs.get(lib)
            if job is None or job.state == "failed" or (job.state == "done" and not lib.exists()):
                job = CompileJob(name, lib, len(code), opt, queued_s=time.monotonic())
                self._jobs[lib] = job
                self._queue.append((job, code, cc))
                self._queue.sort(key=lambda e: e[0].source_bytes)
            if on_done is not None:
                if job.state == "done":
                    on_done(lib)
                else:
                    self._done_cbs.setdefault(lib, []).append(on_done)
            self._start_more()
            return job

    def _start_more(self) -> None:
        while self._running < _n_slots() and self._queue:
            job, code, cc = self._queue.pop(0)
            self._running += 1
            threading.Thread(target=self._run, args=(job, code, cc), name=f"compile {job.name}", daemon=True).start()

    def _run(self, job: CompileJob, code: str, cc: str) -> None:
        try:
            ok, error = _build(job, code, cc)
        except Exception as exc:  # noqa: BLE001 - a compile problem leaves the function on the VM
            ok, error = False, f"{type(exc).__name__}: {exc}"
        with self._cv:
            cbs = self._done_cbs.pop(job.lib, []) if ok else []
        for cb in cbs:  # switch the evaluators before the job reads as done
            with contextlib.suppress(Exception):
                cb(job.lib)
        with self._cv:
            job.state, job.error, job.finished_s = ("done" if ok else "failed"), error, time.monotonic()
            if not ok:
                self._done_cbs.pop(job.lib, None)
            self._running -= 1
            self._start_more()
            self._cv.notify_all()

    def hand_off(self) -> None:
        """At exit: start the compiles still queued (each child waits for a slot), so they are cached too."""
        with self._cv:
            queued, self._queue = self._queue, []
        for job, code, cc in queued:
            with contextlib.suppress(Exception):  # the process is ending: a compile not started costs the next run
                _spawn(job, code, cc, block=False)

    def snapshot(self) -> list[CompileJob]:
        with self._cv:
            return [dataclasses.replace(j) for j in self._jobs.values()]

    def wait(self, jobs: list[CompileJob] | None, timeout_s: float | None) -> bool:
        end = None if timeout_s is None else time.monotonic() + timeout_s
        with self._cv:
            while True:
                pending = [j for j in (jobs if jobs is not None else list(self._jobs.values())) if not j.finished]
                if not pending:
                    return True
                left = None if end is None else end - time.monotonic()
                if left is not None and left <= 0:
                    return False
                self._cv.wait(0.5 if left is None else min(0.5, left))


_SCHED = _Scheduler()
atexit.register(_SCHED.hand_off)


def _spawn(job: CompileJob, code: str, cc: str, block: bool = True) -> tuple[subprocess.Popen[bytes], Path] | None:
    """Start the child that compiles ``code`` into ``job.lib``: (child, its build folder); None when the library is there.

    Takes the library's lock first (waiting for another process's compile of it, or, with
    ``block`` False, returning None at once when another process holds it) and hands it to the
    child, which holds it until it has published.
    """
    lib = job.lib
    lock = open(lib.with_suffix(".lock"), "a+")  # noqa: SIM115 - handed to the child below
    try:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if not block:
                return None
            job.state = "elsewhere"  # another process is compiling it: wait for its library
            fcntl.flock(lock, fcntl.LOCK_EX)
        if lib.exists():
            return None
        lib.with_suffix(".err").unlink(missing_ok=True)
        builds = cache_dir() / ".build"
        _sweep(builds)
        build = builds / f"{lib.stem}.{os.getpid()}"
        build.mkdir(parents=True, exist_ok=True)
        (build / f"{job.name}.c").write_text(code)
        spec = {
            "name": job.name,
            "owner": _owner(),
            "cc": cc,
            "opt": job.opt,
            "source": f"{job.name}.c",
            "lib": str(lib),
            "slots": str(cache_dir() / ".slots"),
            "n_slots": _n_slots(),
            "nice": _nice(),
        }
        (build / "job.json").write_text(json.dumps(spec))
        job.state = "waiting"
        child = subprocess.Popen(
            [sys.executable, str(Path(__file__).with_name("cc_job.py")), str(build)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            pass_fds=(lock.fileno(),),  # the child holds the lock until it has published
            start_new_session=True,  # a Ctrl-C or SIGTERM of this process does not stop it
        )
        (build / "pid").write_text(str(child.pid))
        return child, build
    finally:
        lock.close()


def _build(job: CompileJob, code: str, cc: str) -> tuple[bool, str]:
    """Compile ``code`` into ``job.lib`` unless another process is: (published, error)."""
    lib = job.lib
    spawned = _spawn(job, code, cc)
    if spawned is None:
        return (True, "") if lib.exists() else (False, f"compiling {job.name} elsewhere did not publish {lib.name}")
    child, build = spawned
    while child.poll() is None:
        if job.started_s is None and (build / "started").exists():
            job.state, job.started_s = "compiling", time.monotonic()
        time.sleep(0.1)
    if lib.exists():
        return True, ""
    err = lib.with_suffix(".err")
    return False, err.read_text() if err.exists() else f"compiling {job.name} ended with code {child.returncode}"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _sweep(builds: Path) -> None:
    """Remove the build folders of compiles that were killed (their child is gone)."""
    if not builds.is_dir():
        return
    for d in builds.iterdir():
        try:
            pid = int((d / "pid").read_text())
        except (OSError, ValueError):
            if time.time() - d.stat().st_mtime > 60:  # never started
                shutil.rmtree(d, ignore_errors=True)
            continue
        if not _alive(pid):
            shutil.rmtree(d, ignore_errors=True)


def _known_library(f: ca.Function) -> tuple[Path, Path] | None:
    """(index entry, library) of ``f`` by a hash of its serialised form, if generated before.

    Generating the C only to hash it costs seconds a run for the large functions (6 MB of C
    for the tip follower's); serialising the Function costs about a third of that. The index
    (``index/<name>_<hash>`` in the cache: the library's file name) maps the one to the other;
    the library is still named after its C, so a changed code generator compiles anew.
    Returns None when the Function cannot be serialised (the C is generated then).
    """
    try:
        blob = f.serialize()
    except RuntimeError:
        return None
    digest = hashlib.sha256((blob + ca.CasadiMeta.version()).encode()).hexdigest()[:16]
    entry = cache_dir() / "index" / f"{f.name()}_{digest}"
    try:
        return entry, cache_dir() / entry.read_text().strip()
    except (OSError, ValueError):
        return entry, entry.with_suffix(".missing")  # no entry yet: a path that does not exist


def _remember_library(entry: Path, lib: Path) -> None:
    """Write the index entry ``entry`` -> ``lib`` (atomically; a failure only costs the next run a generate)."""
    with contextlib.suppress(OSError):
        entry.parent.mkdir(parents=True, exist_ok=True)
        tmp = entry.with_name(f"{entry.name}.{os.getpid()}.tmp")
        tmp.write_text(lib.name)
        os.replace(tmp, entry)


def jobs() -> list[CompileJob]:
    """This process's compiles (copies), in the order they were asked for."""
    return _SCHED.snapshot()


def builds_elsewhere() -> list[tuple[str, str, float | None]]:
    """Compiles other processes run in this cache now: (function, program, UNIX time it started or None while waiting)."""
    builds = cache_dir() / ".build"
    out: list[tuple[str, str, float | None]] = []
    if not builds.is_dir():
        return out
    mine = f".{os.getpid()}"
    for d in builds.iterdir():
        if d.name.endswith(mine):
            continue
        try:
            spec = json.loads((d / "job.json").read_text())
            pid = int((d / "pid").read_text())
        except (OSError, ValueError):
            continue
        if not _alive(pid):
            continue
        started = d / "started"
        try:
            t0: float | None = float(started.read_text()) if started.exists() else None
        except (OSError, ValueError):
            t0 = None
        out.append((str(spec.get("name", d.name)), str(spec.get("owner", "?")), t0))
    return sorted(out)


def wait(timeout_s: float | None = None) -> bool:
    """Wait until this process's compiles have ended (and its evaluators switched); False on timeout."""
    return _SCHED.wait(None, timeout_s)


def compile_function(f: ca.Function, opt: str = "auto") -> Path:
    """Generate C for ``f``, compile it (once) and return the library's path; waits for the compile.

    Processes that need the same library at once wait for the first one's compile (a file
    lock next to the library) instead of all compiling it.

    Args:
        f: the function (made dense).
        opt: gcc optimisation flag, or ``auto`` (-O2, or -O1 for large sources).

    Raises:
        RuntimeError: no C compiler, or the compile failed.
    """
    f = _dense(f)
    code = _generate(f)
    lib, opt = _library(f.name(), code, opt)
    if lib.exists():
        return lib
    cc = _compiler()
    if cc is None:
        raise RuntimeError("no C compiler found (set CC)")
    job = _SCHED.submit(f.name(), code, opt, lib, cc, None)
    _SCHED.wait([job], None)
    if job.state != "done":
        raise RuntimeError(job.error or f"compiling {f.name()} failed")
    return lib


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


class Evaluator:
    """Evaluates a CasADi Function from Python: its compiled library once that is loaded, CasADi's
    virtual machine until then (no compiler, compiling off, or the compile still running).

    Called like :class:`Compiled`: inputs flattened column-major or in their shapes, outputs
    as numpy arrays of the Function's output shapes (fresh arrays). Both ways give the same
    values bit for bit. Not for concurrent calls from several threads (one set of buffers).
    """

    def __init__(self, f: ca.Function) -> None:
        self.function = _dense(f)
        self.compiled: Compiled | None = None
        self.job: CompileJob | None = None
        self._in_shapes = [self.function.size_in(i) for i in range(self.function.n_in())]

    @property
    def name(self) -> str:
        """The function's name."""
        return str(self.function.name())

    def load(self, lib: Path) -> None:
        """Switch to the compiled library ``lib`` (from any thread; the next call uses it)."""
        self.compiled = Compiled(self.function, lib)

    def __call__(self, *args: Any) -> list[np.ndarray]:
        c = self.compiled
        if c is not None:
            return c(*args)
        ins = [ca.DM(np.asarray(a, dtype=float).reshape(r, cc)) for a, (r, cc) in zip(args, self._in_shapes, strict=True)]
        return [o.full() for o in self.function.call(ins)]


def evaluator(f: ca.Function) -> Evaluator:
    """An :class:`Evaluator` of ``f``: compiled from the cache, else compiling as ``ONWING_COMPILE`` says."""
    ev = Evaluator(f)
    mode = compile_mode()
    if mode == "off":
        return ev
    cc = _compiler()
    known = _known_library(ev.function)
    if known is not None and known[1].exists():
        try:
            ev.load(known[1])
            return ev
        except OSError:  # a damaged library: compile it again
            known[1].unlink(missing_ok=True)
    code = _generate(ev.function)
    lib, opt = _library(ev.name, code, "auto")
    if known is not None:
        _remember_library(known[0], lib)
    if lib.exists():
        try:
            ev.load(lib)
            return ev
        except OSError:  # a damaged library: compile it again
            lib.unlink(missing_ok=True)
    if cc is None:
        return ev
    ev.job = _SCHED.submit(ev.name, code, opt, lib, cc, ev.load)
    if mode == "wait":
        _SCHED.wait([ev.job], None)
    return ev
