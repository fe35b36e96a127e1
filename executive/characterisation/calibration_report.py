"""``onwing calibrate``'s report: every parameter against the truth where there is one, the fit's residual, in words with plots.

``report.json`` lists every parameter as ``{name, group, unit, nominal, identified, true,
identifiable, posterior_sd}`` (``true`` only on a simulator: from the ``model_equivalent`` block of
the as-built file the simulated pack writes, ``hw_sim/equivalent.py``; for a lumped parameter
without a counterpart in the as-built arm it is null), the per-group errors, the residual, the
hysteresis; ``report.md`` says it in words; ``report.png`` plots the residual per measurement and
each group's error before and after.

How the parameter error is averaged (:func:`group_errors`): per group, the RMS of its values'
error against the truth, divided by the group's as-built spread (its tolerance, one standard
deviation: ``identification.GROUPS``), before (the robot file's values) and after (the identified
ones); the average reduction is ``1 - mean(after) / mean(before)`` over the groups with a truth,
every group counted, identified or not (a group the data cannot inform keeps the robot file's
values: no reduction). Groups are weighted alike whatever their size.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from executive.characterisation.identification import GROUPS, FitResult, Group
from skills.models.arm import Arm
from skills.yamlio import load_yaml

__all__ = ["read_truth", "group_errors", "GroupError", "write_report", "display_unit"]

_BY_NAME = {g.name: g for g in GROUPS}


def _file_name(group: str) -> tuple[str, float]:
    """The group's name in files and the report (angles in degrees) and the factor to it."""
    if group.endswith("_rad"):
        return group[: -len("_rad")] + "_deg", 180.0 / math.pi
    return group, 1.0


def display_unit(group: str) -> str:
    """The unit of a group's values as the report gives them."""
    name = _file_name(group)[0]
    for suffix, unit in (("_mm", "mm"), ("_deg", "deg"), ("_g", "g")):
        if name.endswith(suffix):
            return unit
    return ""


def read_truth(path: Path, arm: Arm) -> dict[str, np.ndarray]:
    """The as-built arm's values in the calibration's terms from an as-built file's ``model_equivalent`` block.

    Raises:
        skills.yamlio.FileError: the file has no such block (write it with ``onwing sim
            --as-built ... --write-as-built FILE``) or a value of the wrong size.
    """
    doc = load_yaml(Path(path))
    block = doc.get(("model_equivalent",))
    if not isinstance(block, dict):
        raise doc.error(("model_equivalent",), "missing", "write the as-built file with onwing sim --as-built SPEC --write-as-built FILE")
    out: dict[str, np.ndarray] = {}
    for g in GROUPS:
        name, scale = _file_name(g.name)
        if name not in block:
            continue
        raw = block[name]
        vals = np.array(raw if isinstance(raw, list) else [raw], dtype=float) / scale
        if vals.size != g.count(arm):
            raise doc.error(("model_equivalent", name), f"has {vals.size} values, the robot needs {g.count(arm)}")
        out[g.name] = vals
    return out


@dataclass(frozen=True)
class GroupError:
    """One group's error against the truth, in units of its as-built spread."""

    group: str
    spread: float  # the group's tolerance (one sd), its internal unit
    before: float  # RMS error of the robot file's values / spread
    after: float  # RMS error of the identified values / spread
    identified: int  # how many of its values the data informed
    size: int

    @property
    def reduction(self) -> float:
        """1 - after / before (nan when there was nothing to reduce)."""
        return 1.0 - self.after / self.before if self.before > 0 else float("nan")


def group_errors(result: FitResult, truth: dict[str, np.ndarray]) -> tuple[list[GroupError], float]:
    """Per group with a truth, its error before and after, and the average reduction (module docstring)."""
    rows = []
    for name in result.fitted:
        g = _BY_NAME[name]
        if not g.truth or name not in truth:
            continue
        tr = truth[name]
        b = float(np.sqrt(np.mean((result.nominal[name] - tr) ** 2))) / g.prior_sd
        a = float(np.sqrt(np.mean((result.values[name] - tr) ** 2))) / g.prior_sd
        rows.append(GroupError(name, g.prior_sd, b, a, int(result.identifiable[name].sum()), int(result.identifiable[name].size)))
    if not rows:
        return rows, float("nan")
    mean_b = float(np.mean([r.before for r in rows]))
    mean_a = float(np.mean([r.after for r in rows]))
    return rows, (1.0 - mean_a / mean_b) if mean_b > 0 else float("nan")


def _parameters(arm: Arm, result: FitResult, truth: dict[str, np.ndarray] | None) -> list[dict[str, Any]]:
    out = []
    for name in [g.name for g in GROUPS]:
        g: Group = _BY_NAME[name]
        fname, scale = _file_name(name)
        n = g.count(arm)
        nom = result.nominal[name]
        val = result.values[name]
        fitted = name in result.fitted
        for k in range(n):
            label = f"{fname}[{k}]" if n > 1 else fname
            tv = None
            if truth is not None and g.truth and name in truth:
                tv = float(truth[name][k]) * scale
            out.append(
                {
                    "name": label,
                    "group": fname,
                    "unit": display_unit(name),
                    "nominal": float(nom[k]) * scale,
                    "identified": float(val[k]) * scale,
                    "true": tv,
                    "fitted": fitted,
                    "identifiable": bool(result.identifiable[name][k]) if fitted else False,
                    "posterior_sd": float(result.posterior_sd[name][k]) * scale if fitted else None,
                    "prior_sd": g.prior_sd * scale,
                }
            )
    return out


def write_report(
    out: Path,
    arm: Arm,
    setup: dict[str, Any],
    result: FitResult | None,
    truth: dict[str, np.ndarray] | None,
    hysteresis_mm: list[list[float]],
    labels: list[str],
    extra: dict[str, Any],
) -> dict[str, Any]:
    """Write ``report.json``, ``report.md`` and ``report.png`` into ``out``; returns the JSON's content."""
    data: dict[str, Any] = {"setup": setup, **extra}
    hyst = np.linalg.norm(np.asarray(hysteresis_mm, dtype=float).reshape(-1, 3), axis=1) if hysteresis_mm else np.zeros(0)
    data["hysteresis_mm"] = {
        "rms": float(np.sqrt(np.mean(hyst**2))) if hyst.size else None,
        "max": float(hyst.max()) if hyst.size else None,
    }
    groups: list[GroupError] = []
    avg = float("nan")
    if result is not None:
        data["parameters"] = _parameters(arm, result, truth)
        rb, ra = result.residual_before_mm, result.residual_after_mm
        lab = np.asarray(labels)
        data["residual_mm"] = {
            "before_rms": float(np.sqrt(np.mean(rb**2))),
            "after_rms": float(np.sqrt(np.mean(ra**2))),
            "before_max": float(rb.max()),
            "after_max": float(ra.max()),
            "noise_weight_mm": result.noise_mm,
            "per_part": {
                str(k): {
                    "before_rms": float(np.sqrt(np.mean(rb[lab == k] ** 2))),
                    "after_rms": float(np.sqrt(np.mean(ra[lab == k] ** 2))),
                    "count": int((lab == k).sum()),
                }
                for k in dict.fromkeys(labels)
            },
        }
        data["weak_directions"] = [{"remaining_share_of_spread": w, "parameters": p} for w, p in result.weak_directions]
        data["solver"] = {"jacobians": result.iterations, "message": result.message}
        if truth is not None:
            groups, avg = group_errors(result, truth)
            data["groups"] = [
                {
                    "group": _file_name(r.group)[0],
                    "spread": r.spread * _file_name(r.group)[1],
                    "error_before_spreads": r.before,
                    "error_after_spreads": r.after,
                    "reduction": r.reduction,
                    "identified": r.identified,
                    "size": r.size,
                }
                for r in groups
            ]
            data["average_reduction"] = avg
    (out / "report.json").write_text(json.dumps(data, indent=1, default=_json_default), encoding="utf-8")
    plotted = _plot(out, result, groups, labels) if result is not None else False
    (out / "report.md").write_text(_markdown(arm, setup, result, truth, groups, avg, data, plotted), encoding="utf-8")
    return data


def _json_default(o: object) -> object:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)


def _plot(out: Path, result: FitResult, groups: list[GroupError], labels: list[str]) -> bool:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2 if groups else 1, figsize=(11 if groups else 6, 4.2))
    ax = axes[0] if groups else axes
    idx = np.arange(len(result.residual_before_mm))
    ax.semilogy(idx, np.maximum(result.residual_before_mm, 1e-4), ".", ms=3, label="robot file's model")
    ax.semilogy(idx, np.maximum(result.residual_after_mm, 1e-4), ".", ms=3, label="calibrated model")
    for k, lab in enumerate(dict.fromkeys(labels)):
        first = labels.index(lab)
        ax.axvline(first - 0.5, color="0.8", lw=0.8)
        ax.text(first, ax.get_ylim()[1] if k % 2 else ax.get_ylim()[0], lab, fontsize=6, rotation=90, va="top" if k % 2 else "bottom")
    ax.set_xlabel("measurement")
    ax.set_ylabel("tracked TCP - model (mm)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    if groups:
        ax2 = axes[1]
        y = np.arange(len(groups))
        ax2.barh(y + 0.2, [g.before for g in groups], 0.4, label="robot file")
        ax2.barh(y - 0.2, [g.after for g in groups], 0.4, label="calibrated")
        ax2.set_yticks(y, [_file_name(g.group)[0] for g in groups], fontsize=7)
        ax2.set_xlabel("RMS error against the truth (as-built spreads)")
        ax2.invert_yaxis()
        ax2.grid(True, axis="x", alpha=0.3)
        ax2.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "report.png", dpi=110)
    plt.close(fig)
    return True


def _markdown(
    arm: Arm,
    setup: dict[str, Any],
    result: FitResult | None,
    truth: dict[str, np.ndarray] | None,
    groups: list[GroupError],
    avg: float,
    data: dict[str, Any],
    plotted: bool,
) -> str:
    L = [f"# Calibration of {arm.name}", "", "## Setup", ""]
    L += [f"- {k.replace('_', ' ')}: {v}" for k, v in setup.items()] + [""]
    if data.get("error"):
        L += [f"**INCOMPLETE: {data['error']}**", ""]
    if result is None:
        L += ["No fit: too few measurements.", ""]
        return "\n".join(L)
    res = data["residual_mm"]
    L += [
        "## The fit",
        "",
        f"{len(result.residual_after_mm)} tracked poses (each the mean of approaches from below and above on every spool). "
        f"The robot file's model predicted them within {res['before_rms']:.3f} mm RMS (max {res['before_max']:.3f} mm); "
        f"the calibrated model within {res['after_rms']:.3f} mm RMS (max {res['after_max']:.3f} mm). "
        f"The fit weighted each coordinate by {res['noise_weight_mm']:.3f} mm (the residual's own scatter, so that the model's "
        "error counts as noise and the documented tolerances keep what the data cannot tell apart).",
        "",
        "| part of the plan | poses | before (mm RMS) | after (mm RMS) |",
        "|---|---:|---:|---:|",
    ]
    for k, v in res["per_part"].items():
        L.append(f"| {k} | {v['count']} | {v['before_rms']:.3f} | {v['after_rms']:.3f} |")
    h = data.get("hysteresis_mm", {})
    if h.get("rms") is not None:
        L += ["", f"Friction hysteresis (the TCP approached from above minus from below): {h['rms']:.3f} mm RMS, {h['max']:.3f} mm max."]
    if plotted:
        L += ["", "![residual and parameter errors](report.png)", ""]
    if truth is not None and groups:
        L += [
            "## Against the truth (simulator only)",
            "",
            "Errors are the RMS over a group's values against the as-built arm in the model's terms "
            "(the simulator's `model_equivalent`), in units of the group's as-built spread (one sd).",
            "",
            "| group | spread | before | after | reduction | identified |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        for g in groups:
            fname, scale = _file_name(g.group)
            L.append(
                f"| {fname} | {g.spread * scale:.4g} {display_unit(g.group)} | {g.before:.2f} | {g.after:.2f} | "
                f"{100 * g.reduction:+.0f} % | {g.identified}/{g.size} |"
            )
        L += [
            "",
            f"Average over the {len(groups)} groups (every group counted, identified or not): the error falls by **{100 * avg:.0f} %** "
            "(1 - mean after / mean before, in spreads).",
            "",
        ]
    L += ["## What the data could not identify", ""]
    kept = [
        (n, int((~result.identifiable[n]).sum()), result.identifiable[n].size) for n in result.fitted if (~result.identifiable[n]).any()
    ]
    if kept:
        L += [
            f"- `{_file_name(n)[0]}`: {k} of {s} not identifiable on their own (the measurements leave more than 60 % of "
            "the tolerance's spread: their effect on the TCP is below the model's error); the prior keeps them near the robot "
            "file's value, moved only within the combinations below that the data do inform"
            for n, k, s in kept
        ]
    else:
        L += ["- every fitted parameter was informed by the data."]
    for w in data.get("weak_directions", []):
        comb = ", ".join(f"{k} {v:+.2f}" for k, v in w["parameters"].items())
        L.append(f"- weakest combination ({100 * w['remaining_share_of_spread']:.0f} % of its spread left): {comb}")
    unfitted = [g.name for g in GROUPS if g.name not in result.fitted]
    if unfitted:
        L += ["", "Not fitted (kept at the robot file's): " + ", ".join(f"`{_file_name(n)[0]}`" for n in unfitted) + "."]
    L += ["", "## Parameters", "", "| parameter | nominal | identified | true | identified? |", "|---|---:|---:|---:|:---:|"]
    for p in data["parameters"]:
        if not p["fitted"]:
            continue
        tv = "—" if p["true"] is None else f"{p['true']:.6g}"
        L.append(
            f"| {p['name']} ({p['unit']}) | {p['nominal']:.6g} | {p['identified']:.6g} | {tv} | {'yes' if p['identifiable'] else 'no'} |"
        )
    for k in ("compile", "check"):
        if k in data:
            L += ["", f"{data[k]}"]
    return "\n".join(L) + "\n"
