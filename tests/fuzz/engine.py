"""Two engines over the same targets (tests/fuzz/targets.py):

* :func:`mutate` — in-process, seeded, structure-aware mutation of the seed corpus (byte
  flips, interesting bytes, insert/delete, splices; the structured modes of each target add
  field-level edits). Deterministic for a seed; ``dev.py test`` runs a short campaign with it.
* ``atheris`` — coverage-guided (libFuzzer), one subprocess per target
  (tests/fuzz/campaign.py); ``dev.py fuzz`` uses it when atheris is installed.

Both report the same :class:`Stats`.
"""

from __future__ import annotations

import random
import time
import traceback
from dataclasses import dataclass, field

from tests.fuzz.targets import Target

_INTERESTING = (0x00, 0x01, 0x7F, 0x80, 0xFF, 0xFD, 0xFE, 0xC0, 0xC1, 0x90, 0xDC, 0xDD,
                0xCF, 0xD3, 0xCB, 0xCA)


@dataclass
class Stats:
    target: str
    inputs: int = 0
    decoded: int = 0
    rejected: int = 0  # the documented error type
    crashes: int = 0
    seconds: float = 0.0
    engine: str = "mutate"
    coverage: str = ""  # atheris: libFuzzer's final "cov: N ft: M"
    reproducers: list[str] = field(default_factory=list)  # hex of crashing inputs (first 5)
    tracebacks: list[str] = field(default_factory=list)

    @property
    def decoded_share(self) -> float:
        return self.decoded / self.inputs if self.inputs else 0.0

    def line(self) -> str:
        cov = f"  {self.coverage}" if self.coverage else ""
        return (f"{self.target:<24} {self.inputs:>8} inputs  decoded {self.decoded_share:6.1%}"
                f"  rejected {self.rejected / max(self.inputs, 1):6.1%}  crashes "
                f"{self.crashes}  {self.seconds:7.1f} s  [{self.engine}]{cov}")


def one(target: Target, data: bytes, stats: Stats) -> None:
    """Run one input; classify it into ``stats``."""
    stats.inputs += 1
    try:
        if target.run(data):
            stats.decoded += 1
    except target.allowed:
        stats.rejected += 1
    except Exception:  # noqa: BLE001 - the point: anything else is a finding
        stats.crashes += 1
        if len(stats.reproducers) < 5:
            stats.reproducers.append(data.hex())
            stats.tracebacks.append(traceback.format_exc(limit=8))


def _mutated(rng: random.Random, corpus: list[bytes], max_len: int) -> bytes:
    buf = bytearray(rng.choice(corpus))
    for _ in range(1 + int(rng.expovariate(0.7))):
        op = rng.randrange(8)
        n = len(buf)
        if op == 0 and n:
            buf[rng.randrange(n)] ^= 1 << rng.randrange(8)
        elif op == 1 and n:
            buf[rng.randrange(n)] = rng.choice(_INTERESTING)
        elif op == 2:
            i = rng.randrange(n + 1)
            buf[i:i] = rng.randbytes(rng.randrange(1, 9))
        elif op == 3 and n > 1:
            i = rng.randrange(n)
            del buf[i:i + rng.randrange(1, 9)]
        elif op == 4 and n:
            buf[rng.randrange(n)] = rng.randrange(256)
        elif op == 5:  # splice with another corpus entry
            other = rng.choice(corpus)
            cut = rng.randrange(len(buf) + 1)
            buf = buf[:cut] + other[rng.randrange(len(other) + 1):]
        elif op == 6 and n > 1:
            del buf[rng.randrange(1, n):]
        else:
            buf = bytearray(rng.randbytes(rng.randrange(1, 64)))
    return bytes(buf[:max_len])


def mutate(target: Target, n: int, seed: int = 1, budget_s: float | None = None) -> Stats:
    """``n`` inputs: the seeds first, then mutations of seeds and of inputs that decoded
    (a small feedback loop: a decoded input joins the corpus, up to 256 of them)."""
    rng = random.Random(seed)
    stats = Stats(target.name)
    corpus = list(target.seeds)
    t0 = time.perf_counter()
    for data in target.seeds[:n]:
        one(target, data, stats)
    while stats.inputs < n:
        data = _mutated(rng, corpus, target.max_len)
        dec = stats.decoded
        one(target, data, stats)
        if stats.decoded > dec and len(corpus) < 256 + len(target.seeds) and rng.random() < 0.05:
            corpus.append(data)
        if budget_s is not None and stats.inputs % 256 == 0 and \
                time.perf_counter() - t0 > budget_s:
            break
    stats.seconds = time.perf_counter() - t0
    return stats
