"""The router subject of the generated access rules and the start-up check of rules that
would refuse every link a router dials (pure: no zenoh)."""

from __future__ import annotations

from ground.secure.acl import build_acl
from gscommon.secure import router_link_key, router_link_refusal


def test_only_the_router_subject_is_matched_on_the_certificate_alone() -> None:
    acl = build_acl("s1", [1, 2])
    subjects = {s["id"]: s for s in acl["subjects"]}
    assert subjects["s-router"] == {"id": "s-router", "cert_common_names": ["router"]}
    for sid, sub in subjects.items():
        if sid != "s-router":  # every client: its certificate and its zenoh user
            role = sid.removeprefix("s-")
            assert sub["cert_common_names"] == [role] and sub["usernames"] == [role]
    rules = {r["id"]: r for r in acl["rules"]}
    for rid in ("router-in", "router-out"):
        assert rules[rid]["key_exprs"] == ["gs/s1/**", router_link_key("s1", "*")]


def test_rules_that_refuse_every_dialled_link_are_named() -> None:
    new = build_acl("s1", [1])
    assert router_link_refusal(new, "p/router/acl.json5") is None
    old = build_acl("s1", [1])
    for sub in old["subjects"]:
        if sub["id"] == "s-router":
            sub["usernames"] = ["router"]  # as profiles made before the fix
    why = router_link_refusal(old, "p/router/acl.json5")
    assert why is not None and why.startswith("p/router/acl.json5: ")
    assert "secure init --force" in why
    # a subject without a policy admits nothing either
    unused = build_acl("s1", [1])
    unused["policies"] = [p for p in unused["policies"] if p["subjects"] != ["s-router"]]
    assert router_link_refusal(unused, "x") is not None
    assert router_link_refusal({**old, "enabled": False}, "x") is None
