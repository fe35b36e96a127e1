"""The simulated pack's environment: the engine mock-up as ground truth.

:class:`SimEnvironment` gives the pack what the real engine would: what the tip cameras see
(:meth:`~SimEnvironment.capture` -> ``skills.pack.protocol.CameraFrame``), the blade material the
spinning cutter removes (:meth:`~SimEnvironment.step`), the blades' leading-edge profiles
(:meth:`~SimEnvironment.profile`) and the arm's clearance and contacts
(:meth:`~SimEnvironment.clearance`). All poses are in the arm's base frame, lengths in mm.

A turning tool (``hw_sim.turning_tool``) turns a rotor stage with :meth:`~SimEnvironment.set_rotor`:
the world's blades of that row move (``skills.world.rotor.turned``) and the cameras, clearance and
material follow; the cuts made so far stay on their blades.
"""

from __future__ import annotations

import numpy as np

from skills.models.arm import Arm
from skills.pack.protocol import SCHEMA, CameraFrame
from skills.world.cameras import CAMERA_NAMES, Renderer
from skills.world.clearance import Clearance, ClearanceResult
from skills.world.material import BladeMaterial
from skills.world.model import World
from skills.world.rotor import turned

__all__ = ["SimEnvironment", "CAMERA_NAMES"]

_MIN_CUTTING_RPM = 100.0  # below this the spindle is taken as stopped


class SimEnvironment:
    """Ground truth of the world for the simulated pack.

    Args:
        world: the mock-up.
        arm: the robot (camera block, cutter diameter, section radii).
        noise_dn: camera noise, grey levels.
    """

    def __init__(self, world: World, arm: Arm, noise_dn: float = 1.0) -> None:
        self.world = world
        self.built_world = world  # as the world file builds it, before any turn
        self.rotor_rad: dict[str, float] = {}
        self.arm = arm
        self.cutter_radius_mm = 0.5 * arm.end_effector.cutter_diameter_mm
        self._renderer: Renderer | None = None
        self._noise = float(noise_dn)
        self._clearance = Clearance(world, arm)
        self.materials: dict[str, BladeMaterial] = {d.blade: BladeMaterial(world, d.blade) for d in world.defects}
        self._last_tcp: np.ndarray | None = None
        self.removed_mm = 0.0

    @property
    def renderer(self) -> Renderer:
        """The camera renderer (built on first use: the scene takes about a second)."""
        if self._renderer is None:
            self._renderer = Renderer(self.world, self.arm.end_effector.cameras, noise_dn=self._noise)
        return self._renderer

    # ------------------------------------------------------------------ rotor
    def set_rotor(self, stage: str, angle_rad: float) -> None:
        """Put the blades of rotor stage ``stage`` at ``angle_rad`` from where the world file
        builds them (about the engine's +X axis): the cameras, clearance and material follow."""
        a = float(angle_rad)
        before = self.rotor_rad.get(stage, 0.0)
        if before == a:
            return
        self.rotor_rad[stage] = a
        w = self.built_world
        for name, ang in self.rotor_rad.items():
            w = turned(w, name, ang)
        self.world = w
        self._clearance = Clearance(w, self.arm)
        for mat in self.materials.values():
            mat.world = w
        if self._renderer is not None:  # the blades' triangles turned with the rotor (not meshed again)
            self._renderer.turn_row(w, stage, a - before)

    # ------------------------------------------------------------------ cameras
    def capture(self, camera_name: str, tcp_pose_base: np.ndarray, sim_time_s: float) -> CameraFrame:
        """What one tip camera sees at a TCP pose (base frame, 4x4).

        Raises:
            KeyError: an unknown camera (the names are ``left`` and ``right``).
        """
        seed = int(round(float(sim_time_s) * 1000.0)) * 2 + (1 if camera_name == "right" else 0)
        img, pose = self.renderer.capture(camera_name, np.asarray(tcp_pose_base, dtype=float), self.materials, seed=seed)
        K = self.renderer.K
        return CameraFrame(
            schema=SCHEMA,
            camera=camera_name,
            sim_time_s=float(sim_time_s),
            width=K.width,
            height=K.height,
            pixels=img.tobytes(),
            pose=[float(v) for v in pose.reshape(-1)],
            fx=K.fx,
            fy=K.fy,
            cx=K.cx,
            cy=K.cy,
        )

    # ------------------------------------------------------------------ cutting
    def step(self, tcp_pose_base: np.ndarray, spindle_rpm: float, dt_s: float) -> float:
        """Advance the cutter to a TCP pose; with the spindle running, remove the material the
        ball cutter passes through on the way from the previous pose.

        Returns:
            The largest depth increase on any blade in this step, mm.
        """
        if dt_s < 0:
            raise ValueError(f"dt_s = {dt_s} must not be negative")
        p = np.asarray(tcp_pose_base, dtype=float)[:3, 3]
        prev = self._last_tcp if self._last_tcp is not None else p
        self._last_tcp = p.copy()
        if abs(float(spindle_rpm)) < _MIN_CUTTING_RPM:
            return 0.0
        seg = np.vstack([prev, p])
        d, code = self._clearance.distances(seg)
        inc = 0.0
        for j in np.unique(code[d < self.cutter_radius_mm + 2.0]):
            if j < 0:
                continue
            blade = self._clearance.surface_name(int(j))
            mat = self.materials.get(blade)
            if mat is None:
                row, _k = self.world.blade(blade)
                w = float(self.world.point_to_blade_local(blade, self.world.to_engine(p.reshape(1, 3)))[0, 2])
                mat = BladeMaterial(self.world, blade, window_mm=(max(0.0, w - 6.0), min(row.span_mm, w + 6.0)))
                self.materials[blade] = mat
            inc = max(inc, mat.remove(seg, self.cutter_radius_mm, frame="base"))
        self.removed_mm = max(self.removed_mm, inc)
        return inc

    def restore_blades(self) -> int:
        """Put every blade's material back as the world file builds it (the cuts are forgotten);
        a simulator's reset between missions. Returns the number of blades restored."""
        for mat in self.materials.values():
            mat.restore()
        self.removed_mm = 0.0
        return len(self.materials)

    def profile(self, blade: str) -> tuple[np.ndarray, np.ndarray]:
        """A blade's leading-edge profile: (span stations mm from the hub, cut-back depth mm)."""
        mat = self.materials.get(blade)
        if mat is None:
            self.world.blade(blade)  # KeyError for an unknown blade
            mat = BladeMaterial(self.world, blade)
            self.materials[blade] = mat
        return mat.profile()

    # ------------------------------------------------------------------ clearance
    def clearance(self, backbone_mm: np.ndarray, radii_mm: np.ndarray | None = None) -> ClearanceResult:
        """The arm body's clearance per section and its contacts (section, surface)."""
        return self._clearance.check(backbone_mm, radii_mm)
