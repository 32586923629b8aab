"""Incremental linear programs of ORCA in 2D and 3D (numba kernels, private).

The programs follow van den Berg et al. (2011), "Reciprocal n-body collision avoidance", and the
structure of the authors' RVO2 / RVO2-3D libraries: a randomisable incremental program over
half-planes (half-spaces) bounded by a speed circle (sphere), and, when that program is
infeasible, a program one dimension up that minimises the maximal penetration of the soft
constraints. Written from the paper's description; see docs/orca.md.

Constraint conventions (velocities in m/s):
    2D line k (point P_k, unit direction d_k): a velocity v is allowed when
        det(d_k, P_k - v) <= 0 (v on the left of d_k); its penetration is det(d_k, P_k - v).
    3D plane k (point P_k, unit normal n_k): v is allowed when n_k . (v - P_k) >= 0;
        its penetration is n_k . (P_k - v).
The first ``n_hard`` constraints are hard: the fallback program never relaxes them (used for
the altitude band), exactly as RVO2 treats its obstacle lines.
"""

import math

import numpy as np

from uam_common.numba_cache import njit_cached

# Feasibility tolerance of the reference libraries (parallel-constraint tests of two
# constraints: the plane pair of lp2_3d, the bisectors of the fallbacks).
EPS = 1e-5
# Rounding tolerance when two parallel constraints touch exactly (zero-thickness altitude band):
# far below any physical velocity, well above float64 rounding at 20 m/s.
TOUCH_EPS = 1e-9
# lp1: a constraint whose penetration changes by at most this along the whole remaining
# segment of the line [m/s] is parallel to it (then only its value at the line point counts).
# The reference skips a constraint as parallel when the slope alone is below EPS, i.e. up to
# ~0.2 degrees in 3D: along a 40 m/s segment that can leave it violated by ~0.1 m/s.
PARALLEL_SPAN_EPS = 1e-12


@njit_cached(error_model='numpy', _nrt=False)
def _det(ax: float, ay: float, bx: float, by: float) -> float:
    return ax * by - ay * bx


# ----------------------------------------------------------------------------------------- 2D

@njit_cached(error_model='numpy', _nrt=False)
def lp1_2d(lp: np.ndarray, ld: np.ndarray, line_no: int, radius: float, opt: np.ndarray,
           dir_opt: bool, result: np.ndarray) -> bool:
    """Optimise on line ``line_no`` subject to lines [0, line_no) and the speed circle.

    Returns False (result untouched) when the line segment inside the circle is empty.
    """
    px = lp[line_no, 0]
    py = lp[line_no, 1]
    dx = ld[line_no, 0]
    dy = ld[line_no, 1]
    dot = px * dx + py * dy
    discriminant = dot * dot + radius * radius - (px * px + py * py)
    if discriminant < 0.0:
        return False  # the speed circle fully invalidates this line
    sqrt_disc = math.sqrt(discriminant)
    t_left = -dot - sqrt_disc
    t_right = -dot + sqrt_disc
    for i in range(line_no):
        denominator = _det(dx, dy, ld[i, 0], ld[i, 1])
        numerator = _det(ld[i, 0], ld[i, 1], px - lp[i, 0], py - lp[i, 1])
        if abs(denominator) * (t_right - t_left) <= PARALLEL_SPAN_EPS:
            # lines parallel (within rounding over the segment): line i's penetration
            # t * denominator - numerator is the same all along it
            if 0.5 * (t_left + t_right) * denominator - numerator > TOUCH_EPS:
                return False
            continue
        t = numerator / denominator
        if denominator >= 0.0:
            t_right = min(t_right, t)  # line i bounds line line_no on the right
        else:
            t_left = max(t_left, t)
        if t_left > t_right:
            return False
    if dir_opt:
        if opt[0] * dx + opt[1] * dy > 0.0:
            t = t_right
        else:
            t = t_left
    else:
        t = dx * (opt[0] - px) + dy * (opt[1] - py)
        if t < t_left:
            t = t_left
        elif t > t_right:
            t = t_right
    result[0] = px + t * dx
    result[1] = py + t * dy
    return True


@njit_cached(error_model='numpy', _nrt=False)
def lp2_2d(lp: np.ndarray, ld: np.ndarray, n_lines: int, radius: float, opt: np.ndarray,
           dir_opt: bool, result: np.ndarray) -> int:
    """Closest velocity to ``opt`` (or furthest along it if ``dir_opt``) in all lines and circle.

    Returns the number of lines processed: ``n_lines`` on success, else the index of the first
    line that made the program infeasible (result then holds the optimum of the lines before it).
    """
    if dir_opt:
        # opt is a unit direction: the optimum is on the circle
        result[0] = opt[0] * radius
        result[1] = opt[1] * radius
    else:
        speed_sq = opt[0] * opt[0] + opt[1] * opt[1]
        if speed_sq > radius * radius:
            scale = radius / math.sqrt(speed_sq)
            result[0] = opt[0] * scale
            result[1] = opt[1] * scale
        else:
            result[0] = opt[0]
            result[1] = opt[1]
    for i in range(n_lines):
        if _det(ld[i, 0], ld[i, 1], lp[i, 0] - result[0], lp[i, 1] - result[1]) > 0.0:
            # result violates line i: the new optimum lies on line i
            keep_x = result[0]
            keep_y = result[1]
            if not lp1_2d(lp, ld, i, radius, opt, dir_opt, result):
                result[0] = keep_x
                result[1] = keep_y
                return i
    return n_lines


@njit_cached(error_model='numpy', _nrt=False)
def penetration_2d(lp: np.ndarray, ld: np.ndarray, k: int, vx: float, vy: float) -> float:
    """Signed penetration of velocity (vx, vy) into line k [m/s]; <= 0 means satisfied."""
    return _det(ld[k, 0], ld[k, 1], lp[k, 0] - vx, lp[k, 1] - vy)


@njit_cached(error_model='numpy', _nrt=False)
def lp3_2d(lp: np.ndarray, ld: np.ndarray, n_lines: int, n_hard: int, begin: int, radius: float,
           result: np.ndarray, proj_p: np.ndarray, proj_d: np.ndarray,
           opt_dir: np.ndarray) -> None:
    """Fallback: minimise the maximal penetration of the soft lines [n_hard, n_lines).

    Hard lines [0, n_hard) are kept as they are. ``proj_p``/``proj_d`` are work buffers of at
    least ``n_lines`` rows. Starts from the partial optimum in ``result`` and the first line
    ``begin`` that was infeasible.
    """
    distance = 0.0
    if begin < n_hard:
        begin = n_hard
    for i in range(begin, n_lines):
        if penetration_2d(lp, ld, i, result[0], result[1]) > distance:
            # result violates line i by more than the current maximum: optimise on the
            # bisectors between line i and each earlier soft line (the "projected" program)
            n_proj = 0
            for j in range(n_hard):
                proj_p[n_proj, 0] = lp[j, 0]
                proj_p[n_proj, 1] = lp[j, 1]
                proj_d[n_proj, 0] = ld[j, 0]
                proj_d[n_proj, 1] = ld[j, 1]
                n_proj += 1
            for j in range(n_hard, i):
                determinant = _det(ld[i, 0], ld[i, 1], ld[j, 0], ld[j, 1])
                if abs(determinant) <= EPS:
                    if ld[i, 0] * ld[j, 0] + ld[i, 1] * ld[j, 1] > 0.0:
                        continue  # same direction: line j never binds before line i
                    # opposite directions: the bisector lies half-way between them
                    proj_p[n_proj, 0] = 0.5 * (lp[i, 0] + lp[j, 0])
                    proj_p[n_proj, 1] = 0.5 * (lp[i, 1] + lp[j, 1])
                else:
                    s = _det(ld[j, 0], ld[j, 1], lp[i, 0] - lp[j, 0],
                             lp[i, 1] - lp[j, 1]) / determinant
                    proj_p[n_proj, 0] = lp[i, 0] + s * ld[i, 0]
                    proj_p[n_proj, 1] = lp[i, 1] + s * ld[i, 1]
                bx = ld[j, 0] - ld[i, 0]
                by = ld[j, 1] - ld[i, 1]
                norm = math.sqrt(bx * bx + by * by)
                proj_d[n_proj, 0] = bx / norm
                proj_d[n_proj, 1] = by / norm
                n_proj += 1
            keep_x = result[0]
            keep_y = result[1]
            # optimise along the outward normal of line i (towards its allowed side)
            opt_dir[0] = -ld[i, 1]
            opt_dir[1] = ld[i, 0]
            if lp2_2d(proj_p, proj_d, n_proj, radius, opt_dir, True, result) < n_proj:
                # in exact arithmetic the previous result is feasible here; a failure is
                # rounding, so keep it
                result[0] = keep_x
                result[1] = keep_y
            distance = penetration_2d(lp, ld, i, result[0], result[1])


# ----------------------------------------------------------------------------------------- 3D

@njit_cached(error_model='numpy', _nrt=False)
def lp1_3d(pp: np.ndarray, pn: np.ndarray, plane_no: int, lpt: np.ndarray, ldir: np.ndarray,
           radius: float, opt: np.ndarray, dir_opt: bool, result: np.ndarray) -> bool:
    """Optimise on the line (lpt, ldir) subject to planes [0, plane_no) and the speed sphere."""
    dot = lpt[0] * ldir[0] + lpt[1] * ldir[1] + lpt[2] * ldir[2]
    discriminant = dot * dot + radius * radius - (
        lpt[0] * lpt[0] + lpt[1] * lpt[1] + lpt[2] * lpt[2])
    if discriminant < 0.0:
        return False  # the speed sphere fully invalidates this line
    sqrt_disc = math.sqrt(discriminant)
    t_left = -dot - sqrt_disc
    t_right = -dot + sqrt_disc
    for i in range(plane_no):
        numerator = ((pp[i, 0] - lpt[0]) * pn[i, 0] + (pp[i, 1] - lpt[1]) * pn[i, 1]
                     + (pp[i, 2] - lpt[2]) * pn[i, 2])
        denominator = ldir[0] * pn[i, 0] + ldir[1] * pn[i, 1] + ldir[2] * pn[i, 2]
        if abs(denominator) * (t_right - t_left) <= PARALLEL_SPAN_EPS:
            # line parallel to plane i (within rounding over the segment): the plane's
            # penetration numerator - t * denominator is the same all along it
            if numerator - 0.5 * (t_left + t_right) * denominator > TOUCH_EPS:
                return False
            continue
        t = numerator / denominator
        if denominator >= 0.0:
            t_left = max(t_left, t)
        else:
            t_right = min(t_right, t)
        if t_left > t_right:
            return False
    if dir_opt:
        if opt[0] * ldir[0] + opt[1] * ldir[1] + opt[2] * ldir[2] > 0.0:
            t = t_right
        else:
            t = t_left
    else:
        t = (ldir[0] * (opt[0] - lpt[0]) + ldir[1] * (opt[1] - lpt[1])
             + ldir[2] * (opt[2] - lpt[2]))
        if t < t_left:
            t = t_left
        elif t > t_right:
            t = t_right
    for c in range(3):
        result[c] = lpt[c] + t * ldir[c]
    return True


@njit_cached(error_model='numpy', _nrt=False)
def lp2_3d(pp: np.ndarray, pn: np.ndarray, plane_no: int, radius: float, opt: np.ndarray,
           dir_opt: bool, result: np.ndarray, lpt: np.ndarray, ldir: np.ndarray) -> bool:
    """Optimise on plane ``plane_no`` subject to planes [0, plane_no) and the sphere.

    ``lpt``/``ldir`` are 3-element work buffers. Returns False when infeasible.
    """
    nx = pn[plane_no, 0]
    ny = pn[plane_no, 1]
    nz = pn[plane_no, 2]
    plane_dist = pp[plane_no, 0] * nx + pp[plane_no, 1] * ny + pp[plane_no, 2] * nz
    plane_dist_sq = plane_dist * plane_dist
    radius_sq = radius * radius
    if plane_dist_sq > radius_sq:
        return False  # the sphere fully invalidates this plane
    plane_radius_sq = radius_sq - plane_dist_sq
    cx = plane_dist * nx
    cy = plane_dist * ny
    cz = plane_dist * nz
    if dir_opt:
        # furthest point along opt on the circle where the plane cuts the sphere
        on = opt[0] * nx + opt[1] * ny + opt[2] * nz
        ox = opt[0] - on * nx
        oy = opt[1] - on * ny
        oz = opt[2] - on * nz
        o_sq = ox * ox + oy * oy + oz * oz
        if o_sq <= EPS:
            result[0] = cx
            result[1] = cy
            result[2] = cz
        else:
            s = math.sqrt(plane_radius_sq / o_sq)
            result[0] = cx + s * ox
            result[1] = cy + s * oy
            result[2] = cz + s * oz
    else:
        # project opt onto the plane, then into the sphere's circle on it
        on = ((pp[plane_no, 0] - opt[0]) * nx + (pp[plane_no, 1] - opt[1]) * ny
              + (pp[plane_no, 2] - opt[2]) * nz)
        result[0] = opt[0] + on * nx
        result[1] = opt[1] + on * ny
        result[2] = opt[2] + on * nz
        if result[0] * result[0] + result[1] * result[1] + result[2] * result[2] > radius_sq:
            rx = result[0] - cx
            ry = result[1] - cy
            rz = result[2] - cz
            s = math.sqrt(plane_radius_sq / (rx * rx + ry * ry + rz * rz))
            result[0] = cx + s * rx
            result[1] = cy + s * ry
            result[2] = cz + s * rz
    for i in range(plane_no):
        violation = (pn[i, 0] * (pp[i, 0] - result[0]) + pn[i, 1] * (pp[i, 1] - result[1])
                     + pn[i, 2] * (pp[i, 2] - result[2]))
        if violation > 0.0:
            # result violates plane i: the optimum lies on the line where planes i and
            # plane_no meet
            crx = pn[i, 1] * nz - pn[i, 2] * ny
            cry = pn[i, 2] * nx - pn[i, 0] * nz
            crz = pn[i, 0] * ny - pn[i, 1] * nx
            cr_sq = crx * crx + cry * cry + crz * crz
            if cr_sq <= EPS:
                # planes plane_no and i are (nearly) parallel: infeasible, unless they touch
                # and the violation is rounding from the projection onto plane_no (two
                # opposed planes of a zero-thickness altitude band, as in lp1_3d)
                if violation <= TOUCH_EPS:
                    continue
                return False
            cr = math.sqrt(cr_sq)
            ldir[0] = crx / cr
            ldir[1] = cry / cr
            ldir[2] = crz / cr
            # in-plane normal of the line, pointing across plane_no
            lnx = ldir[1] * nz - ldir[2] * ny
            lny = ldir[2] * nx - ldir[0] * nz
            lnz = ldir[0] * ny - ldir[1] * nx
            num = ((pp[i, 0] - pp[plane_no, 0]) * pn[i, 0] + (pp[i, 1] - pp[plane_no, 1])
                   * pn[i, 1] + (pp[i, 2] - pp[plane_no, 2]) * pn[i, 2])
            den = lnx * pn[i, 0] + lny * pn[i, 1] + lnz * pn[i, 2]
            s = num / den
            lpt[0] = pp[plane_no, 0] + s * lnx
            lpt[1] = pp[plane_no, 1] + s * lny
            lpt[2] = pp[plane_no, 2] + s * lnz
            if not lp1_3d(pp, pn, i, lpt, ldir, radius, opt, dir_opt, result):
                return False
    return True


@njit_cached(error_model='numpy', _nrt=False)
def lp3_3d(pp: np.ndarray, pn: np.ndarray, n_planes: int, radius: float, opt: np.ndarray,
           dir_opt: bool, result: np.ndarray, lpt: np.ndarray, ldir: np.ndarray,
           keep: np.ndarray) -> int:
    """Closest velocity to ``opt`` (or furthest along it) in all planes and the sphere.

    Returns ``n_planes`` on success, else the index of the first plane that made it infeasible
    (result then holds the optimum of the planes before it). ``keep`` is a 3-element buffer.
    """
    if dir_opt:
        result[0] = opt[0] * radius
        result[1] = opt[1] * radius
        result[2] = opt[2] * radius
    else:
        speed_sq = opt[0] * opt[0] + opt[1] * opt[1] + opt[2] * opt[2]
        if speed_sq > radius * radius:
            scale = radius / math.sqrt(speed_sq)
            for c in range(3):
                result[c] = opt[c] * scale
        else:
            for c in range(3):
                result[c] = opt[c]
    for i in range(n_planes):
        if (pn[i, 0] * (pp[i, 0] - result[0]) + pn[i, 1] * (pp[i, 1] - result[1])
                + pn[i, 2] * (pp[i, 2] - result[2])) > 0.0:
            for c in range(3):
                keep[c] = result[c]
            if not lp2_3d(pp, pn, i, radius, opt, dir_opt, result, lpt, ldir):
                for c in range(3):
                    result[c] = keep[c]
                return i
    return n_planes


@njit_cached(error_model='numpy', _nrt=False)
def penetration_3d(pp: np.ndarray, pn: np.ndarray, k: int, v: np.ndarray) -> float:
    """Signed penetration of velocity v into plane k [m/s]; <= 0 means satisfied."""
    return (pn[k, 0] * (pp[k, 0] - v[0]) + pn[k, 1] * (pp[k, 1] - v[1])
            + pn[k, 2] * (pp[k, 2] - v[2]))


@njit_cached(error_model='numpy', _nrt=False)
def lp4_3d(pp: np.ndarray, pn: np.ndarray, n_planes: int, n_hard: int, begin: int, radius: float,
           result: np.ndarray, proj_p: np.ndarray, proj_n: np.ndarray, lpt: np.ndarray,
           ldir: np.ndarray, keep: np.ndarray, keep2: np.ndarray) -> None:
    """Fallback: minimise the maximal penetration of the soft planes [n_hard, n_planes).

    Hard planes [0, n_hard) are copied unchanged into every projected program, so they are
    never relaxed. ``proj_p``/``proj_n`` are work buffers of at least ``n_planes`` rows.
    """
    distance = 0.0
    if begin < n_hard:
        begin = n_hard
    for i in range(begin, n_planes):
        if penetration_3d(pp, pn, i, result) > distance:
            n_proj = 0
            for j in range(n_hard):
                for c in range(3):
                    proj_p[n_proj, c] = pp[j, c]
                    proj_n[n_proj, c] = pn[j, c]
                n_proj += 1
            for j in range(n_hard, i):
                crx = pn[j, 1] * pn[i, 2] - pn[j, 2] * pn[i, 1]
                cry = pn[j, 2] * pn[i, 0] - pn[j, 0] * pn[i, 2]
                crz = pn[j, 0] * pn[i, 1] - pn[j, 1] * pn[i, 0]
                if crx * crx + cry * cry + crz * crz <= EPS:
                    if pn[i, 0] * pn[j, 0] + pn[i, 1] * pn[j, 1] + pn[i, 2] * pn[j, 2] > 0.0:
                        continue  # same direction
                    for c in range(3):
                        proj_p[n_proj, c] = 0.5 * (pp[i, c] + pp[j, c])
                else:
                    # a point on the line where planes i and j meet
                    lnx = cry * pn[i, 2] - crz * pn[i, 1]
                    lny = crz * pn[i, 0] - crx * pn[i, 2]
                    lnz = crx * pn[i, 1] - cry * pn[i, 0]
                    num = ((pp[j, 0] - pp[i, 0]) * pn[j, 0] + (pp[j, 1] - pp[i, 1]) * pn[j, 1]
                           + (pp[j, 2] - pp[i, 2]) * pn[j, 2])
                    den = lnx * pn[j, 0] + lny * pn[j, 1] + lnz * pn[j, 2]
                    s = num / den
                    proj_p[n_proj, 0] = pp[i, 0] + s * lnx
                    proj_p[n_proj, 1] = pp[i, 1] + s * lny
                    proj_p[n_proj, 2] = pp[i, 2] + s * lnz
                bx = pn[j, 0] - pn[i, 0]
                by = pn[j, 1] - pn[i, 1]
                bz = pn[j, 2] - pn[i, 2]
                norm = math.sqrt(bx * bx + by * by + bz * bz)
                proj_n[n_proj, 0] = bx / norm
                proj_n[n_proj, 1] = by / norm
                proj_n[n_proj, 2] = bz / norm
                n_proj += 1
            for c in range(3):
                keep2[c] = result[c]
            normal = pn[i]
            if lp3_3d(proj_p, proj_n, n_proj, radius, normal, True, result, lpt, ldir,
                      keep) < n_proj:
                for c in range(3):
                    result[c] = keep2[c]  # rounding: keep the previous result
            distance = penetration_3d(pp, pn, i, result)

