"""The compiled-code cache: the virtual machine until the library lands, then the library, same values."""

from __future__ import annotations

import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from skills.models import cables, codegen
from skills.models.arm import Arm


def _small(name: str) -> ca.Function:
    """A small Function with the operations the models use (trig, sqrt, division, matrix out)."""
    x = ca.SX.sym("x", 3)
    y = ca.SX.sym("y", 2, 2)
    r = ca.sqrt(x[0] ** 2 + x[1] ** 2 + 1e-9)
    out = ca.vertcat(ca.sin(x[0]) * ca.cos(x[1]) / (1.0 + r), ca.atan2(x[1], x[2] + 2.0), ca.tanh(x[2]))
    return ca.Function(name, [x, y], [out, ca.mtimes(y, y.T) * r])


@pytest.fixture
def empty_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    cache = tmp_path / "cache"
    monkeypatch.setenv("ONWING_CACHE", str(cache))
    monkeypatch.delenv("ONWING_NO_COMPILE", raising=False)
    return cache


def _args(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    return rng.normal(size=3), rng.normal(size=(2, 2))


def test_background_starts_on_the_vm_and_switches_to_the_library(empty_cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """On an empty cache the evaluator answers at once (VM), and after the compile from the library, bit for bit."""
    monkeypatch.setenv("ONWING_COMPILE", "background")
    ev = codegen.evaluator(_small("cg_bg"))
    assert ev.job is not None and ev.compiled is None
    rng = np.random.default_rng(1)
    cases = [_args(rng) for _ in range(20)]
    vm = [ev(*a) for a in cases]
    assert codegen.wait(timeout_s=300), "the compile did not end in 300 s"
    assert ev.compiled is not None, [j.error for j in codegen.jobs() if j.name == "cg_bg"]
    assert list(empty_cache.glob("cg_bg_*.so"))
    for a, before in zip(cases, vm, strict=True):
        for v, c in zip(before, ev(*a), strict=True):
            assert np.array_equal(v, c), (v, c)
    done = [j for j in codegen.jobs() if j.name == "cg_bg"]
    assert done and done[-1].state == "done" and done[-1].finished_s is not None
    assert not list((empty_cache / ".build").glob("*")), "the build folder was not removed"


def test_a_cached_library_loads_at_once(empty_cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Once compiled, a new evaluator of the same Function is compiled from the start and compiles nothing."""
    monkeypatch.setenv("ONWING_COMPILE", "wait")
    first = codegen.evaluator(_small("cg_cached"))
    assert first.compiled is not None
    assert len(list((empty_cache / "index").glob("cg_cached_*"))) == 1

    def no_generate(f: ca.Function) -> str:
        raise AssertionError("the C was generated again for a cached function")

    monkeypatch.setattr(codegen, "_generate", no_generate)
    second = codegen.evaluator(_small("cg_cached"))
    assert second.compiled is not None and second.job is None
    assert second.compiled.path == first.compiled.path


def test_an_index_entry_without_its_library_compiles_again(empty_cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A library removed from the cache (its index entry left) is generated and compiled again."""
    monkeypatch.setenv("ONWING_COMPILE", "wait")
    first = codegen.evaluator(_small("cg_gone"))
    assert first.compiled is not None
    first.compiled.path.unlink()
    again = codegen.evaluator(_small("cg_gone"))
    assert again.compiled is not None and again.job is not None and again.compiled.path.exists()


def test_off_keeps_the_vm(empty_cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``ONWING_COMPILE=off`` compiles nothing and evaluates on the VM."""
    monkeypatch.setenv("ONWING_COMPILE", "off")
    ev = codegen.evaluator(_small("cg_off"))
    assert ev.compiled is None and ev.job is None
    (out, m) = ev(np.array([0.1, 0.2, 0.3]), np.eye(2))
    assert out.shape == (3, 1) and m.shape == (2, 2)
    assert not list(empty_cache.glob("*.so"))


def test_a_bad_mode_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ONWING_COMPILE", "sometimes")
    with pytest.raises(ValueError, match="ONWING_COMPILE='sometimes'.*background"):
        codegen.compile_mode()


def test_a_failed_compile_stays_on_the_vm(empty_cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A compiler that fails leaves the evaluator on the VM, still answering, with the reason kept."""
    monkeypatch.setenv("ONWING_COMPILE", "wait")
    monkeypatch.setenv("CC", "false")
    ev = codegen.evaluator(_small("cg_fail"))
    assert ev.compiled is None
    job = [j for j in codegen.jobs() if j.name == "cg_fail"][-1]
    assert job.state == "failed" and "cg_fail" in job.error
    (out, _m) = ev(np.array([0.1, 0.2, 0.3]), np.eye(2))
    assert np.all(np.isfinite(out))


def test_a_model_function_is_the_same_on_the_vm_and_compiled() -> None:
    """The spool model (shared cache, compiled by the warm-up): VM and library agree bit for bit."""
    arm = Arm.default()
    ev = codegen.evaluator(cables.spool_function(arm))
    if ev.compiled is None:
        assert codegen.wait(timeout_s=600)
    assert ev.compiled is not None
    rng = np.random.default_rng(7)
    for _ in range(10):
        q = rng.uniform(-0.3, 0.3, size=(arm.n_sections, 2)).reshape(-1)
        lib = ev.compiled(q)
        vm = [o.full() for o in ev.function.call([ca.DM(q)])]
        for a, b in zip(lib, vm, strict=True):
            assert np.array_equal(a, b)


def test_compiles_are_listed_while_they_run(empty_cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """:func:`codegen.jobs` reports a compile (name, size, flag) from the moment it is asked for."""
    monkeypatch.setenv("ONWING_COMPILE", "background")
    t0 = time.monotonic()
    codegen.evaluator(_small("cg_listed"))
    job = [j for j in codegen.jobs() if j.name == "cg_listed"][-1]
    assert job.source_bytes > 0 and job.opt == "-O2" and job.queued_s >= t0 - 1.0
    assert codegen.wait(timeout_s=300)
    job = [j for j in codegen.jobs() if j.name == "cg_listed"][-1]
    assert job.state == "done" and job.started_s is not None and job.finished_s is not None


def test_compiles_still_queued_at_exit_are_started_and_cached(empty_cache: Path) -> None:
    """A process that exits with compiles queued (one slot: the second waits) leaves both libraries in the cache."""
    import os
    import subprocess
    import sys

    script = (
        "import casadi as ca\n"
        "from skills.models import codegen\n"
        "x = ca.SX.sym('x', 3)\n"
        "for i in range(3):\n"
        "    codegen.evaluator(ca.Function(f'cg_exit{i}', [x], [ca.sin(x) * (i + 1)]))\n"
        "assert len(codegen.jobs()) == 3\n"
    )
    env = dict(os.environ, ONWING_CACHE=str(empty_cache), ONWING_COMPILE="background", ONWING_COMPILE_JOBS="1")
    subprocess.run([sys.executable, "-c", script], env=env, check=True, timeout=120)
    end = time.monotonic() + 300
    while time.monotonic() < end and len(list(empty_cache.glob("cg_exit*.so"))) < 3:
        time.sleep(0.2)
    assert sorted(p.name.split("_")[1] for p in empty_cache.glob("cg_exit*.so")) == ["exit0", "exit1", "exit2"]
    import psutil

    def children() -> list[psutil.Process]:
        out = []
        for p in psutil.process_iter(["cmdline"]):
            if any(str(empty_cache) in a for a in p.info["cmdline"] or []):
                out.append(p)
        return out

    psutil.wait_procs(children(), timeout=60)  # each child exits just after publishing
    assert not children()
