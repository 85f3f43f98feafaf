"""Robustness sweep of the defaults on "scans we have not seen" (issues 12 and 13).

Makes variants of the shared meshes the way real scans differ (small holes, scanner noise, subdivided
dense copies, a rotated + scaled copy, shuffled vertex order, unwelded OBJ, zero-area triangles closing a
T-junction, a small extra component, part of the faces flipped, PLY / OFF copies), writes them to
``/tmp/nurbsfit_unseen`` (never into the project), runs the default CLI on each (``surface`` on all,
``solid`` on closed genus-0 ones, ``segment`` on all; ``timeout 300``, one case at a time) and prints one
row per case: exit code, seconds, patches, RMS / max % of the diagonal, surface-to-mesh max (s>m), the
warnings / notes / error line, and the verdict against the sweep's failure rules:

* a traceback, or exit != 0 without a one-line message;
* ``surface`` exit 0 with RMS > 0.5 % or max > 3 % of the diagonal; ``solid`` exit 0 and not valid;
* more than 2x the seconds of the unmodified mesh;
* a file left in the output folder of a failed run (a partial output);
* a scaled / rotated / reordered copy whose RMS or max differs from the unmodified one by > 5 %
  (relative; the figures are % of the diagonal, so they should not move).

Usage::

    PYTHONPATH=src python benchmarks/bench_unseen.py            # every case (~1 h on one core)
    PYTHONPATH=src python benchmarks/bench_unseen.py --quick    # a subset (~15 min)
    PYTHONPATH=src python benchmarks/bench_unseen.py --only tooth_speck,face_noise05
    PYTHONPATH=src python benchmarks/bench_unseen.py --commands surface

Method choices: the variants are made here with numpy (trimesh only to write PLY / OFF and to subdivide),
seeded, so that a failing case is a file recipe anyone can rebuild (``--write-only`` writes the files and
prints their paths).  Decimated copies are not made (no decimation library in the environment); the
mushroom (226 vertices) and the tooth (1758) stand for coarse scans.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
TMP = Path("/tmp/nurbsfit_unseen")
TIMEOUT = 300

#: base meshes: key -> (shared path, kind)
BASES = {
    "tooth": ("closed/tooth_molar_t8.stl", "closed"),
    "face": ("open/face_fran_cut.stl", "open"),
    "penguin": ("closed/penguin.stl", "closed"),
    "mushroom": ("closed/mushroom_gismo.off", "closed"),
    "torus": ("genus1/torus_oded.stl", "genus1"),
    "duck": ("closed/duck_gismo.stl", "closed"),
}


# ----------------------------------------------------------------------------- variants (numpy, seeded)

def _read(rel):
    from nurbsfit.mesh import read_mesh

    m = read_mesh(str(DATA / rel))
    return np.array(m.vertices), np.array(m.faces)


def _diag(v):
    return float(np.linalg.norm(np.ptp(v, axis=0)))


def _compact(v, f):
    used = np.unique(f)
    remap = np.full(len(v), -1)
    remap[used] = np.arange(len(used))
    return v[used], remap[f]


def punched(v, f, holes, radius):
    """``holes`` round holes (``radius`` times the diagonal) around triangles spread by farthest-point
    sampling from triangle 0 (``bench_segment_general.punched`` reads a file and calls this)."""
    c = v[f].mean(axis=1)
    diag = _diag(v)
    centres = [0]
    d = np.linalg.norm(c - c[0], axis=1)
    for _ in range(holes - 1):
        centres.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(c - c[centres[-1]], axis=1))
    keep = np.ones(len(f), bool)
    for i in centres:
        keep &= np.linalg.norm(c - c[i], axis=1) > radius * diag
    return _compact(v, f[keep])


def noisy(v, f, sigma, seed=0):
    """Normal displacement, N(0, sigma * diagonal)."""
    from nurbsfit.examples.handles import _vertex_normals      # area-weighted, as the generated plates' noise

    rng = np.random.default_rng(seed)
    return v + _vertex_normals(v, f) * (rng.normal(size=len(v)) * sigma * _diag(v))[:, None], f


def subdivided(v, f, times):
    import trimesh

    for _ in range(times):
        v, f = trimesh.remesh.subdivide(v, f)
    return v, f


def rotated_scaled(v, f, scale, seed=1):
    from scipy.spatial.transform import Rotation

    r = Rotation.random(random_state=seed).as_matrix()
    return (v @ r.T) * scale + np.array([3.0, -2.0, 1.0]) * scale * _diag(v), f


def shuffled(v, f, seed=2):
    """Vertex order and face order permuted (the same surface)."""
    rng = np.random.default_rng(seed)
    p = rng.permutation(len(v))
    inv = np.empty_like(p)
    inv[p] = np.arange(len(p))
    return v[p], inv[f][rng.permutation(len(f))]


def degenerate(v, f, count=5, seed=3):
    """``count`` T-junctions closed by a zero-area triangle: triangle (a, b, c) -> (a, m, c), (m, b, c) and
    the sliver (a, b, m) with m the midpoint of ab (manifold, closed meshes stay closed)."""
    rng = np.random.default_rng(seed)
    picks = rng.choice(len(f), size=count, replace=False)
    v = list(v)
    out = [row for i, row in enumerate(f) if i not in set(picks.tolist())]
    for i in picks:
        a, b, c = f[i]
        m = len(v)
        v.append((v[a] + v[b]) / 2)
        out += [[a, m, c], [m, b, c], [a, b, m]]
    return np.array(v), np.array(out)


def speck(v, f):
    """A small tetrahedron (1 % of the diagonal) 10 % of the diagonal beside the bounding box."""
    d = _diag(v)
    o = v.max(axis=0) + 0.1 * d
    t = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) * 0.01 * d + o
    tf = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]) + len(v)
    return np.vstack([v, t]), np.vstack([f, tf])


def part_flipped(v, f, share=0.2):
    """The faces nearest to vertex 0 (``share`` of them) with reversed orientation."""
    c = v[f].mean(axis=1)
    d = np.linalg.norm(c - v[0], axis=1)
    sel = d <= np.quantile(d, share)
    f = f.copy()
    f[sel] = f[sel][:, ::-1]
    return v, f


def unwelded(v, f):
    """Every triangle with its own three vertices (an OBJ as STL exporters write it)."""
    return v[f].reshape(-1, 3), np.arange(3 * len(f)).reshape(-1, 3)


def write(v, f, path):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".obj":  # numpy: exact, and keeps the vertex order (trimesh would merge)
        with open(path, "w") as fh:
            fh.write("".join(f"v {float(a)!r} {float(b)!r} {float(c)!r}\n" for a, b, c in v))
            fh.write("".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f))
        return path
    import trimesh

    tm = trimesh.Trimesh(v, f, process=False)
    tm.export(str(path))
    return path


# ----------------------------------------------------------------------------- cases

def variants(key):
    """(case name, builder returning (v, f), suffix, reference case for invariance or None)."""
    rel, kind = BASES[key]
    base = (lambda: _read(rel))
    out = [(f"{key}", base, ".stl", None)]
    if True:  # a closed scan with holes becomes a disk / several loops; an open one gets more loops
        out += [(f"{key}_hole1", lambda: punched(*base(), 1, 0.03), ".stl", None),
                (f"{key}_holes3", lambda: punched(*base(), 3, 0.02), ".stl", None),
                (f"{key}_holes5", lambda: punched(*base(), 5, 0.01), ".stl", None)]
    out += [(f"{key}_noise01", lambda: noisy(*base(), 0.001), ".stl", None),
            (f"{key}_noise05", lambda: noisy(*base(), 0.005), ".stl", None),
            (f"{key}_sub1", lambda: subdivided(*base(), 1), ".stl", None),
            (f"{key}_sub2", lambda: subdivided(*base(), 2), ".stl", None),
            (f"{key}_rot_e-3", lambda: rotated_scaled(*base(), 1e-3), ".stl", key),
            (f"{key}_rot_e3", lambda: rotated_scaled(*base(), 1e3), ".stl", key),
            (f"{key}_shuffled", lambda: shuffled(*base()), ".obj", key),
            (f"{key}_unwelded", lambda: unwelded(*base()), ".obj", key),
            (f"{key}_degenerate", lambda: degenerate(*base()), ".obj", None),
            (f"{key}_speck", lambda: speck(*base()), ".stl", key),
            (f"{key}_flipped", lambda: part_flipped(*base()), ".obj", key),
            (f"{key}_ply", base, ".ply", key),
            (f"{key}_off", base, ".off", key)]
    return out, kind


#: noise sigma (% of the diagonal) of the noisy variants, added to the accuracy thresholds
NOISE = {"noise01": 0.1, "noise05": 0.5}
#: scale of the rotated + scaled copies
SCALE = {"rot_e-3": 1e-3, "rot_e3": 1e3}

#: the --quick subset (with the unmodified meshes they compare with; ~15 min on one core)
QUICK = {"tooth_hole1", "tooth_noise05", "tooth_rot_e-3", "tooth_speck", "tooth_flipped", "tooth_unwelded",
         "face_noise05", "face_rot_e3", "face_speck", "face_flipped", "penguin_hole1", "mushroom_holes3"}


def run_case(cmd, path, out):
    if out.exists():
        shutil.rmtree(out)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    t = time.perf_counter()
    try:
        p = subprocess.run(["timeout", str(TIMEOUT), sys.executable, "-m", "nurbsfit", cmd, str(path), "-o",
                            str(out)], capture_output=True, text=True, env=env)
        rc, text = p.returncode, p.stdout + p.stderr
    except Exception as exc:  # pragma: no cover
        rc, text = -1, str(exc)
    sec = time.perf_counter() - t
    row = {"cmd": cmd, "rc": rc, "s": sec, "text": text}
    s = {}
    if (out / "summary.json").exists():
        try:
            s = json.loads((out / "summary.json").read_text())
        except ValueError:
            s = {"_bad": True}
    row["summary"] = s
    row["files"] = sorted(p.name for p in out.iterdir()) if out.exists() else []
    if cmd == "surface":
        row["patches"] = s.get("n_patches", 1 if s else None)
        row["rms"] = 100 * s["rms_distance_rel"] if "rms_distance_rel" in s else None
        row["max"] = 100 * s["max_distance_rel"] if "max_distance_rel" in s else None
        row["s2m"] = 100 * s["surface_to_mesh"]["max_distance_rel"] if "surface_to_mesh" in s else None
        row["notes"] = s.get("notes", [])
        row["abs"] = (s["rms_distance"], s["max_distance"]) if "rms_distance" in s else None
    elif cmd == "solid":
        row["valid"] = s.get("is_valid")
        ff = s.get("faces_fit") or {}
        tot = ff.get("total", {}) if isinstance(ff, dict) else {}
        row["rms"] = 100 * tot["rms_distance_rel"] if "rms_distance_rel" in tot else None
        row["max"] = 100 * tot["max_distance_rel"] if "max_distance_rel" in tot else None
        row["patches"] = 6 if s else None
        row["abs"] = (tot["rms_distance"], tot["max_distance"]) if "rms_distance" in tot else None
    else:
        if (out / "segments.json").exists():
            seg = json.loads((out / "segments.json").read_text())
            row["patches"] = seg.get("n_patches")
            row["aspect"] = (seg.get("worst") or {}).get("aspect_ratio")
    return row


def verdict(row, base_row, ref_row):
    bad = []
    text = row["text"]
    if "Traceback" in text:
        bad.append("traceback")
    if row["rc"] in (124, 137):
        bad.append("timeout")
    elif row["rc"] != 0:
        lines = [ln for ln in text.strip().splitlines() if ln.strip()]
        if not lines or len(lines[-1]) < 20:
            bad.append("no message")
        if row["files"]:
            bad.append("partial output " + ",".join(row["files"]))
    else:
        if row["cmd"] == "surface" and row.get("rms") is not None:
            noise = NOISE.get(row.get("case", "").rsplit("_", 1)[-1], 0.0)  # the fit cannot go below the noise
            if row["rms"] > 0.5 + noise or row["max"] > 3.0 + 3 * noise:
                bad.append("accuracy")
        if row["cmd"] == "solid" and row.get("valid") is not True:
            bad.append("invalid solid")
    if base_row is not None and base_row["rc"] == 0 and row["s"] > 2 * base_row["s"] + 5:
        bad.append(f"slow x{row['s'] / base_row['s']:.1f}")
    if ref_row is not None and ref_row["rc"] == 0 and row["rc"] == 0 and row.get("abs") and ref_row.get("abs"):
        # in the mesh's units over the copy's scale: "% of the bounding-box diagonal" moves with a rotation
        # (the axis-aligned box changes: the face's diagonal is 30 % longer rotated) while the fit does not
        sc = SCALE.get(row["case"].split("_", 1)[-1], 1.0)
        for k, (a, b) in zip(("rms", "max"), zip(row["abs"], ref_row["abs"])):
            if abs(a / sc - b) > 0.05 * b:
                bad.append(f"{k} x{a / sc / b:.3g} of the unmodified (absolute)")
    if ref_row is not None and row.get("patches") != ref_row.get("patches") and row["rc"] == 0:
        bad.append(f"patches {ref_row.get('patches')}->{row.get('patches')}")
    return bad


def _msg(row):
    lines = [ln.strip() for ln in row["text"].strip().splitlines() if ln.strip()]
    if row["rc"] != 0:
        return lines[-1][:150] if lines else ""
    notes = row.get("notes") or []
    warn = [ln for ln in lines if "warning" in ln.lower()]
    return "; ".join((warn + [str(n) for n in notes]))[:150]


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    quick = "--quick" in argv
    only = None
    cmds = ("surface", "solid", "segment")
    bases = list(BASES)
    for i, a in enumerate(argv):
        if a == "--only":
            only = set(argv[i + 1].split(","))
        if a == "--commands":
            cmds = tuple(argv[i + 1].split(","))
        if a == "--bases":
            bases = argv[i + 1].split(",")
    write_only = "--write-only" in argv
    print(f"{'case':<22} {'cmd':<8} {'rc':>3} {'s':>6} {'pat':>4} {'RMS%':>6} {'max%':>6} {'s>m%':>6}  "
          "verdict | message")
    results = {}
    n_fail = 0
    for key in bases:
        if not (DATA / BASES[key][0]).exists():
            print(f"{key}: {BASES[key][0]} missing, skipped")
            continue
        if quick and not any(q.startswith(key + "_") for q in QUICK):
            continue
        cases, kind = variants(key)
        for name, build, suffix, ref in cases:
            if only is not None and name not in only and not (ref is None and name == key and any(
                    o.startswith(key + "_") for o in only)):
                continue
            if quick and name not in QUICK and name != key:
                continue
            path = TMP / "meshes" / f"{name}{suffix}"
            if not path.exists():
                write(*build(), path)
            if write_only:
                print(path)
                continue
            for cmd in cmds:
                if cmd == "solid" and kind != "closed":
                    continue
                if cmd == "solid" and "hole" in name:
                    continue
                row = run_case(cmd, path, TMP / "out" / f"{name}_{cmd}")
                row["case"] = name
                results[(name, cmd)] = row
                bad = verdict(row, results.get((key, cmd)) if name != key else None,
                              results.get((ref, cmd)) if ref else None)
                n_fail += bool(bad)

                def f(x):
                    return "-" if x is None else f"{x:.3g}"
                print(f"{name:<22} {cmd:<8} {row['rc']:>3} {row['s']:>6.1f} {f(row.get('patches')):>4} "
                      f"{f(row.get('rms')):>6} {f(row.get('max')):>6} {f(row.get('s2m')):>6}  "
                      f"{'FAIL ' + ', '.join(bad) if bad else 'ok'} | {_msg(row)}", flush=True)
    print(f"{n_fail} failing case(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
