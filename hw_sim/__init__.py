"""hw_sim: a simulated actuation pack that speaks the pack protocol (``skills.pack.protocol``) over Zenoh.

``python -m hw_sim`` / ``onwing sim`` runs it (``hw_sim.launch``); ``hw_sim.node`` is the Zenoh
node, ``hw_sim.sim`` the state machine and physics, ``hw_sim.motors`` the motor loops,
``hw_sim.shape`` the arm's true shape from the models, ``hw_sim.environment`` (the world
engineer's) the cameras and material removal. See ``docs/protocol.md``.
"""
