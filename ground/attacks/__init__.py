"""Issue 11's forged inputs replayed against a running swarm, with an oracle for what the
swarm did: obeyed, or rejected and by what (docs/deployment.md, "Security": "Attacks
replayed"). ``goalswap attack`` is the command line (ground/attacks/cli.py)."""

from ground.attacks.observer import Observer
from ground.attacks.replay import Report, fly, replay
from ground.attacks.rows import CASES, NOT_RUN, OBEYED, REJECTED, Case, Outcome
from ground.attacks.target import AttackError, CannotConnect, Target

__all__ = ["CASES", "NOT_RUN", "OBEYED", "REJECTED", "AttackError", "CannotConnect", "Case",
           "Observer", "Outcome", "Report", "Target", "fly", "replay"]
