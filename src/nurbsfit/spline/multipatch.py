"""Several spline patches glued along interfaces (surfaces or volumes)."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import InputError

__all__ = ["MultiPatch", "enclosed_volume"]


@dataclass(frozen=True, eq=False)
class MultiPatch:
    """A multi-patch geometry.

    Parameters
    ----------
    patches : tuple of spline objects (all surfaces or all volumes)
    interfaces : tuple of dict
        Each ``{"patches": [a, b], "sides": [side_a, side_b], ...}`` with sides from
        ``u0, u1, v0, v1, w0, w1``; optional keys ``"orientation"`` (how the
        parameters of b follow those of a, e.g. ``[0, 1]`` / ``[1, 0]`` and
        ``"flip": [false, true]``) and ``"continuity"`` (``"C0"`` or ``"C1"``).
    boundaries : tuple of dict
        Free sides, ``{"patch": a, "side": s}`` (optional, may be empty).
    """

    patches: tuple
    interfaces: tuple = field(default=())
    boundaries: tuple = field(default=())

    def __post_init__(self):
        patches = tuple(self.patches)
        if not patches:
            raise InputError("a MultiPatch needs at least one patch")
        kinds = {p._kind for p in patches}
        if len(kinds) != 1:
            raise InputError(f"all patches of a MultiPatch must be of one kind, got {sorted(kinds)}")
        n = len(patches)
        for i, itf in enumerate(self.interfaces):
            if not isinstance(itf, dict) or "patches" not in itf or "sides" not in itf:
                raise InputError(f"interface {i} must be a dict with keys 'patches' and 'sides'")
            a, b = itf["patches"]
            if not (0 <= int(a) < n and 0 <= int(b) < n):
                raise InputError(f"interface {i} refers to patches {a}, {b}, but there are only {n}")
        object.__setattr__(self, "patches", patches)
        object.__setattr__(self, "interfaces", tuple(dict(i) for i in self.interfaces))
        object.__setattr__(self, "boundaries", tuple(dict(b) for b in self.boundaries))

    _kind = "multipatch"

    def __len__(self):
        return len(self.patches)

    def __getitem__(self, i):
        return self.patches[i]

    def __iter__(self):
        return iter(self.patches)

    @property
    def patch_kind(self) -> str:
        return self.patches[0]._kind

    def to_dict(self) -> dict:
        """The ``nurbsfit/1`` JSON object (docs/format.md)."""
        pats = []
        for p in self.patches:
            d = p.to_dict()
            d.pop("format", None)
            pats.append(d)
        return {"format": "nurbsfit/1", "kind": "multipatch", "patches": pats,
                "interfaces": [dict(i) for i in self.interfaces],
                "boundaries": [dict(b) for b in self.boundaries]}


def enclosed_volume(multipatch, *, extra_points: int = 2) -> float:
    """Volume enclosed by a closed multi-patch surface (divergence theorem).

    ``V = (1/3) Σ_patches ∫∫ S · (S_u x S_v) du dv``, by Gauss-Legendre quadrature on every
    knot span.  The integrand of a degree-(p, q) B-spline patch is a polynomial of degree
    3p - 1 by 3q - 1 on a span.  ``ceil(3p / 2)`` points are exact for it, and ``extra_points``
    more cover rational patches, whose integrand is not polynomial.  The sign follows the
    patches' orientation: positive when ``S_u x S_v`` points outward.  A surface that is not
    closed gives the flux through it, which is not a volume.

    Parameters
    ----------
    multipatch : MultiPatch of surfaces (or a single Surface)
    extra_points : int, Gauss points per span beyond the polynomial-exact number

    Returns
    -------
    float
    """
    import numpy as np

    patches = getattr(multipatch, "patches", (multipatch,))
    total = 0.0
    for s in patches:
        rules = []
        for k in range(2):
            p = int(s.degrees[k])
            q = (3 * p + 1) // 2 + int(extra_points)
            x, w = np.polynomial.legendre.leggauss(q)
            br = np.unique(np.asarray(s.knots[k], dtype=np.float64))
            a, b = br[:-1], br[1:]
            t = ((b - a)[:, None] * (x[None, :] + 1.0) / 2.0 + a[:, None]).ravel()
            wt = ((b - a)[:, None] * w[None, :] / 2.0).ravel()
            rules.append((t, wt))
        (tu, wu), (tv, wv) = rules
        U, V = np.meshgrid(tu, tv, indexing="ij")
        W = np.outer(wu, wv).ravel()
        d = s.derivatives(np.column_stack([U.ravel(), V.ravel()]), order=1)
        total += float(np.einsum("i,ij,ij->", W, d[:, 0, 0], np.cross(d[:, 1, 0], d[:, 0, 1])))
    return total / 3.0
