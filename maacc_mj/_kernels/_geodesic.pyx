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
* :func:`roots` — the non-shadow branch of :func:`maacc_mj.geodesic._roots`: where
  |q − x_a| + o_a = |q − x_b| + o_b on each ray X + r D (the quadratic's candidates, the
  first smallest |h| among those in [0, 1], two Newton steps, the sign and residual checks).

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


cdef inline bint _star_contains(double qx, double qy, Py_ssize_t s, const double[:, ::1] src,
                                const double[::1] start, const unsigned char[::1] full,
                                const Py_ssize_t[::1] lo, const Py_ssize_t[::1] size,
                                const double[::1] rel, const double[:, ::1] hits, double tol) noexcept nogil:
    cdef double dx = qx - src[s, 0]
    cdef double dy = qy - src[s, 1]
    cdef double r = _npmod(atan2(dy, dx) - start[s], TWO_PI)
    cdef Py_ssize_t l0 = lo[s], sz = size[s], a, b, mid, k
    if full[s] and r < rel[l0]:
        r = r + TWO_PI
    # searchsorted side="right" in rel[l0:l0+sz]
    a = 0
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
    cdef double h0x = hits[l0 + k - 1, 0], h0y = hits[l0 + k - 1, 1]
    cdef double ex = hits[l0 + k, 0] - h0x, ey = hits[l0 + k, 1] - h0y
    cdef double cq = ex * (qy - h0y) - ey * (qx - h0x)
    cdef double cs = ex * (src[s, 1] - h0y) - ey * (src[s, 0] - h0x)
    cdef double sg = 1.0 if cs > 0 else (-1.0 if cs < 0 else (0.0 if cs == 0 else cs))
    cdef bint vis = inside and (cq * sg >= -tol * hypot(ex, ey))
    if dx * dx + dy * dy <= 0.0:
        vis = True
    return vis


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
    cdef Py_ssize_t m = Q.shape[0], n = P.shape[0], k = C.shape[0]
    cdef Py_ssize_t t, j, v, jbest, cnt, bi, ba, av
    cdef double qx, qy, bd, dj, dmin, dg, x
    cdef bint have_eq
    with nogil:
        for t in range(m):
            qx = Q[t, 0]
            qy = Q[t, 1]
            for j in range(n):
                de[j] = hypot(qx - P[j, 0], qy - P[j, 1])
                done[j] = 0
            bd = INFINITY
            bi = -1
            ba = -1
            have_eq = False
            for cnt in range(n):
                # the Euclidean-nearest source not yet evaluated
                jbest = -1
                dmin = INFINITY
                for j in range(n):
                    if not done[j] and (jbest < 0 or de[j] < dmin):
                        jbest = j
                        dmin = de[j]
                if jbest < 0 or not (dmin < bd):
                    break                       # d_g ≥ the Euclidean distance: none can be nearer
                done[jbest] = 1
                if _star_contains(qx, qy, jbest, a_src, a_start, a_full, a_lo, a_size, a_rel, a_hits, tol):
                    dg = dmin
                    av = -1
                else:
                    dg = INFINITY
                    av = -1
                    if k:
                        if not have_eq:
                            for v in range(k):
                                if _star_contains(qx, qy, v, c_src, c_start, c_full, c_lo, c_size, c_rel,
                                                  c_hits, tol):
                                    eq[v] = hypot(qx - C[v, 0], qy - C[v, 1])
                                else:
                                    eq[v] = INFINITY
                            have_eq = True
                        for v in range(k):            # the first smallest (np.argmin)
                            x = eq[v] + D[jbest, v]
                            if v == 0 or x < dg:
                                dg = x
                                av = v
                        if not isfinite(dg):
                            av = -1
                if bi < 0 or dg < bd:           # a tie: the Euclidean-nearer (earlier) one stays
                    bd = dg
                    bi = jbest
                    ba = av
            if isfinite(bd):
                agent[t] = bi
                anchor[t] = ba
            else:
                agent[t] = 0
                anchor[t] = -1
            best[t] = bd


cdef inline void _h(double X0, double X1, double D0, double D1, double xa0, double xa1, double xb0,
                    double xb1, double oa, double ob, double t, double* val, double* dv) noexcept nogil:
    cdef double q0 = X0 + t * D0, q1 = X1 + t * D1
    cdef double va0 = q0 - xa0, va1 = q1 - xa1, vb0 = q0 - xb0, vb1 = q1 - xb1
    cdef double la = hypot(va0, va1), lb = hypot(vb0, vb1)
    val[0] = ((la + oa) - lb) - ob
    cdef double da = (va0 * D0 + va1 * D1) / (la if la > 1e-300 else 1e-300)
    cdef double db = (vb0 * D0 + vb1 * D1) / (lb if lb > 1e-300 else 1e-300)
    dv[0] = da - db


def roots(const double[:, ::1] X, const double[:, ::1] D, const double[:, ::1] xa, const double[:, ::1] xb,
          const double[::1] oa, const double[::1] ob, double[::1] out):
    """r* on each ray X + r D (R, 2) where |q − xa| + oa = |q − xb| + ob with h(0) ≤ 0 ≤ h(1)
    (NaN if none) into ``out`` (R,): the non-shadow branch of :func:`maacc_mj.geodesic._roots`."""
    cdef Py_ssize_t R = X.shape[0], i, kk, it
    cdef double c, wv0, wv1, al, be, c4, qa_, qb_, qc_, disc, sq, t, v, dv, tn, h0, h1, vk, bestv, best, scl
    cdef double cands[3]
    cdef double X0, X1, D0, D1, a0, a1, b0, b1, o_a, o_b
    cdef bint inb
    with nogil:
        for i in range(R):
            X0 = X[i, 0]
            X1 = X[i, 1]
            D0 = D[i, 0]
            D1 = D[i, 1]
            a0 = xa[i, 0]
            a1 = xa[i, 1]
            b0 = xb[i, 0]
            b1 = xb[i, 1]
            o_a = oa[i]
            o_b = ob[i]
            c = o_b - o_a
            wv0 = X0 - b0
            wv1 = X1 - b1
            al = (2.0 * (X0 * (b0 - a0) + X1 * (b1 - a1)) + (a0 * a0 + a1 * a1) - (b0 * b0 + b1 * b1)) - c * c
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
            best = NAN
            bestv = INFINITY
            for kk in range(3):
                vk = cands[kk]
                if not isfinite(vk):
                    vk = NAN
                inb = (vk >= -1e-9) and (vk <= 1 + 1e-9)
                if vk != vk:
                    vk = 0.5
                if vk < 0.0:
                    vk = 0.0
                elif vk > 1.0:
                    vk = 1.0
                _h(X0, X1, D0, D1, a0, a1, b0, b1, o_a, o_b, vk, &v, &dv)
                v = fabs(v) if inb else INFINITY
                if v < bestv:
                    best = vk
                    bestv = v
            _h(X0, X1, D0, D1, a0, a1, b0, b1, o_a, o_b, 0.0, &h0, &dv)
            _h(X0, X1, D0, D1, a0, a1, b0, b1, o_a, o_b, 1.0, &h1, &dv)
            t = 0.5 if best != best else best
            for it in range(2):
                _h(X0, X1, D0, D1, a0, a1, b0, b1, o_a, o_b, t, &v, &dv)
                tn = t - v / dv
                if isfinite(tn) and fabs(tn - t) < 1e-3:
                    t = tn
            _h(X0, X1, D0, D1, a0, a1, b0, b1, o_a, o_b, t, &v, &dv)
            scl = hypot(D0, D1)
            if (h0 <= 0) and (h1 >= 0) and (fabs(v) <= 1e-9 * (scl if scl > 1e-300 else 1e-300)) \
                    and (t >= 0) and (t <= 1):
                out[i] = t
            else:
                out[i] = NAN
