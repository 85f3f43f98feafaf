"""Fuzz the file readers for a given time; report executions and crashes per format.

A *crash* is any exception other than :class:`nurbsfit.errors.InputError` (and its
subclasses) escaping ``nurbsfit.read_mesh`` (STL ASCII/binary, OBJ, PLY ASCII/binary,
OFF), ``nurbsfit.read_nurbsfit`` (JSON) or ``nurbsfit.read_gismo`` (G+Smo XML); an
input that runs past ``--timeout`` seconds or past the memory limit is reported too.

With ``atheris`` installed (``pip install nurbsfit[fuzz]``) each format is fuzzed by
libFuzzer in a child process (coverage-guided over the nurbsfit modules, seeded with a
valid file of that format); without it, the same readers are driven by the seeded
random mutations of ``tests/test_fuzz_readers.py`` (truncation, bit flips, spliced
headers, ...).  Crashing inputs are saved under ``--out`` (default a temp folder).

    OPENBLAS_NUM_THREADS=1 python benchmarks/fuzz_readers.py --seconds 600
    python benchmarks/fuzz_readers.py --seconds 60 --formats obj json --engine random
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))


def _signature(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    where = f"{Path(tb[-1].filename).name}:{tb[-1].lineno}" if tb else "?"
    return f"{type(exc).__name__} at {where}"


class _Stats:
    def __init__(self, path: Path, out: Path, fmt: str):
        self.path, self.out, self.fmt = path, out, fmt
        self.execs = 0
        self.crashes: dict[str, int] = {}
        self.last = 0.0

    def record(self, data: bytes, exc: BaseException | None, *, force=False):
        self.execs += 1
        if exc is not None:
            sig = _signature(exc)
            if sig not in self.crashes:
                (self.out / f"crash-{self.fmt}-{len(self.crashes)}.bin").write_bytes(data)
            self.crashes[sig] = self.crashes.get(sig, 0) + 1
        now = time.monotonic()
        if force or exc is not None or now - self.last > 1.0:
            self.last = now
            tmp = self.path.with_suffix(".tmp")
            tmp.write_text(json.dumps({"execs": self.execs, "crashes": self.crashes}))
            os.replace(tmp, self.path)


def _child(fmt: str, seconds: float, stats_path: Path, out: Path, engine: str, timeout: int, rss_mb: int):
    if engine == "atheris":
        import atheris

        with atheris.instrument_imports(include=["nurbsfit"]):
            import test_fuzz_readers as fz
    else:
        import test_fuzz_readers as fz
    from nurbsfit.errors import InputError

    suffix, seed = fz.SEEDS[fmt]
    reader = fz.READERS[suffix]
    case = Path(tempfile.mkdtemp(prefix=f"fuzz-{fmt}-")) / f"case{suffix}"
    stats = _Stats(stats_path, out, fmt)

    def one(data: bytes):
        case.write_bytes(data)
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                reader(case)
                exc = None
            except InputError:
                exc = None
            except Exception as e:  # noqa: BLE001 - what we count
                exc = e
        stats.record(data, exc)

    # first call outside the fuzzer: lazy imports (trimesh for PLY) must not count as a slow input
    case.write_bytes(seed)
    reader(case)
    if engine == "atheris":
        corpus = Path(tempfile.mkdtemp(prefix=f"corpus-{fmt}-"))
        (corpus / f"seed{suffix}").write_bytes(seed)
        atheris.Setup([sys.argv[0], f"-max_total_time={int(seconds)}", f"-timeout={timeout}",
                       f"-rss_limit_mb={rss_mb}", "-seed=1", f"-artifact_prefix={out}/{fmt}-",
                       "-max_len=65536", str(corpus)], one)
        atheris.Fuzz()
    else:
        import random

        rng = random.Random(1)
        kinds = ["truncate", "flip", "byte", "splice", "repeat", "digits", "delete"]
        donors = [d for k, (_, d) in sorted(fz.SEEDS.items()) if k != fmt]
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if rng.random() < 0.1:
                data = rng.randbytes(rng.randrange(600))
            else:
                ops = [(rng.choice(kinds), rng.random(), rng.randrange(2**16)) for _ in range(rng.randint(1, 4))]
                data = fz.mutate(seed, ops, rng.choice(donors))
            one(data)
    stats.record(b"", None, force=True)
    stats.execs -= 1


def main(argv=None):
    import test_fuzz_readers as fz

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="total fuzzing time, split over the formats")
    ap.add_argument("--formats", nargs="+", default=sorted(fz.SEEDS), choices=sorted(fz.SEEDS))
    ap.add_argument("--engine", choices=["auto", "atheris", "random"], default="auto")
    ap.add_argument("--timeout", type=int, default=20, help="seconds one input may take (atheris)")
    ap.add_argument("--rss-mb", type=int, default=3000, help="memory limit of a fuzzing child (atheris)")
    ap.add_argument("--out", type=Path, default=None, help="folder for crashing inputs")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--stats", type=Path, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    engine = a.engine
    if engine == "auto":
        try:
            import atheris  # noqa: F401
            engine = "atheris"
        except ImportError:
            engine = "random"
            print("atheris is not installed: falling back to seeded random mutations", flush=True)
    out = a.out or Path(tempfile.mkdtemp(prefix="nurbsfit-fuzz-out-"))
    out.mkdir(parents=True, exist_ok=True)
    if a.child:
        _child(a.child, a.seconds, a.stats, out, engine, a.timeout, a.rss_mb)
        return 0
    per = a.seconds / len(a.formats)
    print(f"engine {engine}, {per:.0f} s per format, crashing inputs -> {out}", flush=True)
    print(f"{'format':12s} {'seconds':>8s} {'execs':>9s} {'execs/s':>8s} {'crashes':>8s}  notes", flush=True)
    total_e = total_c = 0
    for fmt in a.formats:
        stats = out / f"stats-{fmt}.json"
        t0 = time.monotonic()
        proc = subprocess.run([sys.executable, __file__, "--child", fmt, "--seconds", str(per), "--stats",
                               str(stats), "--engine", engine, "--out", str(out), "--timeout", str(a.timeout),
                               "--rss-mb", str(a.rss_mb)], capture_output=True, text=True,
                              timeout=per + 120)
        dt = time.monotonic() - t0
        s = json.loads(stats.read_text()) if stats.exists() else {"execs": 0, "crashes": {}}
        n_crash = sum(s["crashes"].values())
        notes = "; ".join(f"{k} x{v}" for k, v in s["crashes"].items())
        if proc.returncode != 0 and not n_crash:
            tail = [ln for ln in proc.stderr.splitlines() if "ERROR" in ln or "Error" in ln][-1:]
            notes = f"child exit {proc.returncode}: {' '.join(tail)[:100]}"
            n_crash += 1
        total_e += s["execs"]
        total_c += n_crash
        print(f"{fmt:12s} {dt:8.1f} {s['execs']:9d} {s['execs'] / max(dt, 1e-9):8.1f} {n_crash:8d}  {notes}",
              flush=True)
    print(f"{'total':12s} {a.seconds:8.0f} {total_e:9d} {'':8s} {total_c:8d}")
    return 1 if total_c else 0


if __name__ == "__main__":
    sys.exit(main())
