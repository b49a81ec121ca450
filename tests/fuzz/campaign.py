"""The fuzz campaign: ``python3 dev.py fuzz [--n N] [--engine atheris|mutate] [TARGET ...]``.

Runs every target of tests/fuzz/targets.py for ``N`` inputs (default 100000) and prints per
target: inputs, the share that decoded (was accepted by that receiver), the share rejected
with the documented error, crashes and time; exits 1 on any crash, with each crash's input
(hex) and traceback. ``--engine atheris`` (coverage-guided, libFuzzer; the default when
atheris is installed) runs each target in its own process and adds libFuzzer's coverage
counters; ``mutate`` is the in-process seeded mutation engine (tests/fuzz/engine.py).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

# tests.fuzz.* (and through it gscommon, agent, ...) is imported only after atheris has
# set up its instrumentation in the child: a module imported before is not instrumented,
# and libFuzzer would then fuzz it blind


def _have_atheris() -> bool:
    try:
        import atheris  # noqa: F401
    except ImportError:
        return False
    return True


def _atheris_child(name: str, n: int, out: Path) -> None:
    """In a child process: fuzz ``name`` with atheris for ``n`` runs, stats to ``out``."""
    import atheris

    with atheris.instrument_imports(include=["gscommon", "agent", "sim_plant", "ground"]):
        from tests.fuzz.engine import Stats, one
        from tests.fuzz.targets import all_targets

        target = all_targets()[name]()
    stats = Stats(name, engine="atheris")
    t0 = time.perf_counter()

    def dump() -> None:
        stats.seconds = time.perf_counter() - t0
        out.write_text(json.dumps(stats.__dict__))

    def test_one(data: bytes) -> None:
        one(target, data, stats)
        if stats.inputs % 5000 == 0 or stats.inputs >= n:
            dump()

    corpus = Path(tempfile.mkdtemp(prefix=f"gs-fuzz-{name}-"))
    for i, s in enumerate(target.seeds):
        (corpus / f"seed{i}").write_bytes(s)
    atheris.Setup([sys.argv[0], f"-runs={n}", "-seed=1", f"-max_len={target.max_len}",
                   "-print_final_stats=1", str(corpus)], test_one)
    atheris.Fuzz()


def _run_atheris(name: str, n: int) -> Any:
    from tests.fuzz.engine import Stats

    out = Path(tempfile.mkstemp(prefix=f"gs-fuzz-{name}-", suffix=".json")[1])
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, __file__, "--atheris-child", name, "--n", str(n),
                           "--out", str(out)], cwd=ROOT, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        stats = Stats(**json.loads(out.read_text()))
    except (OSError, ValueError, TypeError):
        stats = Stats(name, engine="atheris", crashes=1,
                      tracebacks=[f"atheris child exited {proc.returncode}:\n"
                                  + proc.stderr[-3000:]])
    finally:
        out.unlink(missing_ok=True)
    cov = [ln for ln in proc.stderr.splitlines() if " cov: " in ln]
    if cov:
        stats.coverage = " ".join(w for w in cov[-1].split()[2:6])
    stats.seconds = time.perf_counter() - t0
    return stats


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="dev.py fuzz", description=__doc__.split("\n\n")[0])
    ap.add_argument("targets", nargs="*", help="target names (default: all)")
    ap.add_argument("--n", type=int, default=100_000, help="inputs per target")
    ap.add_argument("--engine", choices=("atheris", "mutate"), default=None)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--atheris-child", help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.atheris_child:
        _atheris_child(args.atheris_child, args.n, Path(args.out))
        return 0
    from tests.fuzz.engine import mutate
    from tests.fuzz.targets import all_targets
    table = all_targets()
    names = args.targets or list(table)
    unknown = [t for t in names if t not in table]
    if unknown:
        ap.error(f"unknown target(s) {', '.join(unknown)}; expected some of {', '.join(table)}")
    engine = args.engine or ("atheris" if _have_atheris() else "mutate")
    if engine == "atheris" and not _have_atheris():
        ap.error("--engine atheris: atheris is not installed (pip install atheris)")
    print(f"[fuzz] {len(names)} targets x {args.n} inputs, engine {engine}", flush=True)
    t0 = time.perf_counter()
    crashes = 0
    for name in names:
        stats = (_run_atheris(name, args.n) if engine == "atheris"
                 else mutate(table[name](), args.n, seed=args.seed))
        print(stats.line(), flush=True)
        crashes += stats.crashes
        for rep, tb in zip(stats.reproducers, stats.tracebacks, strict=False):
            print(f"  crash input {rep[:400]}\n{tb}", flush=True)
        if stats.crashes and not stats.reproducers:
            print("\n".join(stats.tracebacks), flush=True)
    print(f"[fuzz] {crashes} crashes; wall time {time.perf_counter() - t0:.0f} s", flush=True)
    return 1 if crashes else 0


if __name__ == "__main__":
    sys.exit(main())
