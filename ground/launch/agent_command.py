"""The ``goalswap agent`` command line of one follower, for every launcher.

``goalswap up`` (local processes) and ``goalswap compose`` (docker services) start the same
follower with different endpoints; both build its arguments here, so a flag added to the
agent is added for both.
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["agent_command"]


def agent_command(scenario: str, agent_id: int, swarm: str, zenoh: str, mavlink: str, *,
                  on_exit: str | None = None, no_ga: bool = False,
                  extra: Sequence[str] = (), secure: str | None = None) -> list[str]:
    """``goalswap`` arguments (after the program name) that run follower ``agent_id``.

    ``zenoh``: the endpoint its session connects to; ``mavlink``: its vehicle link, e.g.
    ``udpin:127.0.0.1:14540`` or ``udpout:plant:14580``; ``on_exit``: the agent's
    ``--on-exit`` (its own default when None); ``no_ga``: never exchange goals; ``extra``:
    further agent flags, appended as given; ``secure``: the security profile directory
    (``--secure``: the follower takes its credentials and its vehicle's MAVLink key there)."""
    cmd = ["agent", scenario, "--id", str(agent_id), "--swarm", swarm, "--zenoh", zenoh,
           "--mavlink", mavlink]
    if on_exit is not None:
        cmd += ["--on-exit", on_exit]
    if no_ga:
        cmd.append("--no-ga")
    if secure is not None:
        cmd += ["--secure", secure]
    return cmd + list(extra)
