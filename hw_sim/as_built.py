"""The as-built arm: how one real arm differs from its robot file, drawn from a seed or read from a file.

A robot file (``missions/robots/*.yaml``) is the arm as designed; no arm is built exactly so.
:class:`AsBuilt` holds the differences the simulator's true arm has and the controller does
not know: per-section lengths, cable-hole radii and angles, joint and cable stiffness, cable
pretension and friction, spool radii and zero offsets, the drum's feed scale and backlash, the
coil, guide and exit geometry, the masses and the end-effector's centre of mass. The tolerances
(:data:`TOLERANCES`) are documented in ``docs/as-built.md``; :func:`draw` draws one arm from a
seed, :func:`nominal` is the arm exactly as its file says (with the physics of
``hw_sim.arm_physics`` still applied), and :func:`load` / :meth:`AsBuilt.write` read and write the
YAML format an engineer can read and edit.

Units: mm, rad internally; the file writes angles in degrees (``_deg`` fields) and says the unit
in every field name.
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from skills.models.arm import Arm
from skills.yamlio import Doc, FileError, load_yaml

__all__ = ["AsBuilt", "TOLERANCES", "draw", "nominal", "load", "resolve", "FORMAT_VERSION"]

FORMAT_VERSION = 1

#: the effective axial stiffness of a cable as the joints feel it (rope, spool, terminations and
#: the pack's cable guide in series), as a fraction of the robot file's rope stiffness: the paper's
#: Table IV (5.4..21.1 mm under 50..200 g) is 2.6 times the sag the rope alone gives (docs/as-built.md)
EFFECTIVE_STIFFNESS_FRACTION = 0.42

#: (what, spread, unit) of every as-built difference; "sd" is a standard deviation of a normal
#: draw (truncated at 3 sd), "range" a uniform draw. Estimates: docs/as-built.md says where each
#: comes from.
TOLERANCES: dict[str, tuple[str, float, str]] = {
    "section_length": ("sd", 0.15, "mm"),
    "cable_radius": ("sd", 0.05, "mm"),
    "cable_angle": ("sd", math.radians(0.05), "rad"),  # the systematic part: a disk's own scatter averages out over a section
    "joint_stiffness": ("sd", 0.10, "fraction"),
    "cable_stiffness": ("sd", 0.05, "fraction"),
    "pretension": ("sd", 1.0, "N"),
    "spool_radius": ("sd", 0.003, "fraction"),
    "spool_zero": ("sd", 2.0, "N"),  # homing: each pair tensioned to within this, then its encoder set
    "drum_feed_scale": ("sd", 0.001, "fraction"),
    "drum_backlash": ("range", math.radians(0.2), "rad"),  # 0.6..0.8 deg at the output
    "coil_radius": ("sd", 0.5, "mm"),
    "helix_pitch": ("sd", 0.3, "mm"),
    "guide_length": ("sd", 1.0, "mm"),
    "guide_play": ("sd", 0.2, "mm"),
    "exit_offset": ("sd", 0.10, "mm"),
    "exit_angle": ("sd", 1.0e-3, "rad"),
    "friction": ("range", 0.03, "1/rad"),  # mu in 0.02..0.05
    "friction_per_cable": ("sd", 0.2, "fraction"),
    "section_mass": ("sd", 0.05, "fraction"),
    "end_effector_mass": ("sd", 2.0, "g"),
    "end_effector_com": ("sd", 1.0, "mm"),
    "guide_settle_moment": ("range", 50.0, "N mm"),  # 30..80
}


@dataclass(frozen=True)
class AsBuilt:
    """One arm as built. Arrays are read-only numpy arrays; every field says its unit.

    Attributes:
        source: how it was made ("seed 3", "nominal", or a file path).
        robot_name: the robot file's ``name``; robot_hash: sha256 of the robot file's arm (its
            nominal values), so an as-built file cannot be applied to another arm by mistake.
        section_length_mm: (n,) true section lengths.
        cable_radius_mm: (n,) true pitch radius of each section's cable holes at its tip disk.
        cable_angle_error_rad: (4n,) error of each cable's hole angle (on every disk it passes).
        joint_stiffness_scale: (n,) true joint stiffness / nominal.
        cable_stiffness_n_per_mm: (4n,) effective axial stiffness of each cable over the arm's length.
        pretension_n: (4n,) each cable's tension at the straight, fully fed arm with the spools at zero.
        friction_per_rad: (4n,) each cable's friction coefficient mu against the disks (capstan).
        spool_radius_scale: (2n,) true spool radius / nominal (cable mm per encoder mm).
        spool_zero_mm: (2n,) the error of each spool's homing, mm of spool (the pack is homed with the arm at
            rest: its encoders set to what the robot file's model reads there; this is how far off).
        drum_feed_scale: true feed / measured feed.
        drum_backlash_rad: the drum gear's backlash at its output.
        coil_radius_mm, helix_pitch_mm, guide_length_mm, guide_play_mm: the pack's true geometry.
        exit_offset_mm: (2,) true (dy, dz) of the guide's exit axis.
        exit_angle_rad: (2,) true (yaw, pitch) of the guide's exit axis.
        guide_settle_moment_nmm: moment the guide's friction holds before the arm tilts in its play.
        section_mass_g: (n,) true section masses.
        end_effector_mass_g: the end-effector's true mass.
        end_effector_com_mm: (3,) its centre of mass in the TCP frame (x along the tool).
    """

    source: str
    robot_name: str
    robot_hash: str
    section_length_mm: np.ndarray
    cable_radius_mm: np.ndarray
    cable_angle_error_rad: np.ndarray
    joint_stiffness_scale: np.ndarray
    cable_stiffness_n_per_mm: np.ndarray
    pretension_n: np.ndarray
    friction_per_rad: np.ndarray
    spool_radius_scale: np.ndarray
    spool_zero_mm: np.ndarray
    drum_feed_scale: float
    drum_backlash_rad: float
    coil_radius_mm: float
    helix_pitch_mm: float
    guide_length_mm: float
    guide_play_mm: float
    exit_offset_mm: np.ndarray
    exit_angle_rad: np.ndarray
    guide_settle_moment_nmm: float
    section_mass_g: np.ndarray
    end_effector_mass_g: float
    end_effector_com_mm: np.ndarray

    # ------------------------------------------------------------------ derived
    def true_arm(self, arm: Arm) -> Arm:
        """The robot with this arm's true geometry and masses (what the truth's kinematics use)."""
        self.check(arm)
        secs = []
        for k, s in enumerate(arm.sections):
            L = float(self.section_length_mm[k])
            disk = (L / s.n_segments - 2.0 * s.joint_length_mm) / 2.0
            secs.append(
                dataclasses.replace(
                    s,
                    length_mm=L,
                    disk_thickness_mm=disk,
                    cable_radius_mm=float(self.cable_radius_mm[k]),
                    mass_g=float(self.section_mass_g[k]),
                )
            )
        ee = dataclasses.replace(arm.end_effector, mass_g=float(self.end_effector_mass_g))
        dr = dataclasses.replace(
            arm.drum, coil_radius_mm=self.coil_radius_mm, helix_pitch_mm=self.helix_pitch_mm, backlash_rad=self.drum_backlash_rad
        )
        return dataclasses.replace(arm, sections=tuple(secs), end_effector=ee, drum=dr)

    def check(self, arm: Arm) -> None:
        """Raise ValueError unless this as-built arm belongs to ``arm`` (same robot, same sizes)."""
        n = arm.n_sections
        if self.robot_hash != robot_hash(arm):
            raise ValueError(
                f"as-built arm ({self.source}) was made for robot {self.robot_name!r} ({self.robot_hash[:12]}), "
                f"not for {arm.name!r} ({robot_hash(arm)[:12]}): draw or write one for this robot file"
            )
        for name, size in (("section_length_mm", n), ("cable_stiffness_n_per_mm", 4 * n), ("spool_zero_mm", 2 * n)):
            if len(getattr(self, name)) != size:
                raise ValueError(f"as-built arm ({self.source}): {name} has {len(getattr(self, name))} values, the robot needs {size}")

    def errors(self, arm: Arm) -> dict[str, np.ndarray]:
        """Each parameter's difference from the robot file (true - nominal), in its own unit."""
        nom = nominal(arm)
        out = {}
        for f in dataclasses.fields(self):
            a, b = getattr(self, f.name), getattr(nom, f.name)
            if isinstance(a, np.ndarray | float):
                out[f.name] = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
        return out

    # ------------------------------------------------------------------ file
    def to_doc(self) -> dict[str, Any]:
        """The YAML mapping of :meth:`write` (angles in degrees)."""
        d: dict[str, Any] = {"format": FORMAT_VERSION, "source": self.source, "robot": {"name": self.robot_name, "sha256": self.robot_hash}}
        for f in dataclasses.fields(self):
            if f.name in ("source", "robot_name", "robot_hash"):
                continue
            v = getattr(self, f.name)
            name, scale = _file_name(f.name)
            if isinstance(v, np.ndarray):
                d[name] = [round(float(x) * scale, 9) for x in v]
            else:
                d[name] = round(float(v) * scale, 9)
        return d

    def write(self, path: Path, equivalent: dict[str, Any] | None = None) -> None:
        """Write this arm as an as-built file (``docs/as-built.md`` says the format).

        Args:
            path: the file.
            equivalent: the arm in the controller model's terms (``hw_sim.equivalent``), written as
                the ``model_equivalent`` block for comparison (never read back).
        """
        header = (
            f"# An as-built arm for the simulated pack (onwing sim --as-built FILE); {self.source}.\n"
            "# Every value is this arm's true one; the robot file holds the nominal. Units are in the\n"
            "# field names (mm, N, g, deg, fractions). Format: docs/as-built.md.\n"
        )
        doc = self.to_doc()
        if equivalent is not None:
            block = {}
            for name, v in equivalent.items():
                fname, scale = _file_name(name)
                block[fname] = (
                    [round(float(x) * scale, 9) for x in v] if isinstance(v, list | tuple | np.ndarray) else round(float(v) * scale, 9)
                )
            doc["model_equivalent"] = block
        text = yaml.safe_dump(doc, sort_keys=False, width=120, default_flow_style=None)
        if equivalent is not None:
            text = text.replace(
                "model_equivalent:",
                "# the arm in the controller model's terms: what a perfect calibration identifies (onwing calibrate\n"
                "# compares with it; the pack does not read it; hw_sim/equivalent.py says what each value means)\n"
                "model_equivalent:",
            )
        Path(path).write_text(header + text)


def _file_name(field: str) -> tuple[str, float]:
    """The file's name for a field and the factor from internal units to the file's."""
    if field.endswith("_rad"):
        return field[: -len("_rad")] + "_deg", 180.0 / math.pi
    if field == "friction_per_rad":
        return field, 1.0
    return field, 1.0


def robot_hash(arm: Arm) -> str:
    """sha256 of the arm's nominal description (what an as-built arm is drawn around)."""
    return hashlib.sha256(repr(arm.sections).encode() + repr((arm.spool, arm.drum, arm.cable, arm.end_effector)).encode()).hexdigest()


def _ro(a: Any) -> np.ndarray:
    out = np.array(a, dtype=float)
    out.setflags(write=False)
    return out


def nominal(arm: Arm) -> AsBuilt:
    """The arm exactly as its robot file says (the truth's physics still apply to it)."""
    n = arm.n_sections
    from skills.models import drum

    return AsBuilt(
        source="nominal",
        robot_name=arm.name,
        robot_hash=robot_hash(arm),
        section_length_mm=_ro(arm.section_lengths_mm),
        cable_radius_mm=_ro([s.cable_radius_mm for s in arm.sections]),
        cable_angle_error_rad=_ro(np.zeros(4 * n)),
        joint_stiffness_scale=_ro(np.ones(n)),
        cable_stiffness_n_per_mm=_ro(np.full(4 * n, EFFECTIVE_STIFFNESS_FRACTION * arm.cable.stiffness_n_per_mm)),
        pretension_n=_ro(np.full(4 * n, arm.cable.pretension_n)),
        friction_per_rad=_ro(np.full(4 * n, 0.035)),
        spool_radius_scale=_ro(np.ones(2 * n)),
        spool_zero_mm=_ro(np.zeros(2 * n)),
        drum_feed_scale=1.0,
        drum_backlash_rad=float(arm.drum.backlash_rad),
        coil_radius_mm=float(arm.drum.coil_radius_mm),
        helix_pitch_mm=float(arm.drum.helix_pitch_mm),
        guide_length_mm=drum.guide_length_mm(arm),
        guide_play_mm=drum.play_mm(arm),
        exit_offset_mm=_ro(np.zeros(2)),
        exit_angle_rad=_ro(np.zeros(2)),
        guide_settle_moment_nmm=drum.GUIDE_SETTLE_MOMENT_NMM,
        section_mass_g=_ro([s.mass_g for s in arm.sections]),
        end_effector_mass_g=float(arm.end_effector.mass_g),
        end_effector_com_mm=_ro([0.5 * arm.end_effector.length_mm, 0.0, 0.0]),
    )


def draw(arm: Arm, seed: int) -> AsBuilt:
    """One arm as it might be built, drawn from ``seed`` with the spreads of :data:`TOLERANCES`."""
    rng = np.random.default_rng([int(seed), 0x0A5B])
    nom = nominal(arm)
    n = arm.n_sections

    def sd(key: str, size: int | None = None) -> Any:
        kind, spread, _unit = TOLERANCES[key]
        assert kind == "sd"
        return np.clip(rng.standard_normal(size), -3.0, 3.0) * spread

    def rng_range(key: str) -> float:
        kind, spread, _unit = TOLERANCES[key]
        assert kind == "range"
        return float(rng.uniform(0.0, spread))

    mu = 0.02 + rng_range("friction")
    return dataclasses.replace(
        nom,
        source=f"seed {int(seed)}",
        section_length_mm=_ro(nom.section_length_mm + sd("section_length", n)),
        cable_radius_mm=_ro(nom.cable_radius_mm + sd("cable_radius", n)),
        cable_angle_error_rad=_ro(sd("cable_angle", 4 * n)),
        joint_stiffness_scale=_ro(1.0 + sd("joint_stiffness", n)),
        cable_stiffness_n_per_mm=_ro(nom.cable_stiffness_n_per_mm * (1.0 + sd("cable_stiffness", 4 * n))),
        pretension_n=_ro(nom.pretension_n + sd("pretension", 4 * n)),
        friction_per_rad=_ro(mu * (1.0 + sd("friction_per_cable", 4 * n))),
        spool_radius_scale=_ro(1.0 + sd("spool_radius", 2 * n)),
        spool_zero_mm=_ro(sd("spool_zero", 2 * n) / _pair_stiffness_n_per_mm(arm, nom)),
        drum_feed_scale=float(1.0 + sd("drum_feed_scale")),
        drum_backlash_rad=float(math.radians(0.6) + rng_range("drum_backlash")),
        coil_radius_mm=float(nom.coil_radius_mm + sd("coil_radius")),
        helix_pitch_mm=float(nom.helix_pitch_mm + sd("helix_pitch")),
        guide_length_mm=float(nom.guide_length_mm + sd("guide_length")),
        guide_play_mm=float(max(0.5, nom.guide_play_mm + sd("guide_play"))),
        exit_offset_mm=_ro(sd("exit_offset", 2)),
        exit_angle_rad=_ro(sd("exit_angle", 2)),
        guide_settle_moment_nmm=float(30.0 + rng_range("guide_settle_moment")),
        section_mass_g=_ro(nom.section_mass_g * (1.0 + sd("section_mass", n))),
        end_effector_mass_g=float(nom.end_effector_mass_g + sd("end_effector_mass")),
        end_effector_com_mm=_ro(nom.end_effector_com_mm + sd("end_effector_com", 3)),
    )


def _pair_stiffness_n_per_mm(arm: Arm, nom: AsBuilt) -> np.ndarray:
    """Each spool's cables' axial stiffness (2n,), N/mm: a cable is as stiff as it is short."""
    ends = np.cumsum(arm.section_lengths_mm)
    k = np.asarray(nom.cable_stiffness_n_per_mm).reshape(-1, 4)[:, 0] * arm.total_length_mm / ends
    return np.repeat(k, 2)


def load(path: Path, arm: Arm) -> AsBuilt:
    """Read an as-built file written by :meth:`AsBuilt.write` (or edited by hand) for ``arm``.

    Raises:
        skills.yamlio.FileError: the file is not an as-built file for this robot (file:line:col,
            the field, what to do).
    """
    doc: Doc = load_yaml(Path(path))
    nom = nominal(arm)
    if doc.get(("format",)) != FORMAT_VERSION:
        raise doc.error(
            ("format",), f"is {doc.get(('format',))!r}, expected {FORMAT_VERSION}", "write the file with onwing sim --write-as-built"
        )
    h = doc.get(("robot", "sha256"))
    if h != nom.robot_hash:
        raise doc.error(
            ("robot", "sha256"),
            f"the file is for robot {doc.get(('robot', 'name'))!r} ({str(h)[:12]}), not {arm.name!r} ({nom.robot_hash[:12]})",
            "draw an as-built arm for this robot file (onwing sim --as-built SEED --write-as-built FILE)",
        )
    values: dict[str, Any] = {}
    for f in dataclasses.fields(AsBuilt):
        if f.name in ("source", "robot_name", "robot_hash"):
            continue
        name, scale = _file_name(f.name)
        want = getattr(nom, f.name)
        raw = doc.get((name,))
        if raw is None:
            raise doc.error((name,), "missing", "every field of the format is required (docs/as-built.md)")
        if isinstance(want, np.ndarray):
            if not isinstance(raw, list) or len(raw) != len(want):
                raise doc.error((name,), f"must be a list of {len(want)} numbers", "one value per section, cable or spool, base first")
            try:
                arr = np.array([float(x) for x in raw]) / scale
            except (TypeError, ValueError):
                raise doc.error((name,), "must hold numbers only") from None
            if not np.all(np.isfinite(arr)):
                raise doc.error((name,), "must be finite")
            values[f.name] = _ro(arr)
        else:
            if isinstance(raw, bool) or not isinstance(raw, int | float) or not math.isfinite(float(raw)):
                raise doc.error((name,), f"must be a finite number, got {raw!r}")
            values[f.name] = float(raw) / scale
    ab = dataclasses.replace(nom, source=str(path), **values)
    _plausible(ab, nom, doc)
    return ab


def _plausible(ab: AsBuilt, nom: AsBuilt, doc: Doc) -> None:
    """Refuse values no arm of this design could have (a typo, a wrong unit)."""
    checks = [
        ("section_length_mm", np.abs(ab.section_length_mm - nom.section_length_mm).max() <= 5.0, "within 5 mm of the robot file"),
        ("cable_radius_mm", np.abs(ab.cable_radius_mm - nom.cable_radius_mm).max() <= 1.0, "within 1 mm of the robot file"),
        ("joint_stiffness_scale", bool(np.all((ab.joint_stiffness_scale > 0.3) & (ab.joint_stiffness_scale < 3.0))), "between 0.3 and 3"),
        ("cable_stiffness_n_per_mm", bool(np.all(ab.cable_stiffness_n_per_mm > 0)), "positive"),
        ("pretension_n", bool(np.all(ab.pretension_n > 0)), "positive"),
        ("friction_per_rad", bool(np.all((ab.friction_per_rad >= 0) & (ab.friction_per_rad < 0.5))), "in 0..0.5"),
        ("spool_radius_scale", bool(np.all(np.abs(ab.spool_radius_scale - 1.0) < 0.1)), "within 10 % of 1"),
        ("guide_play_mm", ab.guide_play_mm > 0, "positive"),
        ("end_effector_mass_g", ab.end_effector_mass_g > 0, "positive"),
    ]
    for name, ok, what in checks:
        if not ok:
            raise doc.error((_file_name(name)[0],), f"is not plausible for this arm: it must be {what}")


def resolve(spec: str, arm: Arm) -> AsBuilt | None:
    """``--as-built`` as given on a command line: ``nominal`` (None: the robot file's perfect arm,
    simulated with the controller's own models), ``physics`` (the robot file's values with the
    truth's physics), a seed (an integer), or a file.

    Raises:
        ValueError: the spec is none of these (with what to give instead).
        skills.yamlio.FileError: the file is bad.
    """
    s = str(spec).strip()
    if s == "nominal":
        return None
    if s == "physics":
        return nominal(arm)
    if s.lstrip("-").isdigit():
        seed = int(s)
        if seed < 0:
            raise ValueError(f"--as-built {s}: a seed is a whole number >= 0")
        return draw(arm, seed)
    p = Path(s)
    if not p.exists():
        raise ValueError(f"--as-built {s}: not 'nominal', 'physics', a seed (a whole number) or an existing as-built file")
    try:
        return load(p, arm)
    except FileError:
        raise
