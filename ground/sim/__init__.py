"""The lockstep simulator: ``goalswap sim``.

Owns the virtual-clock engine that runs every follower's estimator, controller, collision
filter and assignment over one array (:mod:`~ground.sim.engine`), the distributed
assignment through the real swap-protocol state machines over a seeded in-memory link
(:mod:`~ground.sim.protocol_assigner`, :mod:`~ground.sim.memlink`), the paper's figures
(:mod:`~ground.sim.figures`) and the command (:mod:`~ground.sim.cli`).
"""
