"""Navigation on as-built arms: the true drift of tip-following, open loop, against the model's own.

The controller plans tip-following along a path with its model (``skills.solvers.tip_follower``)
and commands each step's spools through the insertion model (``skills.models.insertion``: the
coil's bend behind the exit, the arm's weight). Here each commanded step is applied to an as-built
arm's physics (``hw_sim.arm_physics``, statically: the equilibrium at each step's spools and feed)
and the drift of its TRUE backbone from the path is measured the way tip-following measures its
own (``drift_mm``), with the tip's true error at the end of the path. No pack process, no
executive: the figure isolates what the arm as built does with the controller's open-loop
commands.

    python bench/bench_as_built.py [--seeds 0,1,2] [--path FILE] [--robot FILE]

Prints, per arm: the model's max drift (what the controller believes), the true max drift, the
true tip error at the end, and the largest cable tension on the way.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hw_sim import as_built as AB  # noqa: E402
from hw_sim.arm_physics import ArmPhysics  # noqa: E402
from skills.models import drum, insertion  # noqa: E402
from skills.models.arm import Arm  # noqa: E402
from skills.models.paths import load_path  # noqa: E402
from skills.solvers.tip_follower import TipFollower, drift_mm  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DEFAULT_PATH = REPO / "missions" / "paths" / "trent_xwb_ipc_stage1.yaml"


def true_navigation(arm: Arm, ab: AB.AsBuilt, steps: list, path_pts: np.ndarray) -> dict[str, float]:
    """Apply the plan's steps to the as-built arm; the true drift along the way and the tip error at the end."""
    ph = ArmPhysics(arm, ab)
    L = arm.total_length_mm
    ph.home(L, insertion.spools_for(arm, arm.zero_q(), L, weight=False))
    worst, tension = 0.0, 0.0
    st = None
    for s in steps:
        feed = float(s.insertion_mm)
        st = ph.solve(insertion.spools_for(arm, np.asarray(s.q), feed), feed)
        sel = path_pts[: max(2, int(np.searchsorted(np.cumsum(np.r_[0, np.linalg.norm(np.diff(path_pts, axis=0), axis=1)]), feed)) + 1)]
        out = st.backbone_mm[st.backbone_mm[:, 0] >= 0.0]
        if len(out) >= 2:
            d, _ = drift_mm(sel, out)
            worst = max(worst, float(d))
        tension = max(tension, float(st.tension_n.max()))
    assert st is not None
    tip_err = float(
        np.linalg.norm(st.tip_pose[:3, 3] - insertion.placed_shape(arm, np.asarray(steps[-1].q), steps[-1].insertion_mm).tip_pose[:3, 3])
    )
    return {"true_max_drift_mm": worst, "true_tip_error_mm": tip_err, "max_tension_n": tension}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", default="0,1,2", help="as-built seeds, comma-separated; 'physics' for the robot file's values")
    ap.add_argument("--path", type=Path, default=DEFAULT_PATH)
    ap.add_argument("--robot", type=Path, default=None)
    ap.add_argument("--step-mm", type=float, default=4.0)
    args = ap.parse_args()
    arm = Arm.load(args.robot) if args.robot else Arm.default()
    spec = load_path(args.path)
    pts = spec.points_mm(1.0)
    t0 = time.process_time()
    tf = TipFollower(arm, args.step_mm, exit_transform=lambda f: drum.exit_transform(arm, f))
    steps = tf.plan(spec, arm.zero_q(), 0.0)
    if not steps[-1].ok:
        print(f"the path cannot be followed: {steps[-1].reason}")
        return 1
    model_drift = max(float(s.drift_mm) for s in steps)
    print(
        f"{args.path.name}: {len(steps)} steps of {args.step_mm:g} mm planned in {time.process_time() - t0:.1f} s CPU; model max drift {model_drift:.2f} mm"
    )
    for seed in [s.strip() for s in args.seeds.split(",") if s.strip()]:
        ab = AB.nominal(arm) if seed == "physics" else AB.draw(arm, int(seed))
        c0 = time.process_time()
        r = true_navigation(arm, ab, steps, pts)
        print(
            f"  as-built {seed:>7s}: true max drift {r['true_max_drift_mm']:6.2f} mm, true tip error at the end "
            f"{r['true_tip_error_mm']:6.2f} mm, max tension {r['max_tension_n']:5.1f} N  ({time.process_time() - c0:.1f} s CPU)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
