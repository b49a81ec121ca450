"""The parameter microservice: PARAM_REQUEST_LIST / _READ / PARAM_SET -> PARAM_VALUE, as PX4
answers them (INT32 bytewise in the float field), over pymavlink on loopback against a real
PlantServer thread, plus the pure table and a fuzz loop through the offline endpoint."""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Callable
from typing import Any

import pytest
from conftest import PORTS, PlantFactory
from hypothesis import given, settings
from hypothesis import strategies as st
from plant_client import NAN, Client, poll
from plant_scenarios import di3_scenario, quad_scenario
from pymavlink.dialects.v20 import common as mavlink
from test_plant_protocol import enter_offboard
from test_plant_robustness import KEY, _offline_endpoint

from sim_plant.commander import Command, Commander, CommanderConfig, Observation
from sim_plant.errors import ParamRejected
from sim_plant.params import PARAMS, TYPE_INT32, TYPE_REAL32, decode_value, find, set_value
from sim_plant.px4 import Mode

ClientFactory = Callable[..., Client]
ARM, TAKEOFF = 400, 22
NAMES = {"COM_DISARM_LAND", "COM_DISARM_PRFLT", "COM_OBL_RC_ACT", "COM_OF_LOSS_T",
         "MIS_TAKEOFF_ALT", "MPC_LAND_SPEED", "NAV_RCL_ACT"}


def int_bits(v: int) -> float:
    """An INT32 as PX4 puts it in param_value: its bytes read as a float32."""
    return float(struct.unpack("<f", struct.pack("<i", v))[0])


def value_of(m: Any) -> float | int:
    """A PARAM_VALUE's value, decoded by its type as MAVSDK and QGC do."""
    if m.param_type == TYPE_INT32:
        return int(struct.unpack("<i", struct.pack("<f", m.param_value))[0])
    assert m.param_type == TYPE_REAL32
    return float(m.param_value)


def read(c: Client, name: str, target: int = 1) -> Any:
    c.mav.param_request_read_send(target, 1, name.encode(), -1)
    return c.wait("PARAM_VALUE", lambda m: m.param_id == name, timeout_s=2.0, sysid=target)


def set_param(c: Client, name: str, value: float, ptype: int, target: int = 1) -> Any:
    """PARAM_SET, returns the PARAM_VALUE that answers it."""
    c.drain()
    c.mav.param_set_send(target, 1, name.encode(), value, ptype)
    return c.wait("PARAM_VALUE", lambda m: m.param_id == name, timeout_s=2.0, sysid=target)


# ---------------------------------------------------------------------- pure


def test_table_has_every_honoured_parameter_with_todays_defaults() -> None:
    cfg = CommanderConfig()
    assert {p.name for p in PARAMS} == NAMES
    assert [p.name for p in PARAMS] == sorted(NAMES)  # PX4 lists in name order
    for spec in PARAMS:
        assert hasattr(cfg, spec.field)
    got = {p.name: getattr(cfg, p.field) for p in PARAMS}
    assert got == {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 5, "NAV_RCL_ACT": 2,
                   "MIS_TAKEOFF_ALT": 2.5, "COM_DISARM_PRFLT": 10.0, "COM_DISARM_LAND": 2.0,
                   "MPC_LAND_SPEED": 0.7}


def test_set_value_checks_type_range_and_what_the_plant_can_fly() -> None:
    cfg = CommanderConfig()
    spec = find("COM_OBL_RC_ACT")
    assert spec is not None
    assert set_value(cfg, spec[1], int_bits(4), TYPE_INT32).com_obl_rc_act == 4
    with pytest.raises(ParamRejected, match="type REAL32 sent, the parameter is INT32"):
        set_value(cfg, spec[1], 4.0, TYPE_REAL32)
    with pytest.raises(ParamRejected, match="COM_OBL_RC_ACT: .*Terminate"):
        set_value(cfg, spec[1], int_bits(6), TYPE_INT32)
    with pytest.raises(ParamRejected, match="outside 0..7"):
        set_value(cfg, spec[1], int_bits(8), TYPE_INT32)
    loss = find("COM_OF_LOSS_T")
    assert loss is not None
    for bad in (NAN, math.inf, -0.5, 61.0):
        with pytest.raises(ParamRejected, match="COM_OF_LOSS_T"):
            decode_value(loss[1], bad, TYPE_REAL32)
    # NAV_RCL_ACT 0 (Disabled) is refused only where it would be used (COM_OBL_RC_ACT 0-2),
    # with the CLI's reason
    rcl = find("NAV_RCL_ACT")
    assert rcl is not None
    assert set_value(cfg, rcl[1], int_bits(0), TYPE_INT32).nav_rcl_act == 0
    pos = set_value(cfg, spec[1], int_bits(0), TYPE_INT32)
    with pytest.raises(ParamRejected, match="without RC PX4 would carry out NAV_RCL_ACT"):
        set_value(pos, rcl[1], int_bits(0), TYPE_INT32)


def _set(c: Commander, name: str, value: float) -> None:
    found = find(name)
    assert found is not None
    c.config = set_value(c.config, found[1], value, TYPE_REAL32)


GROUND = Observation((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), True)
AIR = Observation((0.0, 0.0, 5.0), (0.0, 0.0, 0.0), False)
ARM_CMD = Command(400, (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))


def test_disarm_delays_set_change_when_the_commander_disarms() -> None:
    c = Commander.create(CommanderConfig(), (0.0, 0.0, 0.0))
    _set(c, "COM_DISARM_PRFLT", 1.0)
    c.command(ARM_CMD, 0.0, GROUND)
    c.tick(0.9, GROUND)
    assert c.armed
    c.tick(1.0, GROUND)
    assert not c.armed  # 1 s, not the default 10 s
    _set(c, "COM_DISARM_PRFLT", -1.0)  # PX4: negative disables
    c.command(ARM_CMD, 2.0, GROUND)
    c.tick(60.0, GROUND)
    assert c.armed


def test_land_speed_set_is_the_descent_speed() -> None:
    c = Commander.create(CommanderConfig(), (0.0, 0.0, 0.0))
    _set(c, "MPC_LAND_SPEED", 1.2)
    c.command(ARM_CMD, 0.0, GROUND)
    c.tick(1.0, AIR)
    c.command(Command(21, (0.0,) * 7), 2.0, AIR)  # type: ignore[arg-type]
    assert c.mode is Mode.AUTO_LAND and c.target.vel[2] == pytest.approx(-1.2)


# ---------------------------------------------------------------------- over UDP


def test_list_returns_every_parameter_with_count_and_index(make_plant: PlantFactory,
                                                           make_client: ClientFactory) -> None:
    make_plant(quad_scenario(1))
    c = make_client()
    c.mav.param_request_list_send(1, 1)
    got: dict[int, Any] = {}
    deadline = time.monotonic() + 3.0
    while len(got) < len(NAMES) and time.monotonic() < deadline:
        m = c.wait("PARAM_VALUE", timeout_s=3.0)
        got[m.param_index] = m
    assert sorted(got) == list(range(len(NAMES)))
    assert {m.param_count for m in got.values()} == {len(NAMES)}
    by_name = {m.param_id: m for m in got.values()}
    assert set(by_name) == NAMES
    assert by_name["COM_OBL_RC_ACT"].param_type == TYPE_INT32
    assert value_of(by_name["COM_OBL_RC_ACT"]) == 5  # bytewise, not 5.0
    assert value_of(by_name["NAV_RCL_ACT"]) == 2
    assert by_name["COM_OF_LOSS_T"].param_type == TYPE_REAL32
    assert value_of(by_name["COM_OF_LOSS_T"]) == 1.0
    assert value_of(by_name["MIS_TAKEOFF_ALT"]) == 2.5
    assert by_name["COM_OF_LOSS_T"].get_srcComponent() == 1


def test_read_by_id_and_by_index(make_plant: PlantFactory, make_client: ClientFactory) -> None:
    make_plant(quad_scenario(1))
    c = make_client()
    m = read(c, "NAV_RCL_ACT")
    assert value_of(m) == 2 and m.param_count == len(NAMES)
    c.mav.param_request_read_send(1, 1, b"IGNORED", m.param_index)  # index wins when >= 0
    by_index = c.wait("PARAM_VALUE", timeout_s=2.0)
    assert (by_index.param_id, by_index.param_index) == ("NAV_RCL_ACT", m.param_index)
    c.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    st_ = c.wait("STATUSTEXT", lambda s: "unknown param" in s.text, timeout_s=2.0)
    assert "NO_SUCH_PARAM" in st_.text
    c.mav.param_request_read_send(1, 1, b"", 999)
    c.wait("STATUSTEXT", lambda s: "999" in s.text, timeout_s=2.0)


def test_set_takeoff_altitude_changes_the_takeoff_height(make_plant: PlantFactory,
                                                         make_client: ClientFactory) -> None:
    srv = make_plant(di3_scenario(2))
    gcs = make_client(PORTS.gcs_remote)
    api = make_client()
    ans = set_param(gcs, "MIS_TAKEOFF_ALT", 4.0, TYPE_REAL32)
    assert value_of(ans) == 4.0
    # the change is broadcast on the vehicle's other link too (a companion sees it)
    api.wait("PARAM_VALUE", lambda m: m.param_id == "MIS_TAKEOFF_ALT" and m.param_value == 4.0,
             timeout_s=2.0)
    other = make_client(PORTS.offboard_remote + 1)
    assert value_of(read(other, "MIS_TAKEOFF_ALT", target=2)) == 2.5  # per vehicle
    assert api.command(ARM, 1) == 0
    assert api.command(TAKEOFF, 0, 0, 0, NAN, NAN, NAN, NAN) == 0  # NaN: MIS_TAKEOFF_ALT
    cmdr = srv.endpoint(1).commander
    poll(lambda: cmdr.mode is Mode.AUTO_LOITER, 6.0, "take-off done")
    api.drain()
    lpn = api.wait("LOCAL_POSITION_NED")
    assert lpn.z == pytest.approx(-4.0, abs=0.2)  # 4 m up, not the default 2.5 m


def test_set_offboard_loss_timeout_makes_the_failsafe_sooner(
        make_plant: PlantFactory, make_client: ClientFactory) -> None:
    srv = make_plant(di3_scenario(1))
    c = make_client()
    assert value_of(set_param(c, "COM_OF_LOSS_T", 0.3, TYPE_REAL32)) == pytest.approx(0.3)
    assert value_of(set_param(c, "COM_OBL_RC_ACT", int_bits(4), TYPE_INT32)) == 4  # Land
    assert c.command(ARM, 1) == 0
    assert c.command(TAKEOFF) == 0
    cmdr = srv.endpoint(1).commander
    poll(lambda: cmdr.mode is Mode.AUTO_LOITER, 5.0, "take-off done")
    enter_offboard(c, srv, arm=False)
    c.accel(0.0, 0.0, 0.0)
    poll(lambda: cmdr.mode is not Mode.OFFBOARD, 2.0, "offboard-loss failsafe", step_s=0.002)
    last = cmdr.last_setpoint_s
    assert last is not None
    assert srv.now_s() - last < 0.9  # well before the default 1 s
    assert cmdr.mode is Mode.AUTO_LAND  # the COM_OBL_RC_ACT just set, not the default Hold


def test_bad_sets_leave_the_value_and_answer_the_current_one(
        make_plant: PlantFactory, make_client: ClientFactory) -> None:
    srv = make_plant(quad_scenario(1))
    c = make_client()
    cnt = srv.counters[1]
    assert value_of(set_param(c, "COM_OBL_RC_ACT", 4.0, TYPE_REAL32)) == 5  # wrong type
    assert value_of(set_param(c, "COM_OBL_RC_ACT", int_bits(6), TYPE_INT32)) == 5  # Terminate
    assert value_of(set_param(c, "COM_OBL_RC_ACT", int_bits(-3), TYPE_INT32)) == 5  # range
    assert value_of(set_param(c, "COM_OF_LOSS_T", 100.0, TYPE_REAL32)) == 1.0  # range
    assert value_of(set_param(c, "COM_OF_LOSS_T", NAN, TYPE_REAL32)) == 1.0
    assert value_of(set_param(c, "MIS_TAKEOFF_ALT", -1.0, TYPE_REAL32)) == 2.5
    assert cnt["param_rejected"] == 6
    c.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, TYPE_REAL32)
    c.wait("STATUSTEXT", lambda s: "unknown param: NO_SUCH_PARAM" in s.text, timeout_s=2.0)
    c.mav.param_set_send(7, 1, b"COM_OF_LOSS_T", 0.5, TYPE_REAL32)  # another system
    poll(lambda: cnt["rx_wrong_target"] == 1, 2.0, "wrong-target PARAM_SET dropped")
    cfg = srv.endpoint(1).commander.config
    assert (cfg.com_obl_rc_act, cfg.offboard_loss_timeout_s, cfg.takeoff_alt_default_m) == (
        5, 1.0, 2.5)
    assert cnt["rx_unsupported"] == 0 and cnt["rx_handler_errors"] == 0


def test_params_need_a_signature_on_a_signed_link(make_plant: PlantFactory,
                                                  make_client: ClientFactory) -> None:
    srv = make_plant(quad_scenario(1), signing_keys={1: KEY})
    cnt = srv.counters[1]
    unsigned = make_client(wait_first=False)
    poll(lambda: unsigned.recv(0.01) is unsigned or bool(unsigned.conn.clients), 2.0,
         "first datagram from the plant")
    unsigned.mav.param_set_send(1, 1, b"COM_OF_LOSS_T", 0.5, TYPE_REAL32)
    poll(lambda: cnt["rx_unsigned"] >= 1, 2.0, "unsigned PARAM_SET rejected")
    assert srv.endpoint(1).commander.config.offboard_loss_timeout_s == 1.0
    unsigned.close()
    good = make_client(signing_key=KEY)
    ans = set_param(good, "COM_OF_LOSS_T", 0.5, TYPE_REAL32)
    assert ans.get_signed() and value_of(ans) == 0.5
    assert srv.endpoint(1).commander.config.offboard_loss_timeout_s == 0.5


# ---------------------------------------------------------------------- fuzz (offline)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(NAMES) + ["", "X" * 16, "COM_OF_LOSS_\xff"]),
       st.floats(width=32, allow_nan=True, allow_infinity=True),
       st.integers(0, 255), st.integers(-32768, 32767))
def test_any_param_message_is_answered_or_refused_never_raises(
        name: str, value: float, ptype: int, index: int) -> None:
    ep, link = _offline_endpoint()
    pid = name.encode("latin-1")
    for msg in (mavlink.MAVLink_param_set_message(1, 1, pid, value, ptype),
                mavlink.MAVLink_param_request_read_message(1, 1, pid, index),
                mavlink.MAVLink_param_request_list_message(1, 1)):
        ep.handle(msg, link)
    cfg = ep.commander.config
    for spec in PARAMS:  # whatever was set is in range
        v = getattr(cfg, spec.field)
        assert math.isfinite(v) and spec.min_value <= v <= spec.max_value


def test_command_line_values_are_what_the_parameters_read(make_plant: PlantFactory,
                                                          make_client: ClientFactory) -> None:
    """--com-obl-rc-act / --nav-rcl-act (CommanderConfig) are the parameters' values."""
    make_plant(quad_scenario(1), commander=CommanderConfig(com_obl_rc_act=0, nav_rcl_act=3))
    c = make_client()
    assert value_of(read(c, "COM_OBL_RC_ACT")) == 0
    assert value_of(read(c, "NAV_RCL_ACT")) == 3
    # 0 (Position) without RC takes NAV_RCL_ACT's action, so NAV_RCL_ACT 0 is refused now
    assert value_of(set_param(c, "NAV_RCL_ACT", int_bits(0), TYPE_INT32)) == 3
