"""The paper's track: a rectangular lap cut into 32 sections, plus the analytic sensor geometry.

Everything is in *paper units* (the coordinates of the paper's lap); :data:`SCALE` converts to
metres for the physics. Sections and distance sensors are computed here in numpy from the car's
pose against the known geometry, which is exact and far cheaper than MuJoCo rangefinders.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Metres per paper unit: the 22.5 x 11 unit lap becomes a 2.25 m x 1.1 m table-top track.
SCALE = 0.1
#: The lap's centreline, driven counter-clockwise, starting and finishing at (0, 0).
CENTRELINE = np.array([(0.0, 0.0), (20.0, 0.0), (20.0, 11.0), (-2.5, 11.0), (-2.5, 0.0), (0.0, 0.0)])
N_SECTIONS = 32
#: Track width in paper units (0.3 m): about 2.5 car widths.
TRACK_WIDTH = 3.0
SECTION_COLOURS = ((214, 39, 40), (240, 240, 240))  # alternating red / white, as kerbs


@dataclass(frozen=True)
class Track:
    """Geometry of the lap: centreline, width, the 32 sections and the two edge rectangles."""

    centreline: np.ndarray = field(default_factory=lambda: CENTRELINE.copy())
    width: float = TRACK_WIDTH
    n_sections: int = N_SECTIONS

    def __post_init__(self) -> None:
        pts = self.centreline
        seg = np.diff(pts, axis=0)
        object.__setattr__(self, "_seg_start", pts[:-1])
        object.__setattr__(self, "_seg_vec", seg)
        lengths = np.linalg.norm(seg, axis=1)
        object.__setattr__(self, "_seg_len", lengths)
        object.__setattr__(self, "_seg_s0", np.concatenate([[0.0], np.cumsum(lengths)[:-1]]))
        corners = pts[1:-1]  # (20,0), (20,11), (-2.5,11), (-2.5,0)
        object.__setattr__(self, "corners", corners)
        object.__setattr__(self, "corner_s", np.cumsum(lengths)[:-1])
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        h = self.width / 2
        object.__setattr__(self, "outer", (lo - h, hi + h))  # (min xy, max xy) of the outer edge
        object.__setattr__(self, "inner", (lo + h, hi - h))  # of the inner edge (the infield)

    # ------------------------------------------------------------------ arc length
    @property
    def length(self) -> float:
        """Lap length along the centreline, paper units (67)."""
        return float(self._seg_len.sum())

    @property
    def section_length(self) -> float:
        return self.length / self.n_sections

    def on_track(self, xy: np.ndarray) -> np.ndarray:
        """True where points ``(..., 2)`` lie on the raised track surface (between the edges)."""
        (olo, ohi), (ilo, ihi) = self.outer, self.inner
        inside_outer = np.all((xy >= olo) & (xy <= ohi), axis=-1)
        inside_inner = np.all((xy > ilo) & (xy < ihi), axis=-1)
        return inside_outer & ~inside_inner

    def arc_length(self, xy: np.ndarray) -> np.ndarray:
        """Centreline arc length of the track point nearest each point ``(..., 2)``.

        Points of a corner square (within half a width of a corner in both axes) take the
        corner's arc length, so each section is a union of axis-aligned rectangles.
        """
        xy = np.asarray(xy, dtype=float)
        rel = xy[..., None, :] - self._seg_start  # (..., S, 2)
        t = np.einsum("...sk,sk->...s", rel, self._seg_vec) / self._seg_len**2
        t = np.clip(t, 0.0, 1.0)
        foot = self._seg_start + t[..., None] * self._seg_vec
        dist = np.einsum("...sk,...sk->...s", xy[..., None, :] - foot, xy[..., None, :] - foot)
        best = np.argmin(dist, axis=-1)
        s = np.take_along_axis(self._seg_s0 + t * self._seg_len, best[..., None], axis=-1)[..., 0]
        # snap corner squares to the corner's arc length
        d = np.abs(xy[..., None, :] - self.corners).max(axis=-1)  # (..., 4)
        in_corner = d <= self.width / 2
        corner_s = np.where(in_corner, self.corner_s, np.nan)
        snapped = np.nanmax(np.where(in_corner.any(axis=-1, keepdims=True), corner_s, -1.0), axis=-1)
        return np.where(in_corner.any(axis=-1), snapped, s)

    def section_of(self, xy: np.ndarray) -> np.ndarray:
        """Section index (0..31) of each point on the track, -1 off it."""
        xy = np.asarray(xy, dtype=float)
        finite = np.isfinite(xy).all(axis=-1)
        xy = np.where(finite[..., None], xy, 0.0)
        s = self.arc_length(xy)
        k = np.floor(s / self.section_length).astype(np.int64) % self.n_sections
        return np.where(self.on_track(xy) & finite, k, -1)

    # -------------------------------------------------------------------- drawing
    def section_rectangles(self) -> list[list[tuple[float, float, float, float]]]:
        """Per section, the axis-aligned rectangles ``(xmin, ymin, xmax, ymax)`` it consists of.

        The public geometry for figures and recordings; consistent with :meth:`section_of`.
        """
        h = self.width / 2
        L = self.section_length
        cuts = np.arange(self.n_sections + 1) * L
        out: list[list[tuple[float, float, float, float]]] = [[] for _ in range(self.n_sections)]
        # straight strips between corner squares
        for start, vec, length, s0 in zip(self._seg_start, self._seg_vec, self._seg_len, self._seg_s0):
            u = vec / length
            lo_s = s0 + (h if _is_corner(self, start) else 0.0)
            hi_s = s0 + length - (h if _is_corner(self, start + vec) else 0.0)
            inner_cuts = cuts[(cuts > lo_s) & (cuts < hi_s)]
            edges = np.concatenate([[lo_s], inner_cuts, [hi_s]])
            for a, b in zip(edges[:-1], edges[1:]):
                k = int(np.floor((a + b) / 2 / L)) % self.n_sections
                p, q = start + (a - s0) * u, start + (b - s0) * u
                n = np.array([-u[1], u[0]]) * h
                corners = np.array([p + n, p - n, q + n, q - n])
                x0, y0 = corners.min(axis=0)
                x1, y1 = corners.max(axis=0)
                out[k].append((float(x0), float(y0), float(x1), float(y1)))
        for c, s in zip(self.corners, self.corner_s):
            k = int(np.floor(s / L)) % self.n_sections
            out[k].append((float(c[0] - h), float(c[1] - h), float(c[0] + h), float(c[1] + h)))
        return out

    def section_colour(self, k: int) -> tuple[int, int, int]:
        return SECTION_COLOURS[k % 2]

    def point_at(self, s: float) -> tuple[np.ndarray, float]:
        """Centreline point and heading (radians) at arc length ``s`` (wraps around the lap)."""
        s = float(s) % self.length
        i = int(np.searchsorted(self._seg_s0, s, side="right") - 1)
        u = self._seg_vec[i] / self._seg_len[i]
        return self._seg_start[i] + (s - self._seg_s0[i]) * u, float(np.arctan2(u[1], u[0]))

    # -------------------------------------------------------------------- sensors
    def edge_segments(self) -> np.ndarray:
        """The 8 edge segments (outer and inner rectangle sides) as ``(8, 2, 2)`` endpoints."""
        segs = []
        for lo, hi in (self.outer, self.inner):
            a, b, c, d = (lo[0], lo[1]), (hi[0], lo[1]), (hi[0], hi[1]), (lo[0], hi[1])
            segs += [(a, b), (b, c), (c, d), (d, a)]
        return np.array(segs, dtype=float)

    def ray_distances(self, origin: np.ndarray, direction: np.ndarray, max_range: np.ndarray) -> np.ndarray:
        """Distance along rays to the first track edge, capped at ``max_range``.

        ``origin`` (k, 2), ``direction`` (k, r, 2) unit vectors, ``max_range`` (r,): returns (k, r).
        All edges are axis-aligned, so each is one division per ray and axis.
        """
        return _ray_to_box_edges(origin, direction, self.outer, self.inner, max_range)


def _is_corner(track: Track, p: np.ndarray) -> bool:
    return bool(np.any(np.all(np.isclose(track.corners, p), axis=1)))


def _ray_to_box_edges(origin, direction, outer, inner, max_range):
    """Nearest positive crossing of rays with the sides of the outer and inner rectangles."""
    o = origin[:, None, :]  # (k, 1, 2)
    d = direction  # (k, r, 2)
    best = np.broadcast_to(np.asarray(max_range, dtype=float), d.shape[:2]).copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        for lo, hi in (outer, inner):
            for axis in (0, 1):
                other = 1 - axis
                for value in (lo[axis], hi[axis]):
                    t = (value - o[..., axis]) / d[..., axis]
                    w = o[..., other] + t * d[..., other]
                    hit = (t > 0) & (w >= lo[other]) & (w <= hi[other])
                    best = np.where(hit & (t < best), t, best)
    return best


TRACK = Track()
