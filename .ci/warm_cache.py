"""Compile every CasADi function onwing uses into the disk cache, before the tests run.

A fresh machine has no compiled code: the first test that builds a solver would pay its
compile (tens of seconds each on 2 cores) inside the test suite's time budget. CI runs this
first; it builds the same Functions the product builds, through their public constructors,
so the cache keys (hashes of the generated code) are exactly the ones the tests will ask for.
"""

from __future__ import annotations

import time

import numpy as np


def main() -> None:
    t0 = time.perf_counter()
    from skills.models import cables, kinematics, statics
    from skills.models.arm import Arm

    arm = Arm.default()
    q = np.zeros((arm.n_sections, 2))
    q[-3:] = 0.2
    kinematics.forward_kinematics(arm, q)
    kinematics.tip_jacobian(arm, q)
    kinematics.tip_jacobian(arm, q, tcp=True)
    s = cables.spool_positions(arm, q)
    cables.q_from_spools(arm, s)
    cables.q_from_cable_lengths(arm, cables.cable_lengths(arm, q))
    statics.payload_sag_q(arm, q, 100.0)
    statics.cable_tensions_n(arm, q, s, 0.0)
    print(f"warm: models {time.perf_counter() - t0:.1f} s", flush=True)

    from skills.solvers.machining_ik import MachiningIK, line_path
    from skills.solvers.sbend import solve_sbend
    from skills.solvers.tip_follower import TipFollower

    solve_sbend(arm, 150.0, arm.zero_q())
    ik = MachiningIK(arm, q)
    tcp = kinematics.forward_kinematics(arm, q).tcp_pose[:3, 3]
    ik.track(line_path(tcp, tcp + np.array([0.0, 0.5, 0.0])))
    pts = np.stack([np.linspace(0.0, 20.0, 11), np.zeros(11), np.zeros(11)], axis=1)
    TipFollower(arm).plan(pts, arm.zero_q(), 0.0)
    print(f"warm: solvers {time.perf_counter() - t0:.1f} s", flush=True)


if __name__ == "__main__":
    main()
