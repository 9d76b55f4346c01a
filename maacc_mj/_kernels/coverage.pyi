import numpy as np

def integrate(
    V: np.ndarray, labels: np.ndarray, size: np.ndarray, start: np.ndarray, p: np.ndarray,
    phi0: float, bx: float, by: float, tp: np.ndarray, tv: np.ndarray,
    cutoff: float, skip_reach: float, mu: float, lam: float, few_targets: int,
    fixed: bool, h_tri: float, o_tri: int, h_edge: float, o_edge: int,
    breaks: np.ndarray, reach_of: np.ndarray, order_of: np.ndarray,
    seg_reach: np.ndarray, seg_orders: np.ndarray,
    far: float, near: float, reach_base: float,
    glx: np.ndarray, glw: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int, int]: ...

def cells_all_pairs(p: np.ndarray, W: np.ndarray, tol2: float,
                    boundary: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[float, int, int]]: ...

def exp_values(x: np.ndarray) -> np.ndarray: ...

def cells_delaunay(p: np.ndarray, simplices: np.ndarray, neighbors: np.ndarray, nptr: np.ndarray,
                   nidx: np.ndarray, W: np.ndarray, A: np.ndarray, bh: np.ndarray, margin: float, tol2: float,
                   boundary: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[float, int, int]]: ...
