"""Scenario.initial_state keeps drawn vehicles out of contact (2 x vehicle_radius_m apart):
what `goalswap scenario` generates for quadrotors on the ground started 7 of 10 seeds with
two vehicles in contact (grid --n 40), and `goalswap up` then failed with a collision before
the mission."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from ground.scenario_gen import generate
from gscommon.scenario import ScenarioError, parse_scenario


@pytest.mark.parametrize(("kind", "n", "extra"), [
    ("grid", 40, {"model": "quadrotor"}),
    ("sphere", 14, {"model": "quadrotor"}),
    ("grid", 7, {"dim": 2, "spacing": 0.3}),
])
def test_generated_starts_are_never_in_contact(kind, n, extra):
    sc = parse_scenario(generate(kind, n, **extra))
    contact = 2.0 * sc.safety.vehicle_radius_m
    for seed in range(10):
        p, _ = sc.initial_state(seed)
        assert pdist(p).min() >= contact, seed
        lo, hi = sc.initial.position_low, sc.initial.position_high
        assert np.all(p >= lo) and np.all(p <= hi)


def test_a_draw_without_contact_is_the_plain_uniform_draw(pentagon):
    p, v = pentagon.initial_state(3)
    rng = np.random.default_rng(3)
    ini = pentagon.initial
    assert np.array_equal(p, rng.uniform(ini.position_low, ini.position_high,
                                         size=p.shape))
    assert np.array_equal(v, rng.uniform(ini.velocity_low, ini.velocity_high, size=v.shape))


def test_a_box_too_small_for_the_vehicles_is_named():
    text = generate("grid", 9, dim=2).replace("position_low = [", "position_low = [0.0, 0.0]\n"
                                              "# was [", 1)
    text = text.replace("position_high = [", "position_high = [0.1, 0.1]\n# was [", 1)
    sc = parse_scenario(text)
    with pytest.raises(ScenarioError, match=r"\[initial.position_low\] the box .* cannot hold "
                                            r"9 vehicles"):
        sc.initial_state(0)


def test_goals_on_top_of_each_other_are_named_not_the_safety_keys_nobody_wrote(pentagon):
    """Goal 2 equal to goal 1 (or 1e-5 m from it) in a file without [safety]: the error is
    the goals', naming the pair; it used to blame [safety.min_separation_m] or
    [safety.vehicle_radius_m]."""
    text = pentagon.source and open(pentagon.source).read()
    g1 = "[0.796, 0.0]"
    assert g1 in text and "[safety]" not in text
    for second in ("[0.796, 0.0]", "[0.79601, 0.0]"):
        bad = text.replace("[0.246, 0.757]", second, 1)
        with pytest.raises(ScenarioError, match=r"\[slots.goals\] goals 1 and 2 are "
                                                r"[0-9.e-]+ m apart"):
            parse_scenario(bad, "bad.toml")
    # with the vehicle given, a too-large vehicle is still the radius's fault
    sized = text.replace("[0.246, 0.757]", "[0.6, 0.0]", 1) + "\n[safety]\nvehicle_radius_m = 0.1\n"
    with pytest.raises(ScenarioError, match=r"\[safety.vehicle_radius_m\]"):
        parse_scenario(sized, "sized.toml")
