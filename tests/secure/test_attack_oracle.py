"""The attacks' oracle (ground/attacks) against a real secured router: it tells "cannot
connect", "put denied" and "delivered, then dropped by the receiver" apart by what arrives
at a read-only observer (the ``monitor`` role), as the replay against a secured swarm
relies on (tests/integration/test_attacks.py)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from ground.attacks.observer import Observer
from ground.attacks.rows import REJECTED, Ctx, _put, _zenoh_play
from ground.attacks.target import CannotConnect, Target
from gscommon.keys import Keys
from gscommon.scenario import load_scenario
from gscommon.secure import Profile
from tests.conftest import SCENARIOS
from tests.secure.conftest import SWARM

pytestmark = pytest.mark.integration


@pytest.fixture()
def ctx(profile: Profile, secure_router: str) -> Iterator[Ctx]:
    keys = Keys(SWARM)
    target = Target(secure_router, keys, load_scenario(SCENARIOS / "pentagon.toml"),
                    profile_dir=profile.dir)
    obs = Observer(keys, lambda: target.session("monitor"))
    obs.connect(timeout_s=10.0)
    c = Ctx(target, obs)
    try:
        yield c
    finally:
        c.close()
        obs.close()


def _play(ctx: Ctx, role: str | None, key: str) -> Any:
    return _zenoh_play(ctx, "probe", role, lambda s: {_put(ctx, s, key, b"forged " + key.encode())},
                       lambda t0: None, effect_wait_s=0.2)


def test_the_oracle_names_what_rejected_a_forgery(ctx: Ctx) -> None:
    k = ctx.keys
    with pytest.raises(CannotConnect):
        ctx.target.session(None)
    o = _play(ctx, None, k.cmd())
    assert (o.verdict, o.by) == (REJECTED, "cannot connect"), o.line()
    # follower 3 may not send commands nor publish on follower 1's key: the router drops it
    for key in (k.cmd(), k.ctl(1), k.leader()):
        o = _play(ctx, "follower-3", key)
        assert (o.verdict, o.by) == (REJECTED, "put denied"), (key, o.line())
    # its own key is delivered: what happens next is the receiver's business
    o = _play(ctx, "follower-3", k.ctl(3))
    assert (o.verdict, o.by) == (REJECTED, "receiver dropped"), o.line()
    assert ctx.obs.delivered({b"forged " + k.ctl(3).encode()}, 0.0, 0.1)
