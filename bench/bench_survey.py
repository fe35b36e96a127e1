"""Benchmark of a 36-blade survey without repairs: the turning tool, the cameras' frames and the measurement.

Run: ``python bench/bench_survey.py [--blades N]`` (about a minute on 2 cores). The ``survey``
skill runs on the in-process simulated pack (``tests.support.fakes.SimFakeLink``) with the
simulated turning tool (``hw_sim.turning_tool``) stepped by its clock at 25 Hz, as in lockstep: every
blade is turned to the cameras at 30 deg/s, both frames are rendered and the edge measured in
the world turned to the tool's angle (a measurement's wall time is one tick of mission time, as
the executive's lockstep executor makes it). The cameras are held 15 mm in front of blade 00's
leading edge at 60 % span, looking along the engine axis (the stand-off of the shipped
navigation path, without navigating there). The world is the mock-up with defects placed in
view on more blades (:data:`PLACED`); the bench prints the defects found against those placed,
depth and length errors, false positives on the clean blades, and the mission and wall time.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import yaml

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from skills.behaviours.classify import BladeLimits, classify_entry  # noqa: E402
from skills.behaviours.motion import FEED_KEY, Q_KEY  # noqa: E402
from skills.behaviours.survey import Survey  # noqa: E402
from skills.models.arm import Arm  # noqa: E402
from skills.world import load_world  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
WORLD = REPO / "missions" / "worlds" / "trent_ipc_mockup.yaml"
#: defects placed besides the mock-up's notch on ipc_r1/00 (0.8 mm deep, 3 mm wide, u, 60 % span)
PLACED = [
    {"blade": "ipc_r1/05", "kind": "notch", "span_position": 0.6, "width_mm": 1.5, "depth_mm": 0.3, "shape": "v"},
    {"blade": "ipc_r1/11", "kind": "notch", "span_position": 0.62, "width_mm": 2.5, "depth_mm": 0.5, "shape": "u"},
    {"blade": "ipc_r1/17", "kind": "notch", "span_position": 0.58, "width_mm": 4.0, "depth_mm": 1.0, "shape": "v"},
    {"blade": "ipc_r1/23", "kind": "notch", "span_position": 0.6, "width_mm": 5.0, "depth_mm": 1.6, "shape": "u"},
    {"blade": "ipc_r1/29", "kind": "notch", "span_position": 0.6, "width_mm": 1.0, "depth_mm": 0.2, "shape": "v"},
]
LIMITS = BladeLimits(0.25, 3.0, 1.5, 10.0, 0.1, 0.9)  # the survey mission's placeholders


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--blades", type=int, default=36, help="blades to survey (default: the whole stage, 36)")
    args = ap.parse_args()
    from tests.support.fakes import FakeClock, FakeEvents, SimFakeLink
    from tests.support.recordings import tcp_at_notch
    from tests.support.skill_env import bb_client
    from tests.support.turning import attach_turning

    doc = yaml.safe_load(WORLD.read_text())
    doc["defects"] = doc["defects"] + PLACED
    with tempfile.TemporaryDirectory() as d:
        wf = Path(d) / "world.yaml"
        wf.write_text(yaml.safe_dump(doc, sort_keys=False))
        world = load_world(wf)
    arm = Arm.default()
    pose = tcp_at_notch(load_world(WORLD), 15.0)

    class ParkedLink(SimFakeLink):
        """The simulated pack with the cameras parked at the stand-off."""

        def tcp_pose(self):  # noqa: ANN202 - the fake's own signature
            return pose

    link = ParkedLink(arm, world)
    tl = attach_turning(link)
    clock = FakeClock(0.04)
    sk = Survey("survey", count=args.blades, speed_deg_s=30.0)
    sk.setup(link=link, clock=clock, events=FakeEvents(), arm=arm, world=world, executor=None, turning=tl)
    bb = bb_client(Q_KEY, FEED_KEY, "survey")
    bb.set(Q_KEY, arm.zero_q())
    bb.set(FEED_KEY, 0.0)  # the model arm at the guide exit: clear of the stage (the interlock)
    wall0, cpu0 = time.monotonic(), time.process_time()
    import py_trees

    while True:
        sk.tick_once()
        if sk.status != py_trees.common.Status.RUNNING:
            break
        link.advance(clock.tick_period_s)
        clock.t += clock.tick_period_s
    wall, cpu = time.monotonic() - wall0, time.process_time() - cpu0
    if sk.status != py_trees.common.Status.SUCCESS:
        print(f"survey failed: {sk.failure_reason}")
        return 1
    sv = bb.get("survey")
    truth = {d.blade: d for d in world.defects}
    found = [e for e in sv["blades"] if e["kind"] is not None]
    placed_in = [b for b in truth if int(b.split("/")[1]) < args.blades]
    hits = [e for e in found if e["blade"] in truth]
    fps = [e for e in found if e["blade"] not in truth]
    print(f"{sv['n_blades']} blades surveyed in {sv['time_s']:.1f} s of mission time, {wall:.1f} s wall, {cpu:.1f} s CPU")
    print(
        f"defects found {len(hits)} of {len(placed_in)} placed; false positives {len(fps)} on {sv['n_blades'] - len(placed_in)} clean blades"
    )
    print(f"{'blade':<10} {'placed':<22} {'measured':<30} {'depth err':>9} {'length err':>10}  decision")
    for b in placed_in:
        t = truth[b]
        e = next(x for x in sv["blades"] if x["blade"] == b)
        placed = f"{t.shape} {t.depth_mm:.2f} x {t.width_mm:.1f} mm @{t.span_position:.2f}"
        if e["kind"] is None:
            print(f"{b:<10} {placed:<22} {'not found':<30}")
            continue
        meas = f"{e['depth_mm']:.3f} +- {e['uncertainty_mm']:.3f} x {e['length_mm']:.2f} @{e['span_position']:.2f}"
        dec, _ = classify_entry(e, LIMITS)
        print(f"{b:<10} {placed:<22} {meas:<30} {e['depth_mm'] - t.depth_mm:>+9.3f} {e['length_mm'] - t.width_mm:>+10.3f}  {dec}")
    for e in fps:
        print(f"false positive: {e['blade']} {e['depth_mm']:.3f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
