"""Cheap link geometry fitted to collision meshes: bounding capsules and convex hulls.

Spatial arms (UR5, Panda, SO-100 from ``example-robot-data``) come with
triangle-mesh collision geometry.  The search wants cheap geometry, the final
verification exact-enough geometry:

* :func:`capsule_geometry_model`: ONE capsule per moving body (per parent
  joint), CONTAINING every piece of collision geometry attached to that joint,
  so a motion clear for the capsules is clear for the meshes;
* :func:`convex_geometry_model`: every mesh replaced by its convex hull (a
  ``coal.Convex``), which contains the mesh and is much cheaper to query.

Containment gives the ordering of Coal distances to any obstacle::

    d(capsule) <= d(convex hull) <= d(mesh)

Frames and scales.  Every point here is in the PARENT JOINT's frame:
``obj.placement`` (geometry frame -> joint frame) is applied.
``obj.meshScale`` is NOT applied: Pinocchio 4.1 bakes the URDF ``scale`` into
the BVH vertices when it loads a mesh (``buildGeomFromUrdf``) and keeps
``meshScale`` only for the viewers; Coal never reads it.  So the Coal geometry,
placed by ``obj.placement``, is what collides (tests/test_fitting.py checks the
vertices of a mesh loaded with ``scale="2 3 0.5"`` against the STL file).

Coal's swept-sphere radius (``ShapeBase.getSweptSphereRadius``, which inflates
a primitive or convex by a ball) is honoured: :func:`geometry_spheres` returns
balls of that radius, and :func:`geometry_vertices` refuses inflated shapes.

Loading the example-robot-data arms: their URDFs name meshes
``package://example-robot-data/robots/...``, so ``package_dirs`` must be the
``share`` folder that holds ``example-robot-data/``::

    root = md.distribution("example-robot-data").locate_file(
        "cmeel.prefix/share/example-robot-data/robots")
    pin.buildGeomFromUrdf(model, urdf, pin.GeometryType.COLLISION,
                          package_dirs=[str(root.parent.parent)])

(``root`` or ``root.parent`` do not resolve them.)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

__all__ = [
    "Capsule",
    "capsule_geometry_model",
    "convex_geometry_model",
    "fit_capsule",
    "fit_geometry",
    "geometry_spheres",
    "geometry_vertices",
]

#: Sides of the regular polygon circumscribing a cylinder's or cone's circular
#: faces in :func:`geometry_vertices` (the prism contains the cylinder; its
#: corners lie 1 / cos(pi / 64) - 1 = 0.12 % of the radius outside it).
CYLINDER_SIDES = 64

#: Outward rounding of every fitted capsule: ``radius * (1 + REL) + ABS`` [-, m]
#: (:func:`fit_capsule` adds 8 ulps of the largest coordinate).
RADIUS_ROUNDING_REL = 1e-12
RADIUS_ROUNDING_ABS = 1e-12

#: Flatness below which a mesh is padded before Coal's Qhull sees it, relative
#: to the size of its coordinates.  Coal 3.0.3's ``ConvexBase.convexHull``
#: SEGFAULTS on coplanar, collinear or coincident points (and throws on fewer
#: than 4): flat to 1e-8 m at coordinates ~5 m crashed, 1e-7 m did not.
_FLAT = 1e-6

_Z = np.array([0.0, 0.0, 1.0])

# Search settings of fit_capsule (see its docstring).
_COARSE_DIRECTIONS = 64  # support directions choosing the coarse search's points
_FINE_DIRECTIONS = 256  # ... and the fine search's
_RADIUS_GRID = 21  # radii tried per axis, then as many again around the best
_STEP_START = 0.25  # first tilt of the coarse axis pattern search [rad]
_STEP_COARSE = 16e-3  # last tilt of the coarse search, first of the fine one [rad]
_STEP_STOP = 1e-3  # last tilt of the fine search [rad], less for long thin sets (_refine)


@dataclass(frozen=True, eq=False)
class Capsule:
    """The points within ``radius`` of the segment ``center ± half_axis``.

    Attributes:
        center: ``(3,)`` midpoint of the segment [m].
        half_axis: ``(3,)`` half of the segment, from the center to one end [m];
            zeros for a sphere.
        radius: Distance from the segment to the surface [m].
    """

    center: np.ndarray
    half_axis: np.ndarray
    radius: float

    def __post_init__(self) -> None:
        center = np.array(self.center, dtype=float).reshape(3)
        half_axis = np.array(self.half_axis, dtype=float).reshape(3)
        radius = float(self.radius)
        if not (np.isfinite(center).all() and np.isfinite(half_axis).all()):
            raise ValueError("capsule center and half_axis must be finite")
        if not (math.isfinite(radius) and radius >= 0.0):
            raise ValueError(f"capsule radius must be finite and >= 0, got {radius}")
        center.setflags(write=False)
        half_axis.setflags(write=False)
        object.__setattr__(self, "center", center)
        object.__setattr__(self, "half_axis", half_axis)
        object.__setattr__(self, "radius", radius)

    @property
    def length(self) -> float:
        """Length of the segment, ``2 |half_axis|`` [m]."""
        return 2.0 * float(np.linalg.norm(self.half_axis))

    @property
    def volume(self) -> float:
        """``pi r^2 L + 4/3 pi r^3`` [m^3]."""
        r = self.radius
        return math.pi * r * r * self.length + 4.0 / 3.0 * math.pi * r**3

    @property
    def endpoints(self) -> np.ndarray:
        """``(2, 3)`` ends of the segment, ``center - half_axis`` then ``+`` [m]."""
        return np.stack([self.center - self.half_axis, self.center + self.half_axis])

    def distances(self, points: np.ndarray) -> np.ndarray:
        """Distance from each point to the segment [m].

        Args:
            points: ``(..., 3)`` points, in the frame of ``center`` [m].

        Returns:
            ``(...)`` distances; ``<= radius`` means inside the capsule.
        """
        p = np.asarray(points, dtype=float) - (self.center - self.half_axis)
        ab = 2.0 * self.half_axis
        ab2 = float(ab @ ab)
        t = np.clip(p @ ab / ab2, 0.0, 1.0) if ab2 > 0.0 else np.zeros(p.shape[:-1])
        return np.linalg.norm(p - t[..., None] * ab, axis=-1)

    def placement(self) -> pin.SE3:
        """Pose of Coal's capsule (axis along its z) in the frame of ``center``."""
        n = float(np.linalg.norm(self.half_axis))
        R = _align_z(self.half_axis / n) if n > 0.0 else np.eye(3)
        return pin.SE3(R, self.center.copy())

    def to_coal(self) -> coal.Capsule:
        """``coal.Capsule(radius, length)``, to place with :meth:`placement`."""
        return coal.Capsule(self.radius, self.length)


def _align_z(direction: np.ndarray) -> np.ndarray:
    """Rotation matrix taking +Z to the unit vector ``direction``."""
    return np.array(pin.Quaternion.FromTwoVectors(_Z, direction).matrix())


# ---------------------------------------------------------------------------
# geometry -> points
# ---------------------------------------------------------------------------


def _local_vertices(geometry: coal.CollisionGeometry) -> np.ndarray:
    """``(m, 3)`` points in the geometry's own frame whose hull contains it (no inflation)."""
    if isinstance(geometry, coal.BVHModelBase):
        if geometry.num_vertices == 0:
            raise ValueError("BVH model has no vertices")
        return np.array(geometry.vertices(), dtype=float).reshape(-1, 3)
    if isinstance(geometry, coal.ConvexBase):
        return np.array(geometry.points(), dtype=float).reshape(-1, 3)
    if isinstance(geometry, coal.Box):
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
        return signs * np.asarray(geometry.halfSide, dtype=float)
    if isinstance(geometry, coal.Cylinder | coal.Cone):
        angle = 2.0 * np.pi * np.arange(CYLINDER_SIDES) / CYLINDER_SIDES
        rim = geometry.radius / np.cos(np.pi / CYLINDER_SIDES)
        ring = np.stack([rim * np.cos(angle), rim * np.sin(angle)], axis=1)
        h = float(geometry.halfLength)
        bottom = np.c_[ring, np.full(CYLINDER_SIDES, -h)]
        if isinstance(geometry, coal.Cone):  # apex at +halfLength
            return np.vstack([bottom, [[0.0, 0.0, h]]])
        return np.vstack([bottom, np.c_[ring, np.full(CYLINDER_SIDES, h)]])
    raise TypeError(
        f"no vertices for {type(geometry).__name__}: meshes, convexes, boxes, cylinders "
        "and cones have them; use geometry_spheres for spheres and capsules"
    )


def _swept_radius(geometry: coal.CollisionGeometry) -> float:
    """Coal's swept-sphere inflation of a shape [m] (0 for BVH models)."""
    getter = getattr(geometry, "getSweptSphereRadius", None)
    return float(getter()) if getter is not None else 0.0


def _to_joint(obj: pin.GeometryObject, local: np.ndarray) -> np.ndarray:
    """Points of ``obj``'s geometry frame in its parent joint's frame."""
    M = obj.placement
    return local @ np.asarray(M.rotation).T + np.asarray(M.translation)


def geometry_vertices(obj: pin.GeometryObject) -> np.ndarray:
    """Points whose convex hull contains a geometry object, in its parent joint's frame.

    ``obj.placement`` is applied, ``obj.meshScale`` is not (Pinocchio bakes it
    into mesh vertices at load time and Coal ignores it; see the module docstring).

    * mesh (``coal.BVHModelBase``): its vertices (exact hull);
    * ``coal.ConvexBase``: its points (exact);
    * ``coal.Box``: its 8 corners (exact);
    * ``coal.Cylinder`` / ``coal.Cone``: the prism / pyramid on the regular
      ``CYLINDER_SIDES``-gon circumscribing the circular face(s)
      (contains it, corners 0.12 % of the radius outside).

    Args:
        obj: A geometry object of a ``pin.GeometryModel``.

    Returns:
        ``(m, 3)`` points [m].

    Raises:
        TypeError: For spheres, capsules and other types (use :func:`geometry_spheres`).
        ValueError: For a shape with a nonzero Coal swept-sphere radius, whose
            hull is larger than the hull of its vertices, or a BVH without vertices.
    """
    if _swept_radius(obj.geometry) > 0.0:
        raise ValueError(
            f"{obj.name}: swept-sphere radius {_swept_radius(obj.geometry)} m inflates the "
            "shape beyond its vertices; use geometry_spheres"
        )
    return _to_joint(obj, _local_vertices(obj.geometry))


def geometry_spheres(obj: pin.GeometryObject) -> tuple[np.ndarray, np.ndarray]:
    """Balls whose convex hull contains a geometry object, in its parent joint's frame.

    Exact for spheres (one ball), capsules (a ball at each end of the segment)
    and shapes inflated by Coal's swept-sphere radius (a ball of that radius at
    each vertex); otherwise the points of :func:`geometry_vertices` with radius 0.

    Args:
        obj: A geometry object of a ``pin.GeometryModel``.

    Returns:
        ``(centers (m, 3), radii (m,))`` [m].

    Raises:
        TypeError: For planes, half-spaces, ellipsoids, height fields, octrees.
    """
    geometry = obj.geometry
    swept = _swept_radius(geometry)
    if isinstance(geometry, coal.Sphere):
        local = np.zeros((1, 3))
        inflation = float(geometry.radius)
    elif isinstance(geometry, coal.Capsule):
        h = float(geometry.halfLength)
        local = np.array([[0.0, 0.0, -h], [0.0, 0.0, h]])
        inflation = float(geometry.radius)
    else:
        local = _local_vertices(geometry)
        inflation = 0.0
    radii = np.full(len(local), inflation + swept)
    return _to_joint(obj, local), radii


# ---------------------------------------------------------------------------
# capsule fitting
# ---------------------------------------------------------------------------


def _circle_through(
    p: tuple[float, float], q: tuple[float, float], k: tuple[float, float]
) -> tuple[float, float, float]:
    """Circumcircle ``(x, y, radius^2)`` of three 2-D points, or the widest pair's circle."""
    bx, by, cx, cy = q[0] - p[0], q[1] - p[1], k[0] - p[0], k[1] - p[1]
    bb, cc = bx * bx + by * by, cx * cx + cy * cy
    d = 2.0 * (bx * cy - by * cx)
    if abs(d) > 1e-12 * max(bb, cc):
        ux, uy = (cy * bb - by * cc) / d, (bx * cc - cx * bb) / d
        return p[0] + ux, p[1] + uy, ux * ux + uy * uy
    # (nearly) collinear: the circle on the two farthest apart
    a, e = max(((p, q), (p, k), (q, k)), key=lambda ab: math.dist(*ab))
    return 0.5 * (a[0] + e[0]), 0.5 * (a[1] + e[1]), 0.25 * math.dist(a, e) ** 2


def _welzl(points: list[list[float]], slack: float) -> tuple[float, float, float]:
    """Smallest circle ``(x, y, radius^2)`` enclosing a few 2-D points (within ``slack``).

    The classic incremental algorithm (Welzl 1991, iterative form) with the
    points in the given order, on Python floats (faster than numpy for the
    few dozen points :func:`_enclosing_circle` passes).
    """
    x, y, r2 = points[0][0], points[0][1], 0.0
    for i in range(1, len(points)):
        px, py = points[i]
        if (px - x) ** 2 + (py - y) ** 2 <= r2 + slack:
            continue
        x, y, r2 = px, py, 0.0
        for j in range(i):
            qx, qy = points[j]
            if (qx - x) ** 2 + (qy - y) ** 2 <= r2 + slack:
                continue
            x, y = 0.5 * (px + qx), 0.5 * (py + qy)
            r2 = 0.25 * ((px - qx) ** 2 + (py - qy) ** 2)
            for k in range(j):
                kx, ky = points[k]
                if (kx - x) ** 2 + (ky - y) ** 2 > r2 + slack:
                    x, y, r2 = _circle_through((px, py), (qx, qy), (kx, ky))
    return x, y, r2


#: Directions in the plane whose extreme points seed :func:`_enclosing_circle`.
_CIRCLE_DIRECTIONS = np.stack(
    [np.cos(np.arange(24) * np.pi / 12), np.sin(np.arange(24) * np.pi / 12)], axis=1
)


def _shuffled(indices: np.ndarray) -> np.ndarray:
    """A fixed pseudo-random order of distinct indices (deterministic, no RNG state)."""
    return indices[np.argsort((indices * 2654435761) % 4294967291, kind="stable")]


def _enclosing_circle(Q: np.ndarray) -> np.ndarray:
    """Center of the smallest circle enclosing the 2-D points ``Q``.

    Exact up to rounding: :func:`_welzl` on the points in a fixed pseudo-random
    order; beyond 64 points, first on those extreme along 24 directions, then,
    while some points lie outside, with those added (the smallest circle of a
    subset enclosing everything is the smallest circle of everything).  Only
    the center is returned: the caller measures the radius itself, so rounding
    here costs tightness, never containment.
    """
    span = float(np.ptp(Q, axis=0).max())
    slack = 1e-12 * span * span
    if len(Q) <= 64:
        x, y, _ = _welzl(Q[_shuffled(np.arange(len(Q)))].tolist(), slack)
        return np.array([x, y])
    chosen = _shuffled(np.unique(np.argmax(Q @ _CIRCLE_DIRECTIONS.T, axis=0)))
    while True:
        x, y, r2 = _welzl(Q[chosen].tolist(), slack)
        center = np.array([x, y])
        d = Q - center
        outside = np.flatnonzero(np.einsum("ij,ij->i", d, d) > r2 + slack)
        outside = outside[~np.isin(outside, chosen)]
        if len(outside) == 0:
            return center
        chosen = np.concatenate([chosen, _shuffled(outside)])


def _plane_basis(u: np.ndarray) -> np.ndarray:
    """``(3, 2)`` orthonormal basis of the plane normal to the unit vector ``u``."""
    x, y, z = u.tolist()
    # e1 = u x (the coordinate axis least aligned with u), normalised; e2 = u x e1
    if abs(x) <= abs(y) and abs(x) <= abs(z):
        a, b, c = 0.0, z, -y
    elif abs(y) <= abs(z):
        a, b, c = -z, 0.0, x
    else:
        a, b, c = y, -x, 0.0
    n = math.sqrt(a * a + b * b + c * c)
    a, b, c = a / n, b / n, c / n
    return np.array([[a, y * c - z * b], [b, z * a - x * c], [c, x * b - y * a]])


@dataclass(frozen=True, eq=False)
class _AxisFit:
    """The best capsule found along one axis direction (internal)."""

    volume: float
    axis: np.ndarray  # unit direction
    offset: np.ndarray  # (2,) axis line's point in the plane basis
    radius: float


def _segment(
    t: np.ndarray, rho: np.ndarray, s: np.ndarray, radii: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Shortest segment ``[a, b]`` along the axis for each trial radius.

    A ball (axial coordinate ``t``, distance ``rho`` from the axis, radius ``s``)
    lies in the capsule of radius ``r`` iff ``rho + s <= r`` and the segment
    reaches within ``h = sqrt((r - s)^2 - rho^2)`` of ``t`` along the axis:
    ``a <= t + h`` and ``b >= t - h``.  So ``a = min(t + h)``, ``b = max(t - h)``
    when ``a <= b``; otherwise any single point in ``[b, a]`` does (a sphere).

    Returns:
        ``(a, b)``, each shaped like ``radii``; ``a > b`` means a sphere suffices.
    """
    reach = np.maximum(radii[:, None] - s, 0.0)
    h = np.sqrt(np.maximum(reach * reach - rho * rho, 0.0))
    return np.min(t + h, axis=1), np.max(t - h, axis=1)


def _volumes(radii: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    length = np.maximum(b - a, 0.0)
    return np.pi * radii**2 * length + 4.0 / 3.0 * np.pi * radii**3


def _fit_axis(P: np.ndarray, s: np.ndarray, u: np.ndarray) -> _AxisFit:
    """Least-volume capsule with axis direction ``u``, over a 1-D search on the radius.

    The axis line passes through the center of the smallest circle enclosing
    the projections of the ball centers (exactly optimal when the radii are
    equal); the smallest radius is the farthest ball's reach from that line,
    and larger radii shorten the segment.  V(r) is tried on a grid from that
    radius to one at which a sphere suffices, then on a finer grid around the best.
    """
    E = _plane_basis(u)
    t = P @ u
    Q = P @ E
    offset = _enclosing_circle(Q)
    rho = np.linalg.norm(Q - offset, axis=1)
    r0 = float(np.max(rho + s))
    mid = 0.5 * (t.max() + t.min())
    r_sphere = float(np.max(np.hypot(rho, t - mid) + s))
    lo, hi = r0, max(r_sphere, r0)
    best_r, best_v = r0, math.inf
    for _ in range(2):
        grid = lo + (hi - lo) * np.linspace(0.0, 1.0, _RADIUS_GRID) ** 2
        a, b = _segment(t, rho, s, grid)
        v = _volumes(grid, a, b)
        k = int(np.argmin(v))
        if v[k] < best_v:
            best_r, best_v = float(grid[k]), float(v[k])
        lo, hi = float(grid[max(k - 1, 0)]), float(grid[min(k + 1, len(grid) - 1)])
    return _AxisFit(best_v, u, offset, best_r)


def _fibonacci_sphere(n: int) -> np.ndarray:
    """``(n, 3)`` nearly uniform unit vectors."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = np.pi * (1.0 + 5.0**0.5) * k
    w = np.sqrt(1.0 - z * z)
    return np.stack([w * np.cos(phi), w * np.sin(phi), z], axis=1)


def _search_subset(P: np.ndarray, s: np.ndarray, directions: int) -> np.ndarray:
    """Indices of the balls extreme along ``directions`` fixed directions (the hull's outline).

    All of them when there are at most ``directions`` balls.
    """
    if len(P) <= directions:
        return np.arange(len(P))
    support = P @ _fibonacci_sphere(directions).T + s[:, None]
    return np.unique(np.argmax(support, axis=0))


def _principal_axes(P: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rows: unit principal axes of the points, by decreasing spread."""
    centered = P - P.mean(axis=0)
    _, vectors = np.linalg.eigh(centered.T @ centered)
    return np.ascontiguousarray(vectors[:, ::-1].T)


def _candidate_axes(P: np.ndarray) -> list[np.ndarray]:
    """Principal axes of the points, then the coordinate axes, without near-repeats."""
    axes: list[np.ndarray] = []
    for u in [*_principal_axes(P), *np.eye(3)]:
        u = u / np.linalg.norm(u)
        if all(abs(float(u @ w)) < 1.0 - 1e-9 for w in axes):
            axes.append(u)
    return axes


def _refine(P: np.ndarray, s: np.ndarray, fit: _AxisFit, step: float, stop: float) -> _AxisFit:
    """Pattern search on the axis direction: tilt by ``±step`` about two normals, halve.

    The tilt ``step`` [rad] halves down to ``stop``; for point sets longer
    along the axis than 10 radii, down to ``stop * 10 radius / extent`` (the
    radius a tilt costs grows with the extent), but not below ``1e-4 * stop``.
    """
    t = P @ fit.axis
    extent = float(t.max() - t.min())
    if fit.radius <= 1e-12 * extent or extent == 0.0:  # collinear or coincident: exact
        return fit
    while step >= stop * min(1.0, max(10.0 * fit.radius / extent, 1e-4)):
        E = _plane_basis(fit.axis)
        improved = False
        for e in (E[:, 0], -E[:, 0], E[:, 1], -E[:, 1]):
            u = fit.axis * math.cos(step) + e * math.sin(step)
            trial = _fit_axis(P, s, u / np.linalg.norm(u))
            if trial.volume < fit.volume * (1.0 - 1e-12):
                fit, improved = trial, True
                break
        if not improved:
            step *= 0.5
    return fit


def fit_capsule(points: np.ndarray, radii: np.ndarray | None = None) -> Capsule:
    """A tight capsule containing every point (or ball).

    Search (deterministic): candidate axis directions are the principal axes
    and the coordinate axes; along each, the axis line goes through the center
    of the smallest circle enclosing the projected points (Welzl) and a 1-D
    search on the radius picks the least volume ``pi r^2 L + 4/3 pi r^3``
    (a larger radius shortens the segment).  The best direction is then
    refined by a pattern search: tilts of 0.25 rad down to 0.016 rad on the
    points extreme along 64 directions, then down to 1e-3 rad (less for long
    thin sets) on those extreme along 256 directions (all points when fewer).

    Containment is exact, up to rounding: with the chosen axis, the radius is
    the farthest point's distance from it and the segment ends are
    ``a = min(t + h)``, ``b = max(t - h)`` over ALL points (see
    :func:`_segment`); then the distance of every point to that segment is
    measured, the radius raised to the largest, and rounded outward to
    ``radius * (1 + 1e-12) + 1e-12 m + 8 eps max|points|`` (the last term, ~2e-15 m
    for points within 1 m, covers the rounding of the distances themselves).

    Args:
        points: ``(m, 3)`` points, ``m >= 1`` [m].
        radii: Optional ``(m,)`` radii >= 0: contain the ball of that radius
            around each point instead [m].

    Returns:
        The capsule; its ``half_axis`` is zero when a sphere is best (one point,
        or points on a sphere).

    Raises:
        ValueError: On an empty, non-finite or wrongly shaped input or negative radii.
    """
    P = np.array(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or len(P) == 0:
        raise ValueError(f"points must be (m, 3) with m >= 1, got shape {P.shape}")
    s = np.zeros(len(P)) if radii is None else np.array(radii, dtype=float).reshape(-1)
    if s.shape != (len(P),):
        raise ValueError(f"radii must be ({len(P)},), got shape {s.shape}")
    if not (np.isfinite(P).all() and np.isfinite(s).all()):
        raise ValueError("points and radii must be finite")
    if (s < 0.0).any():
        raise ValueError("radii must be >= 0")

    # translate to the centroid for conditioning; shifted back at the end
    origin = P.mean(axis=0)
    X = P - origin
    # coarse search on few extreme points, then a fine one on more
    fine = _search_subset(X, s, _FINE_DIRECTIONS)
    Xf, sf = X[fine], s[fine]
    coarse = _search_subset(Xf, sf, _COARSE_DIRECTIONS)
    Xc, sc = Xf[coarse], sf[coarse]
    start = min((_fit_axis(Xc, sc, u) for u in _candidate_axes(Xc)), key=lambda f: f.volume)
    start = _refine(Xc, sc, start, _STEP_START, _STEP_COARSE)
    best = _refine(Xf, sf, _fit_axis(Xf, sf, start.axis), _STEP_COARSE, _STEP_STOP)

    # final, on every point: radius, segment, then measured containment
    u, E = best.axis, _plane_basis(best.axis)
    t = X @ u
    rho = np.linalg.norm(X @ E - best.offset, axis=1)
    r = max(best.radius, float(np.max(rho + s)))
    a_arr, b_arr = _segment(t, rho, s, np.array([r]))
    a, b = float(a_arr[0]), float(b_arr[0])
    if a > b:  # a sphere suffices: any center in [b, a]
        a = b = 0.5 * (a + b)
    center = E @ best.offset + 0.5 * (a + b) * u + origin
    half_axis = 0.5 * (b - a) * u
    # measured in the caller's coordinates, then rounded outward
    r = max(r, float(np.max(Capsule(center, half_axis, r).distances(P) + s)))
    r = r * (1.0 + RADIUS_ROUNDING_REL) + RADIUS_ROUNDING_ABS
    r += 8.0 * np.finfo(float).eps * float(np.abs(P).max())
    return Capsule(center, half_axis, r)


def fit_geometry(objects: Sequence[pin.GeometryObject]) -> Capsule:
    """A tight capsule containing geometry objects of one joint, in that joint's frame.

    Fits :func:`fit_capsule` to the balls of :func:`geometry_spheres` of every
    object (exact for meshes, convexes, boxes, spheres, capsules; a cylinder or
    cone by its circumscribing prism/pyramid).  A lone cylinder also gets the
    exact least-volume capsule on its axis (radius a little above its own,
    segment a little shorter); the smaller of the two wins.

    Args:
        objects: Geometry objects with a common ``parentJoint``.

    Returns:
        The capsule, in the parent joint's frame [m].

    Raises:
        ValueError: If ``objects`` is empty or their parent joints differ.
        TypeError: For geometry types :func:`geometry_spheres` does not handle.
    """
    if len(objects) == 0:
        raise ValueError("no geometry objects to fit")
    joints = {int(obj.parentJoint) for obj in objects}
    if len(joints) != 1:
        raise ValueError(f"geometry objects of different parent joints {sorted(joints)}")
    balls = [geometry_spheres(obj) for obj in objects]
    capsule = fit_capsule(np.vstack([c for c, _ in balls]), np.concatenate([r for _, r in balls]))
    if len(objects) == 1 and isinstance(objects[0].geometry, coal.Cylinder):
        exact = _cylinder_capsule(objects[0])
        if exact.volume < capsule.volume:
            capsule = exact
    return capsule


def _cylinder_capsule(obj: pin.GeometryObject) -> Capsule:
    """The least-volume capsule coaxial with a cylinder containing it, in the joint frame.

    A capsule of radius ``r >= R`` contains the cylinder (radius ``R``, half
    length ``h``) iff its segment reaches within ``sqrt(r^2 - R^2)`` of each
    rim: half length ``max(h - sqrt(r^2 - R^2), 0)``.  ``r = R`` gives the
    capsule of the same radius and length; slightly more than ``R`` always
    gives less volume.  ``r`` is searched on two grids up to the sphere
    ``r = sqrt(R^2 + h^2)``, then rounded outward like :func:`fit_capsule`.
    A swept-sphere radius adds to ``r``.
    """
    geometry = obj.geometry
    R, h = float(geometry.radius), float(geometry.halfLength)
    lo, hi = R, math.hypot(R, h)
    best_r, best_v = R, math.inf
    for _ in range(2):
        r = lo + (hi - lo) * np.linspace(0.0, 1.0, 4 * _RADIUS_GRID) ** 2
        half = np.maximum(h - np.sqrt(np.maximum(r * r - R * R, 0.0)), 0.0)
        v = np.pi * r * r * 2.0 * half + 4.0 / 3.0 * np.pi * r**3
        k = int(np.argmin(v))
        if v[k] < best_v:
            best_r, best_v = float(r[k]), float(v[k])
        lo, hi = float(r[max(k - 1, 0)]), float(r[min(k + 1, len(r) - 1)])
    half_length = max(h - math.sqrt(max(best_r * best_r - R * R, 0.0)), 0.0)
    radius = best_r + _swept_radius(geometry)
    radius = radius * (1.0 + RADIUS_ROUNDING_REL) + RADIUS_ROUNDING_ABS
    M = obj.placement
    return Capsule(np.asarray(M.translation), np.asarray(M.rotation)[:, 2] * half_length, radius)


def capsule_geometry_model(
    model: pin.Model, collision: pin.GeometryModel
) -> tuple[pin.GeometryModel, dict[int, tuple[int, ...]]]:
    """One containing capsule per joint that carries collision geometry.

    Every joint (moving body) that is the ``parentJoint`` of at least one
    object of ``collision`` gets ONE ``coal.Capsule`` (:func:`fit_geometry`)
    containing all of them, in increasing joint order; joint 0 (the fixed base,
    ``universe``) too if it carries geometry.  Each is named
    ``f"{model.names[joint]}_capsule"``, attached to that joint and to the
    ``parentFrame`` of the joint's first source object, placed with its z axis
    along the segment, with ``meshScale`` ones.  The new model has no collision
    pairs.

    Args:
        model: The kinematic model ``collision`` belongs to.
        collision: Its collision geometry (e.g. from ``pin.buildGeomFromUrdf``).

    Returns:
        ``(capsules, sources)``: the capsule geometry model, and for each of its
        geometry ids the ids in ``collision`` of the objects that capsule contains.

    Raises:
        ValueError: If an object's parent joint is not a joint of ``model``.
    """
    by_joint: dict[int, list[int]] = {}
    for gid, obj in enumerate(collision.geometryObjects):
        joint = int(obj.parentJoint)
        if not 0 <= joint < model.njoints:
            raise ValueError(f"{obj.name}: parent joint {joint} not in the model")
        by_joint.setdefault(joint, []).append(gid)
    capsules = pin.GeometryModel()
    sources: dict[int, tuple[int, ...]] = {}
    for joint in sorted(by_joint):
        ids = by_joint[joint]
        objects = [collision.geometryObjects[i] for i in ids]
        capsule = fit_geometry(objects)
        obj = pin.GeometryObject(
            f"{model.names[joint]}_capsule",
            joint,
            int(objects[0].parentFrame),
            capsule.placement(),
            capsule.to_coal(),
        )
        obj.meshScale = np.ones(3)
        sources[capsules.addGeometryObject(obj)] = tuple(ids)
    return capsules, sources


def _hull_input(vertices: np.ndarray) -> np.ndarray:
    """The vertices, padded to a slab/prism/cube when (nearly) flat, for Coal's Qhull.

    Coal 3.0.3 crashes on degenerate input (see ``_FLAT``).  Along each
    principal axis over which the points spread less than ``pad = _FLAT`` times
    the size of their coordinates, the points are replaced by copies shifted by
    ``±pad``: the hull then contains the flat mesh, ``pad`` thicker on each side.
    """
    V = np.asarray(vertices, dtype=float)
    pad = _FLAT * (float(np.abs(V).max() + np.ptp(V, axis=0).max()) or 1.0)
    for n in _principal_axes(V):
        if np.ptp(V @ n) < pad:
            V = np.vstack([V + pad * n, V - pad * n])
    return V


def _convex_hull(vertices: np.ndarray) -> coal.ConvexBase:
    """Coal's Qhull hull (triangulated, ``"Qt"``) of the points, as a ``coal.Convex``."""
    points = coal.StdVec_Vec3s()
    points.extend(list(_hull_input(vertices)))
    return coal.ConvexBase.convexHull(points, True, "Qt")


def convex_geometry_model(collision: pin.GeometryModel) -> pin.GeometryModel:
    """A copy of a geometry model with every mesh replaced by its convex hull.

    Each ``coal.BVHModelBase`` becomes the ``coal.Convex`` hull of its vertices
    (Coal's Qhull, ``ConvexBase.convexHull(points, True, "Qt")``; the hull's
    points are mesh vertices; a flat mesh is first padded, see ``_hull_input``),
    in the same geometry frame.  Since the BVH vertices are already scaled
    (module docstring), the new object's ``meshScale`` is ones, so a viewer
    drawing the convex does not scale it twice; its ``meshPath`` still names
    the source mesh.  Other geometry (primitives, convexes) is deep-copied
    unchanged.  Names, parent joints and frames, placements, the order of the
    objects and the collision pairs are kept.  ``collision`` is not modified.

    Args:
        collision: A geometry model.

    Returns:
        The convex geometry model.
    """
    convex = pin.GeometryModel()
    for obj in collision.geometryObjects:
        if isinstance(obj.geometry, coal.BVHModelBase):
            new = obj.copy()
            new.geometry = _convex_hull(_local_vertices(obj.geometry))
            new.meshScale = np.ones(3)
        else:
            new = obj.clone()
        convex.addGeometryObject(new)
    for pair in collision.collisionPairs:
        convex.addCollisionPair(pin.CollisionPair(pair.first, pair.second))
    return convex
