"""Compile every CasADi function onwing uses into the disk cache, before the tests run.

A fresh machine has no compiled code: the first test that builds a solver would pay its
compile (tens of seconds each on 2 cores) inside the test suite's time budget. CI runs this
first; it builds the same Functions the product builds, through their public constructors,
so the cache keys (hashes of the generated code) are exactly the ones the tests will ask for:
the models, the solvers (every machining orientation mode), and the simulated pack's truth
(``hw_sim``'s arm physics). The functions compile in parallel
(``skills.models.codegen``: one compile per core, in the background while this script goes on
building the next ones on CasADi's virtual machine); the script ends when every compile has.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np


def _models(arm: object) -> None:
    from skills.models import cables, kinematics, statics

    q = np.zeros((arm.n_sections, 2))  # type: ignore[attr-defined]
    q[-3:] = 0.2
    kinematics.forward_kinematics(arm, q)
    kinematics.tip_jacobian(arm, q)
    kinematics.tip_jacobian(arm, q, tcp=True)
    s = cables.spool_positions(arm, q)
    cables.q_from_spools(arm, s)
    cables.q_from_cable_lengths(arm, cables.cable_lengths(arm, q))
    statics.payload_sag_q(arm, q, 100.0)
    statics.cable_tensions_n(arm, q, s, 0.0)


def _solvers(arm: object) -> None:
    from skills.models import kinematics
    from skills.solvers.machining_ik import MachiningIK, line_path
    from skills.solvers.sbend import solve_sbend
    from skills.solvers.tip_follower import TipFollower

    q = np.zeros((arm.n_sections, 2))  # type: ignore[attr-defined]
    q[-3:] = 0.2
    solve_sbend(arm, 150.0, arm.zero_q())  # type: ignore[attr-defined]
    tcp = kinematics.forward_kinematics(arm, q).tcp_pose[:3, 3]
    for orientation in ("axis", "position", "frame"):
        MachiningIK(arm, q, orientation=orientation).track(line_path(tcp, tcp + np.array([0.0, 0.5, 0.0])))
    pts = np.stack([np.linspace(0.0, 20.0, 11), np.zeros(11), np.zeros(11)], axis=1)
    TipFollower(arm).plan(pts, arm.zero_q(), 0.0)  # type: ignore[attr-defined]


def _truth(arm: object) -> None:
    from hw_sim.arm_physics import ArmPhysics
    from hw_sim.as_built import nominal

    ArmPhysics(arm, nominal(arm))  # type: ignore[arg-type]


def main() -> None:
    os.environ.setdefault("ONWING_COMPILE", "background")
    os.environ.setdefault("ONWING_COMPILE_NICE", "0")  # the compiles are this job's foreground work
    t0 = time.perf_counter()
    from skills.models import codegen
    from skills.models.arm import Arm

    arm = Arm.default()
    _models(arm)
    _truth(arm)
    print(f"warm: models and the pack's truth {time.perf_counter() - t0:.1f} s", flush=True)
    _solvers(arm)
    print(f"warm: solvers {time.perf_counter() - t0:.1f} s", flush=True)
    codegen.wait()
    jobs = codegen.jobs()
    failed = [j for j in jobs if j.state == "failed"]
    print(f"warm: {len(jobs)} functions compiled, {time.perf_counter() - t0:.1f} s in all", flush=True)
    for j in failed:
        print(f"warm: compiling {j.name} failed: {j.error.strip()[:500]}", file=sys.stderr, flush=True)
    if failed:
        sys.exit(1)


if __name__ == "__main__":
    main()
