# cython: language_level=3
"""Compiled coverage integrals (SPEC §2–3): the quadrature, density and integral stages of
:func:`maacc_mj.partition.compute_coverage` and the small-n bounded Voronoi cells, cell by
cell in one pass, with no per-point arrays.

The arithmetic per quadrature point is that of the NumPy reference
(:mod:`maacc_mj.partition`, :mod:`maacc_mj.quadrature`, :mod:`maacc_mj.density`): the same
rules (chosen by the same measured tables, passed in), the same points and weights, the same
density formula; only the order of the sums differs (sequential here, BLAS there), and the
targets left out of an element are chosen per sub-element rather than per chunk of elements
(every left-out term still below the same cut-off). Deterministic: the loops run in a fixed
order and the module is built without FMA contraction.
"""
from libc.math cimport exp, sqrt, fabs, ceil, hypot, atan2
from libc.stdlib cimport malloc, free, realloc

import numpy as np

cdef enum:
    MAX_SPLIT = 256
    NACC = 21          # 7 area integrands x (1, dx, dy)
    NEDGE = 24         # 2 densities x 3 moments x 4 factors


# e^x = 2^k · 2^(j/128) · e^r with |r| ≤ ln 2 / 256 and e^r a degree-5 Taylor polynomial in
# Estrin's form (short dependency chains): within a few ulp of the correctly rounded value
# (tests/test_kernels_partition.py measures it), pure arithmetic, so the same bits on every
# machine; several times faster than libm's exp, the cost of every quadrature point.
cdef double[128] _EXP2_TAB = [
    1.0, 1.0054299011128027, 1.0108892860517005, 1.016378314910953,
    1.0218971486541166, 1.0274459491187637, 1.0330248790212284, 1.0386341019613787,
    1.0442737824274138, 1.0499440858006872, 1.0556451783605572, 1.061377227289262,
    1.0671404006768237, 1.0729348675259756, 1.0787607977571199, 1.0846183622133092,
    1.0905077326652577, 1.0964290818163769, 1.102382583307841, 1.1083684117236787,
    1.1143867425958924, 1.1204377524096067, 1.1265216186082418, 1.1326385195987192,
    1.1387886347566916, 1.1449721444318042, 1.1511892299529827, 1.1574400736337511,
    1.1637248587775775, 1.1700437696832502, 1.1763969916502812, 1.182784710984341,
    1.189207115002721, 1.1956643920398273, 1.202156731452703, 1.2086843236265816,
    1.215247359980469, 1.2218460329727576, 1.22848053610687, 1.2351510639369334,
    1.241857812073484, 1.2486009771892048, 1.255380757024691, 1.2621973503942507,
    1.2690509571917332, 1.275941778396392, 1.2828700160787783, 1.2898358734066657,
    1.2968395546510096, 1.3038812651919358, 1.3109612115247644, 1.318079601266064,
    1.3252366431597413, 1.3324325470831615, 1.339667524053303, 1.3469417862329458,
    1.3542555469368927, 1.3616090206382248, 1.3690024229745905, 1.3764359707545302,
    1.383909881963832, 1.3914243757719262, 1.3989796725383112, 1.4065759938190154,
    1.4142135623730951, 1.4218926021691656, 1.42961333839197, 1.4373759974489824,
    1.4451808069770467, 1.4530279958490526, 1.460917794180647, 1.4688504333369818,
    1.4768261459394993, 1.4848451658727524, 1.4929077282912648, 1.5010140696264256,
    1.5091644275934228, 1.5173590411982147, 1.5255981507445384, 1.533881997840956,
    1.5422108254079407, 1.550584877685, 1.559004400237837, 1.567469639965553,
    1.5759808451078865, 1.5845382652524937, 1.593142151342267, 1.6017927556826934,
    1.6104903319492543, 1.6192351351948637, 1.6280274218573478, 1.6368674497669644,
    1.645755478153965, 1.6546917676561943, 1.6636765803267364, 1.6727101796415966,
    1.681792830507429, 1.6909247992693053, 1.7001063537185235, 1.709337763100463,
    1.718619298122478, 1.7279512309618377, 1.7373338352737062, 1.746767386199169,
    1.7562521603732995, 1.7657884359332727, 1.7753764925265212, 1.785016611318935,
    1.7947090750031072, 1.804454167806624, 1.8142521755003989, 1.8241033854070534,
    1.8340080864093424, 1.843966568958626, 1.8539791250833855, 1.864046048397789,
    1.8741676341103, 1.8843441790323345, 1.8945759815869656, 1.9048633418176741,
    1.9152065613971474, 1.925605943636125, 1.9360617934922943, 1.9465744175792332,
    1.9571441241754002, 1.9677712232331759, 1.978456026387951, 1.9891988469672663,
]
cdef double _INV_LN2_N = 184.6649652337873      # 128 / ln 2
cdef double _LN2_N_HI = 0.005415212348111709    # ln 2 / 128 to 38 significant bits (k · HI is exact)
cdef double _LN2_N_LO = 1.2864023111638346e-14
cdef double _SHIFT = 6755399441055744.0          # 1.5 · 2^52: x + SHIFT − SHIFT rounds x to an integer


cdef union _Bits:
    double d
    long long i


cdef inline double _exp(double x) noexcept nogil:
    if not (x > -700.0 and x < 700.0):
        return exp(x)
    cdef double kf = x * _INV_LN2_N + _SHIFT
    kf = kf - _SHIFT
    cdef long long ki = <long long>kf
    cdef int j = <int>(ki & 127)
    cdef long long k = (ki - j) // 128
    cdef double r = (x - kf * _LN2_N_HI) - kf * _LN2_N_LO
    cdef double r2 = r * r
    cdef double p = (1.0 + r) + r2 * (0.5 + r * (1.0 / 6.0)) + (r2 * r2) * (1.0 / 24.0 + r * (1.0 / 120.0))
    cdef _Bits b
    b.i = (k + 1023) << 52
    return (_EXP2_TAB[j] * p) * b.d


def exp_values(const double[::1] x):
    """The kernel's e^x at every x (for the tests)."""
    out_a = np.empty(x.shape[0])
    cdef double[::1] out = out_a
    cdef Py_ssize_t i
    with nogil:
        for i in range(x.shape[0]):
            out[i] = _exp(x[i])
    return out_a


cdef inline double _skip_bound(double dist, double maxb, double minb) noexcept nogil:
    cdef double d = dist if dist > 0.0 else 0.0
    cdef double o = d / maxb
    o = o * o
    o = o * -0.5
    o = exp(o)
    cdef double r = d / minb
    if r > 1.0:
        o = o * r
    return o


cdef inline Py_ssize_t _searchsorted_left(const double[::1] a, double x) noexcept nogil:
    cdef Py_ssize_t lo = 0, hi = a.shape[0], mid
    while lo < hi:
        mid = (lo + hi) >> 1
        if a[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


cdef inline int _levels(double length, double h) noexcept nogil:
    cdef double m = ceil(length / h)
    if m < 1.0:
        m = 1.0
    if m > MAX_SPLIT:
        m = MAX_SPLIT
    return <int>m


cdef void _sub_rule(int m, int order, const double[:, ::1] glx, const double[:, ::1] glw, double* corners,
                    double* pts) noexcept nogil:
    """maacc_mj.quadrature._sub_rule(m, order) with the same arithmetic: per sub-triangle of
    subdivision_template(m) its corner a and edges e1, e2 (6 values), and its order² points
    (s, t, weight as a fraction of the triangle's area)."""
    cdef double hs = 1.0 / m, as0, as1, e1s0, e1s1, e2s0, e2s1, u, v, st0, st1, w
    cdef int si, sj, up, iu, iv, sub = 0, k
    for si in range(m):
        for sj in range(m - si):
            for up in range(2):
                if up == 0:     # (i h, j h), ((i+1) h, j h), (i h, (j+1) h)
                    as0 = si * hs
                    as1 = sj * hs
                    e1s0 = (si + 1) * hs - as0
                    e1s1 = sj * hs - as1
                    e2s0 = si * hs - as0
                    e2s1 = (sj + 1) * hs - as1
                else:           # ((i+1) h, j h), ((i+1) h, (j+1) h), (i h, (j+1) h)
                    if sj >= m - si - 1:
                        break
                    as0 = (si + 1) * hs
                    as1 = sj * hs
                    e1s0 = (si + 1) * hs - as0
                    e1s1 = (sj + 1) * hs - as1
                    e2s0 = si * hs - as0
                    e2s1 = (sj + 1) * hs - as1
                corners[6 * sub] = as0
                corners[6 * sub + 1] = as1
                corners[6 * sub + 2] = e1s0
                corners[6 * sub + 3] = e1s1
                corners[6 * sub + 4] = e2s0
                corners[6 * sub + 5] = e2s1
                k = sub * order * order
                for iu in range(order):
                    u = glx[order, iu]
                    for iv in range(order):
                        v = glx[order, iv]
                        st0 = u
                        st1 = v * (1.0 - u)
                        w = glw[order, iu] * glw[order, iv] * (1.0 - u) * 2.0
                        pts[3 * k] = as0 + st0 * e1s0 + st1 * e2s0
                        pts[3 * k + 1] = as1 + st0 * e1s1 + st1 * e2s1
                        pts[3 * k + 2] = w / (m * m)
                        k += 1
                sub += 1


cdef struct Density:
    double phi0
    int L
    const double* tx
    const double* ty
    const double* cx     # -0.5 / bx^2
    const double* cy
    const double* ax     # vx / bx^2
    const double* ay
    double lam2
    double mu
    double lam
    double cutoff
    double maxb
    double minb
    double reach


cdef inline void _point(const Density* D, const int* tl, int nt, double qx, double qy, double px, double py,
                        double* phi, double* dphi, double* f, double* dx, double* dy) noexcept nogil:
    """φ, ∂tφ at q over the targets ``tl[:nt]`` (in index order), and f(‖q − p‖²)."""
    cdef double ph = D.phi0, dp = 0.0, ex, ey, e, g
    cdef int k, h
    for k in range(nt):
        h = tl[k]
        ex = qx - D.tx[h]
        ey = qy - D.ty[h]
        e = (ex * ex) * D.cx[h] + (ey * ey) * D.cy[h]
        g = _exp(e)
        ph = ph + g
        dp = dp + (ex * D.ax[h] + ey * D.ay[h]) * g
    phi[0] = ph
    dphi[0] = dp
    cdef double ddx = qx - px, ddy = qy - py
    dx[0] = ddx
    dy[0] = ddy
    f[0] = D.mu * _exp(-D.lam * (ddx * ddx + ddy * ddy))


cdef inline int _targets(const Density* D, const unsigned char* whole, int* tl, double cx, double cy,
                         double rad) noexcept nogil:
    """Targets of an element with bounding disc (cx, cy, rad), in index order: every ``whole``
    one, and the others within ``D.reach`` of the disc (beyond it the skip bound is below the
    cut-off)."""
    cdef int h, nt = 0
    cdef double ddx, ddy, r
    for h in range(D.L):
        if whole[h]:
            tl[nt] = h
            nt += 1
        else:
            ddx = cx - D.tx[h]
            ddy = cy - D.ty[h]
            r = D.reach + rad
            if ddx * ddx + ddy * ddy <= r * r:
                tl[nt] = h
                nt += 1
    return nt


cdef inline double _near_scale(const Density* D, double cx, double cy, double rad, double far, double near,
                               double reach_base) noexcept nogil:
    """maacc_mj.partition.local_scale for one element."""
    if D.L == 0:
        return far
    cdef double best = 0.0, ddx, ddy, d2, reach
    cdef int h
    for h in range(D.L):
        ddx = cx - D.tx[h]
        ddy = cy - D.ty[h]
        ddx = ddx * ddx
        ddy = ddy * ddy
        d2 = ddx + ddy
        if h == 0 or d2 < best:
            best = d2
    reach = reach_base + rad
    return near if best <= reach * reach else far


def integrate(const double[:, ::1] V, const Py_ssize_t[::1] labels, const Py_ssize_t[::1] size,
              const Py_ssize_t[::1] start, const double[:, ::1] p,
              double phi0, double bx, double by, const double[:, ::1] tp, const double[:, ::1] tv,
              double cutoff, double skip_reach, double mu, double lam, int few_targets,
              bint fixed, double h_tri, int o_tri, double h_edge, int o_edge,
              const double[::1] breaks, const double[::1] reach_of, const Py_ssize_t[::1] order_of,
              const double[::1] seg_reach, const Py_ssize_t[::1] seg_orders,
              double far, double near, double reach_base,
              const double[:, ::1] glx, const double[:, ::1] glw):
    """The cell integrals, centroids, ∂t c and both Jacobians of every cell (SPEC §2–3).

    ``V``, ``labels``, ``size``, ``start``: the flat cells (maacc_mj.partition.Cells); ``p``
    the generators; the density φ0, β, targets' positions/velocities, the cut-off of
    maacc_mj.partition.density_cutoff and the distance beyond which a target's skip bound is
    below it (``skip_reach``), f's μ, λ, density.FEW_TARGETS; the rules: ``fixed``
    (h_max given: ``h_tri``/``o_tri``, ``h_edge``/``o_edge`` everywhere) or the measured
    tables (maacc_mj.partition._triangle_lookup ``breaks``/``reach_of``/``order_of``, the
    segment candidates ``seg_reach``/``seg_orders``, local_scale's widths ``far``/``near`` and
    its reach near_sigmas · max β); ``glx``/``glw`` [order, k]: Gauss–Legendre on [0, 1].

    Returns ``(scalars (5, n), vectors (4, n, 2), pairs (n + E, 2), blocks (2, n + E, 2, 2),
    area points, edge points)``: scalars area, m, m̃, ∂t m, ∂t m̃; vectors c, c̃, ∂t c, ∂t c̃ (c
    absolute); pairs (i, j) sorted, the diagonal included; blocks ∂c_i/∂p_j, [0] plain (ψ = φ),
    [1] generalized (ψ = φ̃_i).
    """
    cdef Py_ssize_t n = size.shape[0], K = V.shape[0], L = tp.shape[0]
    cdef Py_ssize_t i, k, e, t, T = 0, E = 0, kk
    for i in range(n):
        if size[i] != 0 and size[i] < 3:
            raise ValueError(f"cell {i} has {size[i]} vertices (a cell has none or at least 3)")
        if size[i] > 0:
            T += size[i] - 2
    for k in range(K):
        if labels[k] >= 0:
            E += 1
    sca_a = np.zeros((5, n))
    vec_a = np.zeros((4, n, 2))
    pairs_a = np.empty((n + E, 2), dtype=np.intp)
    blocks_a = np.empty((2, n + E, 2, 2))
    cdef double[:, ::1] sca = sca_a
    cdef double[:, :, ::1] vec = vec_a
    cdef Py_ssize_t[:, ::1] pairs = pairs_a
    cdef double[:, :, :, ::1] blocks = blocks_a
    cdef long n_area = 0, n_edge = 0
    if n == 0:
        return sca_a, vec_a, pairs_a, blocks_a, 0, 0

    # target constants
    cdef double* tbuf = <double*>malloc((6 * L + 1) * sizeof(double))
    cdef int* tl = <int*>malloc((L + 1) * sizeof(int))
    cdef unsigned char* whole = <unsigned char*>malloc((L + 1) * sizeof(unsigned char))
    cdef double* tri_d = <double*>malloc((4 * T + 1) * sizeof(double))      # ctr x, y, rad, scale
    cdef int* tri_r = <int*>malloc((2 * T + 1) * sizeof(int))               # m, order
    cdef double* edg_d = <double*>malloc((4 * E + 1) * sizeof(double))     # ctr x, y, rad(hypot), scale
    cdef int* edg_r = <int*>malloc((2 * E + 1) * sizeof(int))
    cdef double* eout = <double*>malloc((NEDGE * E + 1) * sizeof(double))
    cdef Py_ssize_t* eidx = <Py_ssize_t*>malloc((E + 1) * sizeof(Py_ssize_t))
    cdef Py_ssize_t* ej = <Py_ssize_t*>malloc((E + 1) * sizeof(Py_ssize_t))
    cdef Py_ssize_t* ecell = <Py_ssize_t*>malloc((E + 1) * sizeof(Py_ssize_t))
    cdef long* msum = <long*>malloc((seg_reach.shape[0] + 1) * sizeof(long))
    cdef Py_ssize_t* cfirst = <Py_ssize_t*>malloc((n + 2) * sizeof(Py_ssize_t))
    cdef Py_ssize_t* ep_off = <Py_ssize_t*>malloc((E + 2) * sizeof(Py_ssize_t))
    cdef Py_ssize_t* rev = <Py_ssize_t*>malloc((E + 1) * sizeof(Py_ssize_t))
    cdef double* evals = NULL
    cdef double* ev
    cdef double* evr
    cdef bint reuse
    if (tbuf == NULL or tl == NULL or whole == NULL or tri_d == NULL or tri_r == NULL or edg_d == NULL
            or edg_r == NULL or eout == NULL or eidx == NULL or ej == NULL or ecell == NULL or msum == NULL
            or cfirst == NULL or ep_off == NULL or rev == NULL):
        free(tbuf); free(tl); free(whole); free(tri_d); free(tri_r); free(edg_d); free(edg_r); free(eout)
        free(eidx); free(ej); free(ecell); free(msum); free(cfirst); free(ep_off); free(rev)
        raise MemoryError()
    cdef Density D
    D.phi0 = phi0
    D.L = <int>L
    D.tx = tbuf
    D.ty = tbuf + L
    D.cx = tbuf + 2 * L
    D.cy = tbuf + 3 * L
    D.ax = tbuf + 4 * L
    D.ay = tbuf + 5 * L
    D.lam2 = 2.0 * lam
    D.mu = mu
    D.lam = lam
    D.cutoff = cutoff
    D.reach = skip_reach
    D.maxb = bx if bx > by else by
    D.minb = by if bx > by else bx
    cdef int h, nrest, nt
    cdef Py_ssize_t s0, sz, l, ko, nxt, j, a_, b_
    cdef double x0, y0, x1, y1, x2, y2, cx, cy, rad, d2a, d2b, d2c, longest, sc, r, hh
    cdef double e1x, e1y, e2x, e2y, e3x, e3y, area, l2, ddx, ddy, elen, length
    cdef int m, order, si, sj, up, iu, iv, q, best_k, nk
    cdef double hs, as0, as1, e1s0, e1s1, e2s0, e2s1, wsub, u, v, st0, st1, w, rs, rt, qx, qy
    cdef double phi, dphi, fv, dx, dy, lf, lg
    cdef double g1, g2, g3, g4, g5, g6
    cdef double a00, a10, a11, a12, a20, a21, a22, a30, a31, a32, a40, a41, a42, a50, a51, a52, a60, a61, a62
    cdef double acc[NACC]
    cdef double pxi, pyi, inv_d, wpe, wge, sx, sy, ccx, ccy, crad, vx_, vy_
    cdef double u0, u1, gg
    cdef double b00, b01, b02, b03, b10, b11, b12, b13, b20, b21, b22, b23
    cdef double c00, c01, c02, c03, c10, c11, c12, c13, c20, c21, c22, c23
    cdef double dm[2][2]
    cdef double dM[2][2][2]
    cdef double cen[2][2]
    cdef double mass[2]
    cdef double* eo
    cdef Py_ssize_t row, ne_c, ins, tmpi, pos
    cdef long bestv = 0, val
    cdef int cur_m = 0, cur_o = 0, nsub = 0, kq = 0, sub, fail = 0
    cdef Py_ssize_t rcap = 0
    cdef double* rbuf = NULL
    cdef double* pbuf = NULL
    cdef Py_ssize_t pcap = 0
    cdef double* tmpp
    cdef double* sb
    cdef double* rp
    with nogil:
        for h in range(L):
            tbuf[h] = tp[h, 0]
            tbuf[L + h] = tp[h, 1]
            tbuf[2 * L + h] = -0.5 / (bx * bx)
            tbuf[3 * L + h] = -0.5 / (by * by)
            tbuf[4 * L + h] = tv[h, 0] / (bx * bx)
            tbuf[5 * L + h] = tv[h, 1] / (by * by)
            whole[h] = 1
        # ---------------------------------------------------------------- pass 1: elements
        t = 0
        e = 0
        for i in range(n):
            s0 = start[i]
            sz = size[i]
            x0 = V[s0, 0]
            y0 = V[s0, 1]
            for l in range(1, sz - 1):
                x1 = V[s0 + l, 0]
                y1 = V[s0 + l, 1]
                x2 = V[s0 + l + 1, 0]
                y2 = V[s0 + l + 1, 1]
                # triangle_discs
                cx = ((x0 + x1) + x2) / 3.0
                cy = ((y0 + y1) + y2) / 3.0
                d2a = (x0 - cx) * (x0 - cx) + (y0 - cy) * (y0 - cy)
                d2b = (x1 - cx) * (x1 - cx) + (y1 - cy) * (y1 - cy)
                d2c = (x2 - cx) * (x2 - cx) + (y2 - cy) * (y2 - cy)
                rad = d2a if d2a > d2b else d2b
                rad = rad if rad > d2c else d2c
                rad = sqrt(rad)
                tri_d[4 * t] = cx
                tri_d[4 * t + 1] = cy
                tri_d[4 * t + 2] = rad
                # the rule
                e1x = x1 - x0
                e1y = y1 - y0
                e2x = x2 - x0
                e2y = y2 - y0
                e3x = e2x - e1x
                e3y = e2y - e1y
                d2a = e1x * e1x + e1y * e1y
                d2b = e2x * e2x + e2y * e2y
                d2c = e3x * e3x + e3y * e3y
                l2 = d2a if d2a > d2b else d2b
                l2 = sqrt(l2 if l2 > d2c else d2c)        # quadrature._longest_edge
                if fixed:
                    hh = h_tri
                    order = o_tri
                else:
                    d2a = (x0 - x2) * (x0 - x2) + (y0 - y2) * (y0 - y2)
                    d2b = (x1 - x0) * (x1 - x0) + (y1 - y0) * (y1 - y0)
                    d2c = (x2 - x1) * (x2 - x1) + (y2 - y1) * (y2 - y1)
                    longest = d2a if d2a > d2b else d2b
                    longest = sqrt(longest if longest > d2c else d2c)   # triangle_discs
                    sc = _near_scale(&D, cx, cy, rad, far, near, reach_base)
                    r = longest / sc
                    k = _searchsorted_left(breaks, r)
                    hh = reach_of[k] * sc
                    order = <int>order_of[k]
                tri_r[2 * t] = _levels(l2, hh)
                tri_r[2 * t + 1] = order
                t += 1
            for l in range(sz):
                ko = s0 + l
                if labels[ko] < 0:
                    continue
                nxt = ko + 1 if l + 1 < sz else s0
                eidx[e] = ko
                ej[e] = labels[ko]
                ecell[e] = i
                ddx = V[nxt, 0] - V[ko, 0]
                ddy = V[nxt, 1] - V[ko, 1]
                edg_d[4 * e] = (V[ko, 0] + V[nxt, 0]) * 0.5
                edg_d[4 * e + 1] = (V[ko, 1] + V[nxt, 1]) * 0.5
                edg_d[4 * e + 2] = 0.5 * hypot(ddx, ddy)
                e += 1
        # segment rule: one order for all edges (partition.local_rule, segment=True)
        nk = <int>seg_reach.shape[0]
        best_k = 0
        if not fixed:
            for q in range(nk):
                msum[q] = 0
            for e in range(E):
                ko = eidx[e]
                i = ecell[e]
                nxt = ko + 1 if ko + 1 < start[i] + size[i] else start[i]
                ddx = V[nxt, 0] - V[ko, 0]
                ddy = V[nxt, 1] - V[ko, 1]
                elen = sqrt(ddx * ddx + ddy * ddy)
                sc = _near_scale(&D, edg_d[4 * e], edg_d[4 * e + 1], 0.5 * elen, far, near, reach_base)
                edg_d[4 * e + 3] = sc
                r = elen / sc
                for q in range(nk):
                    val = <long>ceil(r * (1.0 / seg_reach[q]))
                    msum[q] += val if val > 1 else 1
            for q in range(nk):
                val = msum[q] * seg_orders[q]
                if q == 0 or val < bestv:
                    bestv = val
                    best_k = q
        for e in range(E):
            ko = eidx[e]
            i = ecell[e]
            nxt = ko + 1 if ko + 1 < start[i] + size[i] else start[i]
            ddx = V[nxt, 0] - V[ko, 0]
            ddy = V[nxt, 1] - V[ko, 1]
            length = hypot(ddx, ddy)
            if fixed:
                hh = h_edge
                order = o_edge
            else:
                hh = edg_d[4 * e + 3] * seg_reach[best_k]
                order = <int>seg_orders[best_k]
            edg_r[2 * e] = _levels(length, hh)
            edg_r[2 * e + 1] = order
        # E_ij and E_ji share their points (reversed): φ, ∂tφ and f (‖q − p_i‖ = ‖q − p_j‖ on
        # the bisector) are evaluated once, on the edge met first, and read back for the other
        for i in range(n + 1):
            cfirst[i] = 0
        for e in range(E):
            cfirst[ecell[e] + 1] += 1
        for i in range(n):
            cfirst[i + 1] += cfirst[i]
        ep_off[0] = 0
        for e in range(E):
            ep_off[e + 1] = ep_off[e] + edg_r[2 * e] * edg_r[2 * e + 1]
            rev[e] = -1
            j = ej[e]
            for kk in range(cfirst[j], cfirst[j + 1]):
                if ej[kk] == ecell[e]:
                    if edg_r[2 * kk] == edg_r[2 * e] and edg_r[2 * kk + 1] == edg_r[2 * e + 1]:
                        rev[e] = kk
                    break
        evals = <double*>malloc((3 * ep_off[E] + 1) * sizeof(double))
        if evals == NULL:
            fail = 1
        # targets near every element: evaluated everywhere (density._phi_and_dphi_runs)
        nrest = 0
        for h in range(L if L > few_targets else 0):     # (at most few_targets: all are whole)
            for t in range(T):
                ddx = tri_d[4 * t] - tbuf[h]
                ddy = tri_d[4 * t + 1] - tbuf[L + h]
                if _skip_bound(sqrt(ddx * ddx + ddy * ddy) - tri_d[4 * t + 2], D.maxb, D.minb) < cutoff:
                    whole[h] = 0
                    break
            if whole[h]:
                for e in range(E):
                    ddx = edg_d[4 * e] - tbuf[h]
                    ddy = edg_d[4 * e + 1] - tbuf[L + h]
                    if _skip_bound(sqrt(ddx * ddx + ddy * ddy) - edg_d[4 * e + 2], D.maxb, D.minb) < cutoff:
                        whole[h] = 0
                        break
            if not whole[h]:
                nrest += 1
        if nrest <= few_targets:
            for h in range(L):
                whole[h] = 1

        # ---------------------------------------------------------------- pass 2: integrals
        t = 0
        e = 0
        for i in range(n if not fail else 0):
            s0 = start[i]
            sz = size[i]
            pxi = p[i, 0]
            pyi = p[i, 1]
            a00 = a10 = a11 = a12 = a20 = a21 = a22 = a30 = a31 = a32 = a40 = a41 = a42 = 0.0
            a51 = a52 = a62 = 0.0
            x0 = V[s0, 0]
            y0 = V[s0, 1]
            for l in range(1, sz - 1):
                e1x = V[s0 + l, 0] - x0
                e1y = V[s0 + l, 1] - y0
                e2x = V[s0 + l + 1, 0] - x0
                e2y = V[s0 + l + 1, 1] - y0
                area = 0.5 * fabs(e1x * e2y - e1y * e2x)
                m = tri_r[2 * t]
                order = tri_r[2 * t + 1]
                if m != cur_m or order != cur_o:
                    nsub = m * m
                    kq = order * order
                    if kq > pcap:
                        pcap = kq
                        tmpp = <double*>realloc(pbuf, 5 * pcap * sizeof(double))
                        if tmpp == NULL:
                            fail = 1
                            break
                        pbuf = tmpp
                    if nsub * (3 * kq + 6) > rcap:
                        rcap = nsub * (3 * kq + 6)
                        tmpp = <double*>realloc(rbuf, rcap * sizeof(double))
                        if tmpp == NULL:
                            fail = 1
                            break
                        rbuf = tmpp
                    _sub_rule(m, order, glx, glw, rbuf, rbuf + 6 * nsub)
                    cur_m = m
                    cur_o = order
                for sub in range(nsub):
                    sb = rbuf + 6 * sub
                    # the sub-triangle's bounding disc (the targets to evaluate)
                    if m == 1:
                        nt = _targets(&D, whole, tl, tri_d[4 * t], tri_d[4 * t + 1], tri_d[4 * t + 2])
                    else:
                        x1 = e1x * sb[0] + e2x * sb[1] + x0
                        y1 = e1y * sb[0] + e2y * sb[1] + y0
                        sx = e1x * sb[2] + e2x * sb[3]
                        sy = e1y * sb[2] + e2y * sb[3]
                        vx_ = e1x * sb[4] + e2x * sb[5]
                        vy_ = e1y * sb[4] + e2y * sb[5]
                        ccx = x1 + (sx + vx_) / 3.0
                        ccy = y1 + (sy + vy_) / 3.0
                        d2a = (x1 - ccx) * (x1 - ccx) + (y1 - ccy) * (y1 - ccy)
                        d2b = (x1 + sx - ccx) * (x1 + sx - ccx) + (y1 + sy - ccy) * (y1 + sy - ccy)
                        d2c = (x1 + vx_ - ccx) * (x1 + vx_ - ccx) + (y1 + vy_ - ccy) * (y1 + vy_ - ccy)
                        crad = d2a if d2a > d2b else d2b
                        crad = sqrt(crad if crad > d2c else d2c) * (1.0 + 1e-12) + 1e-300
                        nt = _targets(&D, whole, tl, ccx, ccy, crad)
                    rp = rbuf + 6 * nsub + 3 * kq * sub
                    # the density first (no accumulator live across the calls), then the sums
                    for iu in range(kq):
                        rs = rp[3 * iu]
                        rt = rp[3 * iu + 1]
                        qx = e1x * rs + e2x * rt + x0
                        qy = e1y * rs + e2y * rt + y0
                        _point(&D, tl, nt, qx, qy, pxi, pyi, pbuf + 5 * iu, pbuf + 5 * iu + 1, pbuf + 5 * iu + 2,
                               pbuf + 5 * iu + 3, pbuf + 5 * iu + 4)
                    for iu in range(kq):
                        w = area * rp[3 * iu + 2]
                        phi = pbuf[5 * iu]
                        dphi = pbuf[5 * iu + 1]
                        fv = pbuf[5 * iu + 2]
                        dx = pbuf[5 * iu + 3]
                        dy = pbuf[5 * iu + 4]
                        g1 = w * phi
                        g3 = w * dphi
                        lf = D.lam2 * fv
                        g2 = lf * g1
                        g4 = lf * g3
                        a00 += w
                        a10 += g1
                        a11 += g1 * dx
                        a12 += g1 * dy
                        a20 += g2
                        g5 = g2 * dx
                        g6 = g2 * dy
                        a21 += g5
                        a22 += g6
                        a30 += g3
                        a31 += g3 * dx
                        a32 += g3 * dy
                        a40 += g4
                        a41 += g4 * dx
                        a42 += g4 * dy
                        # the area terms Σ 2λ φ̃ (q − p_i)_a (q − p_i)_b: the second moments of φ̃
                        a51 += g5 * dx
                        a52 += g5 * dy
                        a62 += g6 * dy
                    n_area += kq
                if fail:
                    break
                t += 1
            if fail:
                break
            acc[0] = a00
            acc[1] = 0.0
            acc[2] = 0.0
            acc[3] = a10
            acc[4] = a11
            acc[5] = a12
            acc[6] = a20
            acc[7] = a21
            acc[8] = a22
            acc[9] = a30
            acc[10] = a31
            acc[11] = a32
            acc[12] = a40
            acc[13] = a41
            acc[14] = a42
            # rows 5, 6 of the area integrands, w 2λ φ̃ (q − p_i)_x and _y, times (1, dx, dy)
            acc[15] = D.lam2 * a21
            acc[16] = D.lam2 * a51
            acc[17] = D.lam2 * a52
            acc[18] = D.lam2 * a22
            acc[19] = D.lam2 * a52
            acc[20] = D.lam2 * a62
            # cell values: area, m, m̃, ∂t m, ∂t m̃; c, c̃, ∂t c, ∂t c̃
            for q in range(5):
                sca[q, i] = acc[3 * q]
            for q in range(2):       # q = 0 plain (rows 1, 3), 1 generalized (rows 2, 4)
                mass[q] = acc[3 * (1 + q)]
                cen[q][0] = acc[3 * (1 + q) + 1] / mass[q]
                cen[q][1] = acc[3 * (1 + q) + 2] / mass[q]
                vec[q, i, 0] = pxi + cen[q][0]
                vec[q, i, 1] = pyi + cen[q][1]
                vec[2 + q, i, 0] = (acc[3 * (3 + q) + 1] - cen[q][0] * acc[3 * (3 + q)]) / mass[q]
                vec[2 + q, i, 1] = (acc[3 * (3 + q) + 2] - cen[q][1] * acc[3 * (3 + q)]) / mass[q]
            # shared edges of cell i: E_ij, points on the segment from cell i's polygon
            ne_c = 0
            while e < E and ecell[e] == i:
                ko = eidx[e]
                j = ej[e]
                nxt = ko + 1 if ko + 1 < s0 + sz else s0
                eo = eout + NEDGE * e
                b00 = b01 = b02 = b03 = b10 = b11 = 0.0
                c00 = c01 = c02 = c03 = c10 = c11 = 0.0
                x1 = V[ko, 0]
                y1 = V[ko, 1]
                sx = V[nxt, 0] - x1
                sy = V[nxt, 1] - y1
                length = hypot(sx, sy)
                ddx = p[j, 0] - pxi
                ddy = p[j, 1] - pyi
                inv_d = 1.0 / sqrt(ddx * ddx + ddy * ddy)
                m = edg_r[2 * e]
                order = edg_r[2 * e + 1]
                reuse = rev[e] >= 0 and rev[e] < e
                ev = evals + 3 * ep_off[e]
                evr = evals + 3 * ep_off[rev[e]] if reuse else ev
                if not reuse:   # the density at every point first (no accumulator live across the calls)
                    for si in range(m):
                        if m == 1:
                            nt = _targets(&D, whole, tl, edg_d[4 * e], edg_d[4 * e + 1], edg_d[4 * e + 2])
                        else:
                            ccx = x1 + sx * ((si + 0.5) / m)
                            ccy = y1 + sy * ((si + 0.5) / m)
                            nt = _targets(&D, whole, tl, ccx, ccy, (0.5 * length / m) * (1.0 + 1e-12) + 1e-300)
                        for iu in range(order):
                            u = (si + glx[order, iu]) / m
                            qx = sx * u + x1
                            qy = sy * u + y1
                            kk = 3 * (si * order + iu)
                            _point(&D, tl, nt, qx, qy, pxi, pyi, ev + kk, ev + kk + 1, ev + kk + 2, &dx, &dy)
                for si in range(m):
                    for iu in range(order):
                        u = (si + glx[order, iu]) / m
                        w = length * (glw[order, iu] / m)
                        qx = sx * u + x1
                        qy = sy * u + y1
                        if reuse:       # the same point of E_ji: piece m − 1 − si, node order − 1 − iu
                            kk = 3 * ((m - 1 - si) * order + (order - 1 - iu))
                        else:
                            kk = 3 * (si * order + iu)
                        phi = evr[kk]
                        dphi = evr[kk + 1]
                        fv = evr[kk + 2]
                        dx = qx - pxi
                        dy = qy - pyi
                        wpe = w * phi * inv_d
                        wge = D.lam2 * fv * wpe
                        # the moments (1, dx, dy, dx², dx dy, dy²) of w ψ / d_ij, ψ = φ, φ̃_i
                        gg = wpe * dx
                        b00 += wpe
                        b01 += gg
                        b02 += wpe * dy
                        b03 += gg * dx
                        b10 += gg * dy
                        b11 += wpe * dy * dy
                        gg = wge * dx
                        c00 += wge
                        c01 += gg
                        c02 += wge * dy
                        c03 += gg * dx
                        c10 += gg * dy
                        c11 += wge * dy * dy
                        n_edge += 1
                # eo[(s · 3 + r) · 4 + u] = Σ w ψ U_u R_r / d_ij, U = (p_j − q, q − p_i), R = (1, q − p_i),
                # with p_j − q = (p_j − p_i) − (q − p_i): from the moments above
                eo[0] = ddx * b00 - b01
                eo[1] = ddy * b00 - b02
                eo[2] = b01
                eo[3] = b02
                eo[4] = ddx * b01 - b03
                eo[5] = ddy * b01 - b10
                eo[6] = b03
                eo[7] = b10
                eo[8] = ddx * b02 - b10
                eo[9] = ddy * b02 - b11
                eo[10] = b10
                eo[11] = b11
                eo[12] = ddx * c00 - c01
                eo[13] = ddy * c00 - c02
                eo[14] = c01
                eo[15] = c02
                eo[16] = ddx * c01 - c03
                eo[17] = ddy * c01 - c10
                eo[18] = c03
                eo[19] = c10
                eo[20] = ddx * c02 - c10
                eo[21] = ddy * c02 - c11
                eo[22] = c10
                eo[23] = c11
                e += 1
                ne_c += 1
            # Jacobian blocks of row i: the diagonal and every edge, sorted by j
            row = e - ne_c                 # this cell's edges are eidx[row:e]
            # insertion sort of the cell's edges by neighbour (few per cell)
            for k in range(row + 1, e):
                tmpi = k
                while tmpi > row and ej[tmpi - 1] > ej[tmpi]:
                    ej[tmpi - 1], ej[tmpi] = ej[tmpi], ej[tmpi - 1]
                    eidx[tmpi - 1], eidx[tmpi] = eidx[tmpi], eidx[tmpi - 1]
                    for q in range(NEDGE):
                        eout[NEDGE * (tmpi - 1) + q], eout[NEDGE * tmpi + q] = \
                            eout[NEDGE * tmpi + q], eout[NEDGE * (tmpi - 1) + q]
                    tmpi -= 1
            pos = row + i                  # pairs before this row: i diagonals and `row` edges
            ins = 0
            for k in range(row, e + 1):
                if ins == 0 and (k == e or ej[k] > i):
                    # the diagonal: Σ_j of the edges' (q − p_i) terms, plus the area term for φ̃
                    for q in range(2):
                        for b_ in range(2):
                            dm[q][b_] = 0.0
                            for a_ in range(2):
                                dM[q][a_][b_] = 0.0
                    for kk in range(row, e):
                        eo = eout + NEDGE * kk
                        for q in range(2):
                            for b_ in range(2):
                                dm[q][b_] += eo[q * 12 + 2 + b_]
                                for a_ in range(2):
                                    dM[q][a_][b_] += eo[q * 12 + (1 + a_) * 4 + 2 + b_]
                    for b_ in range(2):
                        dm[1][b_] += acc[3 * (5 + b_)]
                        for a_ in range(2):
                            dM[1][a_][b_] += acc[3 * (5 + b_) + 1 + a_]
                    pairs[pos, 0] = i
                    pairs[pos, 1] = i
                    for q in range(2):
                        for a_ in range(2):
                            for b_ in range(2):
                                blocks[q, pos, a_, b_] = (dM[q][a_][b_] - cen[q][a_] * dm[q][b_]) / mass[q]
                    pos += 1
                    ins = 1
                if k == e:
                    break
                eo = eout + NEDGE * k
                pairs[pos, 0] = i
                pairs[pos, 1] = ej[k]
                for q in range(2):
                    for a_ in range(2):
                        for b_ in range(2):
                            blocks[q, pos, a_, b_] = (eo[q * 12 + (1 + a_) * 4 + b_]
                                                      - cen[q][a_] * eo[q * 12 + b_]) / mass[q]
                pos += 1
    free(tbuf); free(tl); free(whole); free(tri_d); free(tri_r); free(edg_d); free(edg_r); free(eout)
    free(eidx); free(ej); free(ecell); free(msum); free(rbuf); free(pbuf); free(cfirst); free(ep_off); free(rev)
    free(evals)
    if fail:
        raise MemoryError()
    return sca_a, vec_a, pairs_a, blocks_a, n_area, n_edge


cdef int _clip(double* pv, Py_ssize_t* lv, int k, double ax, double ay, double b, Py_ssize_t label,
               double* ov, Py_ssize_t* ol, double* s) noexcept nogil:
    """Sutherland–Hodgman, the arithmetic of maacc_mj.geometry._clip_py; returns the new count."""
    cdef int e, e1, no = 0
    cdef double smax = 0.0, smin = 0.0, sa, sb, tt, xa, ya, xb, yb
    for e in range(k):
        s[e] = ax * pv[2 * e] + ay * pv[2 * e + 1] - b
        if e == 0 or s[e] > smax:
            smax = s[e]
        if e == 0 or s[e] < smin:
            smin = s[e]
    if smax <= 0.0:
        for e in range(2 * k):
            ov[e] = pv[e]
        for e in range(k):
            ol[e] = lv[e]
        return k
    if smin > 0.0:
        return 0
    for e in range(k):
        e1 = e + 1 if e + 1 < k else 0
        sa = s[e]
        sb = s[e1]
        if sa <= 0.0:
            ov[2 * no] = pv[2 * e]
            ov[2 * no + 1] = pv[2 * e + 1]
            ol[no] = lv[e]
            no += 1
            if sb > 0.0:
                tt = sa / (sa - sb)
                xa = pv[2 * e]
                ya = pv[2 * e + 1]
                xb = pv[2 * e1]
                yb = pv[2 * e1 + 1]
                ov[2 * no] = xa + tt * (xb - xa)
                ov[2 * no + 1] = ya + tt * (yb - ya)
                ol[no] = label
                no += 1
        elif sb <= 0.0:
            tt = sa / (sa - sb)
            xa = pv[2 * e]
            ya = pv[2 * e + 1]
            xb = pv[2 * e1]
            yb = pv[2 * e1 + 1]
            ov[2 * no] = xa + tt * (xb - xa)
            ov[2 * no + 1] = ya + tt * (yb - ya)
            ol[no] = lv[e]
            no += 1
    return no


def cells_all_pairs(const double[:, ::1] p, const double[:, ::1] W, double tol2, Py_ssize_t boundary):
    """maacc_mj.geometry.voronoi_cells_clipped with every other generator as a candidate
    (nearest first, ties by index), the same arithmetic: Ω (``W``, CCW) clipped by each
    bisector, then vertices closer than √tol2 to the next merged and cells left with fewer
    than 3 vertices emptied. Returns ``(vertices (K, 2), labels (K,), size (n,), (d2min, i, j))``,
    the last the closest pair (first in (i, j > i) order; the caller's coincident-generator
    check, maacc_mj.geometry.check_generators')."""
    cdef Py_ssize_t n = p.shape[0], kw = W.shape[0]
    cdef Py_ssize_t cap = kw + n + 2
    cdef double* bufv = <double*>malloc(4 * cap * sizeof(double))
    cdef Py_ssize_t* bufl = <Py_ssize_t*>malloc(2 * cap * sizeof(Py_ssize_t))
    cdef double* s = <double*>malloc(cap * sizeof(double))
    cdef double* dd = <double*>malloc((n + 1) * sizeof(double))
    cdef Py_ssize_t* cand = <Py_ssize_t*>malloc((n + 1) * sizeof(Py_ssize_t))
    outv_a = np.empty((n * cap, 2))
    outl_a = np.empty(n * cap, dtype=np.intp)
    size_a = np.zeros(n, dtype=np.intp)
    cdef double[:, ::1] outv = outv_a
    cdef Py_ssize_t[::1] outl = outl_a
    cdef Py_ssize_t[::1] osz = size_a
    if bufv == NULL or bufl == NULL or s == NULL or dd == NULL or cand == NULL:
        free(bufv); free(bufl); free(s); free(dd); free(cand)
        raise MemoryError()
    cdef double* pv
    cdef double* qv
    cdef Py_ssize_t* pl
    cdef Py_ssize_t* ql
    cdef double* tv
    cdef Py_ssize_t* tlb
    cdef Py_ssize_t i, j, c, nc, k, tot = 0, e, e1, kk
    cdef double xi, yi, xj, yj, ni2, dx, dy, tmpd, x0, y0, x1, y1
    cdef Py_ssize_t tmpc, bi = 0, bj = 0
    cdef int cnt
    cdef double best = 1e308
    with nogil:
        for i in range(n):
            xi = p[i, 0]
            yi = p[i, 1]
            for j in range(i + 1, n):
                dx = p[j, 0] - xi
                dy = p[j, 1] - yi
                tmpd = dx * dx + dy * dy
                if tmpd < best:
                    best = tmpd
                    bi = i
                    bj = j
        for i in range(n):
            xi = p[i, 0]
            yi = p[i, 1]
            nc = 0
            for j in range(n):
                if j == i:
                    continue
                dx = p[j, 0] - xi
                dy = p[j, 1] - yi
                tmpd = dx * dx + dy * dy
                c = nc
                while c > 0 and dd[c - 1] > tmpd:   # stable: ties keep index order
                    dd[c] = dd[c - 1]
                    cand[c] = cand[c - 1]
                    c -= 1
                dd[c] = tmpd
                cand[c] = j
                nc += 1
            pv = bufv
            pl = bufl
            qv = bufv + 2 * cap
            ql = bufl + cap
            for k in range(kw):
                pv[2 * k] = W[k, 0]
                pv[2 * k + 1] = W[k, 1]
                pl[k] = boundary
            cnt = <int>kw
            ni2 = xi * xi + yi * yi
            for c in range(nc):
                j = cand[c]
                xj = p[j, 0]
                yj = p[j, 1]
                cnt = _clip(pv, pl, cnt, xj - xi, yj - yi, 0.5 * (xj * xj + yj * yj - ni2), j, qv, ql, s)
                tv = pv
                pv = qv
                qv = tv
                tlb = pl
                pl = ql
                ql = tlb
                if cnt == 0:
                    break
            # merge short edges
            kk = 0
            for e in range(cnt):
                e1 = e + 1 if e + 1 < cnt else 0
                x0 = pv[2 * e]
                y0 = pv[2 * e + 1]
                x1 = pv[2 * e1]
                y1 = pv[2 * e1 + 1]
                if (x1 - x0) * (x1 - x0) + (y1 - y0) * (y1 - y0) > tol2:
                    outv[tot + kk, 0] = x0
                    outv[tot + kk, 1] = y0
                    outl[tot + kk] = pl[e]
                    kk += 1
            if kk < 3:
                kk = 0
            osz[i] = kk
            tot += kk
    free(bufv); free(bufl); free(s); free(dd); free(cand)
    return outv_a[:tot], outl_a[:tot], size_a, (best, int(bi), int(bj))


def cells_delaunay(const double[:, ::1] p, const int[:, ::1] simplices, const int[:, ::1] neighbors,
                   const int[::1] nptr, const int[::1] nidx, const double[:, ::1] W, const double[:, ::1] A,
                   const double[::1] bh, double margin, double tol2, Py_ssize_t boundary):
    """maacc_mj.voronoi._delaunay_cells and _merge_short_edges with the same arithmetic, from
    Qhull's triangulation (``simplices``, ``neighbors``, ``vertex_neighbor_vertices`` as
    ``nptr``/``nidx``): interior cells as the circumcentres of their triangles by angle,
    boundary cells as Ω (``W``; half-planes ``A`` q ≤ ``bh``) clipped by the Delaunay
    neighbours nearest first (the NumPy passes' sort key). Returns ``(vertices (K, 2),
    labels (K,), size (n,), (d2min, i, j))``, the last the closest pair along a Delaunay edge
    (the caller's coincident-generator check)."""
    cdef Py_ssize_t n = p.shape[0], T = simplices.shape[0], kw = W.shape[0], nh = A.shape[0]
    cdef Py_ssize_t t, k, i, j, c, q, a0, a1, a2, tot = 0, cap, ncand, maxdeg = 0, nb = 0
    cdef Py_ssize_t ci = 0, cj = 0
    cdef double d2min = 1e308, d2, ax_, ay_, bx_, by_, cx_, cy_, b2, c2, dd, s, dmax = 0.0
    for i in range(n):
        if nptr[i + 1] - nptr[i] > maxdeg:
            maxdeg = nptr[i + 1] - nptr[i]
    cap = kw + maxdeg + 2
    # output: interior cells have deg vertices (one per incident triangle), boundary ones ≤ cap
    outv_a = np.empty((n * cap, 2))
    outl_a = np.empty(n * cap, dtype=np.intp)
    size_a = np.zeros(n, dtype=np.intp)
    cdef double[:, ::1] outv = outv_a
    cdef Py_ssize_t[::1] outl = outl_a
    cdef Py_ssize_t[::1] osz = size_a
    cdef int* S = <int*>malloc((3 * T + 1) * sizeof(int))
    cdef double* C = <double*>malloc((2 * T + 1) * sizeof(double))
    cdef unsigned char* tin = <unsigned char*>malloc(T + 1)
    cdef unsigned char* interior = <unsigned char*>malloc(n + 1)
    cdef Py_ssize_t* incp = <Py_ssize_t*>malloc((n + 2) * sizeof(Py_ssize_t))
    cdef Py_ssize_t* inct = <Py_ssize_t*>malloc((3 * T + 1) * sizeof(Py_ssize_t))
    cdef Py_ssize_t* incb = <Py_ssize_t*>malloc((3 * T + 1) * sizeof(Py_ssize_t))
    cdef double* key = <double*>malloc((3 * T + maxdeg + 1) * sizeof(double))
    cdef Py_ssize_t* cand = <Py_ssize_t*>malloc((maxdeg + 1) * sizeof(Py_ssize_t))
    cdef double* bufv = <double*>malloc(4 * cap * sizeof(double))
    cdef Py_ssize_t* bufl = <Py_ssize_t*>malloc(2 * cap * sizeof(Py_ssize_t))
    cdef double* sb = <double*>malloc(cap * sizeof(double))
    if (S == NULL or C == NULL or tin == NULL or interior == NULL or incp == NULL or inct == NULL
            or incb == NULL or key == NULL or cand == NULL or bufv == NULL or bufl == NULL or sb == NULL):
        free(S); free(C); free(tin); free(interior); free(incp); free(inct); free(incb); free(key)
        free(cand); free(bufv); free(bufl); free(sb)
        raise MemoryError()
    cdef double* pv
    cdef double* qv
    cdef double* tv
    cdef Py_ssize_t* pl
    cdef Py_ssize_t* ql
    cdef Py_ssize_t* tlb
    cdef int cnt, tmp
    cdef Py_ssize_t r, m, kk, e, e1, pos
    cdef double xi, yi, xj, yj, ni2, gx, gy, tk, x0, y0, x1, y1
    cdef Py_ssize_t tc, tb
    with nogil:
        # coincident generators along the Delaunay edges (voronoi._check_edges' order)
        for t in range(T):
            for k in range(3):
                a0 = simplices[t, k]
                a1 = simplices[t, (k + 1) % 3]
                ax_ = p[a0, 0] - p[a1, 0]
                ay_ = p[a0, 1] - p[a1, 1]
                d2 = ax_ * ax_ + ay_ * ay_
                if d2 < d2min:
                    d2min = d2
                    ci = a0
                    cj = a1
        # counter-clockwise simplices, circumcentres, strictly inside Ω
        for i in range(n):
            interior[i] = 1
            incp[i] = 0
        incp[n] = 0
        for t in range(T):
            a0 = simplices[t, 0]
            a1 = simplices[t, 1]
            a2 = simplices[t, 2]
            if ((p[a1, 0] - p[a0, 0]) * (p[a2, 1] - p[a0, 1])
                    - (p[a1, 1] - p[a0, 1]) * (p[a2, 0] - p[a0, 0]) < 0):
                tmp = <int>a1
                a1 = a2
                a2 = tmp
            S[3 * t] = <int>a0
            S[3 * t + 1] = <int>a1
            S[3 * t + 2] = <int>a2
            ax_ = p[a0, 0]
            ay_ = p[a0, 1]
            bx_ = p[a1, 0] - ax_
            by_ = p[a1, 1] - ay_
            cx_ = p[a2, 0] - ax_
            cy_ = p[a2, 1] - ay_
            b2 = bx_ * bx_ + by_ * by_
            c2 = cx_ * cx_ + cy_ * cy_
            d2 = 2.0 * (bx_ * cy_ - by_ * cx_)
            C[2 * t] = ax_ + (cy_ * b2 - by_ * c2) / d2
            C[2 * t + 1] = ay_ + (bx_ * c2 - cx_ * b2) / d2
            tin[t] = 1
            for k in range(nh):
                if not (A[k, 0] * C[2 * t] + A[k, 1] * C[2 * t + 1] - bh[k] < -margin):
                    tin[t] = 0
                    break
            for k in range(3):
                incp[S[3 * t + k] + 1] += 1
                if neighbors[t, k] < 0:        # the facet opposite vertex k is on the hull
                    interior[simplices[t, (k + 1) % 3]] = 0
                    interior[simplices[t, (k + 2) % 3]] = 0
        for i in range(n):
            incp[i + 1] += incp[i]
        # incidences (i, t) in triangle order, labelled by the vertex before i
        for t in range(T):
            for k in range(3):
                i = S[3 * t + k]
                q = incp[i]
                inct[q] = t
                incb[q] = S[3 * t + (k + 2) % 3]
                incp[i] = q + 1
                if not tin[t]:
                    interior[i] = 0
        for i in range(n, 0, -1):
            incp[i] = incp[i - 1]
        incp[0] = 0
        # the sort key's scale: the largest squared distance to a candidate of a boundary cell
        for i in range(n):
            if interior[i]:
                continue
            for q in range(nptr[i], nptr[i + 1]):
                j = nidx[q]
                ax_ = p[j, 0] - p[i, 0]
                ay_ = p[j, 1] - p[i, 1]
                dd = ax_ * ax_ + ay_ * ay_
                if dd > dmax:
                    dmax = dd
        for i in range(n):
            if interior[i]:
                # the circumcentres of the incident triangles by the angle of their centroids
                m = incp[i + 1] - incp[i]
                for q in range(incp[i], incp[i + 1]):
                    t = inct[q]
                    gx = (p[S[3 * t], 0] + p[S[3 * t + 1], 0] + p[S[3 * t + 2], 0]) / 3.0 - p[i, 0]
                    gy = (p[S[3 * t], 1] + p[S[3 * t + 1], 1] + p[S[3 * t + 2], 1]) / 3.0 - p[i, 1]
                    tk = atan2(gy, gx)
                    tc = inct[q]
                    tb = incb[q]
                    c = q
                    while c > incp[i] and key[c - 1] > tk:
                        key[c] = key[c - 1]
                        inct[c] = inct[c - 1]
                        incb[c] = incb[c - 1]
                        c -= 1
                    key[c] = tk
                    inct[c] = tc
                    incb[c] = tb
                pv = bufv
                pl = bufl
                cnt = 0
                for q in range(incp[i], incp[i + 1]):
                    pv[2 * cnt] = C[2 * inct[q]]
                    pv[2 * cnt + 1] = C[2 * inct[q] + 1]
                    pl[cnt] = incb[q]
                    cnt += 1
            else:
                # Ω clipped by the Delaunay neighbours, nearest first (voronoi._nearest_first's key)
                xi = p[i, 0]
                yi = p[i, 1]
                ncand = 0
                for q in range(nptr[i], nptr[i + 1]):
                    j = nidx[q]
                    ax_ = p[j, 0] - xi
                    ay_ = p[j, 1] - yi
                    dd = ax_ * ax_ + ay_ * ay_
                    dd = dd / (2.0 * dmax)
                    dd = dd + <double>nb
                    c = ncand
                    while c > 0 and key[c - 1] > dd:
                        key[c] = key[c - 1]
                        cand[c] = cand[c - 1]
                        c -= 1
                    key[c] = dd
                    cand[c] = j
                    ncand += 1
                nb += 1
                pv = bufv
                pl = bufl
                qv = bufv + 2 * cap
                ql = bufl + cap
                for k in range(kw):
                    pv[2 * k] = W[k, 0]
                    pv[2 * k + 1] = W[k, 1]
                    pl[k] = boundary
                cnt = <int>kw
                ni2 = xi * xi + yi * yi
                for c in range(ncand):
                    j = cand[c]
                    xj = p[j, 0]
                    yj = p[j, 1]
                    cnt = _clip(pv, pl, cnt, xj - xi, yj - yi, 0.5 * (xj * xj + yj * yj - ni2), j, qv, ql, sb)
                    tv = pv
                    pv = qv
                    qv = tv
                    tlb = pl
                    pl = ql
                    ql = tlb
                    if cnt == 0:
                        break
            # merge short edges (voronoi._merge_short_edges)
            kk = 0
            for e in range(cnt):
                e1 = e + 1 if e + 1 < cnt else 0
                x0 = pv[2 * e]
                y0 = pv[2 * e + 1]
                x1 = pv[2 * e1] - x0
                y1 = pv[2 * e1 + 1] - y0
                if x1 * x1 + y1 * y1 > tol2:
                    outv[tot + kk, 0] = x0
                    outv[tot + kk, 1] = y0
                    outl[tot + kk] = pl[e]
                    kk += 1
            if kk < 3:
                kk = 0
            osz[i] = kk
            tot += kk
    free(S); free(C); free(tin); free(interior); free(incp); free(inct); free(incb); free(key)
    free(cand); free(bufv); free(bufl); free(sb)
    return outv_a[:tot], outl_a[:tot], size_a, (d2min, int(ci), int(cj))
