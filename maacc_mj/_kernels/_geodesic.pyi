import numpy as np

def nearest_labels(Q: np.ndarray, P: np.ndarray, D: np.ndarray, C: np.ndarray,
                   a_src: np.ndarray, a_start: np.ndarray, a_full: np.ndarray, a_lo: np.ndarray,
                   a_size: np.ndarray, a_rel: np.ndarray, a_hits: np.ndarray,
                   c_src: np.ndarray, c_start: np.ndarray, c_full: np.ndarray, c_lo: np.ndarray,
                   c_size: np.ndarray, c_rel: np.ndarray, c_hits: np.ndarray,
                   tol: float, agent: np.ndarray, anchor: np.ndarray, best: np.ndarray,
                   de: np.ndarray, done: np.ndarray, eq: np.ndarray) -> None: ...
def roots(X: np.ndarray, D: np.ndarray, xa: np.ndarray, xb: np.ndarray, oa: np.ndarray, ob: np.ndarray,
          out: np.ndarray) -> None: ...
