"""The profile on disk: modes, atomic refusal to overwrite, bundles, show (no secrets), and
the errors a damaged profile gives."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest

from ground.launch.compose import ComposeOptions, build_compose, build_parser
from ground.secure.bundle import bundle_role
from ground.secure.cli import main as secure_main
from ground.secure.cli import show
from ground.secure.init import init_profile
from gscommon.secure import Profile, SecureError, load_profile

SECRETS = ("key.pem", "password")


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def test_secret_files_are_0600_and_directories_0700(profile: Profile) -> None:
    d = profile.dir
    dirs = [p for p in d.rglob("*") if p.is_dir()] + [d]
    assert dirs and all(_mode(p) == 0o700 for p in dirs), [(p, oct(_mode(p))) for p in dirs]
    secrets = [d / "ca.key", d / "router" / "users", *d.glob("mavlink/*.key"),
               *(p for p in d.rglob("*") if p.name in SECRETS)]
    assert len(secrets) == 2 + len(profile.vehicles) + 2 * len(profile.roles)
    assert all(_mode(p) == 0o600 for p in secrets)
    assert _mode(d / "ca.pem") == 0o644 and _mode(d / "profile.json") == 0o644


def test_a_group_readable_secret_is_refused_naming_the_file(tmp_path: Path) -> None:
    p = init_profile(tmp_path / "p", [1])
    key = p.role_dir("follower-1") / "key.pem"
    os.chmod(key, 0o640)
    with pytest.raises(SecureError, match=f"{key}: a secret readable by group or others"):
        load_profile(p.dir).role("follower-1")


def test_init_refuses_to_overwrite_and_profile_json_names_the_public_facts(tmp_path: Path
                                                                          ) -> None:
    p = init_profile(tmp_path / "p", [1, 2], swarm="s1", router_hosts=["router", "10.0.0.2"])
    with pytest.raises(SecureError, match="a profile exists already"):
        init_profile(p.dir, [1, 2])
    meta = json.loads((p.dir / "profile.json").read_text())
    assert meta["followers"] == [1, 2] and meta["swarm"] == "s1"
    assert {"router", "10.0.0.2", "127.0.0.1"} <= set(meta["router_hosts"])
    before = (p.dir / "roles/leader/cert.pem").read_bytes()
    init_profile(p.dir, [1], swarm="s1", force=True)
    assert (p.dir / "roles/leader/cert.pem").read_bytes() != before
    assert not (p.dir / "roles/follower-2").exists()  # nothing stale survives --force


def test_bundle_holds_only_what_the_role_needs(profile: Profile, tmp_path: Path) -> None:
    b = bundle_role(profile, "follower-2", tmp_path / "f2")
    files = sorted(str(p.relative_to(b)) for p in b.rglob("*") if p.is_file())
    assert files == ["ca.pem", "mavlink/vehicle-2.key", "profile.json",
                     "roles/follower-2/cert.pem", "roles/follower-2/key.pem",
                     "roles/follower-2/password"]
    assert _mode(b / "roles/follower-2/key.pem") == 0o600
    bp = load_profile(b)
    assert bp.role("follower-2").password == profile.role("follower-2").password
    with pytest.raises(SecureError, match="missing"):
        bp.role("follower-3")
    plant = bundle_role(profile, "plant", tmp_path / "plant")
    assert sorted(p.name for p in (plant / "mavlink").iterdir()) == [
        f"vehicle-{v}.key" for v in profile.vehicles]
    router = bundle_role(profile, "router", tmp_path / "router")
    assert (router / "router/users").exists() and not (router / "ca.key").exists()


def test_show_and_init_print_no_secret(profile: Profile, capsys: pytest.CaptureFixture[str],
                                       tmp_path: Path) -> None:
    assert secure_main(["init", str(tmp_path / "q"), "--followers", "2"]) == 0
    assert secure_main(["show", str(profile.dir)]) == 0
    out = capsys.readouterr().out + "\n".join(show(profile))
    for role in profile.roles:
        pw = profile.role(role).password
        assert pw not in out
        key = (profile.role_dir(role) / "key.pem").read_text().splitlines()[1]
        assert key not in out
    for v in profile.vehicles:
        assert profile.mavlink_key_path(v).read_text().strip() not in out
    assert "follower-3" in out and "0600" in out
    assert "password=" not in repr(profile.role("leader"))


def test_compose_secure_mounts_each_service_only_its_part(sphere14: object) -> None:
    # the goalswap router (zenohd's secured service: tests/ground/test_compose.py)
    args = build_parser().parse_args(["scenarios/pentagon.toml", "--secure", "../secure",
                                      "--router", "goalswap"])
    doc = build_compose(ComposeOptions(args, []))
    svcs = doc["services"]
    assert svcs["router"]["ports"] == ["127.0.0.1:7447:7447"]
    for name, svc in svcs.items():
        cmd = svc["command"]
        assert cmd[cmd.index("--secure") + 1] == "/secure", name
        for flag in ("--zenoh", "--zenoh-connect", "--listen"):
            if flag in cmd:
                assert cmd[cmd.index(flag) + 1].startswith("tls/"), name
        vols = " ".join(svc.get("volumes", []))
        assert "ca.key" not in vols and "/router/users" not in vols or name == "router"
    a2 = " ".join(svcs["agent-2"]["volumes"])
    assert "roles/follower-2:/secure/roles/follower-2:ro" in a2
    assert "mavlink/vehicle-2.key" in a2 and "follower-3" not in a2 and "vehicle-3" not in a2
    assert "../secure/router:/secure/router:ro" in svcs["router"]["volumes"]
