"""Shortest muscle paths around one obstacle: numba kernels for the length l and its gradient (Eq. 4.44-4.46).

The thesis (Section 4.3.1) defines a muscle's length as "the length of the
shortest path between the two muscle anchor points which does not collide with
any other part of the robot" (the map f_mus of Eq. 4.44).  This module computes
that path for the three obstacle kinds robot.toml can name, in the **obstacle
frame**: the obstacle is centred at the origin and a cylinder's axis is the
local z axis.

``kind`` codes (:data:`KIND_CODES`)
    ``NONE = 0``      no obstacle: the straight line ``||p - q||`` (Eq. 4.59).
    ``SPHERE = 1``    sphere of ``radius`` [m]; a wrapped path is tangent line + great-circle arc + tangent
                      line, in the plane through p, q and the centre.
    ``CYLINDER = 2``  infinite cylinder of ``radius`` [m] about z; the path is solved in the projection onto
                      the xy plane (tangent + arc + tangent, length ``L2d``) and, because it unrolls to a
                      straight line on the curtain of vertical lines through that 2-D path, its length is
                      ``sqrt(L2d**2 + dz**2)`` with ``dz = p_z - q_z`` (the arc on the cylinder is a helix).

Returned ``status`` codes
    ``STRAIGHT = 0``  the segment p-q does not enter the obstacle: the path is the segment.
    ``WRAPPED = 1``   the path touches the obstacle along an arc of positive length.
    ``INSIDE = 2``    p or q lies inside or on the obstacle (sphere: ``|x| <= radius``; cylinder: distance
                      to the axis ``<= radius``).  No collision-free path exists; by convention the kernels
                      return the straight segment (its length and gradient), so that callers stay finite,
                      and flag it.
                      :func:`msk.model.path.check_paths` reports such anchors for ``msk robot check``.

Wrap rule (which side)
    The path wraps exactly when the angle ``theta`` between p and q seen from the centre (for a cylinder: in
    the xy projection) exceeds ``beta_p + beta_q``, ``beta = acos(radius / r)`` being the angle between an end
    point and its tangent point.  This is the condition for the segment to cut the obstacle; at equality
    the segment is tangent, the arc has zero length and l, dl/dp, dl/dq are continuous (l is C1 across the
    onset of wrapping).  The wrapped arc is ``phi = theta - beta_p - beta_q`` and always runs the shorter
    way round (``theta <= pi``).  Ties, where p, q and the centre (axis) are collinear with the centre
    between them, have two (sphere: infinitely many) equally short paths; the kernels then choose
    deterministically -- sphere: the plane containing p and the coordinate axis least aligned with p;
    cylinder: counter-clockwise about +z from p to q.  The length is the same either way, the gradient is
    one of the one-sided gradients (l is not differentiable there).

Gradients (envelope theorem)
    The contact points are stationary points of the length, so ``dl/dp`` is the unit vector from the
    first contact point (or from q on a straight path) to p, and ``dl/dq`` the unit vector from the last
    contact point (or from p) to q.  A zero-length straight path has zero gradients.

Units: lengths and coordinates [m]; the gradients are dimensionless [m/m].

The public kernels are ``@njit(cache=True)`` functions with plain signatures (ints, floats, float64
arrays), callable from Python and from other numba code such as the simulator's 1 kHz loop:
:func:`path_length_grad`, the allocation-free :func:`path_eval` and :func:`path_length_status`, and the
velocity-space Jacobian row :func:`jacobian_row_into` / :func:`jacobian_row` (Eq. 4.45-4.46, 4.52).
:func:`path_contacts` and :func:`path_polyline` (plain Python) give the contact points and a polyline for
plots.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]

NONE = 0
SPHERE = 1
CYLINDER = 2
#: robot.toml ``wrap.kind`` -> kernel ``kind`` code (a muscle without ``wrap`` uses ``"none"``).
KIND_CODES = {"none": NONE, "sphere": SPHERE, "cylinder": CYLINDER}

STRAIGHT = 0
WRAPPED = 1
INSIDE = 2
#: kernel ``status`` code -> name.
STATUS_NAMES = {STRAIGHT: "straight", WRAPPED: "wrapped", INSIDE: "inside"}

# Relative size of |p x q| below which p, q and the centre count as collinear (a tie of the wrap side).
_COLLINEAR = 1e-12


# ---- geometry of the wrapped path (scalars only: no allocation) ------------------------------------------
@njit(cache=True, inline="always")
def _sphere_frame(radius, px, py, pz, qx, qy, qz):  # type: ignore[no-untyped-def]
    """Wrap geometry around a sphere at the origin.

    Returns ``(status, rp, rq, tp, tq, phi, nx, ny, nz)``: the distances of p and q from the centre [m], the
    tangent-segment lengths [m], the arc angle [rad] and the unit normal n of the wrapping plane, oriented
    so that the arc runs from p to q counter-clockwise about n (n = p x q / |p x q|).
    """
    rp = math.sqrt(px * px + py * py + pz * pz)
    rq = math.sqrt(qx * qx + qy * qy + qz * qz)
    if rp <= radius or rq <= radius:
        return INSIDE, rp, rq, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    cx = py * qz - pz * qy
    cy = pz * qx - px * qz
    cz = px * qy - py * qx
    sn = math.sqrt(cx * cx + cy * cy + cz * cz)
    theta = math.atan2(sn, px * qx + py * qy + pz * qz)
    tp = math.sqrt((rp - radius) * (rp + radius))
    tq = math.sqrt((rq - radius) * (rq + radius))
    phi = theta - math.atan2(tp, radius) - math.atan2(tq, radius)
    if phi <= 0.0:
        return STRAIGHT, rp, rq, tp, tq, 0.0, 0.0, 0.0, 0.0
    if sn <= _COLLINEAR * rp * rq:
        # Tie (p, centre, q collinear): the plane through p and the coordinate axis least aligned with p.
        ax, ay, az = abs(px), abs(py), abs(pz)
        if ax <= ay and ax <= az:
            cx, cy, cz = 0.0, pz, -py          # p x e_x
        elif ay <= az:
            cx, cy, cz = -pz, 0.0, px          # p x e_y
        else:
            cx, cy, cz = py, -px, 0.0          # p x e_z
        sn = math.sqrt(cx * cx + cy * cy + cz * cz)
    return WRAPPED, rp, rq, tp, tq, phi, cx / sn, cy / sn, cz / sn


@njit(cache=True, inline="always")
def _cylinder_frame(radius, px, py, qx, qy):  # type: ignore[no-untyped-def]
    """Wrap geometry of the xy projection around a circle at the origin (cylinder about z).

    Returns ``(status, rp, rq, tp, tq, phi, s)``: distances of p and q from the axis [m], tangent lengths in
    the projection [m], the arc angle [rad] and the direction ``s = +1`` (counter-clockwise about +z from
    p to q) or ``-1``.
    """
    rp = math.sqrt(px * px + py * py)
    rq = math.sqrt(qx * qx + qy * qy)
    if rp <= radius or rq <= radius:
        return INSIDE, rp, rq, 0.0, 0.0, 0.0, 1.0
    c = px * qy - py * qx
    theta = math.atan2(abs(c), px * qx + py * qy)
    tp = math.sqrt((rp - radius) * (rp + radius))
    tq = math.sqrt((rq - radius) * (rq + radius))
    phi = theta - math.atan2(tp, radius) - math.atan2(tq, radius)
    if phi <= 0.0:
        return STRAIGHT, rp, rq, tp, tq, 0.0, 1.0
    s = -1.0 if c < -_COLLINEAR * rp * rq else 1.0
    return WRAPPED, rp, rq, tp, tq, phi, s


@njit(cache=True, inline="always")
def _straight(px, py, pz, qx, qy, qz):  # type: ignore[no-untyped-def]
    dx, dy, dz = px - qx, py - qy, pz - qz
    l = math.sqrt(dx * dx + dy * dy + dz * dz)
    if l == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    return l, dx / l, dy / l, dz / l, -dx / l, -dy / l, -dz / l


@njit(cache=True, inline="always")
def _path_scalar(kind, radius, px, py, pz, qx, qy, qz):  # type: ignore[no-untyped-def]
    """The kernel on scalars: ``(length, status, gpx, gpy, gpz, gqx, gqy, gqz)``, obstacle frame."""
    if kind == SPHERE:
        st, rp, rq, tp, tq, phi, nx, ny, nz = _sphere_frame(radius, px, py, pz, qx, qy, qz)
        if st == WRAPPED:
            ux, uy, uz = px / rp, py / rp, pz / rp                      # p^
            ex, ey, ez = ny * uz - nz * uy, nz * ux - nx * uz, nx * uy - ny * ux   # n x p^: towards q
            gpx = (tp * ux - radius * ex) / rp
            gpy = (tp * uy - radius * ey) / rp
            gpz = (tp * uz - radius * ez) / rp
            ux, uy, uz = qx / rq, qy / rq, qz / rq                      # q^
            ex, ey, ez = uy * nz - uz * ny, uz * nx - ux * nz, ux * ny - uy * nx   # q^ x n: towards p
            gqx = (tq * ux - radius * ex) / rq
            gqy = (tq * uy - radius * ey) / rq
            gqz = (tq * uz - radius * ez) / rq
            return tp + tq + radius * phi, WRAPPED, gpx, gpy, gpz, gqx, gqy, gqz
        l, gpx, gpy, gpz, gqx, gqy, gqz = _straight(px, py, pz, qx, qy, qz)
        return l, st, gpx, gpy, gpz, gqx, gqy, gqz
    if kind == CYLINDER:
        st, rp, rq, tp, tq, phi, s = _cylinder_frame(radius, px, py, qx, qy)
        if st == WRAPPED:
            l2 = tp + tq + radius * phi
            dz = pz - qz
            l = math.sqrt(l2 * l2 + dz * dz)
            k = l2 / l
            ux, uy = px / rp, py / rp
            ex, ey = -s * uy, s * ux                                   # s perp(p^): towards q
            gpx, gpy = k * (tp * ux - radius * ex) / rp, k * (tp * uy - radius * ey) / rp
            ux, uy = qx / rq, qy / rq
            ex, ey = s * uy, -s * ux                                   # -s perp(q^): towards p
            gqx, gqy = k * (tq * ux - radius * ex) / rq, k * (tq * uy - radius * ey) / rq
            return l, WRAPPED, gpx, gpy, dz / l, gqx, gqy, -dz / l
        l, gpx, gpy, gpz, gqx, gqy, gqz = _straight(px, py, pz, qx, qy, qz)
        return l, st, gpx, gpy, gpz, gqx, gqy, gqz
    if kind == NONE:
        l, gpx, gpy, gpz, gqx, gqy, gqz = _straight(px, py, pz, qx, qy, qz)
        return l, STRAIGHT, gpx, gpy, gpz, gqx, gqy, gqz
    raise ValueError("wrap kind must be 0 (none), 1 (sphere) or 2 (cylinder)")


# ---- public kernels ------------------------------------------------------------------------------------
@njit(cache=True)
def path_eval(kind, radius, p, q, grad_p, grad_q):  # type: ignore[no-untyped-def]
    """Shortest-path length l [m] from p to q around an obstacle, and its gradients, without allocating.

    ``kind``: 0 none, 1 sphere, 2 cylinder (module docstring); ``radius`` [m]; ``p``, ``q`` (3,) end
    points [m] in the obstacle frame.  Writes dl/dp and dl/dq (obstacle frame, unit vectors) into
    ``grad_p``, ``grad_q`` (3,) and returns ``(length, status)``.
    """
    l, st, gpx, gpy, gpz, gqx, gqy, gqz = _path_scalar(kind, radius, p[0], p[1], p[2], q[0], q[1], q[2])
    grad_p[0], grad_p[1], grad_p[2] = gpx, gpy, gpz
    grad_q[0], grad_q[1], grad_q[2] = gqx, gqy, gqz
    return l, st


@njit(cache=True)
def path_length_status(kind, radius, p, q):  # type: ignore[no-untyped-def]
    """``(length [m], status)`` of the shortest path from p to q (obstacle frame), without gradients."""
    l, st, _a, _b, _c, _d, _e, _f = _path_scalar(kind, radius, p[0], p[1], p[2], q[0], q[1], q[2])
    return l, st


@njit(cache=True)
def path_length_grad(kind, radius, p, q):  # type: ignore[no-untyped-def]
    """Shortest-path length and gradients: ``(length [m], grad_p (3,), grad_q (3,))``.

    ``p``, ``q`` (3,) [m] are the end points in the obstacle frame (centre at the origin, cylinder axis =
    local z); ``kind`` 0 straight line, 1 sphere, 2 infinite cylinder; ``radius`` [m].  ``grad_p = dl/dp``
    is the unit vector from the first contact point (or q) to p, ``grad_q`` likewise (envelope theorem).
    An end point inside the obstacle gives the straight line (see :func:`path_eval` for the status flag).
    """
    grad_p = np.empty(3)
    grad_q = np.empty(3)
    l, _st = path_eval(kind, radius, p, q, grad_p, grad_q)
    return l, grad_p, grad_q


@njit(cache=True, inline="always")
def world_gradients(kind, radius, rot, center, p, q):  # type: ignore[no-untyped-def]
    """Length l [m], status and the world-frame gradients dl/dp = rot g_p, dl/dq = rot g_q (unit vectors)
    of the path between the world points ``p``, ``q`` (3,) [m] around the obstacle at ``center`` (3,) [m]
    with world rotation ``rot`` (3, 3) (Eq. 4.44; g = the obstacle-frame gradients of the envelope theorem).
    Returns ``(l, status, wpx, wpy, wpz, wqx, wqy, wqz)``."""
    dpx, dpy, dpz = p[0] - center[0], p[1] - center[1], p[2] - center[2]
    dqx, dqy, dqz = q[0] - center[0], q[1] - center[1], q[2] - center[2]
    # x_loc = rot^T (x - c)
    plx = rot[0, 0] * dpx + rot[1, 0] * dpy + rot[2, 0] * dpz
    ply = rot[0, 1] * dpx + rot[1, 1] * dpy + rot[2, 1] * dpz
    plz = rot[0, 2] * dpx + rot[1, 2] * dpy + rot[2, 2] * dpz
    qlx = rot[0, 0] * dqx + rot[1, 0] * dqy + rot[2, 0] * dqz
    qly = rot[0, 1] * dqx + rot[1, 1] * dqy + rot[2, 1] * dqz
    qlz = rot[0, 2] * dqx + rot[1, 2] * dqy + rot[2, 2] * dqz
    l, st, gpx, gpy, gpz, gqx, gqy, gqz = _path_scalar(kind, radius, plx, ply, plz, qlx, qly, qlz)
    # world gradients rot g
    wpx = rot[0, 0] * gpx + rot[0, 1] * gpy + rot[0, 2] * gpz
    wpy = rot[1, 0] * gpx + rot[1, 1] * gpy + rot[1, 2] * gpz
    wpz = rot[2, 0] * gpx + rot[2, 1] * gpy + rot[2, 2] * gpz
    wqx = rot[0, 0] * gqx + rot[0, 1] * gqy + rot[0, 2] * gqz
    wqy = rot[1, 0] * gqx + rot[1, 1] * gqy + rot[1, 2] * gqz
    wqz = rot[2, 0] * gqx + rot[2, 1] * gqy + rot[2, 2] * gqz
    return l, st, wpx, wpy, wpz, wqx, wqy, wqz


@njit(cache=True, inline="always")
def jacobian_row_into(kind, radius, rot, center, p, q, jac_p, jac_q, row):  # type: ignore[no-untyped-def]
    """One row of the muscle Jacobian, L_row = dl/dq (Eq. 4.45), in velocity space, without allocating.

    ``p``, ``q`` (3,): world positions of the two end points [m]; ``rot`` (3, 3): world rotation of the
    obstacle frame (its z axis = a cylinder's axis); ``center`` (3,): world position of the obstacle centre
    [m]; ``jac_p``, ``jac_q`` (3, nv): world-frame Jacobians of the end points *relative to the obstacle
    body*, ``J_rel(x) = J_point_on_endpoint_body(x) - J_point_rigidly_on_obstacle_body(x)`` (both taken at x,
    linear velocity in world axes, per unit of Pinocchio's tangent vector v).  Writes

        L_row = (rot g_p)^T J_rel(p) + (rot g_q)^T J_rel(q)        (g = obstacle-frame gradients)

    into ``row`` (nv,) and returns ``(length [m], status)``.

    Why: with x_loc = rot^T (x - center), d x_loc/dt = rot^T (xdot - cdot - omega_obs x (x - center))
    = rot^T J_rel(x) v, so ldot = g_p . p_loc_dot + g_q . q_loc_dot = L_row v, which is Eq. 4.46 with v for
    qdot; the torques of muscle forces f are then tau = -L^T f (Eq. 4.52).  For ``kind`` 0 the obstacle is
    irrelevant: g_p = -g_q is parallel to p - q, and the obstacle-motion terms cancel
    ((p - q) . (omega x (p - q)) = 0), so any ``rot``, ``center`` and obstacle body give the same row --
    pass the identity, zeros and the plain world point Jacobians.
    """
    l, st, wpx, wpy, wpz, wqx, wqy, wqz = world_gradients(kind, radius, rot, center, p, q)
    for k in range(row.shape[0]):
        row[k] = (wpx * jac_p[0, k] + wpy * jac_p[1, k] + wpz * jac_p[2, k]
                  + wqx * jac_q[0, k] + wqy * jac_q[1, k] + wqz * jac_q[2, k])
    return l, st


@njit(cache=True)
def jacobian_row(kind, radius, rot, center, p, q, jac_p, jac_q):  # type: ignore[no-untyped-def]
    """:func:`jacobian_row_into` returning ``(length [m], row (nv,), status)`` (allocates the row)."""
    row = np.empty(jac_p.shape[1])
    l, st = jacobian_row_into(kind, radius, rot, center, p, q, jac_p, jac_q, row)
    return l, row, st


# ---- contact points and polylines (for plots and tests; plain Python) -----------------------------------
def path_contacts(kind: int, radius: float, p: ArrayLike, q: ArrayLike) -> tuple[int, Array, Array]:
    """``(status, contact_p, contact_q)``: where the path meets the obstacle [m], obstacle frame.

    For a wrapped path, ``contact_p`` is the tangent point of the segment from p and ``contact_q`` that of
    the segment to q (on a cylinder, 3-D points on the helix).  For a straight (or inside) path both are the
    far end: ``contact_p = q`` and ``contact_q = p``, so that in every case the force of a tendon of tension
    f on the end body at p is ``f (contact_p - p) / |contact_p - p|``.
    """
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    geo = _wrap_geometry(kind, radius, p, q)
    if geo is None:
        st = INSIDE if _status(kind, radius, p, q) == INSIDE else STRAIGHT
        return st, q.copy(), p.copy()
    return WRAPPED, geo["contact_p"], geo["contact_q"]


def path_polyline(kind: int, radius: float, p: ArrayLike, q: ArrayLike, n_arc: int = 24) -> Array:
    """Points of the path from p to q [m], obstacle frame, shape (k, 3): p, the arc sampled at ``n_arc``
    intervals (wrapped paths only) and q.  Its polyline length converges to :func:`path_length_grad`'s
    length as ``n_arc`` grows (chords of the arc)."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    geo = _wrap_geometry(kind, radius, p, q)
    if geo is None:
        return np.stack([p, q])
    s = np.linspace(0.0, 1.0, n_arc + 1)
    if kind == SPHERE:
        n, a = geo["normal"], geo["contact_p"]
        b = np.cross(n, a)
        ang = geo["phi"] * s
        arc = np.cos(ang)[:, None] * a + np.sin(ang)[:, None] * b
    else:
        a = geo["contact_p"]
        ang = geo["s"] * geo["phi"] * s
        arc = np.stack([np.cos(ang) * a[0] - np.sin(ang) * a[1], np.sin(ang) * a[0] + np.cos(ang) * a[1],
                        a[2] + (geo["contact_q"][2] - a[2]) * s], axis=1)
    return np.vstack([p, arc, q])


def _status(kind: int, radius: float, p: Array, q: Array) -> int:
    return int(path_length_status(int(kind), float(radius), p, q)[1])


def _wrap_geometry(kind: int, radius: float, p: Array, q: Array) -> dict[str, object] | None:
    """Contact points, arc angle and orientation of a wrapped path; None if the path is straight/inside."""
    if kind == SPHERE:
        st, rp, rq, tp, tq, phi, nx, ny, nz = _sphere_frame(float(radius), *p, *q)
        if st != WRAPPED:
            return None
        n = np.array([nx, ny, nz])
        up, uq = p / rp, q / rq
        cp = radius / rp * (radius * up + tp * np.cross(n, up))
        cq = radius / rq * (radius * uq + tq * np.cross(uq, n))
        return {"contact_p": cp, "contact_q": cq, "phi": phi, "normal": n}
    if kind == CYLINDER:
        st, rp, rq, tp, tq, phi, s = _cylinder_frame(float(radius), p[0], p[1], q[0], q[1])
        if st != WRAPPED:
            return None
        l2 = tp + tq + radius * phi
        up, uq = p[:2] / rp, q[:2] / rq
        perp_p = np.array([-up[1], up[0]])
        perp_q = np.array([-uq[1], uq[0]])
        cp2 = radius / rp * (radius * up + tp * s * perp_p)
        cq2 = radius / rq * (radius * uq - tq * s * perp_q)
        dz = q[2] - p[2]
        cp = np.array([cp2[0], cp2[1], p[2] + dz * tp / l2])
        cq = np.array([cq2[0], cq2[1], p[2] + dz * (tp + radius * phi) / l2])
        return {"contact_p": cp, "contact_q": cq, "phi": phi, "s": s}
    if kind == NONE:
        return None
    raise ValueError(f"wrap kind must be 0 (none), 1 (sphere) or 2 (cylinder), got {kind}")
