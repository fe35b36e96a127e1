"""The catalogue of skill modules: importing it registers every skill (see skills.registry).

One module per skill; add a new skill's module here.
"""

from __future__ import annotations

import importlib

#: every skill module, in the order the generated docs list them
SKILL_MODULES = (
    "skills.uncoil",
    "skills.tip_follow",
    "skills.endoscope",
    "skills.inspect",
    "skills.blend",
    "skills.verify_blend",
    "skills.retract",
    "skills.hold",
    "skills.wait",
    "skills.spindle",
    "skills.check_clearance",
    "skills.plan_path",
)

for _m in SKILL_MODULES:
    importlib.import_module(_m)
