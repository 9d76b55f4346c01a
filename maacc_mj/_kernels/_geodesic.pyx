# cython: language_level=3
"""Compiled kernels of the geodesic partition (docs/spec.md "Geodesic coverage").

Point by point, the arithmetic of the NumPy references (which stay and which the tests
compare these with):

* :func:`nearest_labels` — :func:`maacc_mj.water.nearest_labels`: the geodesically nearest
  source of each point (Euclidean distance as the lower bound that prunes the candidates;
  a point that sees a source directly gets |q − p| for it; the corners' visibility of a point
  only when an evaluated source is hidden from it; on a tie the Euclidean-nearer source wins).
  The star test is :meth:`maacc_mj.water.Water.star_contains` with the exact per-star binary
  search.
* :func:`element_roots`, :func:`rays_ok`, :func:`fan_errors` — :func:`maacc_mj.geodesic._roots`
  and the stages built on it: where |q − x_a| + o_a = |q − x_b| + o_b on each ray X + r D
  (the quadratic's candidates, the first smallest |h| among those in [0, 1], two Newton
  steps, the sign and residual checks), or where the ray crosses a shadow line.
* :func:`geodesic_du`, :func:`accumulate` — the arithmetic of :func:`maacc_mj.geodesic.integrate`
  around the density (which stays NumPy): d_g u_i per point, and the per-agent sums.

The heavy loops run without the GIL.
"""
from libc.math cimport atan2, copysign, fabs, fmod, hypot, isfinite, sqrt, INFINITY, NAN

cdef double TWO_PI = 6.283185307179586


cdef inline double _npmod(double a, double b) noexcept nogil:
    """NumPy's float remainder (np.mod): the sign of the divisor."""
    cdef double m = fmod(a, b)
    if m != 0.0:
        if (b < 0) != (m < 0):
            m += b
    else:
        m = copysign(0.0, b)
    return m


cdef struct Labeller:
    # the sources (n) and their stars, the corners (k) and their stars (StarSet arrays)
    Py_ssize_t n, k
    const double* P          # (n, 2)
    const double* D          # (n, k)
    const double* C          # (k, 2)
    const double* a_src
    const double* a_start
    const unsigned char* a_full
    const Py_ssize_t* a_lo
    const Py_ssize_t* a_size
    const double* a_rel
    const double* a_hits
    const double* c_src
    const double* c_start
    const unsigned char* c_full
    const Py_ssize_t* c_lo
    const Py_ssize_t* c_size
    const double* c_rel
    const double* c_hits
    double tol
    double* de               # (n,) scratch
    unsigned char* done      # (n,) scratch
    double* eq               # (k,) scratch


cdef inline bint _star_in(double qx, double qy, Py_ssize_t s, const double* src, const double* start,
                          const unsigned char* full, const Py_ssize_t* lo, const Py_ssize_t* size,
                          const double* rel, const double* hits, double tol) noexcept nogil:
    """:meth:`Water.star_contains` of star s at q (the exact per-star search)."""
    cdef double sx = src[2 * s], sy = src[2 * s + 1]
    cdef double dx = qx - sx
    cdef double dy = qy - sy
    cdef double r = _npmod(atan2(dy, dx) - start[s], TWO_PI)
    cdef Py_ssize_t l0 = lo[s], sz = size[s], a, b, mid, k
    if full[s] and r < rel[l0]:
        r = r + TWO_PI
    a = 0                                   # searchsorted side="right" in rel[l0:l0+sz]
    b = sz
    while a < b:
        mid = (a + b) >> 1
        if rel[l0 + mid] <= r:
            a = mid + 1
        else:
            b = mid
    k = a
    cdef bint inside = (k > 0) and (k < sz)
    if k < 1:
        k = 1
    if k > sz - 1:
        k = sz - 1
    cdef double h0x = hits[2 * (l0 + k - 1)], h0y = hits[2 * (l0 + k - 1) + 1]
    cdef double ex = hits[2 * (l0 + k)] - h0x, ey = hits[2 * (l0 + k) + 1] - h0y
    cdef double cq = ex * (qy - h0y) - ey * (qx - h0x)
    cdef double cs = ex * (sy - h0y) - ey * (sx - h0x)
    cdef double sg = 1.0 if cs > 0 else (-1.0 if cs < 0 else (0.0 if cs == 0 else cs))
    cdef bint vis = inside and (cq * sg >= -tol * hypot(ex, ey))
    if dx * dx + dy * dy <= 0.0:
        vis = True
    return vis


cdef double _nearest(Labeller* L, double qx, double qy, Py_ssize_t* agent, Py_ssize_t* anchor) noexcept nogil:
    """d_g of the nearest source at q; its index and anchor into agent[0], anchor[0]."""
    cdef Py_ssize_t n = L.n, k = L.k, j, v, jbest, cnt, bi = -1, ba = -1, av
    cdef double bd = INFINITY, dmin, dg, x, dx, dy
    cdef bint have_eq = False
    for j in range(n):
        dx = qx - L.P[2 * j]
        dy = qy - L.P[2 * j + 1]
        L.de[j] = dx * dx + dy * dy
        L.done[j] = 0
    for cnt in range(n):
        # the Euclidean-nearest source not yet evaluated (squared distances select; the
        # exact distance decides, as in the reference)
        jbest = -1
        dmin = INFINITY
        for j in range(n):
            if not L.done[j] and (jbest < 0 or L.de[j] < dmin):
                jbest = j
                dmin = L.de[j]
        if jbest < 0:
            break
        dmin = hypot(qx - L.P[2 * jbest], qy - L.P[2 * jbest + 1])
        if not (dmin < bd):
            # d_g ≥ the Euclidean distance: no source left can be strictly nearer; sources
            # within rounding of this squared distance are still looked at
            if L.de[jbest] > bd * bd * (1.0 + 1e-12):
                break
            L.done[jbest] = 1
            continue
        L.done[jbest] = 1
        if _star_in(qx, qy, jbest, L.a_src, L.a_start, L.a_full, L.a_lo, L.a_size, L.a_rel, L.a_hits, L.tol):
            dg = dmin
            av = -1
        else:
            dg = INFINITY
            av = -1
            if k:
                if not have_eq:
                    for v in range(k):
                        if _star_in(qx, qy, v, L.c_src, L.c_start, L.c_full, L.c_lo, L.c_size, L.c_rel,
                                    L.c_hits, L.tol):
                            L.eq[v] = hypot(qx - L.C[2 * v], qy - L.C[2 * v + 1])
                        else:
                            L.eq[v] = INFINITY
                    have_eq = True
                for v in range(k):                    # the first smallest (np.argmin)
                    x = L.eq[v] + L.D[jbest * k + v]
                    if v == 0 or x < dg:
                        dg = x
                        av = v
                if not isfinite(dg):
                    av = -1
        if bi < 0 or dg < bd:                         # a tie: the Euclidean-nearer (earlier) one stays
            bd = dg
            bi = jbest
            ba = av
    if isfinite(bd):
        agent[0] = bi
        anchor[0] = ba
    else:
        agent[0] = 0
        anchor[0] = -1
    return bd


cdef Labeller _labeller(const double[:, ::1] P, const double[:, ::1] D, const double[:, ::1] C,
                        const double[:, ::1] a_src, const double[::1] a_start, const unsigned char[::1] a_full,
                        const Py_ssize_t[::1] a_lo, const Py_ssize_t[::1] a_size, const double[::1] a_rel,
                        const double[:, ::1] a_hits,
                        const double[:, ::1] c_src, const double[::1] c_start, const unsigned char[::1] c_full,
                        const Py_ssize_t[::1] c_lo, const Py_ssize_t[::1] c_size, const double[::1] c_rel,
                        const double[:, ::1] c_hits, double tol,
                        double[::1] de, unsigned char[::1] done, double[::1] eq):
    cdef Labeller L
    L.c_src = NULL
    L.c_start = NULL
    L.c_full = NULL
    L.c_lo = NULL
    L.c_size = NULL
    L.c_rel = NULL
    L.c_hits = NULL
    L.n = P.shape[0]
    L.k = C.shape[0]
    L.P = &P[0, 0]
    L.D = &D[0, 0] if D.shape[0] * D.shape[1] else NULL
    L.C = &C[0, 0] if L.k else NULL
    L.a_src = &a_src[0, 0]
    L.a_start = &a_start[0]
    L.a_full = &a_full[0]
    L.a_lo = &a_lo[0]
    L.a_size = &a_size[0]
    L.a_rel = &a_rel[0]
    L.a_hits = &a_hits[0, 0]
    if L.k:
        L.c_src = &c_src[0, 0]
        L.c_start = &c_start[0]
        L.c_full = &c_full[0]
        L.c_lo = &c_lo[0]
        L.c_size = &c_size[0]
        L.c_rel = &c_rel[0]
        L.c_hits = &c_hits[0, 0]
    L.tol = tol
    L.de = &de[0]
    L.done = &done[0]
    L.eq = &eq[0]
    return L


def nearest_labels(const double[:, ::1] Q, const double[:, ::1] P, const double[:, ::1] D,
                   const double[:, ::1] C,
                   const double[:, ::1] a_src, const double[::1] a_start, const unsigned char[::1] a_full,
                   const Py_ssize_t[::1] a_lo, const Py_ssize_t[::1] a_size, const double[::1] a_rel,
                   const double[:, ::1] a_hits,
                   const double[:, ::1] c_src, const double[::1] c_start, const unsigned char[::1] c_full,
                   const Py_ssize_t[::1] c_lo, const Py_ssize_t[::1] c_size, const double[::1] c_rel,
                   const double[:, ::1] c_hits,
                   double tol, Py_ssize_t[::1] agent, Py_ssize_t[::1] anchor, double[::1] best,
                   double[::1] de, unsigned char[::1] done, double[::1] eq):
    """(agent, anchor, d_g) of the nearest of the sources P (n, 2) at each point Q (m, 2),
    written into ``agent``, ``anchor``, ``best`` (m,); D (n, k) the sources' corner distances,
    C (k, 2) the corners, ``a_*`` the sources' stars and ``c_*`` the corners' stars (a
    :class:`~maacc_mj.water.StarSet` each); ``de`` (n,), ``done`` (n,), ``eq`` (k,) scratch."""
    cdef Labeller L = _labeller(P, D, C, a_src, a_start, a_full, a_lo, a_size, a_rel, a_hits, c_src, c_start,
                                c_full, c_lo, c_size, c_rel, c_hits, tol, de, done, eq)
    cdef Py_ssize_t m = Q.shape[0], t
    with nogil:
        for t in range(m):
            best[t] = _nearest(&L, Q[t, 0], Q[t, 1], &agent[t], &anchor[t])


cdef inline void _h(double X0, double X1, double D0, double D1, double xa0, double xa1, double xb0,
                    double xb1, double oa, double ob, double t, double* val, double* dv) noexcept nogil:
    cdef double q0 = X0 + t * D0, q1 = X1 + t * D1
    cdef double va0 = q0 - xa0, va1 = q1 - xa1, vb0 = q0 - xb0, vb1 = q1 - xb1
    cdef double la = hypot(va0, va1), lb = hypot(vb0, vb1)
    val[0] = ((la + oa) - lb) - ob
    cdef double da = (va0 * D0 + va1 * D1) / (la if la > 1e-300 else 1e-300)
    cdef double db = (vb0 * D0 + vb1 * D1) / (lb if lb > 1e-300 else 1e-300)
    dv[0] = da - db


cdef inline double _hv(double X0, double X1, double D0, double D1, double xa0, double xa1, double xb0,
                       double xb1, double oa, double ob, double t) noexcept nogil:
    """The value part of :func:`_h`."""
    cdef double q0 = X0 + t * D0, q1 = X1 + t * D1
    return ((hypot(q0 - xa0, q1 - xa1) + oa) - hypot(q0 - xb0, q1 - xb1)) - ob


cdef struct Curve:
    # one element's curve and the terms of its rays' solution that depend on the apex X only
    bint shadow
    double X0, X1, a0, a1, b0, b1, o_a, o_b
    double c, wv0, wv1, al, h0


cdef inline void _curve(Curve* K, double X0, double X1, bint shadow, double a0, double a1, double b0, double b1,
                        double o_a, double o_b) noexcept nogil:
    K.shadow = shadow
    K.X0 = X0
    K.X1 = X1
    K.a0 = a0
    K.a1 = a1
    K.b0 = b0
    K.b1 = b1
    K.o_a = o_a
    K.o_b = o_b
    if shadow:
        return
    K.c = o_b - o_a
    K.wv0 = X0 - b0
    K.wv1 = X1 - b1
    K.al = (2.0 * (X0 * (b0 - a0) + X1 * (b1 - a1)) + (a0 * a0 + a1 * a1) - (b0 * b0 + b1 * b1)) - K.c * K.c
    K.h0 = _hv(X0, X1, 0.0, 0.0, a0, a1, b0, b1, o_a, o_b, 0.0)     # h at r = 0: q = X on every ray


cdef inline double _root1(double X0, double X1, double D0, double D1, bint shadow, double a0, double a1,
                          double b0, double b1, double o_a, double o_b) noexcept nogil:
    cdef Curve K
    _curve(&K, X0, X1, shadow, a0, a1, b0, b1, o_a, o_b)
    return _root(&K, D0, D1)


cdef inline double _root(const Curve* K, double D0, double D1) noexcept nogil:
    """r* of the ray X + r D (NaN if none): a shadow line through (a0, a1) and (b0, b1), else the
    curve |q − x_a| + o_a = |q − x_b| + o_b (the arithmetic of :func:`maacc_mj.geodesic._roots`)."""
    cdef double e0, e1, den, num, rs
    cdef double be, c4, qa_, qb_, qc_, disc, sq, t, v, dv, tn, h1, vk, bestv, best, scl
    cdef double X0 = K.X0, X1 = K.X1, a0 = K.a0, a1 = K.a1, b0 = K.b0, b1 = K.b1, o_a = K.o_a, o_b = K.o_b
    cdef double c = K.c, wv0 = K.wv0, wv1 = K.wv1, al = K.al
    cdef double cands[3]
    cdef Py_ssize_t kk, it
    cdef bint inb
    if K.shadow:
        e0 = b0 - a0
        e1 = b1 - a1
        den = e0 * D1 - e1 * D0
        num = e0 * (a1 - X1) - e1 * (a0 - X0)
        rs = num / den
        if (rs >= 0) and (rs <= 1):
            return rs
        return NAN
    # the sign change the crossing needs, at r = 0 first (the same verdict as the
    # reference's final check, fewer evaluations)
    if not (K.h0 <= 0):
        return NAN
    be = 2.0 * (D0 * (b0 - a0) + D1 * (b1 - a1))
    c4 = 4.0 * c * c
    qa_ = be * be - c4 * (D0 * D0 + D1 * D1)
    qb_ = 2.0 * (al * be - c4 * (wv0 * D0 + wv1 * D1))
    qc_ = al * al - c4 * (wv0 * wv0 + wv1 * wv1)
    disc = qb_ * qb_ - 4.0 * qa_ * qc_
    if disc < 0.0:                      # np.maximum(disc, 0): NaN stays NaN
        disc = 0.0
    disc = sqrt(disc)
    sq = -0.5 * (qb_ + copysign(disc, qb_))
    cands[0] = sq / qa_
    cands[1] = qc_ / sq
    cands[2] = -al / be
    # the first smallest |h| among the candidates in [0, 1] (as the reference's strict running
    # min; a candidate outside counts +inf there, so it is not evaluated here)
    best = NAN
    bestv = INFINITY
    for kk in range(3):
        vk = cands[kk]
        inb = isfinite(vk) and (vk >= -1e-9) and (vk <= 1 + 1e-9)
        if not inb:
            continue
        if vk < 0.0:
            vk = 0.0
        elif vk > 1.0:
            vk = 1.0
        v = fabs(_hv(X0, X1, D0, D1, a0, a1, b0, b1, o_a, o_b, vk))
        if v < bestv:
            best = vk
            bestv = v
    h1 = _hv(X0, X1, D0, D1, a0, a1, b0, b1, o_a, o_b, 1.0)
    if not (h1 >= 0):
        return NAN
    t = 0.5 if best != best else best
    for it in range(2):
        _h(X0, X1, D0, D1, a0, a1, b0, b1, o_a, o_b, t, &v, &dv)
        tn = t - v / dv
        if isfinite(tn) and fabs(tn - t) < 1e-3:
            t = tn
    v = _hv(X0, X1, D0, D1, a0, a1, b0, b1, o_a, o_b, t)
    scl = hypot(D0, D1)
    if (fabs(v) <= 1e-9 * (scl if scl > 1e-300 else 1e-300)) and (t >= 0) and (t <= 1):
        return t
    return NAN


def element_roots(const double[:, ::1] X, const double[:, ::1] D, const unsigned char[::1] shadow,
                  const double[:, ::1] xa, const double[:, ::1] xb, const double[::1] oa, const double[::1] ob,
                  double[::1] out):
    """r* of rays X + r D (R, 2), each with its element's curve: a shadow line through xa, xb
    (``shadow``) or |q − xa| + oa = |q − xb| + ob; NaN where none in [0, 1] (:func:`maacc_mj.geodesic._roots`)."""
    cdef Py_ssize_t R = X.shape[0], i
    with nogil:
        for i in range(R):
            out[i] = _root1(X[i, 0], X[i, 1], D[i, 0], D[i, 1], shadow[i], xa[i, 0], xa[i, 1], xb[i, 0], xb[i, 1],
                            oa[i], ob[i])


def rays_ok(const double[:, :, ::1] tri, const Py_ssize_t[::1] order, const unsigned char[::1] shadow,
            const double[:, ::1] xa, const double[:, ::1] xb, const double[::1] oa, const double[::1] ob,
            const double[:, ::1] ga, const double[::1] go, const double[:, ::1] svals, const Py_ssize_t[::1] slen,
            const double[:, ::1] P, const double[:, ::1] D, const double[:, ::1] C,
            const double[:, ::1] a_src, const double[::1] a_start, const unsigned char[::1] a_full,
            const Py_ssize_t[::1] a_lo, const Py_ssize_t[::1] a_size, const double[::1] a_rel,
            const double[:, ::1] a_hits,
            const double[:, ::1] c_src, const double[::1] c_start, const unsigned char[::1] c_full,
            const Py_ssize_t[::1] c_lo, const Py_ssize_t[::1] c_size, const double[::1] c_rel,
            const double[:, ::1] c_hits, double tol, double dtol,
            double[::1] de, unsigned char[::1] done, double[::1] eq, unsigned char[::1] out):
    """Per boundary element (apex tri[:, 0]): every ray to Y + s (Z − Y), s in svals[order]
    (its first slen[order] entries), crosses its curve once in (0, 1), and no source is nearer
    there than d_A − dtol, d_A = |q − ga| + go (label A's own distance):
    :func:`maacc_mj.geodesic._rays_ok`, an element given up at its first failing ray."""
    cdef Labeller L = _labeller(P, D, C, a_src, a_start, a_full, a_lo, a_size, a_rel, a_hits, c_src, c_start,
                                c_full, c_lo, c_size, c_rel, c_hits, tol, de, done, eq)
    cdef Py_ssize_t B = tri.shape[0], e, j, o, ns, ag_, an_
    cdef double X0, X1, Y0, Y1, Z0, Z1, sv, D0, D1, r, q0, q1, dmin, dA
    cdef bint good
    cdef Curve K
    with nogil:
        for e in range(B):
            X0 = tri[e, 0, 0]
            X1 = tri[e, 0, 1]
            Y0 = tri[e, 1, 0]
            Y1 = tri[e, 1, 1]
            Z0 = tri[e, 2, 0]
            Z1 = tri[e, 2, 1]
            o = order[e]
            ns = slen[o]
            good = True
            _curve(&K, X0, X1, shadow[e], xa[e, 0], xa[e, 1], xb[e, 0], xb[e, 1], oa[e], ob[e])
            for j in range(ns):
                sv = svals[o, j]
                D0 = (Y0 + sv * (Z0 - Y0)) - X0
                D1 = (Y1 + sv * (Z1 - Y1)) - X1
                r = _root(&K, D0, D1)
                if not (isfinite(r) and r > 0 and r < 1):
                    good = False
                    break
                q0 = X0 + r * D0
                q1 = X1 + r * D1
                dmin = _nearest(&L, q0, q1, &ag_, &an_)
                dA = hypot(q0 - ga[e, 0], q1 - ga[e, 1]) + go[e]
                if not (dmin >= dA - dtol):
                    good = False
                    break
            out[e] = good


def fan_errors(const double[:, :, ::1] tri, const Py_ssize_t[::1] order, const unsigned char[::1] shadow,
               const double[:, ::1] xa, const double[:, ::1] xb, const double[::1] oa, const double[::1] ob,
               const double[:, ::1] gx, const double[:, ::1] gw, double[::1] out):
    """|Σ_k r*(x_k)² w_k at order o − the same at 2o| per boundary element (o = order[e];
    Gauss nodes/weights of order m in gx[m, :m], gw[m, :m]; a ray without a crossing counts 0):
    the fan-splitting criterion of :func:`maacc_mj.geodesic._fan_split`."""
    cdef Py_ssize_t B = tri.shape[0], e, j, o, oo, pas
    cdef double X0, X1, Y0, Y1, Z0, Z1, sv, D0, D1, r, acc
    cdef double vals[2]
    cdef Curve K
    with nogil:
        for e in range(B):
            X0 = tri[e, 0, 0]
            X1 = tri[e, 0, 1]
            Y0 = tri[e, 1, 0]
            Y1 = tri[e, 1, 1]
            Z0 = tri[e, 2, 0]
            Z1 = tri[e, 2, 1]
            o = order[e]
            _curve(&K, X0, X1, shadow[e], xa[e, 0], xa[e, 1], xb[e, 0], xb[e, 1], oa[e], ob[e])
            for pas in range(2):
                oo = o if pas == 0 else 2 * o
                acc = 0.0
                for j in range(oo):
                    sv = gx[oo, j]
                    D0 = (Y0 + sv * (Z0 - Y0)) - X0
                    D1 = (Y1 + sv * (Z1 - Y1)) - X1
                    r = _root(&K, D0, D1)
                    if r != r:
                        r = 0.0
                    acc = acc + (r * r) * gw[oo, j]
                vals[pas] = acc
            out[e] = fabs(vals[0] - vals[1])


def geodesic_du(const double[:, ::1] Q, const Py_ssize_t[::1] ii, const Py_ssize_t[::1] aa,
                const double[:, ::1] P, const double[:, ::1] C, const double[:, ::1] off,
                const double[:, :, ::1] hop_u, double[:, ::1] du, double[::1] d2):
    """d_g u_i at each point (du (N, 2)) and its square norm (d2): q − p_i where the label is
    direct (aa < 0), else (|q − C_a| + off[i, a]) · hop_u[i, a] (:func:`maacc_mj.geodesic.integrate`)."""
    cdef Py_ssize_t N = Q.shape[0], t, i, a
    cdef double dist, u0, u1
    with nogil:
        for t in range(N):
            i = ii[t]
            a = aa[t]
            if a < 0:
                u0 = Q[t, 0] - P[i, 0]
                u1 = Q[t, 1] - P[i, 1]
            else:
                dist = hypot(Q[t, 0] - C[a, 0], Q[t, 1] - C[a, 1]) + off[i, a]
                u0 = dist * hop_u[i, a, 0]
                u1 = dist * hop_u[i, a, 1]
            du[t, 0] = u0
            du[t, 1] = u1
            d2[t] = u0 * u0 + u1 * u1


def accumulate(const double[::1] W, const double[::1] phi, const double[::1] dphi, const double[::1] lf,
               const double[:, ::1] du, const Py_ssize_t[::1] ii, double[:, ::1] out):
    """The per-agent sums of :func:`maacc_mj.geodesic.integrate` (out (13, n), zeroed by the
    caller), point by point in order (the same sums as its bincounts)."""
    cdef Py_ssize_t N = W.shape[0], t, i, b
    cdef double r[13]
    with nogil:
        for t in range(N):
            i = ii[t]
            r[0] = W[t]
            r[1] = W[t] * phi[t]
            r[4] = W[t] * dphi[t]
            r[7] = lf[t] * r[1]
            r[10] = lf[t] * r[4]
            for b in range(1, 13, 3):
                r[b + 1] = r[b] * du[t, 0]
                r[b + 2] = r[b] * du[t, 1]
            for b in range(13):
                out[b, i] += r[b]


def boundary_points(const double[:, :, ::1] tri, const Py_ssize_t[::1] elems, const Py_ssize_t[::1] gstart,
                    const Py_ssize_t[::1] gorder, const unsigned char[::1] shadow, const double[:, ::1] xa,
                    const double[:, ::1] xb, const double[::1] oa, const double[::1] ob,
                    const Py_ssize_t[:, ::1] bA, const Py_ssize_t[:, ::1] bB,
                    const double[:, ::1] gx, const double[:, ::1] gw, double[:, ::1] rs,
                    double[:, ::1] Q, double[::1] W, Py_ssize_t[::1] qi, Py_ssize_t[::1] qa):
    """The quadrature points of boundary elements (:func:`maacc_mj.geodesic._boundary_points`):
    elements ``elems`` (their curves xa, xb, oa, ob, shadow row by row), in groups of one Gauss
    order (group g: rows gstart[g]:gstart[g+1], order gorder[g]); per group the apex side (label
    bA) of every element, then the other side (bB), each o × o points (ray, then along the ray),
    in that order; ``rs`` (rows, max order) scratch for r*. Returns False if some ray has no
    crossing (r* = 0.5 used there)."""
    cdef Py_ssize_t G = gorder.shape[0], g, o, row, e, js, jr, side, at = 0
    cdef double X0, X1, Y0, Y1, Z0, Z1, sv, D0, D1, r, A2, r0, L, rr, ws
    cdef bint ok = True
    cdef Curve K
    with nogil:
        for g in range(G):
            o = gorder[g]
            for row in range(gstart[g], gstart[g + 1]):
                e = elems[row]
                X0 = tri[e, 0, 0]
                X1 = tri[e, 0, 1]
                _curve(&K, X0, X1, shadow[row], xa[row, 0], xa[row, 1], xb[row, 0], xb[row, 1], oa[row], ob[row])
                for js in range(o):
                    sv = gx[o, js]
                    D0 = (tri[e, 1, 0] + sv * (tri[e, 2, 0] - tri[e, 1, 0])) - X0
                    D1 = (tri[e, 1, 1] + sv * (tri[e, 2, 1] - tri[e, 1, 1])) - X1
                    r = _root(&K, D0, D1)
                    if not isfinite(r):
                        ok = False
                        r = 0.5
                    rs[row, js] = r
            for side in range(2):
                for row in range(gstart[g], gstart[g + 1]):
                    e = elems[row]
                    X0 = tri[e, 0, 0]
                    X1 = tri[e, 0, 1]
                    Y0 = tri[e, 1, 0]
                    Y1 = tri[e, 1, 1]
                    Z0 = tri[e, 2, 0]
                    Z1 = tri[e, 2, 1]
                    A2 = fabs((Y0 - X0) * (Z1 - X1) - (Y1 - X1) * (Z0 - X0))
                    for js in range(o):
                        sv = gx[o, js]
                        D0 = (Y0 + sv * (Z0 - Y0)) - X0
                        D1 = (Y1 + sv * (Z1 - Y1)) - X1
                        r = rs[row, js]
                        if side == 0:
                            r0 = 0.0
                            L = r
                        else:
                            r0 = r
                            L = 1.0 - r
                        ws = A2 * gw[o, js]
                        for jr in range(o):
                            rr = r0 + L * gx[o, jr]
                            Q[at, 0] = X0 + rr * D0
                            Q[at, 1] = X1 + rr * D1
                            W[at] = (ws * (L * gw[o, jr])) * rr
                            if side == 0:
                                qi[at] = bA[e, 0]
                                qa[at] = bA[e, 1]
                            else:
                                qi[at] = bB[e, 0]
                                qa[at] = bB[e, 1]
                            at += 1
    return ok


cdef inline bint _ancestor(const Py_ssize_t* pred, Py_ssize_t k, Py_ssize_t i, Py_ssize_t x, Py_ssize_t y) noexcept nogil:
    """Anchor y (−1: the agent) lies on agent i's path to the corner x before x
    (:func:`maacc_mj.geodesic._is_ancestor`)."""
    cdef Py_ssize_t cur, it
    if k == 0 or x < 0:
        return False
    cur = pred[i * k + x]
    for it in range(k + 1):
        if cur == y:
            return True
        if cur < 0:
            return False
        cur = pred[i * k + cur]
    return False


cdef inline void _anchor(const double* P, const double* C, const double* off, Py_ssize_t k, Py_ssize_t i,
                         Py_ssize_t a, double* x, double* o) noexcept nogil:
    if a < 0 or k == 0:
        x[0] = P[2 * i]
        x[1] = P[2 * i + 1]
        o[0] = 0.0
    else:
        x[0] = C[2 * a]
        x[1] = C[2 * a + 1]
        o[0] = off[i * k + a]


def classify(const double[:, :, ::1] tri, const Py_ssize_t[:, ::1] vc, const double[::1] size,
             const double[::1] hq, const Py_ssize_t[::1] order, const Py_ssize_t[:, ::1] ci,
             const Py_ssize_t[:, ::1] ca, const Py_ssize_t[:, ::1] code, const double[::1] spacing,
             double hcheck, double hmin, const double[:, ::1] off, const Py_ssize_t[:, ::1] pred,
             const double[:, ::1] svals, const Py_ssize_t[::1] slen,
             const double[:, ::1] P, const double[:, ::1] D, const double[:, ::1] C,
             const double[:, ::1] a_src, const double[::1] a_start, const unsigned char[::1] a_full,
             const Py_ssize_t[::1] a_lo, const Py_ssize_t[::1] a_size, const double[::1] a_rel,
             const double[:, ::1] a_hits,
             const double[:, ::1] c_src, const double[::1] c_start, const unsigned char[::1] c_full,
             const Py_ssize_t[::1] c_lo, const Py_ssize_t[::1] c_size, const double[::1] c_rel,
             const double[:, ::1] c_hits, double tol, double dtol,
             double[::1] de, unsigned char[::1] done, double[::1] eq,
             signed char[::1] status, double[:, :, ::1] rolled, Py_ssize_t[:, ::1] A, Py_ssize_t[:, ::1] B,
             unsigned char[::1] shadow):
    """One refinement level of :func:`maacc_mj.geodesic.build_partition` after the labelling of
    the 7 check points (ci, ca, code (T, 7)): status[t] = 0 one label (a leaf), 1 a two-label
    boundary element (its triangle rolled to the lone vertex, labels A (apex side) and B, shadow
    flag), 2 neither and at the minimum size (per-point labels), 3 neither (split) — the
    reference's tests in its order: trusted (size ≤ hcheck, no agent inside a triangle larger
    than a quarter of its spacing), one label, or a lone vertex whose edge midpoints and centroid
    agree, no label corner at a vertex but the apex (unless at the minimum size), and every ray
    crossing once with no third label nearer (:func:`rays_ok`)."""
    cdef Labeller L = _labeller(P, D, C, a_src, a_start, a_full, a_lo, a_size, a_rel, a_hits, c_src, c_start,
                                c_full, c_lo, c_size, c_rel, c_hits, tol, de, done, eq)
    cdef Py_ssize_t T = tri.shape[0], n = P.shape[0], k = C.shape[0], t, j, x, y, z, lone, v, s_, vtx, o, ns
    cdef Py_ssize_t cA, cB, ia, aa, ib, ab, deep, shallow, ag_, an_
    cdef double x0x, x0y, x1x, x1y, x2x, x2y, px, py, c0, c1, c2, sv, D0, D1, r, q0, q1, dmin, dA
    cdef double X0, X1, Y0, Y1, Z0, Z1
    cdef double xa[2]
    cdef double xb[2]
    cdef double ga[2]
    cdef double oa, ob, go, tmp
    cdef bint holds, trusted, valid, uniform, good, sh, bad
    cdef const Py_ssize_t* predp = &pred[0, 0] if pred.shape[0] * pred.shape[1] else NULL
    cdef const double* offp = &off[0, 0] if off.shape[0] * off.shape[1] else NULL
    cdef const double* Pp = &P[0, 0]
    cdef const double* Cp = &C[0, 0] if k else NULL
    cdef Curve K
    with nogil:
        for t in range(T):
            # a triangle holding an agent must be small against that agent's spacing
            holds = False
            x0x = tri[t, 0, 0]
            x0y = tri[t, 0, 1]
            x1x = tri[t, 1, 0]
            x1y = tri[t, 1, 1]
            x2x = tri[t, 2, 0]
            x2y = tri[t, 2, 1]
            for j in range(n):
                px = P[j, 0]
                py = P[j, 1]
                c0 = (x1x - x0x) * (py - x0y) - (x1y - x0y) * (px - x0x)
                c1 = (x2x - x1x) * (py - x1y) - (x2y - x1y) * (px - x1x)
                c2 = (x0x - x2x) * (py - x2y) - (x0y - x2y) * (px - x2x)
                if c0 >= 0 and c1 >= 0 and c2 >= 0 and size[t] > 0.25 * spacing[j]:
                    holds = True
                    break
            trusted = (size[t] <= hcheck) and not holds
            valid = True
            uniform = True
            for j in range(7):
                if code[t, j] < 0:
                    valid = False
                if code[t, j] != code[t, 0]:
                    uniform = False
            if valid and uniform and trusted:
                status[t] = 0
                continue
            status[t] = 2 if size[t] <= hmin else 3
            if not (valid and trusted and size[t] <= hq[t]):
                continue
            lone = -1
            for x in range(3):
                y = (x + 1) % 3
                z = (x + 2) % 3
                if code[t, y] == code[t, z] and code[t, x] != code[t, y]:
                    lone = x
                    break
            if lone < 0:
                continue
            cA = code[t, lone]
            cB = code[t, (lone + 1) % 3]
            good = code[t, 3 + (lone + 1) % 3] == cB
            for j in range(3):                      # the other midpoints and the centroid
                v = 3 + lone if j == 0 else (3 + (lone + 2) % 3 if j == 1 else 6)
                if code[t, v] != cA and code[t, v] != cB:
                    good = False
            if not good:
                continue
            ia = ci[t, lone]
            aa = ca[t, lone]
            ib = ci[t, (lone + 1) % 3]
            ab = ca[t, (lone + 1) % 3]
            sh = (ia == ib) and (_ancestor(predp, k, ia, ab, aa) or _ancestor(predp, k, ia, aa, ab))
            # corners of the labels on the element other than an apex anchor: not smooth
            bad = False
            for s_ in range(2):
                v = aa if s_ == 0 else ab
                if v < 0:
                    continue
                for vtx in range(3):
                    if s_ == 0 and vtx == 0:
                        continue
                    if vc[t, (vtx + lone) % 3] == v:
                        bad = True
            if bad and not (size[t] <= hmin):
                continue
            # the element's curve and label A's own distance
            _anchor(Pp, Cp, offp, k, ia, aa, ga, &go)
            if sh:
                deep = ab if _ancestor(predp, k, ia, ab, aa) else aa
                shallow = aa if deep == ab else ab
                _anchor(Pp, Cp, offp, k, ia, shallow, xa, &tmp)
                xb[0] = C[deep, 0]
                xb[1] = C[deep, 1]
                oa = 0.0                            # (a line: no offsets)
                ob = 0.0
            else:
                _anchor(Pp, Cp, offp, k, ia, aa, xa, &oa)
                _anchor(Pp, Cp, offp, k, ib, ab, xb, &ob)
            X0 = tri[t, lone, 0]
            X1 = tri[t, lone, 1]
            Y0 = tri[t, (lone + 1) % 3, 0]
            Y1 = tri[t, (lone + 1) % 3, 1]
            Z0 = tri[t, (lone + 2) % 3, 0]
            Z1 = tri[t, (lone + 2) % 3, 1]
            o = order[t]
            ns = slen[o]
            _curve(&K, X0, X1, sh, xa[0], xa[1], xb[0], xb[1], oa, ob)
            for j in range(ns):
                sv = svals[o, j]
                D0 = (Y0 + sv * (Z0 - Y0)) - X0
                D1 = (Y1 + sv * (Z1 - Y1)) - X1
                r = _root(&K, D0, D1)
                if not (isfinite(r) and r > 0 and r < 1):
                    good = False
                    break
                q0 = X0 + r * D0
                q1 = X1 + r * D1
                dmin = _nearest(&L, q0, q1, &ag_, &an_)
                dA = hypot(q0 - ga[0], q1 - ga[1]) + go
                if not (dmin >= dA - dtol):
                    good = False
                    break
            if not good:
                continue
            status[t] = 1
            rolled[t, 0, 0] = X0
            rolled[t, 0, 1] = X1
            rolled[t, 1, 0] = Y0
            rolled[t, 1, 1] = Y1
            rolled[t, 2, 0] = Z0
            rolled[t, 2, 1] = Z1
            A[t, 0] = ia
            A[t, 1] = aa
            B[t, 0] = ib
            B[t, 1] = ab
            shadow[t] = sh


def split4(const double[:, :, ::1] tri, const Py_ssize_t[:, ::1] vc, double[:, :, ::1] out,
           Py_ssize_t[:, ::1] ovc):
    """Each triangle (a, b, c) into (a, ab, ca), (ab, b, bc), (ca, bc, c), (ab, bc, ca) (4T rows,
    child by child; midpoints 0.5 (x + y)), the corner index of each child vertex (−1 at a
    midpoint): :func:`maacc_mj.geodesic._split4`."""
    cdef Py_ssize_t T = tri.shape[0], t, d, o
    cdef double m[3][2]
    with nogil:
        for t in range(T):
            for d in range(2):
                m[0][d] = 0.5 * (tri[t, 0, d] + tri[t, 1, d])     # ab
                m[1][d] = 0.5 * (tri[t, 1, d] + tri[t, 2, d])     # bc
                m[2][d] = 0.5 * (tri[t, 2, d] + tri[t, 0, d])     # ca
            o = 4 * t
            for d in range(2):
                out[o, 0, d] = tri[t, 0, d]
                out[o, 1, d] = m[0][d]
                out[o, 2, d] = m[2][d]
                out[o + 1, 0, d] = m[0][d]
                out[o + 1, 1, d] = tri[t, 1, d]
                out[o + 1, 2, d] = m[1][d]
                out[o + 2, 0, d] = m[2][d]
                out[o + 2, 1, d] = m[1][d]
                out[o + 2, 2, d] = tri[t, 2, d]
                out[o + 3, 0, d] = m[0][d]
                out[o + 3, 1, d] = m[1][d]
                out[o + 3, 2, d] = m[2][d]
            ovc[o, 0] = vc[t, 0]
            ovc[o, 1] = -1
            ovc[o, 2] = -1
            ovc[o + 1, 0] = -1
            ovc[o + 1, 1] = vc[t, 1]
            ovc[o + 1, 2] = -1
            ovc[o + 2, 0] = -1
            ovc[o + 2, 1] = -1
            ovc[o + 2, 2] = vc[t, 2]
            ovc[o + 3, 0] = -1
            ovc[o + 3, 1] = -1
            ovc[o + 3, 2] = -1


def duffy(const double[:, :, ::1] tri, Py_ssize_t o, const double[:, ::1] gx, const double[:, ::1] gw,
          double[:, :, ::1] Q, double[:, ::1] W):
    """Collapsed Gauss points of order o of triangles with the apex at vertex 0 (Q (T, o², 2),
    W (T, o²); point k at r = x[k // o] towards s = x[k % o]): :func:`maacc_mj.geodesic._duffy`."""
    cdef Py_ssize_t T = tri.shape[0], t, a, b, kk
    cdef double X0, X1, Y0, Y1, Z0, Z1, A2, r, s, P0, P1
    with nogil:
        for t in range(T):
            X0 = tri[t, 0, 0]
            X1 = tri[t, 0, 1]
            Y0 = tri[t, 1, 0]
            Y1 = tri[t, 1, 1]
            Z0 = tri[t, 2, 0]
            Z1 = tri[t, 2, 1]
            A2 = fabs((Y0 - X0) * (Z1 - X1) - (Y1 - X1) * (Z0 - X0))
            for a in range(o):
                r = gx[o, a]
                for b in range(o):
                    kk = a * o + b
                    s = gx[o, b]
                    P0 = Y0 + s * (Z0 - Y0)
                    P1 = Y1 + s * (Z1 - Y1)
                    Q[t, kk, 0] = X0 + r * (P0 - X0)
                    Q[t, kk, 1] = X1 + r * (P1 - X1)
                    W[t, kk] = A2 * ((gw[o, a] * gw[o, b]) * r)


def duffy_var(const double[:, :, ::1] tri, const Py_ssize_t[::1] order, const double[:, ::1] gx,
              const double[:, ::1] gw, double[:, ::1] Q, double[::1] W):
    """:func:`duffy` with an order per triangle, the triangles' points one after another
    (Q (Σ o², 2), W (Σ o²))."""
    cdef Py_ssize_t T = tri.shape[0], t, a, b, at = 0, o
    cdef double X0, X1, Y0, Y1, Z0, Z1, A2, r, s, P0, P1
    with nogil:
        for t in range(T):
            o = order[t]
            X0 = tri[t, 0, 0]
            X1 = tri[t, 0, 1]
            Y0 = tri[t, 1, 0]
            Y1 = tri[t, 1, 1]
            Z0 = tri[t, 2, 0]
            Z1 = tri[t, 2, 1]
            A2 = fabs((Y0 - X0) * (Z1 - X1) - (Y1 - X1) * (Z0 - X0))
            for a in range(o):
                r = gx[o, a]
                for b in range(o):
                    s = gx[o, b]
                    P0 = Y0 + s * (Z0 - Y0)
                    P1 = Y1 + s * (Z1 - Y1)
                    Q[at, 0] = X0 + r * (P0 - X0)
                    Q[at, 1] = X1 + r * (P1 - X1)
                    W[at] = A2 * ((gw[o, a] * gw[o, b]) * r)
                    at += 1


def ray_hits(double sx, double sy, const double[:, ::1] dirs, const double[:, :, ::1] E,
             const unsigned char[::1] keep, double tol, double[::1] out):
    """Distance from (sx, sy) along each direction (R, 2) to the first edge of E (k, 2, 2) with
    keep[e] (hits at distance ≤ tol ignored; inf if none): :meth:`maacc_mj.water.Water._ray_hits`."""
    cdef Py_ssize_t R = dirs.shape[0], K = E.shape[0], i, e
    cdef double d0, d1, a0, a1, e0, e1, den, t, u, best
    with nogil:
        for i in range(R):
            d0 = dirs[i, 0]
            d1 = dirs[i, 1]
            best = INFINITY
            for e in range(K):
                if not keep[e]:
                    continue
                a0 = E[e, 0, 0] - sx
                a1 = E[e, 0, 1] - sy
                e0 = E[e, 1, 0] - E[e, 0, 0]
                e1 = E[e, 1, 1] - E[e, 0, 1]
                den = d0 * e1 - d1 * e0
                if not (fabs(den) > 1e-300):
                    continue
                t = (a0 * e1 - a1 * e0) / den
                u = (a0 * d1 - a1 * d0) / den
                if t > tol and u >= -1e-12 and u <= 1 + 1e-12 and t < best:
                    best = t
            out[i] = best


def check_labels(const double[:, :, ::1] tri, double nudge,
                 const double[:, ::1] P, const double[:, ::1] D, const double[:, ::1] C,
                 const double[:, ::1] a_src, const double[::1] a_start, const unsigned char[::1] a_full,
                 const Py_ssize_t[::1] a_lo, const Py_ssize_t[::1] a_size, const double[::1] a_rel,
                 const double[:, ::1] a_hits,
                 const double[:, ::1] c_src, const double[::1] c_start, const unsigned char[::1] c_full,
                 const Py_ssize_t[::1] c_lo, const Py_ssize_t[::1] c_size, const double[::1] c_rel,
                 const double[:, ::1] c_hits, double tol,
                 double[::1] de, unsigned char[::1] done, double[::1] eq,
                 Py_ssize_t[:, ::1] ci, Py_ssize_t[:, ::1] ca, Py_ssize_t[:, ::1] code):
    """The labels of each triangle's 7 check points (the vertices and edge midpoints moved
    ``nudge`` of the way to the centroid, and the centroid): agent ci, anchor ca and code
    agent·(k + 1) + anchor + 1 (−1 where no source reaches the point), (T, 7) each — the check
    points and :func:`maacc_mj.geodesic._label_codes` of :func:`maacc_mj.geodesic.build_partition`."""
    cdef Labeller L = _labeller(P, D, C, a_src, a_start, a_full, a_lo, a_size, a_rel, a_hits, c_src, c_start,
                                c_full, c_lo, c_size, c_rel, c_hits, tol, de, done, eq)
    cdef Py_ssize_t T = tri.shape[0], k = C.shape[0], t, j, d, ag_, an_
    cdef double c[2]
    cdef double q[7][2]
    cdef double dist
    with nogil:
        for t in range(T):
            for d in range(2):
                c[d] = (tri[t, 0, d] + tri[t, 1, d] + tri[t, 2, d]) / 3.0
                for j in range(3):
                    q[j][d] = tri[t, j, d] + nudge * (c[d] - tri[t, j, d])
                    q[3 + j][d] = (0.5 * (tri[t, j, d] + tri[t, (j + 1) % 3, d])) * (1 - nudge) + nudge * c[d]
                q[6][d] = c[d]
            for j in range(7):
                dist = _nearest(&L, q[j][0], q[j][1], &ag_, &an_)
                ci[t, j] = ag_
                ca[t, j] = an_
                code[t, j] = ag_ * (k + 1) + an_ + 1 if isfinite(dist) else -1
