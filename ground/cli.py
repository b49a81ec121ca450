"""The ``goalswap`` console script: one entry point, one subcommand per tool.

Every subcommand is a module with ``main(argv) -> int`` that tests call directly. Errors
goalswap raises on purpose (a bad scenario, a port in use, ...) and bad options (argparse,
gscommon/validate.py) are printed as one line and exit with status 2; anything else is a bug
and keeps its traceback.
"""

from __future__ import annotations

import importlib
import os
import sys

from gscommon.errors import GoalswapError

__all__ = ["main"]

# subcommand -> (module with main(argv), one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "sim": ("ground.sim.cli", "lockstep simulation of a scenario with summary and figures"),
    "scenario": ("ground.scenario_gen", "generate a grid/sphere/antipodal scenario for N agents"),
    "plant": ("sim_plant.cli", "run simulated vehicles that speak MAVLink like PX4"),
    "agent": ("agent.runtime.main", "one follower process (zenoh + MAVLink)"),
    "leader": ("agent.runtime.leader", "the virtual leader on the mission clock"),
    "router": ("agent.runtime.router", "a zenoh router (zenoh-python in router mode)"),
    "up": ("ground.launch.up", "a whole local swarm: router, plant, leader, followers, monitor"),
    "monitor": ("ground.monitor.cli", "live terminal view of a swarm (or --once / --json)"),
    "command": ("ground.command", "send start|pause|resume|hold|land and wait for the acks"),
    "foxglove": ("ground.foxglove.server", "serve a swarm as a live 3-D Foxglove WebSocket view"),
    "record": ("ground.recording.record", "record every key of a swarm into an MCAP file"),
    "plot": ("ground.recording.plot", "summary.json and figures from a recording (RUN_DIR, .mcap)"),
    "compose": ("ground.launch.compose", "print a docker-compose file for a scenario"),
    "health": ("ground.launch.health", "exit 0 if a swarm role is alive on zenoh (healthchecks)"),
    "secure": ("ground.secure.cli", "create / show / bundle a security profile (TLS, ACL, keys)"),
    "attack": ("ground.attacks.cli", "replay forged inputs against your swarm (security tests)"),
}


# The field's processes do arithmetic on arrays of a few dozen numbers, where a BLAS
# thread pool only costs: its workers (numpy's and scipy's OpenBLAS, one per extra core)
# spin for a while each time they are woken, and at mission start they took 10-15 % of a
# core in every follower for 250 ms while the first exchanges needed the CPU
# (docs/architecture-notes.md, "Why the field's first exchanges came late";
# bench/bench_start_burst.py). Set before numpy is first imported; a user's value wins.
_ONE_BLAS_THREAD = frozenset({"agent", "leader", "plant", "foxglove"})
_BLAS_THREADS_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def _usage() -> str:
    lines = ["usage: goalswap COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<10} {help_}" for name, (_, help_) in COMMANDS.items()]
    lines += ["", "goalswap COMMAND --help shows a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(f"goalswap: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    if name in _ONE_BLAS_THREAD:
        for var in _BLAS_THREADS_VARS:
            os.environ.setdefault(var, "1")
    try:
        # inside the try: a Ctrl-C while numpy/zenoh are still importing exits quietly too
        module = importlib.import_module(COMMANDS[name][0])
        return int(module.main(rest) or 0)
    except GoalswapError as exc:
        print(f"goalswap {name}: error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # argparse: --help (0), a bad option (2, its line printed)
        if exc.code is None or isinstance(exc.code, int):
            return exc.code or 0
        print(exc.code, file=sys.stderr)  # sys.exit("message"), as the interpreter does
        return 1
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        # the reader went away (``goalswap monitor --once | head``): stop quietly, as
        # Unix tools do; stdout is pointed at /dev/null so the interpreter's final flush
        # does not raise again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, what a shell reports for a killed writer


# commands whose process ends with os._exit once its answer is out: a zenoh session's
# runtime threads can abort the interpreter's finalization ("FATAL: exception not rethrown",
# exit -6, seen once in a full test run under load), and a healthcheck's exit status is its
# whole answer (docker reads 0 / 1)
_HARD_EXIT = frozenset({"health"})


def run() -> None:
    """The ``goalswap`` process: :func:`main`, then the exit (hard for ``_HARD_EXIT``)."""
    code = main()
    if sys.argv[1:2] and sys.argv[1] in _HARD_EXIT:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    run()
