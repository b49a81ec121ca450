"""Starting and checking a field swarm: ``goalswap up``, ``compose`` and ``health``.

Owns OS-process management for a local swarm (:mod:`~ground.launch.processes`: start, log,
reap, free ports), the one-command local swarm (:mod:`~ground.launch.up`, with what it
decides before starting in :mod:`~ground.launch.plan` and its verdict on a run in
:mod:`~ground.launch.verdict`), the docker-compose generator (:mod:`~ground.launch.compose`),
the liveness probe its healthchecks run (:mod:`~ground.launch.health`) and the one builder
of a follower's command line both launchers use (:mod:`~ground.launch.agent_command`).
"""
