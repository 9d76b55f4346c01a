"""Signatures of maacc_mj/_kernels/_geodesic.pyx (see its docstrings)."""
import numpy as np

def nearest_labels(Q: np.ndarray, P: np.ndarray, D: np.ndarray, C: np.ndarray,
                   a_src: np.ndarray, a_start: np.ndarray, a_full: np.ndarray, a_lo: np.ndarray,
                   a_size: np.ndarray, a_rel: np.ndarray, a_hits: np.ndarray,
                   c_src: np.ndarray, c_start: np.ndarray, c_full: np.ndarray, c_lo: np.ndarray,
                   c_size: np.ndarray, c_rel: np.ndarray, c_hits: np.ndarray,
                   tol: float, agent: np.ndarray, anchor: np.ndarray, best: np.ndarray,
                   de: np.ndarray, done: np.ndarray, eq: np.ndarray) -> None: ...
def element_roots(X: np.ndarray, D: np.ndarray, shadow: np.ndarray, xa: np.ndarray, xb: np.ndarray,
                  oa: np.ndarray, ob: np.ndarray, out: np.ndarray) -> None: ...
def rays_ok(tri: np.ndarray, order: np.ndarray, shadow: np.ndarray, xa: np.ndarray, xb: np.ndarray,
            oa: np.ndarray, ob: np.ndarray, ga: np.ndarray, go: np.ndarray, svals: np.ndarray, slen: np.ndarray,
            P: np.ndarray, D: np.ndarray, C: np.ndarray,
            a_src: np.ndarray, a_start: np.ndarray, a_full: np.ndarray, a_lo: np.ndarray,
            a_size: np.ndarray, a_rel: np.ndarray, a_hits: np.ndarray,
            c_src: np.ndarray, c_start: np.ndarray, c_full: np.ndarray, c_lo: np.ndarray,
            c_size: np.ndarray, c_rel: np.ndarray, c_hits: np.ndarray, tol: float, dtol: float,
            de: np.ndarray, done: np.ndarray, eq: np.ndarray, out: np.ndarray) -> None: ...
def fan_errors(tri: np.ndarray, order: np.ndarray, shadow: np.ndarray, xa: np.ndarray, xb: np.ndarray,
               oa: np.ndarray, ob: np.ndarray, gx: np.ndarray, gw: np.ndarray, out: np.ndarray) -> None: ...
def geodesic_du(Q: np.ndarray, ii: np.ndarray, aa: np.ndarray, P: np.ndarray, C: np.ndarray, off: np.ndarray,
                hop_u: np.ndarray, du: np.ndarray, d2: np.ndarray) -> None: ...
def accumulate(W: np.ndarray, phi: np.ndarray, dphi: np.ndarray, lf: np.ndarray, du: np.ndarray,
               ii: np.ndarray, out: np.ndarray) -> None: ...
def boundary_points(tri: np.ndarray, elems: np.ndarray, gstart: np.ndarray, gorder: np.ndarray,
                    shadow: np.ndarray, xa: np.ndarray, xb: np.ndarray, oa: np.ndarray, ob: np.ndarray,
                    bA: np.ndarray, bB: np.ndarray, gx: np.ndarray, gw: np.ndarray, rs: np.ndarray,
                    Q: np.ndarray, W: np.ndarray, qi: np.ndarray, qa: np.ndarray) -> bool: ...
def classify(tri: np.ndarray, vc: np.ndarray, size: np.ndarray, hq: np.ndarray, order: np.ndarray,
             ci: np.ndarray, ca: np.ndarray, code: np.ndarray, spacing: np.ndarray, hcheck: float, hmin: float,
             off: np.ndarray, pred: np.ndarray, svals: np.ndarray, slen: np.ndarray,
             P: np.ndarray, D: np.ndarray, C: np.ndarray,
             a_src: np.ndarray, a_start: np.ndarray, a_full: np.ndarray, a_lo: np.ndarray,
             a_size: np.ndarray, a_rel: np.ndarray, a_hits: np.ndarray,
             c_src: np.ndarray, c_start: np.ndarray, c_full: np.ndarray, c_lo: np.ndarray,
             c_size: np.ndarray, c_rel: np.ndarray, c_hits: np.ndarray, tol: float, dtol: float,
             de: np.ndarray, done: np.ndarray, eq: np.ndarray, status: np.ndarray, rolled: np.ndarray,
             A: np.ndarray, B: np.ndarray, shadow: np.ndarray) -> None: ...
def split4(tri: np.ndarray, vc: np.ndarray, out: np.ndarray, ovc: np.ndarray) -> None: ...
def duffy(tri: np.ndarray, o: int, gx: np.ndarray, gw: np.ndarray, Q: np.ndarray, W: np.ndarray) -> None: ...
def duffy_var(tri: np.ndarray, order: np.ndarray, gx: np.ndarray, gw: np.ndarray, Q: np.ndarray,
              W: np.ndarray) -> None: ...
def ray_hits(sx: float, sy: float, dirs: np.ndarray, E: np.ndarray, keep: np.ndarray, tol: float,
             out: np.ndarray) -> None: ...
def check_labels(tri: np.ndarray, nudge: float, P: np.ndarray, D: np.ndarray, C: np.ndarray,
                 a_src: np.ndarray, a_start: np.ndarray, a_full: np.ndarray, a_lo: np.ndarray,
                 a_size: np.ndarray, a_rel: np.ndarray, a_hits: np.ndarray,
                 c_src: np.ndarray, c_start: np.ndarray, c_full: np.ndarray, c_lo: np.ndarray,
                 c_size: np.ndarray, c_rel: np.ndarray, c_hits: np.ndarray, tol: float,
                 de: np.ndarray, done: np.ndarray, eq: np.ndarray, ci: np.ndarray, ca: np.ndarray,
                 code: np.ndarray) -> None: ...
