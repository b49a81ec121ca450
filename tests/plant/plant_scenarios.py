"""Scenario texts for the plant tests (scenarios/ files are owned by another engineer)."""

from __future__ import annotations

from gscommon.scenario import Scenario, parse_scenario


def _scenario(name: str, dim: int, positions: list[list[float]], model: str,
              extra_plant: str = "") -> Scenario:
    return parse_scenario(_text(name, dim, positions, model, extra_plant),
                          source=f"<test {name}>")


def _text(name: str, dim: int, positions: list[list[float]], model: str,
          extra_plant: str = "") -> str:
    n = len(positions)
    goals = [[float(k)] + [0.0] * (dim - 1) for k in range(n)]
    edges = [[k, k + 1] for k in range(1, n)]
    text = f"""
name = "{name}"
dim = {dim}
duration_s = 10.0
[slots]
goals = {goals}
[graph]
edges = {edges}
leader_linked = {list(range(1, n + 1))}
[leader]
[control]
k1 = 1.0
k2 = 2.0
gamma = [1.0, 10.0, 10.0]
[assignment]
period_s = 0.1
comm_range_m = 20.0
[initial]
positions = {positions}
[plant]
model = "{model}"
{extra_plant}
"""
    return text


# vehicles 1 and 2 start 0.15 m apart: in contact (2 x the radius 0.1 m = 0.2 m)
CONTACT_POSITIONS = [[0.0, 0.5], [0.15, 0.5], [3.0, 0.5]]


def contact_scenario_text() -> str:
    """A 2-D double-integrator scenario of 0.1 m vehicles whose 1 and 2 start in contact."""
    return (_text("contact-test", 2, CONTACT_POSITIONS, "double_integrator") +
            "[safety]\nvehicle_radius_m = 0.1\nmin_separation_m = 0.4\n")


def contact_scenario() -> Scenario:
    return parse_scenario(contact_scenario_text(), source="<test contact-test>")


def quad_scenario(n: int = 2) -> Scenario:
    """n quadrotors on the ground, 3 m apart along x (north)."""
    return _scenario("quad-test", 3, [[3.0 * k, 1.0, 0.0] for k in range(n)], "quadrotor")


def di3_scenario(n: int = 2) -> Scenario:
    return _scenario("di3-test", 3, [[3.0 * k, -1.0, 0.0] for k in range(n)],
                     "double_integrator", "max_accel_m_s2 = 8.0")


def di2_scenario(n: int = 3) -> Scenario:
    return _scenario("di2-test", 2, [[2.0 * k, 0.5] for k in range(n)], "double_integrator")


def scenario_text_di2(n: int = 2) -> str:
    """A 2-D double-integrator scenario as TOML text (for the CLI tests)."""
    positions = [[2.0 * k, 0.5] for k in range(n)]
    goals = [[float(k), 0.0] for k in range(n)]
    edges = [[k, k + 1] for k in range(1, n)]
    return f"""
name = "di2-cli"
dim = 2
duration_s = 10.0
[slots]
goals = {goals}
[graph]
edges = {edges}
leader_linked = {list(range(1, n + 1))}
[leader]
[control]
k1 = 1.0
k2 = 2.0
gamma = [1.0, 10.0, 10.0]
[assignment]
period_s = 0.1
comm_range_m = 20.0
[initial]
positions = {positions}
[plant]
model = "double_integrator"
"""
