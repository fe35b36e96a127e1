"""Cost of recording one tick to Rerun, against the 20 ms tick period.

A realistic frame per tick, as ``onwing run`` logs it: begin_tick, telemetry (24 spools, 48
tensions, drum, spindle; the recorder estimates the shape from it: q_from_spools + FK, 481
points), the simulator's truth (481 points), five metrics, and the state of a ~20-node tree
(log on change: a node changes every few ticks). The periodic flush (every 0.1 s of wall time)
is included in the ticks it falls on. Prints the median and mean cost per tick, the 95th
percentile (flush ticks), the ratio of the mean to the tick period, and the same frame logged
naively (one ``rr.log`` per entity per tick) as a baseline measured in the same run.

Run: ``python bench/bench_recording.py [--ticks 1500]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np
import rerun as rr

from executive.recording import CABLES_ENTITY, SPOOLS_ENTITY, Recorder, section_path
from skills.models import cables, kinematics
from skills.models.arm import Arm
from skills.pack.protocol import SCHEMA, Telemetry, Truth

TICK_PERIOD_S = 0.020


def _frames(arm: Arm, n: int) -> list[tuple[np.ndarray, np.ndarray, Telemetry, Truth]]:
    rng = np.random.default_rng(1)
    out = []
    for i in range(n):
        q = 0.05 * np.sin(0.01 * i + np.arange(24)).reshape(12, 2)
        bb = kinematics.forward_kinematics(arm, q).backbone_mm
        spools = cables.spool_positions(arm, q).tolist()
        tel = Telemetry(
            schema=SCHEMA,
            seq=i,
            sim_time_s=i * TICK_PERIOD_S,
            state="ok",
            faults=[],
            spool_pos_mm=spools,
            spool_vel_mm_s=[0.0] * 24,
            spool_err_mm=[0.0] * 24,
            tension_n=(5 + rng.normal(size=48)).tolist(),
            drum_feed_mm=min(0.5 * i, arm.total_length_mm),
            drum_vel_mm_s=25.0,
            spindle_rpm=0.0,
            spindle_on=False,
            watchdog_ok=True,
            last_cmd_seq=i,
        )
        tru = Truth(
            schema=SCHEMA,
            seq=i,
            sim_time_s=i * TICK_PERIOD_S,
            q_rad=q.ravel().tolist(),
            backbone_mm=(bb + 0.3).ravel().tolist(),
            tip_pose=np.eye(4).ravel().tolist(),
            payload_g=0.0,
        )
        out.append((q, bb, tel, tru))
    return out


def _tree(i: int) -> tuple[dict[str, str], list[str], dict[str, str]]:
    names = [f"root/seq/step_{k:02d}" for k in range(19)]
    running = min(i // 40, 18)
    nodes = {"root": "RUNNING", "root/seq": "RUNNING"}
    for k, n in enumerate(names[:18]):
        nodes[n] = "SUCCESS" if k < running else ("RUNNING" if k == running else "INVALID")
    bb = {"insertion_mm": f"{0.5 * (i // 10):.1f}"}
    return nodes, ["root", "root/seq", names[running]], bb


def bench_recorder(arm: Arm, frames, folder: Path, channel_entities: bool = False) -> tuple[np.ndarray, np.ndarray]:
    rec = Recorder(folder / "bench.rrd", recording_name="bench", channel_entities=channel_entities)
    rec.log_static(arm, robot_text="bench", mission_text="bench")
    costs = []
    cpu = []
    flushed = []
    t_next = time.perf_counter()
    p0 = time.process_time()
    for i, (_q, _bb, tel, tru) in enumerate(frames):
        sent = rec._sent_tick
        c0 = time.thread_time()
        t0 = time.perf_counter()
        rec.begin_tick(i, i * TICK_PERIOD_S)
        flushed.append(rec._sent_tick != sent)
        rec.log_telemetry(tel)
        rec.log_truth(tru)  # the estimate comes from the telemetry (q_from_spools + FK), as in onwing run
        rec.log_metrics(drift_mm=0.1 * i, tip_error_mm=0.2, clearance_mm=3.0, insertion_mm=0.5 * i, solve_ms=1.0)
        rec.log_tree(*_tree(i))
        costs.append(time.perf_counter() - t0)
        cpu.append(time.thread_time() - c0)
        # pace like the tick loop so the 0.1 s flush falls every ~5 ticks
        t_next += TICK_PERIOD_S
        time.sleep(max(0.0, t_next - time.perf_counter()))
    t0 = time.perf_counter()
    rec.close()
    close_s = time.perf_counter() - t0
    proc_cpu = time.process_time() - p0  # every thread of the process, Rerun's own included
    c = np.array(cpu)
    print(
        f"  CPU of the tick thread per tick: median {np.median(c) * 1e6:.1f} us, mean {c.mean() * 1e6:.1f} us"
        f" ({c.mean() / TICK_PERIOD_S * 100:.2f} % of the tick period); whole process incl. Rerun's threads:"
        f" {proc_cpu / len(frames) * 1e6:.1f} us per tick ({proc_cpu / len(frames) / TICK_PERIOD_S * 100:.2f} %)"
    )
    print(f"  close (final flush, footer): {close_s * 1e3:.1f} ms")
    return np.array(costs), np.array(flushed)


def bench_naive(arm: Arm, frames, folder: Path) -> np.ndarray:
    """Baseline: the same entities (no shape estimate, no tree) with one rr.log per entity per tick."""
    s = rr.RecordingStream("onwing-bench", recording_id=uuid.uuid4())
    s.save(folder / "naive.rrd")
    idx, _ = kinematics.backbone_layout(arm)
    costs = []
    t_next = time.perf_counter()
    for i, (_q, bb, tel, tru) in enumerate(frames):
        t0 = time.perf_counter()
        s.set_time("tick", sequence=i)
        s.set_time("sim_time", duration=i * TICK_PERIOD_S)
        for k in range(12):
            s.log(section_path(k), rr.LineStrips3D([bb[max(40 * k, 0) : 40 * k + 41]]))
        s.log("world/truth/backbone", rr.LineStrips3D([np.asarray(tru.backbone_mm).reshape(-1, 3)]))
        s.log(SPOOLS_ENTITY, rr.Scalars(tel.spool_pos_mm))
        s.log(CABLES_ENTITY, rr.Scalars(tel.tension_n))
        s.log("pack/drum/feed_mm", rr.Scalars(tel.drum_feed_mm))
        s.log("pack/spindle/rpm", rr.Scalars(tel.spindle_rpm))
        for name in ("drift_mm", "tip_error_mm", "clearance_mm", "insertion_mm", "solve_ms"):
            s.log(f"metrics/{name}", rr.Scalars(1.0))
        costs.append(time.perf_counter() - t0)
        t_next += TICK_PERIOD_S
        time.sleep(max(0.0, t_next - time.perf_counter()))
    s.flush()
    s.disconnect()
    return np.array(costs)


def _report(name: str, c: np.ndarray) -> None:
    print(
        f"{name}: median {np.median(c) * 1e6:7.1f} us  mean {c.mean() * 1e6:7.1f} us  p95 {np.percentile(c, 95) * 1e6:7.1f} us"
        f"  max {c.max() * 1e3:6.2f} ms  mean/tick period {c.mean() / TICK_PERIOD_S * 100:5.2f} %"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=1500)
    args = ap.parse_args()
    arm = Arm.default()
    frames = _frames(arm, args.ticks)
    with tempfile.TemporaryDirectory() as d:
        folder = Path(d)
        print(f"{args.ticks} ticks at {TICK_PERIOD_S * 1e3:.0f} ms (481-point backbone, 24 spools, 48 tensions, 20-node tree)")
        for label, per_channel in (("Recorder          ", False), ("Recorder, 1 entity per spool/cable", True)):
            c, fl = bench_recorder(arm, frames, folder, channel_entities=per_channel)
            _report(label, c)
            print(
                f"  ticks without a flush: median {np.median(c[~fl]) * 1e6:.1f} us; ticks with the 0.1 s flush ({fl.mean() * 100:.0f} %):"
                f" median {np.median(c[fl]) * 1e3:.2f} ms = {np.median(c[fl]) / TICK_PERIOD_S * 100:.1f} % of that tick"
            )
            if not per_channel:
                size_mb = (folder / "bench.rrd").stat().st_size / 1e6
                base = c
        b = bench_naive(arm, frames, folder)
        _report("naive rr.log/tick ", b)
        print(f"Recorder mean / naive mean: {base.mean() / b.mean():.2f}")
        print(f"file size: {size_mb:.1f} MB for {args.ticks} ticks")


if __name__ == "__main__":
    main()
