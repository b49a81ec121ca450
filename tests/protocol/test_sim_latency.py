"""The simulator's per-hop latency model (ground/sim/latency.py): measured quantiles drawn per
message, seeded; what a long tail does to the sim's exchanges; ``goalswap sim --latency``."""

from __future__ import annotations

import json
import random
from pathlib import Path

import numpy as np
import pytest

from ground.cli import main as goalswap
from ground.sim.cli import field_timers, resolve_latency, run_scenario
from ground.sim.engine import LockstepSim, SimConfig
from ground.sim.latency import (
    FIELD,
    FIELD_HOPS,
    FIELD_HOPS_14,
    LEVELS,
    HopLatency,
    LatencyError,
    SizedHops,
    load_latency,
)
from ground.sim.memlink import LinkModel, MemLink
from ground.sim.protocol_assigner import ProtocolAssigner

ROOT = Path(__file__).resolve().parents[2]


def _flat(ms: float) -> HopLatency:
    """Every hop takes exactly ``ms``."""
    return HopLatency(LEVELS, {"all": (ms * 1e-3,) * len(LEVELS)}, {"all": 1})


def _tail(fast_ms: float, slow_ms: float, slow_share: float) -> HopLatency:
    """A share ``slow_share`` of the hops takes ``slow_ms``, the rest ``fast_ms``."""
    qs = tuple(fast_ms * 1e-3 if q <= 1 - slow_share else slow_ms * 1e-3 for q in LEVELS)
    return HopLatency(LEVELS, {"all": qs}, {"all": 1})


def test_draws_reproduce_the_measured_quantiles():
    model = HopLatency.of_samples({"vote": [0.001 * k for k in range(1, 101)],
                                   "ack": [0.5] * 5})  # too few acks: the pooled one
    rng = random.Random(1)
    votes = [model.sample_s("vote", rng) for _ in range(20000)]
    for q in (0.1, 0.5, 0.9, 0.99):
        np.testing.assert_allclose(np.quantile(votes, q), model.quantile_s("vote", q),
                                   atol=0.002)
    np.testing.assert_allclose(model.quantile_s("vote", 0.5), 0.0505, atol=1e-9)
    assert model.of_kind("ack") == model.of_kind("all") == model.of_kind("query")
    assert min(votes) >= 0.001 and max(votes) <= 0.1


def test_the_model_survives_its_json_form_and_bad_files_name_what_is_wrong(tmp_path):
    f = tmp_path / "hops.json"
    f.write_text(json.dumps(FIELD_HOPS.to_dict()))
    back = load_latency(f)
    for kind in ("prepare", "vote", "decision", "ack", "query"):
        np.testing.assert_allclose(back.of_kind(kind), FIELD_HOPS.of_kind(kind), atol=1e-6)
    bad = FIELD_HOPS.to_dict()
    bad["quantiles_ms"]["all"] = bad["quantiles_ms"]["all"][::-1]
    f.write_text(json.dumps(bad))
    with pytest.raises(LatencyError, match=r"hops.json: quantiles.all: expected non-decreasing"):
        load_latency(f)
    f.write_text("{")
    with pytest.raises(LatencyError, match="hops.json: not JSON"):
        load_latency(f)
    with pytest.raises(LatencyError, match="cannot read"):
        load_latency(tmp_path / "missing.json")
    with pytest.raises(LatencyError, match="levels"):
        HopLatency((0.0, 0.7, 0.5, 1.0), {"all": (0.0,) * 4}, {})


def test_memlink_hop_delay_is_drawn_from_its_seed():
    def run(seed: int) -> list[float]:
        link: MemLink[str] = MemLink(LinkModel(delay_s=0.001), seed,
                                     lambda msg, t, rng: FIELD_HOPS.sample_s(msg, rng))
        for k in range(50):
            link.send(0.0, 0, 1, ("vote", "ack")[k % 2])
        return [d.t_s for d in link.pending()]

    assert run(3) == run(3)
    assert run(3) != run(4)
    assert min(run(3)) >= 0.001 + FIELD_HOPS.quantile_s("ack", 0.0) - 1e-12


def test_a_fifo_link_delivers_in_send_order_however_long_each_draw():
    slow_first = iter([0.150, 0.001, 0.001])
    link: MemLink[int] = MemLink(LinkModel(), 0, lambda msg, t, rng: next(slow_first),
                                 fifo=True)
    for k, t in enumerate((0.0, 0.02, 0.04)):
        link.send(t, 0, 1, k)
    assert [(d.payload, d.t_s) for d in link.pop_due(1.0)] == [(0, 0.150), (1, 0.150),
                                                               (2, 0.150)]


def _protocol(sc, hops, seed=3, duration=1.0):
    return run_scenario(sc, ["with_ga"], "paper", seed, duration, 1e-3,
                        assignment="protocol", at_rest=True, hops=hops)["with_ga"]


def test_the_sim_with_the_field_model_is_deterministic_per_seed(pentagon):
    a, b = _protocol(pentagon, FIELD_HOPS), _protocol(pentagon, FIELD_HOPS)
    assert a.swaps and [s["t"] for s in a.swaps] == [s["t"] for s in b.swaps]
    assert a.integral_sum_delta_sq == b.integral_sum_delta_sq
    assert a.assigner_stats == b.assigner_stats


def _commit_waits(sc, hops, seed, duration=1.0):
    asg = ProtocolAssigner(sc, "paper", 1e-3, 0.0, seed=seed, hops=hops,
                           timers=field_timers(sc))
    cfg = SimConfig(assignment=True, seed=seed, duration_s=duration, control_dt_s=1e-3,
                    at_rest=True)
    res = LockstepSim(sc, cfg, "with_ga", asg).run()
    return res, [tc - asg.initiated[txn] for txn, tc in asg.committed.items()]


def test_hop_latency_delays_the_sims_exchanges_as_in_the_field(pentagon):
    """Example 1's first exchange: initiation at t_k, then PREPARE and vote before the
    initiator commits. With every hop 40 ms it commits >= 80 ms after it initiated, the same
    exchange 78 ms later than with 1 ms hops."""
    flat = _protocol(pentagon, _flat(40.0))
    lat = flat.assigner_stats["latency_commit_s"]
    assert flat.swaps and lat["p50"] >= 0.080 - 1e-9
    fast = _protocol(pentagon, _flat(1.0))
    assert fast.swaps[0]["agents"] == flat.swaps[0]["agents"]
    assert fast.swaps[0]["t"] + 2 * 0.039 - 1e-9 <= flat.swaps[0]["t"]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_long_tail_delays_exchanges_and_retransmissions_do_not_hide_it(pentagon, seed):
    """A tail (10 % of hops 150 ms, 75 % 1 ms) delays Example 1's first exchange by a slow
    hop, as a busy receiver does in the field: the PREPARE's retransmission 20 ms later
    queues behind the slow original on its link (fifo) instead of overtaking it."""
    tail_run, tail = _commit_waits(pentagon, _tail(1.0, 150.0, 0.25), seed)
    fast_run, fast = _commit_waits(pentagon, _flat(1.0), seed)
    assert max(fast) < 0.005 and tail_run.swaps and fast_run.swaps
    assert tail_run.swaps[0]["t"] >= fast_run.swaps[0]["t"] + 0.080, (tail, fast)
    assert max(tail) >= 0.100


def test_resolve_latency_follows_the_options():
    assert resolve_latency(None, None, 0.0) == (FIELD, 0.0)
    assert resolve_latency(None, 5.0, 0.0) == (None, 0.005)
    assert resolve_latency("constant", None, 0.0) == (None, 0.005)
    assert resolve_latency("field", 2.0, 0.0) == (FIELD, 0.002)


def _protocol_link(tmp_path, scenario: str, duration_s: float) -> dict:
    """summary.json's ``link`` of a short ``goalswap sim --assignment protocol`` run."""
    out = tmp_path / Path(scenario).stem
    rc = goalswap(["sim", scenario, "--duration", str(duration_s), "--quiet", "--no-figures",
                   "--assignment", "protocol", "--at-rest", "--out", str(out)])
    assert rc == 0
    return json.loads((out / "summary.json").read_text())["link"]


def test_cli_protocol_run_says_which_latency_it_modelled(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    link = _protocol_link(tmp_path, "scenarios/pentagon.toml", 0.5)
    assert link["delay_ms"] == 0.0 and link["hops"] == FIELD_HOPS.to_dict()
    bad = tmp_path / "bad.json"
    bad.write_text("[]")
    rc = goalswap(["sim", "scenarios/pentagon.toml", "--assignment", "protocol",
                   "--latency", str(bad), "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2 and "bad.json: expected a map with schema" in err
    assert not (tmp_path / "x").exists()  # refused before anything ran


def test_the_field_model_is_the_one_measured_nearest_the_swarms_size():
    assert [FIELD.size_for(n) for n in (1, 5, 8, 9, 14, 50, 1000)] == [5, 5, 5, 14, 14, 14, 14]
    assert FIELD.for_size(5) is FIELD_HOPS and FIELD.for_size(14) is FIELD_HOPS_14
    # on one 2-core machine the 14-agent swarm's hops are the slower ones
    assert FIELD_HOPS_14.quantile_s("all", 0.5) > 5 * FIELD_HOPS.quantile_s("all", 0.5)
    with pytest.raises(LatencyError, match="increasing sizes"):
        SizedHops(((14, FIELD_HOPS_14), (5, FIELD_HOPS)))
    with pytest.raises(LatencyError, match="increasing sizes"):
        SizedHops(())


def test_example_2_s_protocol_sim_models_the_hops_measured_at_its_size(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)
    link = _protocol_link(tmp_path, "scenarios/sphere14.toml", 0.2)
    assert link["hops"] == FIELD_HOPS_14.to_dict()


def test_phases_give_early_hops_their_own_distribution_and_survive_json():
    early = [(0.050, t / 1000) for t in range(0, 100)]  # 50 ms hops sent before 0.1 s
    late = [(0.002, 0.1 + t / 100) for t in range(0, 100)]
    model = HopLatency.of_timed({"vote": early + late}, [0.1])
    rng = random.Random(0)
    assert model.sample_s("vote", rng, 0.05) == pytest.approx(0.050)
    assert model.sample_s("vote", rng, 0.5) == pytest.approx(0.002)
    assert model.sample_s("vote", rng) == pytest.approx(0.002)  # no time: the last phase
    back = HopLatency.from_dict(json.loads(json.dumps(model.to_dict())))
    assert back.at(0.05).of_kind("vote") == pytest.approx(model.at(0.05).of_kind("vote"))
    with pytest.raises(LatencyError, match="phases"):
        HopLatency(LEVELS, model.quantiles_s, {}, "", ((0.2, model), (0.1, model)))


def test_a_run_whose_hops_all_came_before_the_last_edge_still_gives_a_model():
    """Every exchange committed early (the field since protocol I/O on arrival): the phase
    after the last edge has no samples, and it takes all of them instead of failing."""
    early = [(0.001 + t / 1e5, t / 1000) for t in range(0, 100)]  # sent before 0.1 s
    model = HopLatency.of_timed({"vote": early}, [0.15, 0.25])
    rng = random.Random(0)
    assert 0.001 <= model.sample_s("vote", rng, 1.0) <= 0.002
    assert model.counts["all"] == 100
