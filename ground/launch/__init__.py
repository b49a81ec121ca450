"""Starting and checking a field swarm: ``goalswap up``, ``compose`` and ``health``.

Owns OS-process management for a local swarm (:mod:`~ground.launch.processes`: start, log,
reap, free ports), the one-command local swarm (:mod:`~ground.launch.up`), the
docker-compose generator (:mod:`~ground.launch.compose`), the liveness probe its
healthchecks run (:mod:`~ground.launch.health`) and the one builder of a follower's
command line both launchers use (:mod:`~ground.launch.agent_command`).
"""
