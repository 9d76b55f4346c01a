"""Water and air that vary: current fields in space and time, wind and its gusts (MuJoCo-free).

The ``[environment]`` section (:class:`maacc_mj.scenario.EnvironmentSpec`) builds one
:class:`CurrentField` and one :class:`Wind`; vehicle models that feel them (``otter``) query
them at every boat's position every physics step. docs/vehicles.md gives every formula.

Current, world frame, m/s, at a point p and time t:

    V_c(p, t) = U(t) + s(t) · F(p, t)
    U(t) = current + current_amplitude · sin(2π t / current_period + current_phase)   (as before)
    s(t) = tide[0] + tide[1] · sin(2π t / current_period + current_phase)

with F one of (d̂ = (cos θ, sin θ), θ = ``direction``, n̂ = (−sin θ, cos θ), q = p − ``center``):

* ``uniform``: F = 0 (only U: the old uniform current, carried by MuJoCo's ``opt.wind``);
* ``shear``: F = (speed + shear_rate · q·n̂) d̂ — a stream along d̂ whose speed grows across it;
* ``vortex``: a Rankine vortex, counter-clockwise for speed > 0: tangential speed
  speed · ρ/R inside ρ = |q| ≤ R (``radius``), speed · R/ρ outside;
* ``channel``: F = speed · max(0, 1 − (2 q·n̂ / width)²) d̂ — a parabolic jet of ``width``
  along d̂ through ``center``, slack water outside it;
* ``current_field = "file.npz"``: F(p, t) from a grid (:class:`GridField`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["CurrentField", "GridField", "Wind", "Windage", "OTTER_WINDAGE", "FieldError",
           "davenport_psd", "wind_force", "AIR_DENSITY"]

#: air density (kg/m³), Fossen 2021 §10.1 at 20 °C
AIR_DENSITY = 1.226


class FieldError(ValueError):
    """A current field that cannot be used (names the file or key)."""


# ----------------------------------------------------------------------------- grids
@dataclass(frozen=True)
class GridField:
    """u, v on a rectilinear grid: bilinear in space, linear in time (held beyond the ends).

    ``x`` (nx,), ``y`` (ny,) strictly increasing, optional ``t`` (nt,); ``u``, ``v`` (ny, nx)
    or (nt, ny, nx). NaN marks land (zero current there). Outside the grid the current is
    zero (``outside = "zero"``) or an error (``"error"``)."""

    x: np.ndarray
    y: np.ndarray
    t: np.ndarray | None
    u: np.ndarray  # (nt, ny, nx), NaN → 0
    v: np.ndarray
    land: np.ndarray  # (ny, nx) bool: NaN in every frame
    outside: str = "zero"
    source: str = "<grid>"

    @classmethod
    def load(cls, path: str | Path, outside: str = "zero", source: str | None = None) -> "GridField":
        path = Path(path)
        name = source or str(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                arrays = {k: np.asarray(z[k], float) for k in z.files}
        except FileNotFoundError:
            raise FieldError(f"{name}: no such file") from None
        except Exception as exc:  # noqa: BLE001 - any unreadable file is one message
            raise FieldError(f"{name}: cannot read as .npz ({exc})") from None
        return cls.from_arrays(arrays, outside=outside, source=name)

    @classmethod
    def from_arrays(cls, a: dict[str, np.ndarray], outside: str = "zero", source: str = "<grid>") -> "GridField":
        for k in ("x", "y", "u", "v"):
            if k not in a:
                raise FieldError(f"{source}: array {k!r} is missing (needs x, y, u, v; t optional)")
        x, y = np.asarray(a["x"], float), np.asarray(a["y"], float)
        t = np.asarray(a["t"], float) if "t" in a else None
        for k, g in (("x", x), ("y", y), ("t", t)):
            if g is None:
                continue
            if g.ndim != 1 or len(g) < 2:
                raise FieldError(f"{source}: {k} must be a 1-D array of at least 2 values, got shape {g.shape}")
            if not np.all(np.isfinite(g)):
                raise FieldError(f"{source}: {k} has NaN or infinite values")
            bad = np.nonzero(np.diff(g) <= 0)[0]
            if len(bad):
                raise FieldError(f"{source}: {k} is not strictly increasing ({k}[{bad[0]}] = {g[bad[0]]:g}, "
                                 f"{k}[{bad[0] + 1}] = {g[bad[0] + 1]:g})")
        u, v = np.asarray(a["u"], float), np.asarray(a["v"], float)
        want = (len(y), len(x)) if t is None else (len(t), len(y), len(x))
        for k, g in (("u", u), ("v", v)):
            if g.shape != want:
                raise FieldError(f"{source}: {k} has shape {g.shape}, expected {want} "
                                 f"({'(ny, nx)' if t is None else '(nt, ny, nx)'})")
            if np.any(np.isinf(g)):
                raise FieldError(f"{source}: {k} has infinite values")
        if t is None:
            u, v = u[None], v[None]
        if not np.array_equal(np.isnan(u), np.isnan(v)):
            raise FieldError(f"{source}: u and v mark different points as land (NaN)")
        land = np.isnan(u).all(axis=0)
        partial = np.isnan(u).any(axis=0) & ~land
        if partial.any():
            j, i = np.argwhere(partial)[0]
            raise FieldError(f"{source}: the point ({x[i]:g}, {y[j]:g}) is land (NaN) in some frames only")
        if outside not in ("zero", "error"):
            raise FieldError(f"{source}: outside must be 'zero' or 'error', got {outside!r}")
        return cls(x=x, y=y, t=t, u=np.nan_to_num(u), v=np.nan_to_num(v), land=land, outside=outside,
                   source=source)

    @property
    def steady(self) -> bool:
        return self.t is None

    def max_speed(self) -> float:
        return float(np.sqrt(self.u ** 2 + self.v ** 2).max())

    def covers(self, points: np.ndarray) -> np.ndarray:
        p = np.asarray(points, float)
        return ((p[..., 0] >= self.x[0]) & (p[..., 0] <= self.x[-1])
                & (p[..., 1] >= self.y[0]) & (p[..., 1] <= self.y[-1]))

    def _frames(self, t: float) -> tuple[int, int, float]:
        if self.t is None:
            return 0, 0, 0.0
        k = int(np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.t) - 2))
        w = float(np.clip((t - self.t[k]) / (self.t[k + 1] - self.t[k]), 0.0, 1.0))
        return k, k + 1, w

    def at(self, p: np.ndarray, t: float) -> np.ndarray:
        """(…, 2) current at points ``p`` (…, 2) at time ``t`` (a float)."""
        p = np.asarray(p, float)
        px, py = p[..., 0], p[..., 1]
        inside = self.covers(p)
        if self.outside == "error" and not np.all(inside):
            q = p.reshape(-1, 2)[~inside.ravel()][0]
            raise FieldError(f"{self.source}: the current is asked at ({q[0]:.3f}, {q[1]:.3f}) m, t = {t:.2f} s, "
                             f"outside the grid x [{self.x[0]:g}, {self.x[-1]:g}], y [{self.y[0]:g}, {self.y[-1]:g}] "
                             f"(outside = \"error\")")
        i = np.clip(np.searchsorted(self.x, px, side="right") - 1, 0, len(self.x) - 2)
        j = np.clip(np.searchsorted(self.y, py, side="right") - 1, 0, len(self.y) - 2)
        fx = np.clip((px - self.x[i]) / (self.x[i + 1] - self.x[i]), 0.0, 1.0)
        fy = np.clip((py - self.y[j]) / (self.y[j + 1] - self.y[j]), 0.0, 1.0)
        k0, k1, w = self._frames(t)
        out = np.empty((*px.shape, 2))
        for c, g in enumerate((self.u, self.v)):
            val = 0.0
            for k, wk in ((k0, 1.0 - w), (k1, w)):
                if wk == 0.0:
                    continue
                G = g[k]
                val = val + wk * ((1 - fy) * ((1 - fx) * G[j, i] + fx * G[j, i + 1])
                                  + fy * ((1 - fx) * G[j + 1, i] + fx * G[j + 1, i + 1]))
            out[..., c] = np.where(inside, val, 0.0)
        return out


# ----------------------------------------------------------------------------- the current
@dataclass(frozen=True)
class CurrentField:
    """V_c(p, t) = U(t) + s(t) F(p, t) (module docstring)."""

    kind: str = "uniform"
    current: tuple[float, float] = (0.0, 0.0)
    current_amplitude: tuple[float, float] = (0.0, 0.0)
    current_period: float = 44712.0
    current_phase: float = 0.0  # deg
    tide: tuple[float, float] = (1.0, 0.0)
    speed: float = 0.0
    direction: float = 0.0  # deg
    center: tuple[float, float] = (0.0, 0.0)
    radius: float = 1.0
    width: float = 1.0
    shear_rate: float = 0.0
    grid: GridField | None = None

    @property
    def uniform(self) -> bool:
        """True when V_c does not depend on position (the old ``opt.wind`` path)."""
        return self.kind == "uniform" and self.grid is None

    @property
    def steady(self) -> bool:
        tidal = self.current_amplitude != (0.0, 0.0) or (not self.uniform and self.tide[1] != 0.0)
        return not tidal and (self.grid is None or self.grid.steady)

    def _omega_phase(self) -> tuple[float, float]:
        return 2.0 * math.pi / self.current_period, math.radians(self.current_phase)

    def uniform_at(self, t: Any) -> np.ndarray:
        """U(t), (2,) or (*t.shape, 2)."""
        t = np.asarray(t, float)
        v = np.broadcast_to(np.array(self.current, float), (*t.shape, 2)).copy()
        if self.current_amplitude != (0.0, 0.0):
            w, ph = self._omega_phase()
            v += np.multiply.outer(np.sin(w * t + ph), self.current_amplitude)
        return v

    def scale(self, t: Any) -> Any:
        """s(t), the tide's factor on the spatial part."""
        if self.tide[1] == 0.0:
            return np.broadcast_to(self.tide[0], np.shape(t)) * 1.0
        w, ph = self._omega_phase()
        return self.tide[0] + self.tide[1] * np.sin(w * np.asarray(t, float) + ph)

    def spatial(self, p: np.ndarray, t: float = 0.0) -> np.ndarray:
        """F(p, t) (…, 2), without the tide's factor."""
        p = np.asarray(p, float)
        if self.grid is not None:
            return self.grid.at(p, t)
        if self.kind == "uniform":
            return np.zeros(p.shape)
        th = math.radians(self.direction)
        d = np.array([math.cos(th), math.sin(th)])
        nrm = np.array([-d[1], d[0]])
        q = p - np.asarray(self.center, float)
        if self.kind == "shear":
            return np.multiply.outer(self.speed + self.shear_rate * (q @ nrm), d)
        if self.kind == "channel":
            s = q @ nrm
            return np.multiply.outer(self.speed * np.maximum(0.0, 1.0 - (2.0 * s / self.width) ** 2), d)
        if self.kind == "vortex":
            rho = np.hypot(q[..., 0], q[..., 1])
            R = self.radius
            # tangential speed / ρ: speed/R inside, speed R/ρ² outside (Rankine)
            k = np.where(rho <= R, self.speed / R, self.speed * R / np.maximum(rho, R) ** 2)
            return np.stack([-k * q[..., 1], k * q[..., 0]], axis=-1)
        raise FieldError(f"unknown current kind {self.kind!r} (uniform, shear, vortex, channel)")

    def at(self, p: np.ndarray, t: float) -> np.ndarray:
        """V_c at points ``p`` (…, 2) and time ``t`` (a float), m/s."""
        p = np.asarray(p, float)
        v = self.uniform_at(t) + np.zeros(p.shape)
        if not self.uniform:
            v = v + float(self.scale(t)) * self.spatial(p, t)
        return v

    def max_speed(self, points: np.ndarray | None = None) -> float:
        """An upper bound of |V_c| over the grid's nodes (file), the given points, and time."""
        u = float(np.hypot(*self.current) + np.hypot(*self.current_amplitude))
        if self.uniform:
            return u
        s = abs(self.tide[0]) + abs(self.tide[1])
        if self.grid is not None:
            return u + s * self.grid.max_speed()
        if self.kind in ("vortex", "channel"):  # the speed at the radius / on the centre line
            return u + s * abs(self.speed)
        if points is None:
            return math.inf
        f = self.spatial(np.asarray(points, float))
        return u + s * float(np.hypot(f[..., 0], f[..., 1]).max())


# ----------------------------------------------------------------------------- wind
@dataclass(frozen=True)
class Windage:
    """Above-water projected areas and Fossen's (2021, §10.1; symmetric-hull approximation) wind
    coefficients of a hull: C_X = −c_x cos γ, C_Y = c_y sin γ, C_N = c_n sin 2γ, γ the wind's
    angle of attack (0: from ahead)."""

    A_F: float   # frontal projected area, m²
    A_L: float   # lateral projected area, m²
    L_oa: float  # length overall, m
    c_x: float
    c_y: float
    c_n: float
    rho_a: float = AIR_DENSITY


#: the Otter (2.0 m × 1.08 m, pontoons 0.2 m out of the water, deck box and mast): docs/vehicles.md
OTTER_WINDAGE = Windage(A_F=0.30, A_L=0.73, L_oa=2.0, c_x=0.70, c_y=0.80, c_n=0.10)


def wind_force(w: Windage, air_rel_body: np.ndarray) -> np.ndarray:
    """(…, 3) body-frame wind force and moment (X, Y, N), z up, y to port, for the air's
    velocity relative to the hull in the body frame ``air_rel_body`` (…, 2): complex or
    pairs. In Fossen's NED notation u_rw = u − u_w, v_rw = v − v_w, γ = −atan2(v_rw, u_rw);
    here the same with y and N mirrored: γ = atan2(−a_y, −a_x) with a = air relative to hull."""
    a = np.asarray(air_rel_body)
    if np.iscomplexobj(a):
        ax, ay = a.real, a.imag
    else:
        ax, ay = a[..., 0], a[..., 1]
    V2 = ax * ax + ay * ay
    # γ in Fossen's frame (NED: y starboard) from the relative wind u_rw = −a_x, v_rw = +a_y (mirror)
    gam = -np.arctan2(ay, -ax)
    q = 0.5 * w.rho_a * V2
    X = q * (-w.c_x * np.cos(gam)) * w.A_F
    Y_ned = q * (w.c_y * np.sin(gam)) * w.A_L
    N_ned = q * (w.c_n * np.sin(2 * gam)) * w.A_L * w.L_oa
    return np.stack([X, -Y_ned, -N_ned], axis=-1)


def davenport_psd(f: np.ndarray, U10: float, kappa: float) -> np.ndarray:
    """Davenport's (1961) gust spectrum S(f) (m²/s² per Hz) of the along-wind speed at mean
    speed U10 (m/s at 10 m), surface drag coefficient κ: f S / (κ U10²) = 4 x² / (1 + x²)^(4/3),
    x = 1200 f / U10. Its variance is 6 κ U10²."""
    f = np.asarray(f, float)
    x = 1200.0 * f / U10
    return 4.0 * kappa * U10 ** 2 * x ** 2 / (f * (1.0 + x ** 2) ** (4.0 / 3.0))


@dataclass(frozen=True)
class Wind:
    """Uniform wind W(t) = (|W̄| + g(t)) Ŵ (m/s at 10 m), g a sum of ``components`` cosines
    sampling Davenport's spectrum on a log grid of frequencies in [f_min, f_max], random phases
    from ``seed`` (deterministic in t: snapshots and restores need no generator state)."""

    mean: tuple[float, float] = (0.0, 0.0)
    kappa: float = 0.0
    seed: int = 0
    components: int = 200
    f_min: float = 1.0 / 1800.0
    f_max: float = 1.0

    @property
    def on(self) -> bool:
        return self.mean != (0.0, 0.0)

    @property
    def steady(self) -> bool:
        return self.kappa == 0.0

    def _spectrum(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        U = float(np.hypot(*self.mean))
        edges = np.geomspace(self.f_min, self.f_max, self.components + 1)
        f = np.sqrt(edges[:-1] * edges[1:])
        amp = np.sqrt(2.0 * davenport_psd(f, U, self.kappa) * np.diff(edges))
        phase = np.random.default_rng(self.seed).uniform(0.0, 2 * np.pi, self.components)
        return f, amp, phase

    def gust(self, t: Any) -> np.ndarray:
        """g(t), m/s (0 when steady)."""
        t = np.asarray(t, float)
        if self.steady or not self.on:
            return np.zeros(t.shape)
        f, amp, ph = self._cached()
        return np.cos(np.multiply.outer(t, 2 * np.pi * f) + ph) @ amp

    def _cached(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = self.__dict__.get("_spec")
        if c is None:
            c = self._spectrum()
            object.__setattr__(self, "_spec", c)
        return c

    def at(self, t: Any) -> np.ndarray:
        """W(t), (2,) or (*t.shape, 2), m/s."""
        t = np.asarray(t, float)
        m = np.array(self.mean, float)
        U = float(np.hypot(*m))
        if U == 0.0:
            return np.zeros((*t.shape, 2))
        return np.multiply.outer(U + self.gust(t), m / U)

    def gust_std(self) -> float:
        """The sampled spectrum's standard deviation (m/s)."""
        if self.steady or not self.on:
            return 0.0
        return float(np.sqrt(0.5 * np.sum(self._cached()[1] ** 2)))
