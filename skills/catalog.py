"""The catalogue of skill modules: importing it registers every skill (see skills.registry).

One module per skill; add a new skill's module here.
"""

from __future__ import annotations
