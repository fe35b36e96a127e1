"""Solvers for the arm's control modes (paper V): tip-following, uncoil S-bend, retract, machining IK.

Pure numerics: arrays in, arrays out; no I/O, no Zenoh, no py_trees. Built on the CasADi
kinematics of :mod:`skills.models.kinematics`; the compiled pieces go through :mod:`skills.models.codegen`
so the C compile is paid once per robot file. See ``docs/solvers.md``.
"""
