"""The argparse checks every goalswap command's rate, period, count and key options use
(gscommon/validate.py): what they accept, what they refuse and what the error says."""

from __future__ import annotations

import argparse
import math
import re

import pytest

from gscommon.keys import Keys
from gscommon.validate import (
    CONTROL_RATE_HZ,
    OneLineParser,
    check_key_segment,
    count,
    duration_s,
    in_range,
    interval,
    key_segment,
    number,
    port_number,
)

RATE = number(*CONTROL_RATE_HZ, unit="Hz", what="a control rate")
BEACON = number(0.0, 1000.0, lo_open=True, unit="Hz", what="a beacon rate")


@pytest.mark.parametrize("text, value", [("1", 1.0), ("100", 100.0), ("1000", 1000.0),
                                         ("2.5e2", 250.0), (" 50 ", 50.0)])
def test_rate_in_range_is_returned_as_a_float(text, value):
    assert RATE(text) == value


@pytest.mark.parametrize("text", ["0", "-100", "0.5", "1000.001", "1e9", "nan", "inf",
                                  "-inf", "", "fast", "1e400"])
def test_rate_out_of_range_or_not_a_number_names_range_and_text(text):
    with pytest.raises(argparse.ArgumentTypeError) as exc:
        RATE(text)
    assert str(exc.value) == f"expected a control rate in [1, 1000] Hz, found {text!r}"


def test_open_lower_end_refuses_the_end_itself_and_accepts_just_above():
    with pytest.raises(argparse.ArgumentTypeError, match=r"in \(0, 1000\] Hz, found '0'"):
        BEACON("0")
    with pytest.raises(argparse.ArgumentTypeError, match="found '-20'"):
        BEACON("-20")
    assert BEACON("0.001") == 0.001


def test_open_upper_end():
    prob = number(0.0, 1.0, hi_open=True, what="a probability")
    assert prob("0") == 0.0 and prob("0.999") == 0.999
    with pytest.raises(argparse.ArgumentTypeError, match=r"a probability in \[0, 1\), "
                                                         r"found '1'"):
        prob("1")


def test_interval_and_in_range_agree():
    assert interval(0, 1, lo_open=True) == "(0, 1]"
    assert interval(1, 1000) == "[1, 1000]"
    assert interval(0, 1, hi_open=True) == "[0, 1)"
    assert in_range(1.0, 1.0, 2.0) and not in_range(1.0, 1.0, 2.0, lo_open=True)
    assert in_range(2.0, 1.0, 2.0) and not in_range(2.0, 1.0, 2.0, hi_open=True)
    assert not in_range(math.nan, -math.inf, math.inf)
    assert not in_range(math.inf, 0.0, math.inf)


def test_duration_is_positive_finite_and_bounded_and_inf_only_when_allowed():
    d = duration_s(100.0)
    assert d("0.2") == 0.2 and d("100") == 100.0
    for bad in ("0", "-1", "nan", "101", "inf"):
        with pytest.raises(argparse.ArgumentTypeError, match=r"\(0, 100\] s"):
            d(bad)
    until_stopped = duration_s(100.0, allow_inf=True)
    assert until_stopped("inf") == math.inf and until_stopped("Infinity") == math.inf
    with pytest.raises(argparse.ArgumentTypeError, match=r"\(or inf\)"):
        until_stopped("nan")


def test_count_is_an_integer_in_range():
    n = count(1, 40, "a number of followers")
    assert n("1") == 1 and n("40") == 40
    for bad in ("0", "41", "-3", "2.5", "1e3", "five"):
        with pytest.raises(argparse.ArgumentTypeError,
                           match=rf"a number of followers in 1\.\.40, found {bad!r}"):
            n(bad)


def test_port_number_range():
    assert port_number()("7447") == 7447 and port_number(lo=0)("0") == 0
    for bad in ("0", "65536", "-1"):
        with pytest.raises(argparse.ArgumentTypeError, match=r"a port in 1\.\.65535"):
            port_number()(bad)


@pytest.mark.parametrize("name", ["default", "pentagon", "sphere14", "swarm-2_b", "Ünï",
                                  "x" * 64])
def test_key_segment_accepts_names_zenoh_takes_as_one_chunk(name):
    assert check_key_segment(name) == name
    assert Keys(name).root == f"gs/{name}"


def test_what_we_accept_zenoh_accepts_and_what_zenoh_refuses_we_refuse():
    zenoh = pytest.importorskip("zenoh")
    for name in ("default", "Ünï", "swarm-2_b", "x" * 64):
        zenoh.KeyExpr(f"gs/{check_key_segment(name)}/ctl/1")
    for name in ("a?b", "a#b", "$x", "a$b"):
        with pytest.raises(zenoh.ZError):
            zenoh.KeyExpr(f"gs/{name}/ctl/1")
        with pytest.raises(ValueError):
            check_key_segment(name)


@pytest.mark.parametrize("name, words", [
    ("", "non-empty"), ("a/b", "'/'"), ("a*", "'*'"), ("**", "'*'"), ("$x", "'$'"),
    ("a?b", "'?'"), ("a#b", "'#'"), ("@admin", "'@'"), ("a b", "spaces"), (" a", "spaces"),
    ("a\t", "spaces"), ("a\x00b", "control"), ("x" * 65, "at most 64"),
])
def test_key_segment_refuses_what_zenoh_or_our_key_space_cannot_take(name, words):
    with pytest.raises(ValueError, match=re.escape(words)):
        check_key_segment(name)
    with pytest.raises(argparse.ArgumentTypeError, match=re.escape(words)):
        key_segment(name)
    with pytest.raises(ValueError, match="swarm name"):
        Keys(name)  # the key builder applies the same rule


def test_one_line_parser_prints_one_line_naming_option_and_value(capsys):
    ap = OneLineParser(prog="goalswap agent")
    ap.add_argument("--beacon-hz", type=BEACON, default=20.0)
    ap.add_argument("--swarm", type=key_segment, default="default")
    assert ap.parse_args([]).beacon_hz == 20.0
    for argv, words in ((["--beacon-hz", "0"], "argument --beacon-hz: expected a beacon "
                                                "rate in (0, 1000] Hz, found '0'"),
                        (["--swarm", "a/b"], "argument --swarm: 'a/b'")):
        with pytest.raises(SystemExit) as exc:
            ap.parse_args(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("goalswap agent: error: ")
        assert words in err and err.endswith("(see goalswap agent --help)\n")
