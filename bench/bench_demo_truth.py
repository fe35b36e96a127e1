"""The demo mission on a simulated arm, in process: the executive's figures beside the simulator's truth.

``onwing run MISSION --as-built SPEC`` runs the same mission against the simulated pack over
Zenoh; this runs it against the same pack in process (``tests.support.fakes.PackSimLink``: the
pack's own arm, physics, state machine and protocol encoding, without the transport), so the
figures do not depend on the machine's load (a loaded machine can stall a subscriber long enough
for the safety layer to halt a lockstep run on stale telemetry). The robot file is the
mission's own (the uncalibrated nominal file unless told otherwise).

    python bench/bench_demo_truth.py [--as-built nominal|SEED|FILE ...] [--mission FILE] [--robot FILE]

Prints, per arm: the outcome, the navigation's figures (the executive's max drift; the truth's
max drift, tip error on arrival and after the camera correction), the inspection's notch, and
the blend (verify_blend's error against the plan; the truth's, from the blade's true profile).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import py_trees  # noqa: E402

from executive.clock import MissionClock  # noqa: E402
from executive.mission import load_mission  # noqa: E402
from executive.runner import Executive  # noqa: E402
from executive.tree import build_tree  # noqa: E402
from hw_sim import as_built as AB  # noqa: E402
from skills.models.arm import Arm  # noqa: E402
from tests.support.fakes import PackSimLink, lockstep_executor  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DEFAULT_MISSION = REPO / "missions" / "ipc_stage1_inspect_and_blend.yaml"


def _f(d: Any, key: str) -> str:
    v = d.get(key) if isinstance(d, dict) else None
    return "-" if not isinstance(v, int | float) else f"{float(v):.4f}"


def run(mission: Path, spec: str, robot: Path | None) -> dict[str, Any]:
    """Run ``mission`` on the arm ``spec`` (``nominal``, a seed or a file); the figures."""
    py_trees.blackboard.Blackboard.storage.clear()
    m = load_mission(mission)
    arm = Arm.load(robot) if robot is not None else m.arm
    root = build_tree(m.root)
    link = PackSimLink(arm, m.world, AB.resolve(spec, arm))
    clock = MissionClock("lockstep", m.tick_hz, source=lambda: link.t)
    ex = Executive(root, link, clock, arm=arm, world=m.world, blackboard=dict(m.blackboard), heartbeat_s=None)
    lockstep_executor(ex, link)
    wall0 = time.monotonic()
    res = ex.run(max_ticks=400_000)
    S = py_trees.blackboard.Blackboard.storage
    truth = ex.truth.results()
    return {
        "spec": spec,
        "outcome": res.outcome,
        "reason": res.reason,
        "wall_s": time.monotonic() - wall0,
        "navigation": dict(S.get("/navigation") or {}),
        "defect": dict(S.get("/defect") or {}),
        "blend_check": dict(S.get("/blend_check") or {}),
        "truth_navigation": dict(truth.get("truth_navigation") or {}),
        "truth_blend": dict(truth.get("truth_blend") or {}),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--as-built", nargs="+", default=["nominal", "0", "11", "12"], help="arms: nominal, seeds or files")
    ap.add_argument("--mission", type=Path, default=DEFAULT_MISSION)
    ap.add_argument("--robot", type=Path, default=None, help="robot file for the controller (default: the mission's)")
    args = ap.parse_args()
    for spec in args.as_built:
        r = run(args.mission, spec, args.robot)
        nav, tn, tb, bc, d = r["navigation"], r["truth_navigation"], r["truth_blend"], r["blend_check"], r["defect"]
        print(f"--as-built {spec}: {r['outcome']} ({r['wall_s']:.0f} s wall){': ' + r['reason'] if r['reason'] else ''}")
        print(
            f"  navigation  model max drift {_f(nav, 'max_drift_mm')} mm; truth: max drift {_f(tn, 'max_drift_mm')} mm, "
            f"tip error on arrival {_f(tn, 'tip_error_arrival_mm')} mm, after the camera correction {_f(tn, 'tip_error_mm')} mm "
            f"(cameras: {_f(nav, 'arrival_error_mm')} -> {_f(nav, 'arrival_corrected_mm')} mm)"
        )
        print(f"  notch       {_f(d, 'depth_mm')} mm deep, {_f(d, 'length_mm')} mm long")
        print(f"  blend       verify {_f(bc, 'error_vs_plan_mm')} mm from the plan; truth {_f(tb, 'error_mm')} mm from the plan")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
