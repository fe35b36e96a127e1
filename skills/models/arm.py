"""The robot description: an immutable :class:`Arm` loaded from a robot file.

A robot file (``missions/robots/*.yaml``) describes the arm section by section (base first),
the spools, the drum, the cables, the end-effector and the payload model. Everything
downstream (kinematics, cables, statics, solvers, the simulator) reads the arm from here and
nowhere else. Internally every length is in mm and every angle in radians; the file uses
degrees where an operator writes angles, and says the unit in every field name.

A calibrated robot file (``onwing calibrate`` writes one) carries the identified values in the
design's own fields (section lengths, cable radii, the end-effector's mass, the coil, the
compliance) and what the design has no field for in a ``calibration:`` block
(:class:`Calibration`: each spool's zero and scale, each section's cable lever, the guide
exit's offset and angle, the guide, the drum's feed scale, each section's bend compliance), with the design's
values it replaced (``calibration.design``) so that :meth:`Arm.as_designed` gives the arm as
designed back. Without the block every model behaves exactly as for the design.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from skills.yamlio import Doc, FileError, load_yaml

__all__ = ["Arm", "Section", "Spool", "Drum", "Cable", "EndEffector", "Cameras", "Calibration", "DEFAULT_ROBOT"]


def _default_robot_path() -> Path:
    return Path(str(resources.files("missions") / "robots" / "slender_25dof.yaml"))


DEFAULT_ROBOT = _default_robot_path()


@dataclass(frozen=True)
class Section:
    """One articulated section (2 DoF) of ``n_segments`` twin-pivot segments.

    Each segment is: gap 1 (a compliant joint bending about the section's first axis,
    length ``joint_length_mm``), a disk, gap 2 (about the second axis), a disk.
    """

    index: int  # 0-based, base first
    stage: str  # base | middle | tip
    length_mm: float
    outer_diameter_mm: float
    n_segments: int
    joint_type: str  # rod | lamella
    joint_length_mm: float  # free length of one compliant joint (one gap)
    joint_thickness_mm: float  # lamella thickness, or rod diameter
    joint_width_mm: float  # lamella width, or rod diameter
    youngs_modulus_mpa: float  # elastic modulus of the joint material (buckling, eq. 22)
    disk_thickness_mm: float
    cable_radius_mm: float  # pitch-circle radius r at the section's tip disk
    cable_radius_step_mm: float  # dr per disk toward the base
    cable_angle_rad: float
    joint_limit_rad: float
    mass_g: float
    bending_modulus_mpa: float = 0.0  # effective (secant) modulus for bending stiffness; 0 = youngs_modulus_mpa

    @property
    def segment_length_mm(self) -> float:
        """Length of one segment (two gaps and two disks), mm."""
        return self.length_mm / self.n_segments

    @property
    def outer_radius_mm(self) -> float:
        """Outer radius of the section's disks, mm."""
        return 0.5 * self.outer_diameter_mm

    @property
    def joint_second_moment_mm4(self) -> float:
        """Area moment of inertia of one twin compliant joint (two rods or two lamellae), mm^4.

        Lamellae bend about their thin axis: I = w t^3 / 12 each; rods: I = pi d^4 / 64 each.
        """
        if self.joint_type == "rod":
            one = math.pi * self.joint_thickness_mm**4 / 64.0
        else:
            one = self.joint_width_mm * self.joint_thickness_mm**3 / 12.0
        return 2.0 * one

    @property
    def effective_bending_modulus_mpa(self) -> float:
        """Modulus used for the joints' bending stiffness, MPa (N/mm^2)."""
        return self.bending_modulus_mpa if self.bending_modulus_mpa > 0 else self.youngs_modulus_mpa

    @property
    def joint_stiffness_nmm_per_rad(self) -> float:
        """Bending stiffness of one joint (one gap), N*mm/rad: E_bending I / l_j."""
        return self.effective_bending_modulus_mpa * self.joint_second_moment_mm4 / self.joint_length_mm

    @property
    def section_stiffness_nmm_per_rad(self) -> float:
        """Stiffness k of the section about one axis (n joints in series), N*mm/rad."""
        return self.joint_stiffness_nmm_per_rad / self.n_segments


@dataclass(frozen=True)
class Spool:
    """A cable spool motor: one per pair of opposite cables."""

    radius_mm: float
    stroke_mm: float  # +- stroke of cable at the spool
    max_speed_mm_s: float
    max_accel_mm_s2: float
    encoder_resolution_mm: float
    following_error_limit_mm: float


@dataclass(frozen=True)
class Drum:
    """The drum that coils the arm and feeds it in and out."""

    coil_radius_mm: float
    helix_pitch_mm: float
    gear_ratio: float
    backlash_rad: float
    encoder_step_mm: float
    feed_speed_mm_s: float
    max_accel_mm_s2: float


@dataclass(frozen=True)
class Cable:
    """Actuation cables."""

    pretension_n: float
    tension_limit_n: float
    stiffness_n_per_mm: float


@dataclass(frozen=True)
class Cameras:
    """The stereo pair on the end-effector."""

    baseline_mm: float
    fov_rad: float
    width_px: int
    height_px: int


@dataclass(frozen=True)
class EndEffector:
    """The camera and machining end-effector at the tip."""

    mass_g: float
    length_mm: float
    cutter_diameter_mm: float
    spindle_max_rpm: float
    spindle_spinup_s: float
    cameras: Cameras


#: the design's fields a calibration may replace: (name in ``calibration.design``, what it is)
DESIGN_FIELDS = (
    ("section_length_mm", "each section's length, base first"),
    ("cable_radius_mm", "each section's cable pitch radius at its tip disk"),
    ("end_effector_mass_g", "the end-effector's mass"),
    ("coil_radius_mm", "the drum's coil radius"),
    ("helix_pitch_mm", "the drum's helix pitch"),
    ("compliance_scale", "payload.compliance_scale"),
)


@dataclass(frozen=True)
class Calibration:
    """What calibrating one arm identified that its design has no field for (``calibration:``).

    Every default is the identity: an arm without the block behaves exactly as designed.

    Attributes:
        spool_zero_mm: (2n,) per spool, the encoder reading at which the model's cable pull is
            zero (the homing's error); empty: zeros.
        spool_scale: (2n,) per spool, mm of cable pulled per mm the encoder reads; empty: ones.
        cable_lever_scale: (2n,) per section and axis (beta1, beta2), the gain of the spool map:
            every cable's lever across that section's joints (its holes' offsets toward the
            bend, ``skills.models.cables``) over the design's; empty: ones.
        exit_offset_mm: (dy, dz) of the guide exit's axis in the base frame.
        exit_angle_rad: (yaw, pitch) of the guide exit's axis (the file gives degrees).
        guide_length_mm: the guide's length from the drum's tangent point to the exit; 0: the
            design's default 2R (``skills.models.drum.guide_length_mm``).
        guide_play_mm: the arm's diametral play in the guide; negative: the design's default.
        drum_feed_scale: mm of arm fed per mm the drum's encoder reads.
        bend_compliance_scale: (n,) per section, how much the stretch of the cables holding its
            joints bent takes off a commanded bend (``skills.models.statics.deflection_q``);
            empty: zeros (the cables inextensible, as the design's spool map takes them).
        identified: when and how the values were identified (for people; not compared).
        design: the design's values the calibrated file replaced, as (name, value) pairs of
            :data:`DESIGN_FIELDS` (not compared; :meth:`Arm.as_designed` restores them).
    """

    spool_zero_mm: tuple[float, ...] = ()
    spool_scale: tuple[float, ...] = ()
    cable_lever_scale: tuple[float, ...] = ()
    exit_offset_mm: tuple[float, float] = (0.0, 0.0)
    exit_angle_rad: tuple[float, float] = (0.0, 0.0)
    guide_length_mm: float = 0.0
    guide_play_mm: float = -1.0
    drum_feed_scale: float = 1.0
    bend_compliance_scale: tuple[float, ...] = ()
    identified: str = field(default="", compare=False)
    design: tuple[tuple[str, Any], ...] = field(default=(), compare=False)

    @property
    def is_identity(self) -> bool:
        """True when nothing here changes any model (an uncalibrated arm)."""
        return self == Calibration()

    def spool_zeros(self, n_spools: int) -> np.ndarray:
        """The spools' zero readings (n_spools,), mm (zeros when not calibrated)."""
        return np.zeros(n_spools) if not self.spool_zero_mm else np.asarray(self.spool_zero_mm, dtype=float)

    def spool_scales(self, n_spools: int) -> np.ndarray:
        """The spools' scales (n_spools,), cable mm per encoder mm (ones when not calibrated)."""
        return np.ones(n_spools) if not self.spool_scale else np.asarray(self.spool_scale, dtype=float)

    def lever_scales(self, n_spools: int) -> np.ndarray:
        """The spool map's gain per section and axis (n_spools,) (ones when not calibrated)."""
        return np.ones(n_spools) if not self.cable_lever_scale else np.asarray(self.cable_lever_scale, dtype=float)

    def bend_compliances(self, n_sections: int) -> np.ndarray:
        """The sections' bend compliance scales (n_sections,) (zeros when not calibrated)."""
        return np.zeros(n_sections) if not self.bend_compliance_scale else np.asarray(self.bend_compliance_scale, dtype=float)

    @property
    def has_exit_misalignment(self) -> bool:
        """True when the exit's axis is offset or tilted."""
        return any(self.exit_offset_mm) or any(self.exit_angle_rad)


@dataclass(frozen=True)
class Arm:
    """An immutable description of the arm.

    Build it with :meth:`Arm.load` or :meth:`Arm.default`. Arrays are read-only.
    """

    name: str
    sections: tuple[Section, ...]
    spool: Spool
    drum: Drum
    cable: Cable
    end_effector: EndEffector
    payload_max_g: float
    compliance_scale: float
    source: str = field(default="", compare=False)
    calibration: Calibration = field(default_factory=Calibration)

    # ------------------------------------------------------------------ hashing
    @cached_property
    def _hash_value(self) -> int:
        return hash(tuple(getattr(self, f.name) for f in fields(self) if f.compare))

    def __hash__(self) -> int:
        """Hash of the compared fields, computed once (models cache per arm on every call)."""
        return self._hash_value

    # ------------------------------------------------------------------ derived
    @property
    def n_sections(self) -> int:
        """Number of sections (12)."""
        return len(self.sections)

    @property
    def n_dof(self) -> int:
        """Bending DoF (2 per section)."""
        return 2 * self.n_sections

    @cached_property
    def section_lengths_mm(self) -> np.ndarray:
        """Lengths of the sections, base first, mm (read-only)."""
        return _ro(np.array([s.length_mm for s in self.sections]))

    @cached_property
    def section_outer_radii_mm(self) -> np.ndarray:
        """Outer radii of the sections, base first, mm (read-only)."""
        return _ro(np.array([s.outer_radius_mm for s in self.sections]))

    @cached_property
    def joint_limits_rad(self) -> np.ndarray:
        """Per-section limit on each of (beta1, beta2), rad, shape (12,) (read-only)."""
        return _ro(np.array([s.joint_limit_rad for s in self.sections]))

    @cached_property
    def section_starts_mm(self) -> np.ndarray:
        """Arc length from the base to the start of each section, mm (read-only)."""
        return _ro(np.concatenate([[0.0], np.cumsum(self.section_lengths_mm)[:-1]]))

    @property
    def total_length_mm(self) -> float:
        """Length of the arm from the base to the tip disk, mm."""
        return float(self.section_lengths_mm.sum())

    def zero_q(self) -> np.ndarray:
        """The straight configuration, shape (12, 2)."""
        return np.zeros((self.n_sections, 2))

    @property
    def is_calibrated(self) -> bool:
        """True for a calibrated robot file (one with a ``calibration:`` block that changes something)."""
        return not self.calibration.is_identity or bool(self.calibration.design)

    def as_designed(self) -> Arm:
        """The arm as designed: the design's values a calibration replaced, without the calibration.

        The pack is built (and the simulator draws its as-built arms) to the design, whatever the
        controller has learnt of it. An uncalibrated arm is returned as it is.
        """
        if not self.is_calibrated:
            return self
        d = dict(self.calibration.design)
        secs = []
        for k, s in enumerate(self.sections):
            length = float(d["section_length_mm"][k]) if "section_length_mm" in d else s.length_mm
            radius = float(d["cable_radius_mm"][k]) if "cable_radius_mm" in d else s.cable_radius_mm
            secs.append(
                dataclasses.replace(
                    s, length_mm=length, disk_thickness_mm=(length / s.n_segments - 2.0 * s.joint_length_mm) / 2.0, cable_radius_mm=radius
                )
            )
        ee = dataclasses.replace(self.end_effector, mass_g=float(d.get("end_effector_mass_g", self.end_effector.mass_g)))
        dr = dataclasses.replace(
            self.drum,
            coil_radius_mm=float(d.get("coil_radius_mm", self.drum.coil_radius_mm)),
            helix_pitch_mm=float(d.get("helix_pitch_mm", self.drum.helix_pitch_mm)),
        )
        return dataclasses.replace(
            self,
            sections=tuple(secs),
            end_effector=ee,
            drum=dr,
            compliance_scale=float(d.get("compliance_scale", self.compliance_scale)),
            calibration=Calibration(),
        )

    def design_sha256(self) -> str:
        """SHA-256 (hex) of the arm as designed: what a pack's description names its arm by.

        A calibrated robot file and the design file it was made from give the same digest (the
        calibration is the controller's knowledge of the arm, not another arm); any design value
        changed gives another.
        """
        import hashlib

        d = self.as_designed()
        key = repr(tuple((f.name, getattr(d, f.name)) for f in fields(d) if f.compare and f.name != "calibration"))
        return hashlib.sha256(key.encode()).hexdigest()

    # ------------------------------------------------------------------ loading
    @classmethod
    def default(cls) -> Arm:
        """The shipped arm of the paper (``missions/robots/slender_25dof.yaml``)."""
        return _load_cached(str(DEFAULT_ROBOT))

    @classmethod
    def load(cls, path: str | Path) -> Arm:
        """Load and check a robot file.

        Raises:
            FileError: naming the file, line and field of anything missing, negative or
                inconsistent.
        """
        return _load_cached(str(path))

    @classmethod
    def from_doc(cls, doc: Doc) -> Arm:
        """Build an arm from a parsed robot document (see :meth:`load`)."""
        return _parse(doc)


def _ro(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


_CACHE: dict[tuple[str, float], Arm] = {}


def _load_cached(path: str) -> Arm:
    p = Path(path)
    try:
        mtime = p.stat().st_mtime
    except OSError:
        raise FileError(path, 0, 0, "", "file not found", "check the robot file's path") from None
    key = (str(p.resolve()), mtime)
    if key not in _CACHE:
        arm = _parse(load_yaml(p))
        _CACHE[key] = arm
    return _CACHE[key]


_STAGES = ("base", "middle", "tip")


def _parse(doc: Doc) -> Arm:
    """The :class:`Arm` of a parsed robot file, each part read and checked in the file's order."""
    if not isinstance(doc.data, dict):
        raise doc.error((), "a robot file must be a mapping", "see missions/robots/slender_25dof.yaml")
    num = doc.number
    n_seg = num(("segments_per_section",), minimum=1)
    if n_seg != int(n_seg):
        raise doc.error(("segments_per_section",), "must be a whole number")
    limit_deg = num(("joint_limit_deg",), minimum=0, exclusive_min=True, maximum=180, unit="deg")
    joints = _stage_joints(doc)
    sections = _sections(doc, joints, int(n_seg), math.radians(limit_deg))
    spool = _spool(doc)
    drum = _drum(doc, sections[0])
    cable = _cable(doc)
    ee = _end_effector(doc)
    name = doc.get(("name",))
    if not isinstance(name, str) or not name:
        raise doc.error(("name",), "missing", "give the robot a name")
    calibration = _calibration(doc, len(sections), spool)
    return Arm(
        name=name,
        sections=sections,
        spool=spool,
        drum=drum,
        cable=cable,
        end_effector=ee,
        payload_max_g=num(("payload", "max_g"), minimum=0, unit="g"),
        compliance_scale=num(("payload", "compliance_scale"), minimum=0, exclusive_min=True),
        source=doc.file,
        calibration=calibration,
    )


@dataclass(frozen=True)
class _Joint:
    """A stage's compliant joint as the robot file gives it (a rod's diameter is its thickness and width)."""

    type: str  # rod | lamella
    length_mm: float
    youngs_modulus_mpa: float
    bending_modulus_mpa: float
    thickness_mm: float
    width_mm: float


def _stage_joints(doc: Doc) -> dict[str, _Joint]:
    """The joint of each stage (``stages.<stage>.joint``)."""
    stages = doc.get(("stages",))
    if not isinstance(stages, dict):
        raise doc.error(("stages",), "missing or not a mapping", "give a joint for each of base, middle, tip")
    num = doc.number
    joints: dict[str, _Joint] = {}
    for st in stages:
        jp = ("stages", st, "joint")
        jtype = doc.get((*jp, "type"))
        if jtype not in ("rod", "lamella"):
            raise doc.error((*jp, "type"), f"joint type must be 'rod' or 'lamella', got {jtype!r}")
        length = num((*jp, "length_mm"), minimum=0, exclusive_min=True, unit="mm")
        e_mpa = num((*jp, "youngs_modulus_mpa"), minimum=0, exclusive_min=True, unit="MPa")
        eb_mpa = num((*jp, "bending_modulus_mpa"), minimum=0, exclusive_min=True, required=False, default=e_mpa, unit="MPa")
        if eb_mpa > e_mpa:
            raise doc.error(
                (*jp, "bending_modulus_mpa"),
                f"the effective bending modulus {eb_mpa:g} MPa exceeds the Young's modulus {e_mpa:g} MPa",
                "give a secant modulus at most the elastic one",
            )
        if jtype == "rod":
            d = num((*jp, "diameter_mm"), minimum=0, exclusive_min=True, unit="mm")
            thickness, width = d, d
        else:
            thickness = num((*jp, "thickness_mm"), minimum=0, exclusive_min=True, unit="mm")
            width = num((*jp, "width_mm"), minimum=0, exclusive_min=True, unit="mm")
        joints[str(st)] = _Joint(str(jtype), length, e_mpa, eb_mpa, thickness, width)
    return joints


def _sections(doc: Doc, joints: dict[str, _Joint], n: int, joint_limit_rad: float) -> tuple[Section, ...]:
    """The sections, base first: each holds its ``n`` segments and its cables, the arm does not
    widen toward the tip, and no two sections' cables share holes."""
    secs_raw = doc.get(("sections",))
    if not isinstance(secs_raw, list) or not secs_raw:
        raise doc.error(("sections",), "missing or empty", "list the sections, base first")
    sections = [_section(doc, i, joints, n, joint_limit_rad) for i in range(len(secs_raw))]
    for i in range(1, len(sections)):
        if sections[i].outer_diameter_mm > sections[i - 1].outer_diameter_mm:
            raise doc.error(
                ("sections", i, "outer_diameter_mm"),
                "the arm must not widen toward the tip",
                "list sections base first with non-increasing diameters",
            )
    angles = [round(math.degrees(s.cable_angle_rad) % 90.0, 6) for s in sections]
    if len(set(angles)) != len(angles):
        dup = next(i for i, a in enumerate(angles) if angles.index(a) != i)
        raise doc.error(
            ("sections", dup, "cable_angle_deg"),
            "two sections' cables would share holes (cable angles equal modulo 90 deg)",
            "give each section its own cable_angle_deg",
        )
    return tuple(sections)


def _section(doc: Doc, i: int, joints: dict[str, _Joint], n: int, joint_limit_rad: float) -> Section:
    """Section ``i`` (``sections[i]``): its disks have room between the joints, its cables inside its disks."""
    sp = ("sections", i)
    spec = doc.get(sp)
    if not isinstance(spec, dict):
        raise doc.error(sp, "a section must be a mapping")
    stage = spec.get("stage")
    if stage not in joints:
        raise doc.error((*sp, "stage"), f"unknown stage {stage!r}", f"use one of {sorted(joints)}")
    j = joints[str(stage)]
    num = doc.number
    length = num((*sp, "length_mm"), minimum=0, exclusive_min=True, unit="mm")
    dia = num((*sp, "outer_diameter_mm"), minimum=0, exclusive_min=True, unit="mm")
    r = num((*sp, "cable_radius_mm"), minimum=0, exclusive_min=True, unit="mm")
    dr = num((*sp, "cable_radius_step_mm"), minimum=0, unit="mm")
    mass = num((*sp, "mass_g"), minimum=0, unit="g")
    ang = num((*sp, "cable_angle_deg"), minimum=-180, maximum=180, unit="deg")
    lj = j.length_mm
    disk = (length / n - 2.0 * lj) / 2.0
    if disk <= 0:
        raise doc.error(
            (*sp, "length_mm"),
            f"section of {length:g} mm cannot hold {n} segments of two {lj:g} mm joints",
            "lengthen the section or shorten the stage's joint",
        )
    r_base = r + dr * (2 * n - 1)
    if r_base >= 0.5 * dia:
        raise doc.error(
            (*sp, "cable_radius_mm"),
            f"cable pitch radius reaches {r_base:g} mm at the section's base disk, outside the {0.5 * dia:g} mm disk",
            "reduce cable_radius_mm or cable_radius_step_mm",
        )
    return Section(
        index=i,
        stage=str(stage),
        length_mm=length,
        outer_diameter_mm=dia,
        n_segments=n,
        joint_type=j.type,
        joint_length_mm=lj,
        joint_thickness_mm=j.thickness_mm,
        joint_width_mm=j.width_mm,
        youngs_modulus_mpa=j.youngs_modulus_mpa,
        disk_thickness_mm=disk,
        cable_radius_mm=r,
        cable_radius_step_mm=dr,
        cable_angle_rad=math.radians(ang),
        joint_limit_rad=joint_limit_rad,
        mass_g=mass,
        bending_modulus_mpa=j.bending_modulus_mpa,
    )


def _spool(doc: Doc) -> Spool:
    """The cable spools' drive (``spool``)."""
    num, spp = doc.number, ("spool",)
    return Spool(
        radius_mm=num((*spp, "radius_mm"), minimum=0, exclusive_min=True, unit="mm"),
        stroke_mm=num((*spp, "stroke_mm"), minimum=0, exclusive_min=True, unit="mm"),
        max_speed_mm_s=num((*spp, "max_speed_mm_s"), minimum=0, exclusive_min=True, unit="mm/s"),
        max_accel_mm_s2=num((*spp, "max_accel_mm_s2"), minimum=0, exclusive_min=True, unit="mm/s^2"),
        encoder_resolution_mm=num((*spp, "encoder_resolution_mm"), minimum=0, exclusive_min=True, unit="mm"),
        following_error_limit_mm=num((*spp, "following_error_limit_mm"), minimum=0, exclusive_min=True, unit="mm"),
    )


def _drum(doc: Doc, base: Section) -> Drum:
    """The drum the arm is coiled on (``drum``): its helix pitch leaves room for the ``base`` section's turns."""
    num, dp = doc.number, ("drum",)
    drum = Drum(
        coil_radius_mm=num((*dp, "coil_radius_mm"), minimum=0, exclusive_min=True, unit="mm"),
        helix_pitch_mm=num((*dp, "helix_pitch_mm"), minimum=0, unit="mm"),
        gear_ratio=num((*dp, "gear_ratio"), minimum=0, exclusive_min=True),
        backlash_rad=math.radians(num((*dp, "backlash_deg"), minimum=0, maximum=10, unit="deg")),
        encoder_step_mm=num((*dp, "encoder_step_mm"), minimum=0, exclusive_min=True, unit="mm"),
        feed_speed_mm_s=num((*dp, "feed_speed_mm_s"), minimum=0, exclusive_min=True, unit="mm/s"),
        max_accel_mm_s2=num((*dp, "max_accel_mm_s2"), minimum=0, exclusive_min=True, unit="mm/s^2"),
    )
    if drum.helix_pitch_mm < base.outer_diameter_mm:
        raise doc.error(
            ("drum", "helix_pitch_mm"),
            f"a helix pitch of {drum.helix_pitch_mm:g} mm would overlap the {base.outer_diameter_mm:g} mm base turns",
            "make the pitch at least the base diameter",
        )
    return drum


def _cable(doc: Doc) -> Cable:
    """The cables (``cable``): the pretension below the tension limit."""
    num, cp = doc.number, ("cable",)
    cable = Cable(
        pretension_n=num((*cp, "pretension_n"), minimum=0, unit="N"),
        tension_limit_n=num((*cp, "tension_limit_n"), minimum=0, exclusive_min=True, unit="N"),
        stiffness_n_per_mm=num((*cp, "stiffness_n_per_mm"), minimum=0, exclusive_min=True, unit="N/mm"),
    )
    if cable.pretension_n >= cable.tension_limit_n:
        raise doc.error(("cable", "pretension_n"), "pretension is at or above the tension limit", "lower it")
    return cable


def _end_effector(doc: Doc) -> EndEffector:
    """The end-effector (``end_effector``): cutter, spindle and the stereo cameras."""
    num, ep = doc.number, ("end_effector",)
    cam = (*ep, "cameras")
    cams = Cameras(
        baseline_mm=num((*cam, "baseline_mm"), minimum=0, exclusive_min=True, unit="mm"),
        fov_rad=math.radians(num((*cam, "fov_deg"), minimum=1, maximum=170, unit="deg")),
        width_px=int(num((*cam, "width_px"), minimum=16, maximum=8192)),
        height_px=int(num((*cam, "height_px"), minimum=16, maximum=8192)),
    )
    return EndEffector(
        mass_g=num((*ep, "mass_g"), minimum=0, unit="g"),
        length_mm=num((*ep, "length_mm"), minimum=0, unit="mm"),
        cutter_diameter_mm=num((*ep, "cutter_diameter_mm"), minimum=0, exclusive_min=True, unit="mm"),
        spindle_max_rpm=num((*ep, "spindle_max_rpm"), minimum=0, exclusive_min=True, unit="rpm"),
        spindle_spinup_s=num((*ep, "spindle_spinup_s"), minimum=0, unit="s"),
        cameras=cams,
    )


#: the ``calibration:`` block's fields: name -> (count: "spools" | "sections" | 2 | 1, minimum, maximum, unit)
_CAL_FIELDS: dict[str, tuple[Any, float, float, str]] = {
    "spool_zero_mm": ("spools", -1.0, 1.0, "mm"),  # the bound is the spools' stroke (set per arm)
    "spool_scale": ("spools", 0.8, 1.2, ""),
    "cable_lever_scale": ("spools", 0.8, 1.2, ""),
    "exit_offset_mm": (2, -10.0, 10.0, "mm"),
    "exit_angle_deg": (2, -5.0, 5.0, "deg"),
    "guide_length_mm": (1, 0.0, 10000.0, "mm"),
    "guide_play_mm": (1, 0.0, 100.0, "mm"),
    "drum_feed_scale": (1, 0.9, 1.1, ""),
    "bend_compliance_scale": ("sections", 0.0, 50.0, ""),
}
_CAL_TEXT = ("identified",)


def _calibration(doc: Doc, n_sections: int, spool: Spool) -> Calibration:
    """The ``calibration:`` block (optional): what onwing calibrate identified beyond the design's fields."""
    cp = ("calibration",)
    block = doc.get(cp)
    if block is None:
        return Calibration()
    if not isinstance(block, dict):
        raise doc.error(cp, "must be a mapping", "see docs/as-built.md (Calibration) for its fields")
    for key in block:
        if key not in _CAL_FIELDS and key not in _CAL_TEXT and key != "design":
            raise doc.error((*cp, key), f"unknown field {key!r}", f"use {', '.join([*_CAL_FIELDS, *_CAL_TEXT, 'design'])}")
    values: dict[str, Any] = {}
    for key, (count, lo, hi, unit) in _CAL_FIELDS.items():
        if key not in block:
            continue
        if key == "spool_zero_mm":
            lo, hi = -spool.stroke_mm, spool.stroke_mm
        size = {"spools": 2 * n_sections, "sections": n_sections}.get(count, count)  # type: ignore[call-overload]
        if size == 1:
            values[key] = doc.number((*cp, key), minimum=lo, maximum=hi, unit=unit)
            continue
        raw = block[key]
        if not isinstance(raw, list) or len(raw) != size:
            raise doc.error((*cp, key), f"must be a list of {size} numbers", "one per spool, section or axis, in the robot's order")
        values[key] = tuple(doc.number((*cp, key, i), minimum=lo, maximum=hi, unit=unit) for i in range(size))
    text = block.get("identified", "")
    if not isinstance(text, str):
        raise doc.error((*cp, "identified"), "must be text", "say when and how the values were identified")
    return Calibration(
        spool_zero_mm=values.get("spool_zero_mm", ()),
        spool_scale=values.get("spool_scale", ()),
        cable_lever_scale=values.get("cable_lever_scale", ()),
        exit_offset_mm=values.get("exit_offset_mm", (0.0, 0.0)),
        exit_angle_rad=tuple(math.radians(v) for v in values.get("exit_angle_deg", (0.0, 0.0))),  # type: ignore[arg-type]
        guide_length_mm=values.get("guide_length_mm", 0.0),
        guide_play_mm=values.get("guide_play_mm", -1.0),
        drum_feed_scale=values.get("drum_feed_scale", 1.0),
        bend_compliance_scale=values.get("bend_compliance_scale", ()),
        identified=text,
        design=_design(doc, n_sections),
    )


def _design(doc: Doc, n_sections: int) -> tuple[tuple[str, Any], ...]:
    """``calibration.design``: the design's values the calibrated fields replaced."""
    dp = ("calibration", "design")
    block = doc.get(dp)
    if block is None:
        return ()
    if not isinstance(block, dict):
        raise doc.error(dp, "must be a mapping of the design's values the calibration replaced")
    known = dict(DESIGN_FIELDS)
    out: list[tuple[str, Any]] = []
    for key in block:
        if key not in known:
            raise doc.error((*dp, key), f"unknown field {key!r}", f"use {', '.join(known)}")
        if key in ("section_length_mm", "cable_radius_mm"):
            raw = block[key]
            if not isinstance(raw, list) or len(raw) != n_sections:
                raise doc.error((*dp, key), f"must be a list of {n_sections} numbers", "one per section, base first")
            out.append((key, tuple(doc.number((*dp, key, i), minimum=0, exclusive_min=True, unit="mm") for i in range(n_sections))))
        else:
            out.append((key, doc.number((*dp, key), minimum=0, exclusive_min=True)))
    return tuple(out)
