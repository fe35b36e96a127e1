"""onwing's skills and everything they stand on, in layers (``docs/architecture.md``).

Each layer imports only the layers below it (checked by ``lint-imports`` in CI):

- ``skills.behaviours``: the py_trees behaviours, one file per mission skill, the registry
  (mission-file name -> class, parameters, blackboard use) and the motion bases;
- ``skills.planning``: path planning through the engine model;
- ``skills.solvers`` (CasADi: tip-following, uncoil S-bend, retract, machining IK) and
  ``skills.world`` (engine mock-up, clearance, cameras, defect measurement), independent of
  each other;
- ``skills.models``: the robot (arm, kinematics, cables, statics, drum, insertion, paths);
- ``skills.pack`` (the contract with any pack: messages, key expressions, link Protocols,
  Zenoh configs) and ``skills.yamlio`` (file errors at file:line:col).

Nothing here imports ``executive`` or ``hw_sim``.
"""
