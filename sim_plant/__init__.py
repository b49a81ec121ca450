"""sim_plant: a world of simulated vehicles, each speaking MAVLink 2 like PX4 SITL.

Layers: pure dynamics/state machines (:mod:`~sim_plant.dynamics`, :mod:`~sim_plant.world`,
:mod:`~sim_plant.control`, :mod:`~sim_plant.commander`, :mod:`~sim_plant.setpoints`,
:mod:`~sim_plant.telemetry`, :mod:`~sim_plant.px4`) and adapters (:mod:`~sim_plant.link`,
:mod:`~sim_plant.endpoint`, :mod:`~sim_plant.server`, :mod:`~sim_plant.cli`).
See docs/plant.md.
"""
