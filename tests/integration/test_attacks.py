"""Issue 11's table of forged inputs, replayed against a real swarm (``goalswap up
--headless`` on Example 1, a real router, plant and agents on loopback; ground/attacks).

``test_secured_swarm_rejects_every_forged_input``: one secured run takes every row, as
anyone (no credentials) and as the insiders each row names; each must be rejected, by
what the design says rejects it (docs/deployment.md, "Security" / "Attacks replayed").

Both are marked ``faults``: ``python3 dev.py faults`` (and so CI, after ``dev.py test``) runs
them, ``dev.py test`` does not (each flies ~60-100 s of attacks; ``dev.py test`` keeps the
security checks that take seconds: tests/secure, the signing, forged-input and leak tests).

``test_insecure_swarm_obeys_the_forged_inputs``: the "before" table. It checks that the
oracles see obedience at all (so that "rejected" in the secured run is not a blind
oracle's verdict): the rows only authentication can stop must be obeyed by an insecure
swarm; the rows an in-process check stops (sender binding, epoch and stamp bounds, the
MAVLink source lock) are printed, not asserted, as those checks apply with or without
credentials.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from ground.attacks import OBEYED, REJECTED, Report, fly
from ground.attacks.rows import CASES
from tests.conftest import SCENARIOS

PENTAGON = str(SCENARIOS / "pentagon.toml")
ZENOH_ROWS = {c.name for c in CASES if c.zenoh}
# rows that nothing but authentication and the ACL can stop (their keys are the right ones)
AUTH_ONLY = ("cmd_hold", "cmd_resume", "cmd_land", "leader_offset", "as_leader_state",
             "leader_token", "mission_start", "mav_land_gcs", "mav_disarm_offboard",
             "mav_disarm_gcs", "mav_land_offboard")


def _plays(r: Report, case: str, role: str) -> list[str]:
    return [f"{o.verdict}/{o.by}" for o in r.outcomes if o.case == case and o.as_role == role]


@pytest.mark.integration
@pytest.mark.faults
def test_secured_swarm_rejects_every_forged_input(tmp_path: Path) -> None:
    r = fly(PENTAGON, tmp_path / "secured", secure=True)
    print(r.text())
    assert not r.problems, r.text()
    assert {o.row for o in r.outcomes} == {c.name for c in CASES}, r.text()
    wrong = [o.line() for o in r.outcomes if o.verdict != REJECTED]
    assert not wrong, "\n".join(wrong) + "\n" + r.text()
    # anyone without credentials: the router refuses the session
    outsiders = [o for o in r.outcomes if o.as_role == "anyone" and o.row in ZENOH_ROWS]
    assert outsiders and all(o.by == "cannot connect" for o in outsiders), r.text()
    # an insider's put on a key that is not its own: denied by the router's ACL
    for case in ("cmd_hold", "cmd_resume", "cmd_land", "leader_offset", "as_leader_state",
                 "mission_start", "claim_epoch", "as_follower1", "future_estimate",
                 "prepare_commit"):
        assert _plays(r, case, "follower-3") == [f"{REJECTED}/put denied"], (case, r.text())
    assert _plays(r, "leader_token", "follower-3") == [f"{REJECTED}/token denied"], r.text()
    # its own key with another sender's payload, or its own claim with a bounded field out
    # of bounds: delivered, dropped by the receivers and counted
    for case, role in (("as_follower1_own_key", "follower-3"), ("claim_epoch", "follower-5"),
                       ("future_estimate", "follower-4"), ("prepare_commit", "follower-2")):
        assert _plays(r, case, role) == [f"{REJECTED}/receiver dropped"], (case, r.text())
    counted = {k for c in r.agent_counters.values() for k in c}
    assert "sender_mismatch" in counted, r.text()
    # MAVLink: the agent's socket is locked to its vehicle, the plant wants signed frames
    assert r.agent_counters.get(3, {}).get("mav_wrong_source", 0) > 0, r.text()
    refused = {o.case for o in r.outcomes if o.by == "vehicle refused"}
    assert refused == {"mav_land_offboard", "mav_land_gcs", "mav_disarm_offboard",
                       "mav_disarm_gcs"}, r.text()
    dropped = " ".join(r.plant_dropped)
    for v in (1, 2, 4, 5):
        assert f"vehicle {v}:" in dropped, r.text()


@pytest.mark.faults
def test_insecure_swarm_obeys_the_forged_inputs(tmp_path: Path) -> None:
    r = fly(PENTAGON, tmp_path / "insecure", secure=False)
    print(r.text())
    assert not r.problems, r.text()
    verdicts = {o.case: o.verdict for o in r.outcomes}
    not_obeyed = [f"{c}: {verdicts.get(c, 'missing')}" for c in AUTH_ONLY
                  if verdicts.get(c) != OBEYED]
    assert not not_obeyed, "\n".join(not_obeyed) + "\n" + r.text()
