"""The router's access-control section (zenoh 1.x ``access_control``), generated from the
swarm name and the follower ids: deny by default, one subject per role matched on the
certificate common name *and* the zenoh user (both must match; another router:
the common name alone, see :func:`build_acl`), and only the keys each role
publishes or reads (docs/deployment.md, "Security"; the key table is gscommon/keys.py).

Zenoh checks every message kind separately and on both directions: *ingress* is what a
client may send or declare, *egress* what the router may deliver to it. Receiving a key
needs ``declare_subscriber`` on ingress and ``put`` on egress; liveliness needs the
subscriber/query on ingress and ``liveliness_token`` on egress. Every role also gets egress
``declare_subscriber`` on the whole swarm prefix: without it a declared publisher never
learns that a subscriber exists and silently drops everything it puts
(/work/shared/reference/zenoh-python.md). Pure: data in, a dict out.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from typing import Any

from gscommon.secure import (
    GROUND,
    LEADER,
    MONITOR,
    PLANT,
    RECORDER,
    ROUTER,
    follower_role,
    router_link_key,
)

__all__ = ["acl_json5", "build_acl"]

_LIVE_READ = ["declare_liveliness_subscriber", "liveliness_query"]


class _Acl:
    def __init__(self) -> None:
        self.rules: list[dict[str, Any]] = []
        self.subjects: list[dict[str, Any]] = []
        self.policies: list[dict[str, Any]] = []

    def rule(self, rid: str, flow: str, messages: Sequence[str], keys: Iterable[str]) -> str:
        self.rules.append({"id": rid, "permission": "allow", "flows": [flow],
                           "messages": list(messages), "key_exprs": list(keys)})
        return rid

    def role(self, role: str, rules: list[str], by_user: bool = True) -> None:
        sid = f"s-{role}"
        subject: dict[str, Any] = {"id": sid, "cert_common_names": [role]}
        if by_user:
            subject["usernames"] = [role]
        self.subjects.append(subject)
        self.policies.append({"id": f"p-{role}", "rules": rules, "subjects": [sid]})

    def reads(self, rid: str, keys: Sequence[str]) -> list[str]:
        """Subscribe to ``keys`` and receive what is put there."""
        return [self.rule(f"{rid}-sub", "ingress", ["declare_subscriber"], keys),
                self.rule(f"{rid}-rx", "egress", ["put", "delete"], keys)]

    def watches(self, rid: str, keys: Sequence[str]) -> list[str]:
        """Subscribe to (and query) liveliness tokens under ``keys`` and see them."""
        return [self.rule(f"{rid}-lsub", "ingress", _LIVE_READ, keys),
                self.rule(f"{rid}-lrx", "egress", ["liveliness_token", "reply"], keys)]


def build_acl(swarm: str, followers: Sequence[int]) -> dict[str, Any]:
    """The ``access_control`` section for swarm ``swarm`` with these follower ids."""
    k = f"gs/{swarm}"
    a = _Acl()
    # what publishers must learn about (see the module docstring): every role
    learn = a.rule("learn-subscribers", "egress", ["declare_subscriber"], [f"{k}/**"])
    for i in followers:
        r = f"f{i}"
        # auction/<id>: the mission-start auction (agent/runtime/auctioneer.py); like ctl/*
        # every follower may read every one (range is a receiver's rule: who is within R
        # changes as they fly), only its own may it put
        sends = [f"{k}/ctl/{i}", f"{k}/est/*/{i}", f"{k}/telemetry/{i}", f"{k}/events/{i}",
                 f"{k}/ack/{i}", f"{k}/swap/*/{i}", f"{k}/auction/{i}"]
        reads = [f"{k}/est/**", f"{k}/ctl/*", f"{k}/swap/{i}/*", f"{k}/leader/state",
                 f"{k}/cmd", f"{k}/events/leader", f"{k}/telemetry/*", f"{k}/auction/*"]
        a.role(follower_role(i), [
            learn,
            a.rule(f"{r}-put", "ingress", ["put"], sends),
            a.rule(f"{r}-token", "ingress", ["liveliness_token"],
                   [f"{k}/alive/{i}", f"{k}/ready/{i}"]),
            *a.reads(r, reads),
            *a.watches(r, [f"{k}/alive/*", f"{k}/ready/*", f"{k}/leader/alive"]),
        ])
    a.role(LEADER, [
        learn,
        a.rule("leader-put", "ingress", ["put"], [f"{k}/leader/state", f"{k}/events/leader"]),
        a.rule("leader-token", "ingress", ["liveliness_token"], [f"{k}/leader/alive"]),
        *a.reads("leader", [f"{k}/cmd", f"{k}/auction/*"]),  # the auction gate's digests
        *a.watches("leader", [f"{k}/alive/*", f"{k}/ready/*"]),
    ])
    a.role(GROUND, [
        learn,
        a.rule("ground-put", "ingress", ["put"], [f"{k}/cmd"]),
        *a.reads("ground", [f"{k}/ack/*", f"{k}/leader/state", f"{k}/events/leader"]),
        *a.watches("ground", [f"{k}/alive/*"]),
    ])
    for ro in (MONITOR, RECORDER):
        a.role(ro, [learn, *a.reads(ro, [f"{k}/**"]), *a.watches(ro, [f"{k}/**"])])
    a.role(PLANT, [
        learn,
        a.rule("plant-put", "ingress", ["put"],
               [f"{k}/truth/*", f"{k}/plant/stats", f"{k}/events/plant"]),
    ])
    # another router of the same swarm (multi-host: routers connect to each other): the
    # link carries everyone's traffic, so it may carry anything of this swarm, and the
    # routers' link check tokens (gscommon/secure.router_link_key: what lets a router say
    # that a link is up but refused). Matched on the certificate CN alone: zenoh's
    # user/password authenticates the dialling side only, so the router that `--connect`ed
    # has no user name for the router it dialled (zenoh-transport: the user is recorded by
    # the accepting side's usrpwd exchange only), and a subject that also asked for the
    # user `router` denied everything on that link, both ways, silently. The CN is enough:
    # mutual TLS proved it with the profile's CA (a public CA issues no certificate for the
    # one-label name `router`), and the accepting router still checks the password.
    every = ["put", "delete", "declare_subscriber", "liveliness_token", *_LIVE_READ, "reply"]
    link = [f"{k}/**", router_link_key(swarm, "*")]
    a.role(ROUTER, [a.rule("router-in", "ingress", every, link),
                    a.rule("router-out", "egress", every, link)], by_user=False)
    return {"enabled": True, "default_permission": "deny", "rules": a.rules,
            "subjects": a.subjects, "policies": a.policies}


def acl_json5(swarm: str, followers: Sequence[int]) -> str:
    """:func:`build_acl` as the text of ``router/acl.json5`` (JSON is valid JSON5)."""
    return json.dumps(build_acl(swarm, followers), indent=1) + "\n"
