"""The seed's §4 ambiguity analysis: how far can a link rotate and still satisfy eq. 1?

Set-up (camera frame, ideal pinhole as in the seed: distortion ignored): A is
known, |B - A| = l, and B's observation is the box of half-width ``d`` px
centred on B's true projection. In normalised coordinates the box is
``[x0 - d/fx, x0 + d/fx] x [y0 - d/fy, y0 + d/fy]``; its four planes through the
optical centre bound a pyramid. A ray ``w = (x, y, 1)`` meets the sphere where

    lambda = (w^.A) +- sqrt((w^.A)^2 - |A|^2 + l^2),     w^ = w / |w|,

so the feasible set of B is a *near sheet* and a *far sheet*, each a graph over
``D = box ∩ E``, where E is the (convex) silhouette of the sphere in the image
(the rays with a non-negative discriminant). The sheets meet along the part of
E's boundary inside the box. Hence, exactly:

* D empty: 0 components (no B satisfies the observation);
* D touches the silhouette boundary (the box straddles the sphere's outline): 1 component;
* the box lies strictly inside the silhouette: 2 components (the seed's two "forks").

θ within a component (the range of link rotations it allows) is reported two ways:
``theta_deg``, the angular diameter of the set of AB directions (the largest angle
between any two feasible links), and ``theta_z_deg``, the seed's own definition,
``acos(AB1·AB2 / |AB1||AB2|)`` with B1 / B2 the feasible points of largest /
smallest depth z. Both extremes of these functions lie on a component's boundary
(the image of the box edges — a linear function on the sphere has no interior
extremum other than the sphere's own poles, which are tested explicitly for
``theta_z``), so only the boundary is sampled: ``samples`` points per box edge
plus the exact box corners and the exact edge/silhouette crossings. Accuracy:
the extremes are attained at corners or crossings (included exactly) or at
smooth boundary maxima, where sampling error is O(h^2); the test suite checks
agreement with a closed form to 1e-6 deg. Valid while no component contains two
antipodal points of the sphere (a link shorter than the box's footprint).

Between two components, ``fork_angle_deg`` is the angle between the near and
far solutions on the box's central ray (the true B and its mirror, "wrong
fork"), and ``component_gap_deg`` the smallest angle between any two links of
different components.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .atomic import atomic_write_text


@dataclass(frozen=True)
class LinkAmbiguity:
    """Result for one link. Angles in degrees; components ordered near (camera side) first."""

    n_components: int
    theta_deg: tuple[float, ...]  # angular diameter per component
    theta_z_deg: tuple[float, ...]  # seed's theta (max-z vs min-z point) per component
    fork_angle_deg: float  # angle between the central ray's two solutions (NaN if tangent/missing)
    component_gap_deg: float  # min angle between components (NaN unless 2 components)
    box_inside_silhouette: bool


def _angles_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angle between unit vectors, robust near 0 and 180 (atan2 of |u x v| and u.v)."""
    cross = np.linalg.norm(np.cross(u, v), axis=-1)
    dot = np.einsum("...i,...i->...", u, v)
    return np.degrees(np.arctan2(cross, dot))


def _extreme_pair_angle_deg(u: np.ndarray, v: np.ndarray, largest: bool) -> float:
    """Largest (or smallest) angle between u[N, 3] and v[M, 3] unit vectors, deg.

    The pair is found by a BLAS dot product (angle is monotone in -u.v), then its
    angle is evaluated with atan2 so tiny angles keep full precision.
    """
    best_val, best = None, (0, 0)
    for start in range(0, len(u), 2048):
        dots = u[start : start + 2048] @ v.T
        idx = np.unravel_index(np.argmin(dots) if largest else np.argmax(dots), dots.shape)
        val = dots[idx]
        if best_val is None or (val < best_val if largest else val > best_val):
            best_val, best = val, (start + idx[0], idx[1])
    return float(_angles_deg(u[best[0]], v[best[1]]))


def _max_pairwise_angle_deg(u: np.ndarray) -> float:
    """Largest angle between any two of the unit vectors u[N, 3], deg."""
    return _extreme_pair_angle_deg(u, u, largest=True)


def _theta_z_deg(points: np.ndarray, a_cam: np.ndarray, l_m: float) -> float:
    b1, b2 = points[np.argmax(points[:, 2])], points[np.argmin(points[:, 2])]
    return float(_angles_deg((b1 - a_cam) / l_m, (b2 - a_cam) / l_m))


def link_ambiguity(
    a_cam_m, b_cam_m, d_px: float, fx_px: float, fy_px: float | None = None, samples: int = 400
) -> LinkAmbiguity:
    """Feasible set of B for the link A->B seen by a pinhole camera at the origin (camera frame, m).

    a_cam_m, b_cam_m: float[3] in the camera frame (z forward, in front of the camera);
    d_px: box half-width (seed eq. 1), px; fx_px, fy_px: focal lengths, px.
    The camera must lie outside the sphere (|A| > l).
    """
    a = np.asarray(a_cam_m, dtype=np.float64)
    b = np.asarray(b_cam_m, dtype=np.float64)
    fy_px = fx_px if fy_px is None else fy_px
    l_m = float(np.linalg.norm(b - a))
    if not (a[2] > 0 and b[2] > 0):
        raise ValueError("A and B must be in front of the camera (z > 0)")
    if np.linalg.norm(a) <= l_m:
        raise ValueError("the camera is inside the sphere |B - A| = l")
    if d_px <= 0:
        raise ValueError("d_px must be > 0")
    c2 = float(a @ a) - l_m * l_m  # > 0
    x0, y0 = b[0] / b[2], b[1] / b[2]
    hx, hy = d_px / fx_px, d_px / fy_px
    xs, ys = (x0 - hx, x0 + hx), (y0 - hy, y0 + hy)

    def disc(x, y):
        """(w.A)^2 - c2 |w|^2 for w = (x, y, 1): >= 0 inside the silhouette."""
        wa = a[0] * x + a[1] * y + a[2]
        return wa * wa - c2 * (x * x + y * y + 1.0)

    def sheets(x, y):
        """Near and far intersections float[N, 3] of the rays through (x, y) (disc >= 0 assumed)."""
        w = np.stack([x, y, np.ones_like(x)], axis=-1)
        n = np.linalg.norm(w, axis=-1, keepdims=True)
        wh = w / n
        wa = wh @ a
        root = np.sqrt(np.maximum(wa * wa - c2, 0.0))
        return (wa - root)[:, None] * wh, (wa + root)[:, None] * wh

    # box boundary: samples per edge (corners included), plus exact silhouette crossings per edge
    t = np.linspace(0.0, 1.0, samples + 1)
    edge_x, edge_y = [], []
    for fixed_is_x, fixed, (lo, hi) in ((True, xs[0], ys), (True, xs[1], ys), (False, ys[0], xs), (False, ys[1], xs)):
        free = lo + (hi - lo) * t
        # crossings: disc along the edge is a quadratic in the free coordinate
        if fixed_is_x:
            p, q = a[1], a[0] * fixed + a[2]  # w.A = p*y + q
            k = fixed * fixed + 1.0  # |w|^2 = y^2 + k
        else:
            p, q = a[0], a[1] * fixed + a[2]
            k = fixed * fixed + 1.0
        roots = np.roots([p * p - c2, 2 * p * q, q * q - c2 * k]) if abs(p * p - c2) > 0 else np.array([])
        roots = np.real(roots[np.isreal(roots)])
        free = np.concatenate([free, roots[(roots > lo) & (roots < hi)]])
        fx_, fy_ = (np.full_like(free, fixed), free) if fixed_is_x else (free, np.full_like(free, fixed))
        edge_x.append(fx_)
        edge_y.append(fy_)
    ex, ey = np.concatenate(edge_x), np.concatenate(edge_y)
    dv = disc(ex, ey)
    scale = c2 * (1 + x0 * x0 + y0 * y0)
    keep = dv >= -1e-12 * scale  # crossings computed by a root solver sit at disc ~ 0
    corners_in = all(disc(x, y) > 0 for x in xs for y in ys)
    # silhouette points inside the box (if any) would make D touch E's boundary
    inside_sil = corners_in  # E convex and all four corners strictly inside => the whole box is inside

    # the central ray and the sphere's depth poles (for theta_z)
    near_c, far_c = sheets(np.array([x0]), np.array([y0]))
    central_ok = disc(x0, y0) > 0

    if not keep.any():
        # no box edge point sees the sphere: either the sphere's silhouette lies wholly inside
        # the box (every B is feasible) or D is empty
        ca = a / np.linalg.norm(a)
        xa, ya = ca[0] / ca[2], ca[1] / ca[2]
        if xs[0] <= xa <= xs[1] and ys[0] <= ya <= ys[1]:
            return LinkAmbiguity(1, (180.0,), (180.0,), float("nan"), float("nan"), False)
        return LinkAmbiguity(0, (), (), float("nan"), float("nan"), False)

    near, far = sheets(ex[keep], ey[keep])
    poles = np.array([a + [0, 0, l_m], a - [0, 0, l_m]])

    def pole_candidates(sheet: str) -> list[np.ndarray]:
        out = []
        for p in poles:
            px_, py_ = p[0] / p[2], p[1] / p[2]
            if p[2] > 0 and xs[0] <= px_ <= xs[1] and ys[0] <= py_ <= ys[1]:
                n_, f_ = sheets(np.array([px_]), np.array([py_]))
                on_near = np.linalg.norm(n_[0] - p) <= np.linalg.norm(f_[0] - p)
                if sheet == "both" or (sheet == "near") == on_near:
                    out.append(p)
        return out

    fork = float(_angles_deg((near_c[0] - a) / l_m, (far_c[0] - a) / l_m)) if central_ok else float("nan")
    if inside_sil:
        comps = []
        for pts, name in ((near, "near"), (far, "far")):
            u = (pts - a) / l_m
            zp = np.vstack([pts] + pole_candidates(name)) if pole_candidates(name) else pts
            comps.append((_max_pairwise_angle_deg(u), _theta_z_deg(zp, a, l_m)))
        u_near, u_far = (near - a) / l_m, (far - a) / l_m
        gap = _extreme_pair_angle_deg(u_near, u_far, largest=False)
        return LinkAmbiguity(2, tuple(c[0] for c in comps), tuple(c[1] for c in comps), fork, gap, True)
    pts = np.vstack([near, far])
    zc = pole_candidates("both")
    zp = np.vstack([pts] + zc) if zc else pts
    return LinkAmbiguity(
        1, (_max_pairwise_angle_deg((pts - a) / l_m),), (_theta_z_deg(zp, a, l_m),), fork, float("nan"), False
    )


def link_at_orientation(link_m: float, distance_m: float, elevation_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """A on the optical axis at ``distance_m``; B = A + l (cos e, 0, sin e).

    elevation 0: fronto-parallel (the link lies in a plane parallel to the image);
    90: along the optical axis, pointing away from the camera.
    """
    e = math.radians(elevation_deg)
    a = np.array([0.0, 0.0, distance_m])
    return a, a + link_m * np.array([math.cos(e), 0.0, math.sin(e)])


def sweep(
    link_m: float = 0.25,
    distance_m: float = 1.5,
    focal_px: float = 800.0,
    d_px: tuple[float, ...] = (0.5, 1.0, 2.0),
    elevations_deg: tuple[float, ...] = (0, 5, 10, 20, 30, 45, 60, 75, 85, 90),
    samples: int = 400,
) -> pd.DataFrame:
    """The seed's §4 sweep: one row per (elevation, d). Columns in degrees, px, m."""
    rows = []
    for d in d_px:
        for e in elevations_deg:
            a, b = link_at_orientation(link_m, distance_m, e)
            r = link_ambiguity(a, b, d, focal_px, samples=samples)
            th = list(r.theta_deg) + [float("nan")] * (2 - len(r.theta_deg))
            tz = list(r.theta_z_deg) + [float("nan")] * (2 - len(r.theta_z_deg))
            rows.append(
                {
                    "link_m": link_m,
                    "distance_m": distance_m,
                    "focal_px": focal_px,
                    "d_px": d,
                    "elevation_deg": e,
                    "components": r.n_components,
                    "theta_near_deg": th[0],
                    "theta_far_deg": th[1],
                    "theta_z_near_deg": tz[0],
                    "theta_z_far_deg": tz[1],
                    "fork_angle_deg": r.fork_angle_deg,
                    "component_gap_deg": r.component_gap_deg,
                }
            )
    return pd.DataFrame(rows)


def save_csv(df: pd.DataFrame, path: str | Path) -> Path:
    return atomic_write_text(path, df.to_csv(index=False))


def format_table(df: pd.DataFrame) -> str:
    cols = [
        "d_px",
        "elevation_deg",
        "components",
        "theta_near_deg",
        "theta_far_deg",
        "theta_z_near_deg",
        "theta_z_far_deg",
        "fork_angle_deg",
        "component_gap_deg",
    ]
    return df[cols].to_string(index=False, float_format=lambda v: f"{v:.3f}", na_rep="-")
