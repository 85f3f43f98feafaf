"""Fuzzing the file readers: random and mutated bytes may raise only InputError (or subclasses).

Seeds are valid files written by nurbsfit's own writers (STL ASCII + binary, OBJ, PLY
ASCII + binary, OFF, nurbsfit/1 JSON, G+Smo XML); hypothesis (seeded, derandomized)
truncates them, flips bits, splices in other files' headers, repeats and inserts
chunks, or replaces them by random bytes.  ``benchmarks/fuzz_readers.py`` runs the same
readers under atheris for a given time.
"""

from __future__ import annotations

import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import nurbsfit
from nurbsfit.errors import InputError

_TMP = Path(tempfile.mkdtemp(prefix="nurbsfit-fuzz-"))


def _seed_mesh():
    s, t = np.meshgrid(np.linspace(0, 1, 4), np.linspace(0, 1, 4), indexing="ij")
    v = np.stack([s, t, 0.1 * s * t], -1).reshape(-1, 3)
    idx = np.arange(16).reshape(4, 4)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return nurbsfit.TriMesh(v, f, name="seed")


def seed_files() -> dict[str, tuple[str, bytes]]:
    """name -> (file suffix, bytes) of one valid file per format."""
    out = {}
    mesh = _seed_mesh()
    for name, suffix, binary in [("stl-binary", ".stl", True), ("stl-ascii", ".stl", False),
                                 ("obj", ".obj", True), ("ply-binary", ".ply", True),
                                 ("ply-ascii", ".ply", False), ("off", ".off", True)]:
        p = _TMP / f"seed-{name}{suffix}"
        nurbsfit.write_mesh(mesh, p, binary=binary)
        out[name] = (suffix, p.read_bytes())
    surf = nurbsfit.Surface(
        knots=(nurbsfit.uniform_knots(2, 1), nurbsfit.uniform_knots(2, 1)), degrees=(2, 2),
        control_points=np.random.default_rng(0).normal(size=(4, 4, 3)))
    nurbsfit.write_nurbsfit(surf, _TMP / "seed.json")
    out["json"] = (".json", (_TMP / "seed.json").read_bytes())
    nurbsfit.write_gismo(surf, _TMP / "seed.xml")
    out["xml"] = (".xml", (_TMP / "seed.xml").read_bytes())
    return out


SEEDS = seed_files()
READERS = {".stl": nurbsfit.read_mesh, ".obj": nurbsfit.read_mesh, ".ply": nurbsfit.read_mesh,
           ".off": nurbsfit.read_mesh, ".json": nurbsfit.read_nurbsfit, ".xml": nurbsfit.read_gismo}


def mutate(data: bytes, ops: list, donor: bytes) -> bytes:
    """Apply mutation ops ``(kind, position fraction, value)`` to ``data``."""
    b = bytearray(data)
    for kind, frac, val in ops:
        pos = int(frac * len(b)) if b else 0
        if kind == "truncate":
            del b[pos:]
        elif kind == "flip" and b:
            b[min(pos, len(b) - 1)] ^= 1 << (val % 8)
        elif kind == "byte" and b:
            b[min(pos, len(b) - 1)] = val % 256
        elif kind == "splice":         # another file's header in front of this file's body
            cut = max(1, int(len(donor) * (val % 100) / 100))
            b[:pos] = donor[:cut]
        elif kind == "repeat":
            n = 1 + val % 64
            b[pos:pos] = b[pos:pos + n] * (1 + val % 3)
        elif kind == "digits":         # a number in a text file becomes huge or negative
            b[pos:pos] = [b"9" * 12, b"-1", b"1e999", b"nan", b"-0"][val % 5]
        elif kind == "delete":
            del b[pos:pos + 1 + val % 32]
    return bytes(b)


def call_reader(suffix: str, data: bytes, tag: str = "case"):
    """Write ``data`` to a file with ``suffix`` and read it; return the exception raised or None."""
    p = _TMP / f"{tag}{suffix}"
    p.write_bytes(data)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            READERS[suffix](p)
        except InputError:
            return None
        except Exception as exc:  # noqa: BLE001 - the property under test
            return exc
    return None


_ops = st.lists(st.tuples(st.sampled_from(["truncate", "flip", "byte", "splice", "repeat", "digits", "delete"]),
                          st.floats(0, 1), st.integers(0, 2**16)), min_size=1, max_size=4)
_FUZZ = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


@pytest.mark.parametrize("fmt", sorted(SEEDS))
def test_seed_files_are_valid(fmt):
    suffix, data = SEEDS[fmt]
    p = _TMP / f"valid-{fmt}{suffix}"
    p.write_bytes(data)
    READERS[suffix](p)   # must not raise


@pytest.mark.parametrize("fmt", sorted(SEEDS))
def test_mutated_files_raise_only_input_errors(fmt):
    suffix, data = SEEDS[fmt]
    others = [d for k, (_, d) in sorted(SEEDS.items()) if k != fmt]

    @_FUZZ
    @given(ops=_ops, donor=st.sampled_from(others))
    def check(ops, donor):
        exc = call_reader(suffix, mutate(data, ops, donor), tag=f"mut-{fmt}")
        assert exc is None, f"{type(exc).__name__}: {exc} (ops {ops})"

    check()


@pytest.mark.parametrize("suffix", sorted(READERS))
def test_random_bytes_raise_only_input_errors(suffix):
    @_FUZZ
    @given(data=st.binary(max_size=600) | st.text(max_size=300).map(lambda s: s.encode("utf-8")))
    def check(data):
        exc = call_reader(suffix, data, tag="rnd")
        assert exc is None, f"{type(exc).__name__}: {exc}"

    check()
