"""Print the OpenBLAS kernel (core type) NumPy uses on this machine, e.g. ``SkylakeX``."""
import numpy  # noqa: F401  (loads NumPy's OpenBLAS)
from threadpoolctl import threadpool_info

print(next((i.get("architecture") or "unknown" for i in threadpool_info() if i.get("internal_api") == "openblas"),
           "none"))
