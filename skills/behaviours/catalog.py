"""The catalogue of skill modules: importing it registers every skill (see skills.behaviours.registry).

One module per skill; add a new skill's module here.
"""

from __future__ import annotations

import importlib

#: every skill module, in the order the generated docs list them
SKILL_MODULES = (
    "skills.behaviours.uncoil",
    "skills.behaviours.tip_follow",
    "skills.behaviours.endoscope",
    "skills.behaviours.inspect",
    "skills.behaviours.blend",
    "skills.behaviours.verify_blend",
    "skills.behaviours.retract",
    "skills.behaviours.replay_setpoints",
    "skills.behaviours.hold",
    "skills.behaviours.wait",
    "skills.behaviours.spindle",
    "skills.behaviours.check_clearance",
    "skills.behaviours.plan_path",
    "skills.behaviours.turn_rotor",
    "skills.behaviours.survey",
    "skills.behaviours.classify",
)

for _m in SKILL_MODULES:
    importlib.import_module(_m)
