"""Per-agent ORCA kernel and the fleet batch kernel (numba, private).

``solve_agent`` is the one routine that turns an agent's state and its candidate neighbours into
a velocity command; the single-agent call and the batch both run it, so they agree exactly.

Speed (measured in docs/orca.md): the per-agent kernels that allocate nothing are compiled with
``_nrt=False`` (no reference counting of the ~30 array arguments: it took about half of an
agent's step) and ``error_model='numpy'`` (a division by zero gives inf/nan as in C instead of
a check and a raise); agents are addressed by row, not by row views. The per-agent loop runs
without reference counting too (``_solve_range``; its caller allocates the work buffers): a
counting caller increfs and decrefs every array argument of ``solve_agent`` around each call,
which cost about a fifth of an agent's time in 3D. IEEE arithmetic is kept (no fastmath):
results are deterministic and do not depend on threads or on which agents are computed.
"""

import math

from numba import prange
import numpy as np

from uam_avoidance.neighbours import build_grid, gather_candidates
from uam_avoidance.orca_lp import lp2_2d, lp3_2d, lp3_3d, lp4_3d, penetration_2d, penetration_3d
from uam_common.numba_cache import njit_cached

# Slack on the minimal maximal penetration when the goal breaks ties in the fallback: the
# tie-break program must be feasible at the fallback's own result despite rounding (else the
# fallback's result is kept), and may end at most this much deeper than the fallback [m/s].
TIE_SLACK_REL = 1e-12
TIE_SLACK_ABS = 1e-10
# Band bounds on v_z are kept this far inside the speed sphere so the hard constraints always
# leave a non-empty set (an aircraft far outside its band climbs/descends at 0.999 v_max).
BAND_SPEED_FRACTION = 0.999
# Below this |w| the closest-boundary direction is undefined (coincident agents with the
# relative velocity that keeps them so); a deterministic reciprocal direction is used instead.
DEGENERATE_W = 1e-12
# Fractional part of id * GOLDEN spreads consecutive ids evenly over [0, 1).
GOLDEN = 0.6180339887498949
# A command further than this (relative) outside the speed bound is pulled back onto it.
SPEED_SLACK_REL = 1e-12


@njit_cached(error_model='numpy', _nrt=False)
def _select(a_pos: np.ndarray, a: int, nb_pos: np.ndarray, nb_ids: np.ndarray, cand: np.ndarray,
            n_cand: int, own_row: int, r_d: float, max_nb: int, dim: int, sel_d: np.ndarray,
            sel_id: np.ndarray, sel_j: np.ndarray) -> int:
    """Nearest ``max_nb`` candidates to row ``a`` of a_pos within r_d, ordered by
    (distance, id); returns the count.
    """
    r_d_sq = r_d * r_d
    n_sel = 0
    if max_nb <= 0:
        return 0
    for c in range(n_cand):
        j = cand[c]
        if j == own_row:
            continue
        d_sq = 0.0
        for k in range(dim):
            d = nb_pos[j, k] - a_pos[a, k]
            d_sq += d * d
        if d_sq > r_d_sq:
            continue
        jid = nb_ids[j]
        if n_sel == max_nb:
            last = n_sel - 1
            if d_sq > sel_d[last] or (d_sq == sel_d[last] and jid >= sel_id[last]):
                continue
            k = last
        else:
            k = n_sel
            n_sel += 1
        # insertion: shift larger keys one place back
        while k > 0 and (d_sq < sel_d[k - 1] or (d_sq == sel_d[k - 1] and jid < sel_id[k - 1])):
            sel_d[k] = sel_d[k - 1]
            sel_id[k] = sel_id[k - 1]
            sel_j[k] = sel_j[k - 1]
            k -= 1
        sel_d[k] = d_sq
        sel_id[k] = jid
        sel_j[k] = j
    return n_sel


@njit_cached(error_model='numpy', _nrt=False)
def _line_2d(a_pos: np.ndarray, a_vel: np.ndarray, a: int, nb_pos: np.ndarray, nb_vel: np.ndarray,
             j: int, own_id: int, nb_id: int, combined_r: float, inv_tau: float, inv_dt: float,
             out_p: np.ndarray, out_d: np.ndarray, row: int) -> None:
    """ORCA half-plane of agent row ``a`` of (a_pos, a_vel) w.r.t. neighbour row ``j`` of
    (nb_pos, nb_vel), into row ``row``.
    """
    rpx = nb_pos[j, 0] - a_pos[a, 0]
    rpy = nb_pos[j, 1] - a_pos[a, 1]
    rvx = a_vel[a, 0] - nb_vel[j, 0]
    rvy = a_vel[a, 1] - nb_vel[j, 1]
    dist_sq = rpx * rpx + rpy * rpy
    r_sq = combined_r * combined_r
    if dist_sq > r_sq:
        # no collision yet: VO truncated by the cut-off circle at the time horizon
        wx = rvx - inv_tau * rpx
        wy = rvy - inv_tau * rpy
        w_sq = wx * wx + wy * wy
        dot1 = wx * rpx + wy * rpy
        if dot1 < 0.0 and dot1 * dot1 > r_sq * w_sq:
            # closest boundary point is on the cut-off circle
            w_len = math.sqrt(w_sq)
            ux = wx / w_len
            uy = wy / w_len
            dx = uy
            dy = -ux
            s = combined_r * inv_tau - w_len
            u0 = s * ux
            u1 = s * uy
        else:
            # closest boundary point is on a leg of the cone
            leg = math.sqrt(dist_sq - r_sq)
            if rpx * wy - rpy * wx > 0.0:
                dx = (rpx * leg - rpy * combined_r) / dist_sq
                dy = (rpx * combined_r + rpy * leg) / dist_sq
            else:
                # right leg; also the deterministic choice for an exact head-on geometry
                dx = -(rpx * leg + rpy * combined_r) / dist_sq
                dy = -(-rpx * combined_r + rpy * leg) / dist_sq
            dot2 = rvx * dx + rvy * dy
            u0 = dot2 * dx - rvx
            u1 = dot2 * dy - rvy
    else:
        # already closer than the combined radius: get out within one time step
        wx = rvx - inv_dt * rpx
        wy = rvy - inv_dt * rpy
        w_len = math.sqrt(wx * wx + wy * wy)
        if w_len < DEGENERATE_W:
            # coincident and co-moving: separate along x, the smaller id towards +x
            ux = 1.0 if own_id < nb_id else -1.0
            uy = 0.0
        else:
            ux = wx / w_len
            uy = wy / w_len
        dx = uy
        dy = -ux
        s = combined_r * inv_dt - w_len
        u0 = s * ux
        u1 = s * uy
    # equal sharing of the responsibility: half of u each
    out_p[row, 0] = a_vel[a, 0] + 0.5 * u0
    out_p[row, 1] = a_vel[a, 1] + 0.5 * u1
    out_p[row, 2] = 0.0
    out_d[row, 0] = dx
    out_d[row, 1] = dy
    out_d[row, 2] = 0.0


@njit_cached(error_model='numpy', _nrt=False)
def _plane_3d(a_pos: np.ndarray, a_vel: np.ndarray, a: int, nb_pos: np.ndarray, nb_vel: np.ndarray,
              j: int, own_id: int, nb_id: int, combined_r: float, inv_tau: float, inv_dt: float,
              out_p: np.ndarray, out_n: np.ndarray, row: int) -> None:
    """ORCA half-space of agent row ``a`` of (a_pos, a_vel) w.r.t. neighbour row ``j`` of
    (nb_pos, nb_vel), into row ``row``.
    """
    rp0 = nb_pos[j, 0] - a_pos[a, 0]
    rp1 = nb_pos[j, 1] - a_pos[a, 1]
    rp2 = nb_pos[j, 2] - a_pos[a, 2]
    rv0 = a_vel[a, 0] - nb_vel[j, 0]
    rv1 = a_vel[a, 1] - nb_vel[j, 1]
    rv2 = a_vel[a, 2] - nb_vel[j, 2]
    dist_sq = rp0 * rp0 + rp1 * rp1 + rp2 * rp2
    r_sq = combined_r * combined_r
    if dist_sq > r_sq:
        w0 = rv0 - inv_tau * rp0
        w1 = rv1 - inv_tau * rp1
        w2 = rv2 - inv_tau * rp2
        w_sq = w0 * w0 + w1 * w1 + w2 * w2
        dot = w0 * rp0 + w1 * rp1 + w2 * rp2
        if dot < 0.0 and dot * dot > r_sq * w_sq:
            # closest boundary point on the cut-off sphere
            w_len = math.sqrt(w_sq)
            n0 = w0 / w_len
            n1 = w1 / w_len
            n2 = w2 / w_len
            s = combined_r * inv_tau - w_len
        else:
            # closest boundary point on the cone: t is the time of the tangent sphere
            qa = dist_sq
            b = rp0 * rv0 + rp1 * rv1 + rp2 * rv2
            cx = rp1 * rv2 - rp2 * rv1
            cy = rp2 * rv0 - rp0 * rv2
            cz = rp0 * rv1 - rp1 * rv0
            c = (rv0 * rv0 + rv1 * rv1 + rv2 * rv2) - (cx * cx + cy * cy + cz * cz) / (
                dist_sq - r_sq)
            disc = b * b - qa * c
            if disc < 0.0:
                disc = 0.0
            t = (b + math.sqrt(disc)) / qa
            ww0 = rv0 - t * rp0
            ww1 = rv1 - t * rp1
            ww2 = rv2 - t * rp2
            ww_len = math.sqrt(ww0 * ww0 + ww1 * ww1 + ww2 * ww2)
            if ww_len < DEGENERATE_W:
                # relative velocity exactly on the cone axis (exact head-on): every direction
                # normal to the axis is closest; take the horizontal one to the agent's right
                # of the line of sight, which is reciprocal (the neighbour takes its right too)
                h0 = rp1
                h1 = -rp0
                h_len = math.sqrt(h0 * h0 + h1 * h1)
                if h_len < DEGENERATE_W:
                    # vertical line of sight: no "right"; +x for the lower aircraft, -x for
                    # the upper one, so the shares still add up (reciprocal)
                    n0 = 1.0 if rp2 > 0.0 else -1.0
                    n1 = 0.0
                else:
                    n0 = h0 / h_len
                    n1 = h1 / h_len
                n2 = 0.0
                # the right-hand choice flips sign with the line of sight; the normal points
                # out of the cone, i.e. the direction the agent shifts its velocity
            else:
                n0 = ww0 / ww_len
                n1 = ww1 / ww_len
                n2 = ww2 / ww_len
            s = combined_r * t - ww_len
    else:
        w0 = rv0 - inv_dt * rp0
        w1 = rv1 - inv_dt * rp1
        w2 = rv2 - inv_dt * rp2
        w_len = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        if w_len < DEGENERATE_W:
            n0 = 1.0 if own_id < nb_id else -1.0
            n1 = 0.0
            n2 = 0.0
        else:
            n0 = w0 / w_len
            n1 = w1 / w_len
            n2 = w2 / w_len
        s = combined_r * inv_dt - w_len
    out_p[row, 0] = a_vel[a, 0] + 0.5 * s * n0
    out_p[row, 1] = a_vel[a, 1] + 0.5 * s * n1
    out_p[row, 2] = a_vel[a, 2] + 0.5 * s * n2
    out_n[row, 0] = n0
    out_n[row, 1] = n1
    out_n[row, 2] = n2


@njit_cached(error_model='numpy', _nrt=False)
def _fence_rows(dim: int, fence: np.ndarray, use_fence: bool, pp: np.ndarray, pn: np.ndarray,
                row: int) -> int:
    """Geofence half-planes n . v_xy <= offset (rows of ``fence``: n_x, n_y, offset; a NaN
    offset marks an unused row) as hard lines / planes from row ``row``; returns the next row.
    """
    if not use_fence:
        return row
    for f in range(fence.shape[0]):
        nx = fence[f, 0]
        ny = fence[f, 1]
        offset = fence[f, 2]
        if offset != offset:
            continue  # NaN: unused row
        # the boundary passes through offset * n; v allowed on the side opposite to n
        pp[row, 0] = offset * nx
        pp[row, 1] = offset * ny
        pp[row, 2] = 0.0
        if dim == 2:
            # line direction with the allowed side on its left: det(d, P - v) <= 0
            pn[row, 0] = -ny
            pn[row, 1] = nx
        else:
            # plane normal pointing into the allowed side: -n . (v - P) >= 0
            pn[row, 0] = -nx
            pn[row, 1] = -ny
        pn[row, 2] = 0.0
        row += 1
    return row


@njit_cached(error_model='numpy', _nrt=False)
def build_constraints(dim: int, own_id: int, a_pos: np.ndarray, a_vel: np.ndarray, a: int,
                      nb_ids: np.ndarray, nb_pos: np.ndarray, nb_vel: np.ndarray,
                      sel_j: np.ndarray, n_sel: int, r_s: float, tau: float, dt: float,
                      v_max: float, has_band: bool, z_lo: float, z_hi: float, fence: np.ndarray,
                      use_fence: bool, pp: np.ndarray, pn: np.ndarray) -> int:
    """ORCA lines (2D) or planes (3D) of agent row ``a`` of (a_pos, a_vel) w.r.t. the selected
    neighbours into pp/pn; returns n_hard.

    Hard rows come first: in 3D with a band rows 0 and 1 are the v_z bounds; then the geofence
    rows (``use_fence``); the neighbours follow.
    """
    combined_r = 2.0 * r_s
    inv_tau = 1.0 / tau
    inv_dt = 1.0 / dt
    if dim == 2:
        n_hard = _fence_rows(dim, fence, use_fence, pp, pn, 0)
        for k in range(n_sel):
            j = sel_j[k]
            _line_2d(a_pos, a_vel, a, nb_pos, nb_vel, j, own_id, nb_ids[j], combined_r, inv_tau,
                     inv_dt, pp, pn, n_hard + k)
        return n_hard
    n_hard = 0
    if has_band:
        lo = (z_lo - a_pos[a, 2]) * inv_dt
        hi = (z_hi - a_pos[a, 2]) * inv_dt
        cap = BAND_SPEED_FRACTION * v_max
        lo = min(lo, cap)
        hi = max(hi, -cap)
        # v_z >= lo and v_z <= hi, as planes with normals +z and -z
        pp[0, 0] = 0.0
        pp[0, 1] = 0.0
        pp[0, 2] = lo
        pn[0, 0] = 0.0
        pn[0, 1] = 0.0
        pn[0, 2] = 1.0
        pp[1, 0] = 0.0
        pp[1, 1] = 0.0
        pp[1, 2] = hi
        pn[1, 0] = 0.0
        pn[1, 1] = 0.0
        pn[1, 2] = -1.0
        n_hard = 2
    n_hard = _fence_rows(dim, fence, use_fence, pp, pn, n_hard)
    for k in range(n_sel):
        j = sel_j[k]
        _plane_3d(a_pos, a_vel, a, nb_pos, nb_vel, j, own_id, nb_ids[j], combined_r, inv_tau,
                  inv_dt, pp, pn, n_hard + k)
    return n_hard


@njit_cached(error_model='numpy', _nrt=False)
def _clip_speed(out: np.ndarray, v_max: float) -> None:
    """Pull ``out`` back onto the speed bound when rounding left it outside by more than
    SPEED_SLACK_REL: the programs lose digits when the constraints lie orders of magnitude
    beyond v_max (r_s / dt >> v_max, absurd speeds). Ordinary results are never touched.
    """
    speed_sq = out[0] * out[0] + out[1] * out[1] + out[2] * out[2]
    limit = v_max * (1.0 + SPEED_SLACK_REL)
    if speed_sq > limit * limit:
        scale = v_max / math.sqrt(speed_sq)
        for c in range(3):
            out[c] *= scale


@njit_cached(error_model='numpy', _nrt=False)
def _goal_tie_break(dim: int, pp: np.ndarray, pn: np.ndarray, n_cons: int, n_hard: int,
                    v_max: float, opt: np.ndarray, result: np.ndarray, proj_p: np.ndarray,
                    proj_n: np.ndarray, lpt: np.ndarray, ldir: np.ndarray, keep: np.ndarray,
                    tie: np.ndarray) -> bool:
    """After the fallback: among the velocities whose maximal soft penetration does not exceed
    the fallback's (``result``), the one closest to ``opt``; written into ``result`` when the
    program finds it (else ``result`` stays). Returns True when it replaced ``result``.
    """
    worst = 0.0
    if dim == 2:
        for k in range(n_hard, n_cons):
            worst = max(worst, penetration_2d(pp, pn, k, result[0], result[1]))
    else:
        for k in range(n_hard, n_cons):
            worst = max(worst, penetration_3d(pp, pn, k, result))
    slack = worst * (1.0 + TIE_SLACK_REL) + TIE_SLACK_ABS
    for k in range(n_cons):
        # every soft constraint relaxed by slack; hard ones are never relaxed
        shift = slack if k >= n_hard else 0.0
        if dim == 2:
            # moving the point by slack along the line's normal relaxes it by slack
            proj_p[k, 0] = pp[k, 0] + shift * pn[k, 1]
            proj_p[k, 1] = pp[k, 1] - shift * pn[k, 0]
            proj_p[k, 2] = 0.0
        else:
            for c in range(3):
                proj_p[k, c] = pp[k, c] - shift * pn[k, c]
        for c in range(3):
            proj_n[k, c] = pn[k, c]
    if dim == 2:
        ok = lp2_2d(proj_p, proj_n, n_cons, v_max, opt, False, tie) == n_cons
    else:
        ok = lp3_3d(proj_p, proj_n, n_cons, v_max, opt, False, tie, lpt, ldir,
                    keep) == n_cons
    if ok:
        for c in range(dim):
            result[c] = tie[c]
    return ok


@njit_cached(error_model='numpy', _nrt=False)
def solve_agent(dim: int, own_id: int, own_row: int, a_pos: np.ndarray, a_vel: np.ndarray,
                a_pref: np.ndarray, a: int, nb_ids: np.ndarray, nb_pos: np.ndarray,
                nb_vel: np.ndarray, cand: np.ndarray, n_cand: int, r_s: float, r_d: float,
                v_max: float, tau: float, dt: float, max_nb: int, bias: float, tie_break: bool,
                has_band: bool, z_lo: float, z_hi: float, fence: np.ndarray, sel_d: np.ndarray,
                sel_id: np.ndarray, sel_j: np.ndarray, pp: np.ndarray, pn: np.ndarray,
                proj_p: np.ndarray, proj_n: np.ndarray, opt: np.ndarray, result: np.ndarray,
                keep: np.ndarray, keep2: np.ndarray, lpt: np.ndarray, ldir: np.ndarray,
                tie: np.ndarray, out: np.ndarray, r: int) -> tuple[bool, int, bool]:
    """Velocity command of agent row ``a`` of (a_pos, a_vel, a_pref) into row ``r`` of
    ``out`` (M, 3) [m/s].

    Returns (feasible, n_used, fence_dropped): fence_dropped is True when the hard set (band,
    geofence and speed bound) was empty, so the geofence rows were dropped for this step (the
    band is kept).

    Args:
        dim: 2 or 3. own_id: the agent's id. own_row: its row in nb_* (-1 if absent).
        a_pos, a_vel, a_pref, a: the agent's position [m], velocity [m/s] and preferred
            velocity [m/s] are row ``a`` of these.
        nb_ids, nb_pos, nb_vel: candidate neighbours' ids, positions [m], velocities [m/s].
        cand, n_cand: the rows of nb_* to consider.
        r_s, r_d, v_max, tau, dt: safety and detection radii [m], speed bound [m/s],
            time horizon [s], time step [s]. max_nb: neighbour cap.
        bias: symmetry-breaking angle [rad] (0: none).
        tie_break: after an infeasible program's fallback, break its ties towards ``pref``.
        has_band, z_lo, z_hi: altitude band [m] (3D only).
        fence: (K, 3) geofence rows (n_x, n_y, offset [m/s]): hard n . v_xy <= offset; NaN
            offset = unused row. K = 0 for none.
        The rest are work buffers (see solve_one for their shapes; pp..proj_n need
        max_nb + 2 + K rows; opt..tie are (3,)).
    """
    n_sel = _select(a_pos, a, nb_pos, nb_ids, cand, n_cand, own_row, r_d, max_nb, dim,
                    sel_d, sel_id, sel_j)
    for c in range(3):
        opt[c] = a_pref[a, c]
        result[c] = 0.0
    if dim == 2:
        opt[2] = 0.0
    if n_sel > 0 and bias != 0.0:
        # symmetry breaking: rotate the preferred velocity about the vertical by an angle in
        # [-bias, bias) fixed by the id (golden-ratio sequence: deterministic, spread evenly,
        # independent of the order agents come in). Exactly symmetric scenes (rings) are
        # equilibria of plain ORCA that never resolve; any asymmetry lets them.
        g = own_id * GOLDEN
        g -= math.floor(g)
        angle = bias * (2.0 * g - 1.0)
        ca = math.cos(angle)
        sa = math.sin(angle)
        ox = opt[0]
        oy = opt[1]
        opt[0] = ca * ox - sa * oy
        opt[1] = sa * ox + ca * oy
    n_band = 2 if (dim == 3 and has_band) else 0
    fence_dropped = False
    feasible = True
    # build and solve; once more without the geofence rows if they alone are infeasible
    for attempt in range(2):
        n_hard = build_constraints(dim, own_id, a_pos, a_vel, a, nb_ids, nb_pos, nb_vel, sel_j,
                                   n_sel, r_s, tau, dt, v_max, has_band, z_lo, z_hi, fence,
                                   not fence_dropped, pp, pn)
        n_cons = n_hard + n_sel
        if dim == 2:
            failed = lp2_2d(pp, pn, n_cons, v_max, opt, False, result)
        else:
            failed = lp3_3d(pp, pn, n_cons, v_max, opt, False, result, lpt, ldir, keep)
        if attempt == 0 and failed < n_hard and n_hard > n_band:
            # the geofence rows (with the band) alone leave no velocity inside the speed
            # bound: drop them (the caller reports it) rather than relax a hard constraint
            fence_dropped = True
            continue
        break
    if failed < n_cons:
        feasible = False
        if dim == 2:
            lp3_2d(pp, pn, n_cons, n_hard, failed, v_max, result, proj_p, proj_n, keep)
        else:
            lp4_3d(pp, pn, n_cons, n_hard, failed, v_max, result, proj_p, proj_n, lpt, ldir,
                   keep, keep2)
        if tie_break:
            _goal_tie_break(dim, pp, pn, n_cons, n_hard, v_max, opt, result, proj_p, proj_n,
                            lpt, ldir, keep, tie)
    if dim == 2:
        result[2] = 0.0
    _clip_speed(result, v_max)
    for c in range(3):
        out[r, c] = result[c]
    return feasible, n_sel, fence_dropped


@njit_cached(error_model='numpy')
def solve_one(dim: int, own_id: int, p: np.ndarray, v: np.ndarray, pref: np.ndarray,
              nb_ids: np.ndarray, nb_pos: np.ndarray, nb_vel: np.ndarray, r_s: float, r_d: float,
              v_max: float, tau: float, dt: float, max_nb: int, bias: float, tie_break: bool,
              has_band: bool, z_lo: float, z_hi: float,
              fence: np.ndarray) -> tuple[np.ndarray, bool, bool]:
    """Single-agent entry: all given neighbours are candidates.

    ``fence`` is (K, 3) (K = 0 for none). Returns (out (3,), feasible, fence_dropped).
    """
    k = max_nb + 2 + fence.shape[0]
    m = max(max_nb, 1)
    n = nb_ids.shape[0]
    cand = np.arange(n)
    out = np.zeros((1, 3))
    vec = np.zeros((7, 3))
    feasible, _, dropped = solve_agent(
        dim, own_id, -1, p.reshape(1, 3), v.reshape(1, 3), pref.reshape(1, 3), 0, nb_ids,
        nb_pos, nb_vel, cand, n, r_s, r_d, v_max, tau, dt, max_nb, bias, tie_break, has_band,
        z_lo, z_hi, fence, np.empty(m), np.empty(m, dtype=np.int64),
        np.empty(m, dtype=np.int64), np.empty((k, 3)), np.empty((k, 3)), np.empty((k, 3)),
        np.empty((k, 3)), vec[0], vec[1], vec[2], vec[3], vec[4], vec[5], vec[6], out, 0)
    return out[0].copy(), feasible, dropped


@njit_cached(error_model='numpy')
def _solve_rows(start: int, stop: int, dim: int, ids: np.ndarray, pos: np.ndarray, vel: np.ndarray,
                pref: np.ndarray, rows: np.ndarray, order: np.ndarray, sorted_keys: np.ndarray,
                origin: np.ndarray, cell: float, shape: np.ndarray, cell_start: np.ndarray,
                r_s: float, r_d: float, v_max: float, tau: float, dt: float, max_nb: int,
                bias: float, tie_break: bool, has_band: bool, bands: np.ndarray, has_fences: bool,
                fences: np.ndarray, out: np.ndarray, feasible: np.ndarray, n_used: np.ndarray,
                fence_dropped: np.ndarray) -> None:
    """solve_agent for rows[start:stop] of the fleet with its own work buffers."""
    k = max_nb + 2 + fences.shape[1]
    m = max(max_nb, 1)
    _solve_range(start, stop, dim, ids, pos, vel, pref, rows, order, sorted_keys, origin, cell,
                 shape, cell_start, r_s, r_d, v_max, tau, dt, max_nb, bias, tie_break, has_band,
                 bands, has_fences, fences, out, feasible, n_used, fence_dropped, np.empty(m),
                 np.empty(m, dtype=np.int64), np.empty(m, dtype=np.int64), np.empty((k, 3)),
                 np.empty((k, 3)), np.empty((k, 3)), np.empty((k, 3)), np.empty((7, 3)),
                 np.empty(max(order.shape[0], 1), dtype=np.int64))


@njit_cached(error_model='numpy', _nrt=False)
def _solve_range(start: int, stop: int, dim: int, ids: np.ndarray, pos: np.ndarray,
                 vel: np.ndarray, pref: np.ndarray, rows: np.ndarray, order: np.ndarray,
                 sorted_keys: np.ndarray, origin: np.ndarray, cell: float, shape: np.ndarray,
                 cell_start: np.ndarray, r_s: float, r_d: float, v_max: float, tau: float,
                 dt: float, max_nb: int, bias: float, tie_break: bool, has_band: bool,
                 bands: np.ndarray, has_fences: bool, fences: np.ndarray, out: np.ndarray,
                 feasible: np.ndarray, n_used: np.ndarray, fence_dropped: np.ndarray,
                 sel_d: np.ndarray, sel_id: np.ndarray, sel_j: np.ndarray, pp: np.ndarray,
                 pn: np.ndarray, proj_p: np.ndarray, proj_n: np.ndarray, vec: np.ndarray,
                 cand: np.ndarray) -> None:
    """The loop of _solve_rows, on given work buffers. Without reference counting: a caller
    that counts references would count every array argument of solve_agent, twice per agent
    (about a fifth of an agent's time in 3D, as the module docstring says).
    """
    opt = vec[0]
    result = vec[1]
    keep = vec[2]
    keep2 = vec[3]
    lpt = vec[4]
    ldir = vec[5]
    tie = vec[6]
    fence = fences[0]
    for r in range(start, stop):
        i = rows[r]
        n_cand = gather_candidates(pos, i, order, sorted_keys, origin, cell, shape, cell_start,
                                   dim, cand)
        z_lo = 0.0
        z_hi = 0.0
        if has_band:
            z_lo = bands[i, 0]
            z_hi = bands[i, 1]
        if has_fences:
            fence = fences[i]
        f, n, d = solve_agent(dim, ids[i], i, pos, vel, pref, i, ids, pos, vel, cand, n_cand, r_s,
                              r_d, v_max, tau, dt, max_nb, bias, tie_break, has_band, z_lo, z_hi,
                              fence, sel_d, sel_id, sel_j, pp, pn, proj_p, proj_n, opt, result,
                              keep, keep2, lpt, ldir, tie, out, r)
        feasible[r] = f
        n_used[r] = n
        fence_dropped[r] = d


@njit_cached(error_model='numpy')
def solve_batch(dim: int, ids: np.ndarray, pos: np.ndarray, vel: np.ndarray, pref: np.ndarray,
                neighbour_ok: np.ndarray, rows: np.ndarray, r_s: float, r_d: float, v_max: float,
                tau: float, dt: float, max_nb: int, bias: float, tie_break: bool, has_band: bool,
                bands: np.ndarray, has_fences: bool, fences: np.ndarray, out: np.ndarray,
                feasible: np.ndarray, n_used: np.ndarray, fence_dropped: np.ndarray) -> None:
    """Commands for ``rows`` of the fleet; neighbours among rows with ``neighbour_ok``.

    ``fences`` is (N, K, 3) when ``has_fences`` (row i = agent i's geofence rows), else any
    (1, 0, 3) array. Writes out (M, 3) [m/s], feasible (M,), n_used (M,) neighbour counts,
    fence_dropped (M,). One thread; ``solve_batch_parallel`` gives the same, bit for bit.
    """
    order, sorted_keys, origin, cell, shape, cell_start = build_grid(pos, neighbour_ok, r_d,
                                                                     dim)
    _solve_rows(0, rows.shape[0], dim, ids, pos, vel, pref, rows, order, sorted_keys, origin,
                cell, shape, cell_start, r_s, r_d, v_max, tau, dt, max_nb, bias, tie_break,
                has_band, bands, has_fences, fences, out, feasible, n_used, fence_dropped)


@njit_cached(parallel=True, error_model='numpy')
def solve_batch_parallel(n_chunks: int, dim: int, ids: np.ndarray, pos: np.ndarray,
                         vel: np.ndarray, pref: np.ndarray, neighbour_ok: np.ndarray,
                         rows: np.ndarray, r_s: float, r_d: float, v_max: float, tau: float,
                         dt: float, max_nb: int, bias: float, tie_break: bool, has_band: bool,
                         bands: np.ndarray, has_fences: bool, fences: np.ndarray, out: np.ndarray,
                         feasible: np.ndarray, n_used: np.ndarray,
                         fence_dropped: np.ndarray) -> None:
    """solve_batch with the rows split into ``n_chunks`` chunks spread over numba's threads.

    Every agent's command depends on its inputs only, never on which thread or chunk ran it,
    so the result equals solve_batch's exactly.
    """
    order, sorted_keys, origin, cell, shape, cell_start = build_grid(pos, neighbour_ok, r_d,
                                                                     dim)
    m = rows.shape[0]
    for c in prange(n_chunks):
        _solve_rows(c * m // n_chunks, (c + 1) * m // n_chunks, dim, ids, pos, vel, pref, rows,
                    order, sorted_keys, origin, cell, shape, cell_start, r_s, r_d, v_max, tau, dt,
                    max_nb, bias, tie_break, has_band, bands, has_fences, fences, out, feasible,
                    n_used, fence_dropped)


@njit_cached(error_model='numpy')
def constraints_one(dim: int, own_id: int, p: np.ndarray, v: np.ndarray, nb_ids: np.ndarray,
                    nb_pos: np.ndarray, nb_vel: np.ndarray, r_s: float, r_d: float, v_max: float,
                    tau: float, dt: float, max_nb: int, has_band: bool, z_lo: float, z_hi: float,
                    fence: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """The constraints solve_one would use (for tests): (points, normals-or-directions, n_hard).

    Rows [0, n_hard) are hard (band, then geofence), the rest one per selected neighbour,
    nearest first. ``fence`` is (K, 3) (K = 0 for none).
    """
    m = max(max_nb, 1)
    n = nb_ids.shape[0]
    sel_j = np.empty(m, dtype=np.int64)
    n_sel = _select(p.reshape(1, 3), 0, nb_pos, nb_ids, np.arange(n), n, -1, r_d, max_nb, dim,
                    np.empty(m), np.empty(m, dtype=np.int64), sel_j)
    pp = np.empty((max_nb + 2 + fence.shape[0], 3))
    pn = np.empty((max_nb + 2 + fence.shape[0], 3))
    n_hard = build_constraints(dim, own_id, p.reshape(1, 3), v.reshape(1, 3), 0, nb_ids, nb_pos,
                               nb_vel, sel_j, n_sel, r_s, tau, dt, v_max, has_band, z_lo, z_hi,
                               fence, True, pp, pn)
    return pp[:n_hard + n_sel].copy(), pn[:n_hard + n_sel].copy(), n_hard


@njit_cached(error_model='numpy')
def solve_constraints(dim: int, pp: np.ndarray, pn: np.ndarray, n_hard: int, v_max: float,
                      opt: np.ndarray, tie_break: bool) -> tuple[np.ndarray, bool]:
    """The programs of solve_agent on given constraints (for tests): (velocity (3,), feasible).

    Rows [0, n_hard) of pp/pn are hard; conventions as in orca_lp (2D: point and unit
    direction, 3D: point and unit normal).
    """
    n_cons = pp.shape[0]
    k = max(n_cons, 1)
    proj_p = np.empty((k, 3))
    proj_n = np.empty((k, 3))
    vec = np.zeros((8, 3))
    result = vec[1]
    if dim == 2:
        failed = lp2_2d(pp, pn, n_cons, v_max, opt, False, result)
    else:
        failed = lp3_3d(pp, pn, n_cons, v_max, opt, False, result, vec[4], vec[5], vec[2])
    if failed < n_cons:
        if dim == 2:
            lp3_2d(pp, pn, n_cons, n_hard, failed, v_max, result, proj_p, proj_n, vec[2])
        else:
            lp4_3d(pp, pn, n_cons, n_hard, failed, v_max, result, proj_p, proj_n, vec[4],
                   vec[5], vec[2], vec[3])
        if tie_break:
            _goal_tie_break(dim, pp, pn, n_cons, n_hard, v_max, opt, result, proj_p, proj_n,
                            vec[4], vec[5], vec[2], vec[6])
    out = result.copy()
    if dim == 2:
        out[2] = 0.0
    return out, failed == n_cons


@njit_cached(error_model='numpy')
def check_rows(pos: np.ndarray, vel: np.ndarray, pref: np.ndarray, has_band: bool,
               bands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row checks of orca_batch: (state_ok, row_ok) (N,) bool. state_ok: finite position and
    velocity (the row is seen as traffic); row_ok: also a finite preferred velocity and, with
    a band, finite z_min <= z_max (the row may get a command).
    """
    n = pos.shape[0]
    state_ok = np.empty(n, dtype=np.bool_)
    row_ok = np.empty(n, dtype=np.bool_)
    for i in range(n):
        ok = True
        for c in range(3):
            ok = ok and math.isfinite(pos[i, c]) and math.isfinite(vel[i, c])
        state_ok[i] = ok
        for c in range(3):
            ok = ok and math.isfinite(pref[i, c])
        if has_band:
            ok = ok and math.isfinite(bands[i, 0]) and math.isfinite(bands[i, 1]) and \
                bands[i, 0] <= bands[i, 1]
        row_ok[i] = ok
    return state_ok, row_ok
