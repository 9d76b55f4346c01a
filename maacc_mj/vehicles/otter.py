"""The Otter USV in MuJoCo: Fossen's planar model, MuJoCo's fluid forces, a measured remainder.

Reference: T. I. Fossen, *Handbook of Marine Craft Hydrodynamics and Motion Control*, 2nd ed.
(Wiley 2021), and its public Python model of the Maritime Robotics Otter (``otter.py``,
PythonVehicleSimulator), reduced to surge u, sway v and yaw rate r (body frame, origin at
Fossen's CO, mid-length; here z up, y to port):

    M ν̇_r + C(ν_r) ν_r + D(ν_r) ν_r = τ,   ν_r = ν − R(ψ)ᵀ V_c,
    M = M_RB + M_A,  C = C_RB + C_A (Munk moment included),
    D ν_r = (X_u u_r, Y_v v_r, N_r r + N_rr |r| r) + strip-theory cross-flow drag,
    τ = (T_p + T_s, 0, l (T_s − T_p)),  T = k n|n|,  ṅ = (n_cmd − n) / T_n.

How each term is realised (docs/vehicles.md lists the measured error of each):

* **Rigid body** (MuJoCo): mass m + X_u̇ (the surge added mass moves with the hull), the
  centre of gravity at m x_g / (m + X_u̇), yaw inertia I_z + N_ṙ about the origin. So M's
  surge, yaw and sway–yaw terms are exact and C_RB comes from MuJoCo's own dynamics.
* **Added-mass Coriolis and Munk moment** (MuJoCo fluid model): two ellipsoids, one per
  pontoon, whose virtual mass (set after compiling, ``model.geom_fluid``) is the sway added
  mass not already in the rigid body, Y_v̇ − X_u̇. MuJoCo's added-mass forces
  (ρ v_A) × ω, (ρ v_A) × v are exactly −C_A(ν_r) ν_r of the remaining mass; the current is
  ``opt.wind`` (the world sets it), so they see ν_r.
* **Linear surge and yaw damping, quadratic yaw damping** (MuJoCo fluid model): Stokes
  viscosity β with the ellipsoids' size chosen so that the two give X_u in surge and N_r in
  yaw (the surge drag at the pontoons' ±l offsets included); the angular-drag coefficient
  gives N_rr. These too see the current.
* **What MuJoCo cannot express** (per physics step, :meth:`Otter.substep`, between
  ``mj_step1`` and ``mj_step2`` as ``qfrc_applied``): the rest of the sway damping
  (Y_v − X_u) v_r (MuJoCo's linear drag is isotropic), the strip-theory cross-flow drag, and
  the sway added inertia (MuJoCo's fluid model has no acceleration term; the force is
  computed from the forces of the current state with the Sherman–Morrison identity, exactly,
  without lagging the acceleration).
* **Propellers** (MuJoCo actuators): the activation is the shaft speed (``filterexact``: the
  first-order shaft lag T_n, exact), the control its command (limits = Fossen's shaft-speed
  limits), and the gain is set to k|n| at every step so the actuator force is Fossen's thrust
  k n|n|. It acts on the yaw hinge with gear ∓l (the moment, exactly); its push along the
  hull, whose world direction turns with the heading, is added per step with the remainder
  (a site transmission at (−1, ±l) is the same force but costs a full-width Jacobian per
  propeller: half of a 100-boat step).

Integrator: Euler (semi-implicit), no joint damping; other bodies (walls, targets) have no
fluid interaction (walls belong to the world body, the targets' mocap bodies are massless).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from ..environment import OTTER_WINDAGE, Windage, wind_force
from ..palette import agent_color
from ..schema import key
from .autopilot import AutopilotGains, AutopilotHull, AutopilotState, CurrentObserver, autopilot, observe_current, ssa
from .base import VehicleModel, register_vehicle

if TYPE_CHECKING:
    import mujoco

    from ..world import StepArrays, World

G = 9.81

#: ``current_feedforward`` values: the autopilot's own estimate, the true current (oracle), none
FEEDFORWARD_MODES = ("estimated", "true", "off")

__all__ = ["OtterHull", "OtterParams", "Otter", "OTTER"]


@dataclass(frozen=True)
class OtterHull:
    """Fossen's Otter (2021) in SI units, and the planar model's coefficients."""

    m_hull: float = 55.0
    m_payload: float = 25.0
    x_hull: float = 0.2         # hull CG ahead of the origin, m
    x_payload: float = 0.05     # payload ahead of the origin, m
    length: float = 2.0
    pontoon_beam: float = 0.25
    lever: float = 0.395        # pontoon centres / propellers from the centre line, m
    prop_x: float = -1.0        # propellers' position along the hull, m
    block_coef: float = 0.4
    rho: float = 1025.0
    rho_crossflow: float = 1026.0  # Fossen's cross-flow routine's water density
    T_sway: float = 1.0
    T_yaw: float = 1.0
    U_max: float = 6 * 0.5144   # 6 kn at full thrust
    shaft_lag: float = 0.1      # s
    k_pos: float = 0.02216 / 2  # N/(rad/s)², one propeller, ahead
    k_neg: float = 0.01289 / 2  # astern
    #: Hoerner's 2-D cross-flow coefficient at B/(2T) ≈ 0.641 (Fossen's digitised curve,
    #: interpolated between (0.5585, 1.0836) and (0.6464, 0.9986))
    Cd_2D: float = 1.00418
    crossflow_strips: int = 20

    @property
    def mass(self) -> float:
        return self.m_hull + self.m_payload

    @property
    def xg(self) -> float:
        return (self.m_hull * self.x_hull + self.m_payload * self.x_payload) / self.mass

    @property
    def Ig(self) -> float:
        """Yaw inertia about the CG as Fossen forms it (R66 = L/4 for the hull, point payload)."""
        return self.m_hull * (self.length / 4) ** 2 + self.m_hull * self.xg ** 2 + self.m_payload * self.x_payload ** 2

    @property
    def Iz(self) -> float:
        """Rigid-body yaw inertia about the origin."""
        return self.Ig + self.mass * self.xg ** 2

    @property
    def added_mass(self) -> tuple[float, float, float]:
        """(−X_u̇, −Y_v̇, −N_ṙ) = (0.1 m_hull, 1.5 m_hull, 1.7 I_g)."""
        return 0.1 * self.m_hull, 1.5 * self.m_hull, 1.7 * self.Ig

    @property
    def M(self) -> np.ndarray:
        """3×3 mass matrix (rigid body + added), z-up body frame (its sway–yaw term is m x_g)."""
        Xa, Ya, Na = self.added_mass
        mx = self.mass * self.xg
        return np.array([[self.mass + Xa, 0, 0], [0, self.mass + Ya, mx], [0, mx, self.Iz + Na]])

    @property
    def X_u(self) -> float:
        return 24.4 * G / self.U_max

    @property
    def Y_v(self) -> float:
        return self.M[1, 1] / self.T_sway

    @property
    def N_r(self) -> float:
        return self.M[2, 2] / self.T_yaw

    @property
    def N_rr(self) -> float:
        return 10.0 * self.N_r

    @property
    def draft(self) -> float:
        return self.mass / self.rho / (2 * self.block_coef * self.pontoon_beam * self.length)

    @property
    def thrust_max(self) -> float:
        return 0.5 * 24.4 * G

    @property
    def thrust_min(self) -> float:
        return -0.5 * 13.6 * G

    @property
    def shaft_max(self) -> float:
        return math.sqrt(self.thrust_max / self.k_pos)

    @property
    def shaft_min(self) -> float:
        return -math.sqrt(-self.thrust_min / self.k_neg)

    @cached_property
    def strips(self) -> tuple[np.ndarray, float]:
        """Cross-flow strips: positions x_j (Fossen's L/20 grid from −L/2 to L/2, both ends
        included) and the coefficient ½ ρ T C_d dx of |v + x r|(v + x r)."""
        n = self.crossflow_strips
        dx = self.length / n
        x = -self.length / 2 + dx * np.arange(n + 1)
        return x, 0.5 * self.rho_crossflow * self.draft * self.Cd_2D * dx

    def crossflow(self, v_r: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cross-flow drag (Y, N) for body sway velocities ``v_r`` and yaw rates ``r`` (z up)."""
        x, k = self.strips
        w = np.add.outer(np.asarray(v_r, float), 0.0 * x) + np.multiply.outer(np.asarray(r, float), x)
        q = k * np.abs(w) * w
        return -q.sum(-1), -(q * x).sum(-1)

    @property
    def N_rr_crossflow(self) -> float:
        """The cross-flow drag's yaw moment for pure rotation: −N_rr,cf |r| r."""
        x, k = self.strips
        return float(k * np.sum(np.abs(x) ** 3))

    def thrust(self, n: np.ndarray) -> np.ndarray:
        """Propeller thrust k n|n| (k ahead / astern) for shaft speeds n (rad/s)."""
        n = np.asarray(n, float)
        return np.where(n > 0, self.k_pos, self.k_neg) * np.abs(n) * n

    def shaft_speed(self, T: np.ndarray) -> np.ndarray:
        """Shaft speed giving thrust T (clipped to the limits)."""
        T = np.clip(np.asarray(T, float), self.thrust_min, self.thrust_max)
        return np.sign(T) * np.sqrt(np.abs(T) / np.where(T > 0, self.k_pos, self.k_neg))

    # ------------------------------------------------------------------ MuJoCo mapping
    @cached_property
    def mujoco(self) -> "MujocoOtter":
        return MujocoOtter.from_hull(self)


@dataclass(frozen=True)
class MujocoOtter:
    """The Otter's numbers as MuJoCo takes them (see the module docstring for the mapping)."""

    body_mass: float       # m + X_u̇
    body_xg: float         # CG ahead of the origin, m
    body_inertia: float    # yaw inertia about the CG, kg m²
    yaw_inertia: float     # about the origin = I_z + N_ṙ
    sway_added: float      # Y_v̇ − X_u̇: the sway added mass the rigid body does not carry
    semiaxes: tuple[float, float, float]  # each pontoon's fluid ellipsoid, m
    viscosity: float       # Pa s (calibrated: X_u, N_r)
    density: float         # kg/m³
    angular_drag: float    # fluidcoef[2] (calibrated: N_rr)
    extra_sway_damping: float  # Y_v − X_u, applied per step

    @classmethod
    def from_hull(cls, h: OtterHull) -> "MujocoOtter":
        Xa, Ya, Na = h.added_mass
        m_b = h.mass + Xa
        xg_b = h.mass * h.xg / m_b
        I_o = h.Iz + Na
        # Stokes terms of MuJoCo's ellipsoid model, per geom: force 3πDβ v, torque πD³β ω,
        # D = 2/3 (a + b + c). Two pontoons at ±l: X_u = 6πDβ, N_r = 2πD³β + X_u l².
        D = math.sqrt(3.0 * (h.N_r / h.X_u - h.lever ** 2))
        b, c = h.pontoon_beam / 2, h.draft
        a = 1.5 * D - b - c
        beta = h.X_u / (6 * math.pi * D)
        # angular drag per geom ρ C_ang (8/15) π c max(a, b)⁴ r|r| (MuJoCo's I_z moment term)
        II_z = 8.0 / 15.0 * math.pi * c * max(a, b) ** 4
        return cls(body_mass=m_b, body_xg=xg_b, body_inertia=I_o - m_b * xg_b ** 2, yaw_inertia=I_o,
                   sway_added=Ya - Xa, semiaxes=(a, b, c), viscosity=beta, density=h.rho,
                   angular_drag=h.N_rr / (2 * h.rho * II_z), extra_sway_damping=h.Y_v - h.X_u)


OTTER = OtterHull()


@dataclass(frozen=True)
class OtterParams:
    """``[agents]`` keys of the Otter (the hull is Fossen's; these are its autopilot's)."""

    heading: float = key("number", 90.0, maximum=360.0,
                         doc="deg, every Otter's heading at t = 0 (counter-clockwise from +x)")
    autopilot_rate: float = key("number", 10.0, positive=True, doc="Hz, low-level control rate")
    heading_gain: float = key("number", 1.0, positive=True, doc="1/s, yaw-rate command per rad of heading error")
    max_yaw_rate: float = key("number", 17.0, positive=True, doc="deg/s, yaw-rate command limit")
    yaw_rate_gain: float = key("number", 150.0, nonneg=True, maximum=1e9, smallest=1e-9,
                              doc="N m s, yaw-rate feedback")
    surge_gain: float = key("number", 200.0, nonneg=True, maximum=1e9, smallest=1e-9,
                              doc="N s/m, surge-speed feedback")
    integral_gain: float = key("number", 0.2, nonneg=True, maximum=1e9, smallest=1e-9,
                              doc="1/s, ground-velocity integral")
    deadband: float = key("number", 0.05, nonneg=True, doc="m/s: slower commands hold the heading")
    reverse_speed: float = key("number", 0.3, nonneg=True,
                               doc="m/s: slower commands behind the boat are met going astern")
    turn_speed: float = key("number", 0.3, nonneg=True,
                            doc="m/s: below it the yaw-rate limit scales with the commanded speed")
    current_feedforward: str = key("string", "estimated", choices=FEEDFORWARD_MODES,
                                   doc="the autopilot's current: estimated from GNSS and the hull model, "
                                       "true (an oracle, for studies) or off (integral action only); "
                                       "true/false as booleans mean \"true\"/\"off\"")
    current_filter: float = key("number", 2.0, positive=True, doc="s, the current estimate's low-pass time constant")
    hold_speed: float = key("number", 0.1, nonneg=True,
                            doc="m/s: slower over ground counts as holding station (energy accounting)")

    @staticmethod
    def upgrade(table: Any) -> dict[str, Any]:
        """``current_feedforward`` used to be a boolean: true → "true", false → "off"."""
        out = dict(table)
        v = out.get("current_feedforward")
        if isinstance(v, bool):
            out["current_feedforward"] = "true" if v else "off"
        return out

    def gains(self) -> AutopilotGains:
        return AutopilotGains(heading_gain=self.heading_gain, max_yaw_rate=math.radians(self.max_yaw_rate),
                              yaw_rate_gain=self.yaw_rate_gain, surge_gain=self.surge_gain,
                              integral_gain=self.integral_gain, deadband=self.deadband,
                              reverse_speed=self.reverse_speed, turn_speed=self.turn_speed,
                              current_feedforward=self.current_feedforward != "off")


@dataclass(frozen=True)
class _StepConstants:
    a: float       # sway added mass missing from the rigid body
    dY: float      # Y_v − X_u
    k_pos: float
    k_neg: float
    lever: float
    aI: float      # a I / (m I − k² + a I)
    ak: float      # a k / (m I − k² + a I)


# userdata layout per agent (MuJoCo state: snapshots, resets and restores carry it)
_CMD, _INT, _HELD, _ASTERN, _ENERGY, _IMPULSE, _DIST, _TRACK = 0, 2, 4, 5, 6, 8, 10, 11
# the current estimator (predicted velocity through the water, body frame; the estimate, world
# frame), thrust energy holding station / moving
_WHAT, _CHAT, _EHOLD, _EMOVE = 12, 14, 16, 17
_STRIDE = 18


@register_vehicle
class Otter(VehicleModel):
    """Fossen's Otter USV with its autopilot (module docstring; docs/vehicles.md)."""

    name: ClassVar[str] = "otter"
    Params: ClassVar[type] = OtterParams
    mjcf: ClassVar[str] = "otter.xml"
    actuator_names: ClassVar[tuple[str, ...]] = ("port", "starboard")
    command_kinds: ClassVar[tuple[str, ...]] = ("velocity", "thrust")
    feels_current: ClassVar[bool] = True
    instability_keys: ClassVar[tuple[str, ...]] = ("sim.physics_step", "environment.current", "agents.heading")

    @staticmethod
    def check_scenario(source: str, parts: Any) -> None:
        """The autopilot runs every k physics steps, k = round(1 / (autopilot_rate · h)): a rate
        above the physics rate is refused; one that is not a whole number of steps is said
        (the rate it actually runs at)."""
        import warnings

        from ..schema import ScenarioError, ScenarioWarning

        rate, h = parts["agents"].vehicle_params.autopilot_rate, parts["sim"].physics_step
        ratio = 1.0 / (rate * h)
        if ratio < 1.0 - 1e-9:
            raise ScenarioError(source, "agents.autopilot_rate",
                                f"{rate:g} Hz is above the physics rate 1 / sim.physics_step = {1.0 / h:g} Hz: the "
                                f"autopilot runs at most once per physics step; lower it or reduce sim.physics_step")
        k = max(1, round(ratio))
        if abs(ratio - k) > 1e-9 * ratio:
            warnings.warn(f"{source}: agents.autopilot_rate: {rate:g} Hz is not a whole number of physics steps of "
                          f"{h:g} s; the autopilot runs every {k} steps, at {1.0 / (k * h):g} Hz",
                          ScenarioWarning, stacklevel=2)
    #: hulls collide with each other unless ``[agents] collide = false``: a failure
    #: of the safety layer shows as a real contact
    collide_default: ClassVar[bool] = True
    #: the safety layer's constraint must allow for the autopilot (maacc_mj.safety)
    underactuated: ClassVar[bool] = True
    #: the hull's numbers (Fossen's Otter)
    hull: ClassVar[OtterHull] = OTTER
    #: its above-water areas and wind coefficients (maacc_mj.environment, docs/vehicles.md)
    windage: ClassVar[Windage] = OTTER_WINDAGE
    params: OtterParams

    # ------------------------------------------------------------------ building
    def add_agent(self, spec: "mujoco.MjSpec", piece: "mujoco.MjSpec", i: int) -> None:
        ag, mj = self.agents, self.hull.mujoco
        frame = spec.worldbody.add_frame()
        frame.attach_body(piece.copy().body("agent"), f"agent{i}/", "")
        p = f"agent{i}/"
        body = spec.body(p + "agent")
        body.mass = mj.body_mass
        body.ipos = [mj.body_xg, 0.0, 0.0]
        body.inertia = [mj.body_inertia] * 3
        body.explicitinertial = True
        for side in ("port", "starboard"):
            hull = spec.geom(f"{p}pontoon_{side}")
            hull.contype = 2
            hull.conaffinity = 3 if ag.collide else 1
            fl = spec.geom(f"{p}fluid_{side}")
            fl.size = list(mj.semiaxes)
            fl.fluid_coefs = [0.0, 0.0, mj.angular_drag, 0.0, 0.0]
            act = spec.actuator(p + side)
            act.dynprm[0] = self.hull.shaft_lag
            act.gear[0] = -self.hull.lever if side == "port" else self.hull.lever
            act.ctrlrange = [self.hull.shaft_min, self.hull.shaft_max]
            site = spec.site(f"{p}prop_{side}")
            site.pos = [self.hull.prop_x, self.hull.lever if side == "port" else -self.hull.lever, 0.0]
        spec.geom(p + "deck").rgba = agent_color(i)

    def finish_spec(self, spec: "mujoco.MjSpec", scenario: Any) -> None:
        import mujoco

        mj = self.hull.mujoco
        spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
        spec.option.density = mj.density
        spec.option.viscosity = mj.viscosity
        self._ud0 = int(spec.nuserdata)
        spec.nuserdata = self._ud0 + _STRIDE * scenario.agents.n
        # threats are boat-sized markers at harbour scale, massless: no fluid forces on them
        for h in range(len(scenario.targets)):
            g = spec.geom(f"target{h}/marker")
            g.size = [1.5, 0, 0]
            g.mass = 0.0

    def bind(self, world: "World") -> None:
        import mujoco

        m, d, ix = world.model, world.data, world.index
        n = ix.n_agents
        self._n = n
        mj = self.hull.mujoco
        # the sway added mass the rigid body lacks, as the pontoons' virtual mass (MuJoCo has no
        # MJCF attribute for it): (ρ V)_y per geom = (Y_v̇ − X_u̇)/2
        for i in range(n):
            for side in ("port", "starboard"):
                gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"agent{i}/fluid_{side}")
                m.geom_fluid[gid, 6:12] = [0.0, 0.5 * mj.sway_added / mj.density, 0.0, 0.0, 0.0, 0.0]
        # every agent's dofs are (x, y, yaw) in a row, and nothing else moves: use views
        base = int(ix.dof_xy[0, 0])
        want = base + 3 * np.arange(n)
        if not (np.array_equal(ix.dof_xy[:, 0], want) and np.array_equal(ix.dof_xy[:, 1], want + 1)
                and np.array_equal(ix.dof_yaw, want + 2) and np.array_equal(ix.qpos_xy[:, 0], want)
                and np.array_equal(ix.qpos_yaw, want + 2)):
            raise ValueError("otter: agents' joints are not laid out as (x, y, yaw) per agent")
        sl = slice(base, base + 3 * n)
        self._qpos = d.qpos[sl].reshape(n, 3)
        self._qvel = d.qvel[sl].reshape(n, 3)
        self._zvel = self._qvel[:, :2].view(np.complex128)[:, 0]
        self._fapp = d.qfrc_applied[sl].reshape(n, 3)
        self._zapp = self._fapp[:, :2].view(np.complex128)[:, 0]
        pas, bias = d.qfrc_passive[sl].reshape(n, 3), d.qfrc_bias[sl].reshape(n, 3)
        self._zpas, self._zbias = pas[:, :2].view(np.complex128)[:, 0], bias[:, :2].view(np.complex128)[:, 0]
        self._Npas, self._Nbias = pas[:, 2], bias[:, 2]
        acts = ix.actuators.ravel()
        a0 = int(acts[0])
        if not np.array_equal(acts, a0 + np.arange(2 * n)):
            raise ValueError("otter: propeller actuators are not in agent order")
        self._ctrl = d.ctrl[a0:a0 + 2 * n].reshape(n, 2)
        adr = m.actuator_actadr[acts]
        self._act = d.act[int(adr[0]):int(adr[0]) + 2 * n].reshape(n, 2)
        if not np.array_equal(adr, adr[0] + np.arange(2 * n)):
            raise ValueError("otter: propeller activations are not contiguous")
        self._gain = m.actuator_gainprm[a0:a0 + 2 * n, 0].reshape(n, 2)
        ud = d.userdata[self._ud0:self._ud0 + _STRIDE * n].reshape(n, _STRIDE)
        self._ud = ud
        self._state = AutopilotState(integral=ud[:, _INT:_INT + 2].view(np.complex128)[:, 0], held=ud[:, _HELD],
                                     astern=ud[:, _ASTERN])
        self._zcmd = ud[:, _CMD:_CMD + 2].view(np.complex128)[:, 0]
        self._wind = m.opt.wind
        h = self.hull
        self._gains = self.params.gains()
        self._aphull = AutopilotHull(X_u=h.X_u, N_r=h.N_r, N_rr=h.N_rr + h.N_rr_crossflow, lever=h.lever,
                                     T_max=h.thrust_max, T_min=h.thrust_min)
        dt = float(m.opt.timestep)
        self._every = max(1, int(round(1.0 / (self.params.autopilot_rate * dt))))
        self._dt_ap = self._every * dt
        self._dt = dt
        x, k = h.strips
        self._W = k * np.stack([np.ones_like(x), x], axis=1)  # (strips, 2): Σ q, Σ x q
        self._xs = x
        kk = mj.body_mass * mj.body_xg
        self._I = mj.yaw_inertia
        self._k = kk
        self._den = mj.body_mass * mj.yaw_inertia - kk * kk + mj.sway_added * mj.yaw_inertia
        self._psi, self._r = self._qpos[:, 2], self._qvel[:, 2]
        self._zwind = m.opt.wind[:2].view(np.complex128)  # the current as one complex number
        a = mj.sway_added
        self._c = _StepConstants(a=a, dY=mj.extra_sway_damping, k_pos=h.k_pos, k_neg=h.k_neg, lever=h.lever,
                                 aI=a * self._I / self._den, ak=a * self._k / self._den)
        self._buf_T = np.zeros((0, n, 2))
        self._start = np.zeros((n, 3, 2))  # qpos, qvel of the agents at the start of an advance
        # contact pruning: a boat tests contacts with the walls only when it could reach one
        # within the coming advance (its top speed is the propellers', plus the current)
        self._hull_geoms = np.array([[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"agent{i}/pontoon_{side}")
                                      for side in ("port", "starboard")] for i in range(n)])
        self._contact = (m.geom_contype[self._hull_geoms].copy(), m.geom_conaffinity[self._hull_geoms].copy())
        self._bodies = ix.bodies
        if not (np.array_equal(m.body_contype[ix.bodies], self._contact[0].max(axis=1))
                and np.array_equal(m.body_conaffinity[ix.bodies], self._contact[1].max(axis=1))):
            raise ValueError("otter: only the pontoons may collide (the contact pruning assumes it)")
        self._prune = not self.agents.collide
        ws = world.scenario.workspace
        #: convex water: the half-planes; non-convex water (maacc_mj.harbour): its land
        self._walls = ws if hasattr(ws, "wall_edges") else ws.halfplanes()
        env = world.scenario.environment
        self._drift_max = float(np.hypot(*env.current) + np.hypot(*env.current_amplitude))
        self._reach = 2.0 * h.length + (0.25 + 1.0) * self.agents.radius  # hull, plane offset, slack
        self._dofs3 = np.stack([ix.dof_xy[:, 0], ix.dof_xy[:, 1], ix.dof_yaw], axis=1)
        self._rot = np.ones(n, complex)
        # varying water and air (maacc_mj.environment): each boat's own current and wind
        self._field = world.field   # a CurrentField when the current varies in space, else None
        self._windm = world.wind    # a Wind when there is wind, else None
        self._buf_C = np.zeros((0, n), complex)  # per step: each boat's current (field path)
        self._U = self._S = self._Wt = np.zeros(0, complex)
        if self._field is not None:
            self._drift_max = self._field.max_speed(np.asarray(world.scenario.workspace.vertices, float))
        if self._windm is not None:  # wind drift bound: the beam force at the gusts' 4 sigma over Y_v
            wm = self._windm
            U = float(np.hypot(*wm.mean)) + 4.0 * wm.gust_std()
            w = self.windage
            self._drift_max += 0.5 * w.rho_a * U * U * max(w.c_x * w.A_F, w.c_y * w.A_L) / h.X_u
        # the current observer (autopilot.observe_current) and its GNSS velocity noise
        self._that = ud[:, _WHAT:_WHAT + 2].view(np.complex128)[:, 0]
        self._chat = ud[:, _CHAT:_CHAT + 2].view(np.complex128)[:, 0]
        loc = world.scenario.localization
        self._obs = CurrentObserver(M11=mj.body_mass, M22=h.M[1, 1], mxg=h.mass * h.xg, X_u=h.X_u, Y_v=h.Y_v,
                                    tau=self.params.current_filter, velocity_sigma=(loc.velocity_sigma if loc else 0.0),
                                    seed=int(world.scenario.sim.seed))
        self._mode = self.params.current_feedforward
        self._scenario = world.scenario

    #: s: how far past where a command turns it the boat may still go, per m/s of speed — the
    #: largest "advance" along the old heading after a 90° change of the command, measured on
    #: this hull and autopilot (1.48 m at 0.5 m/s, 2.66 m at 1 m/s, 3.74 m at 1.5 m/s; its
    #: stopping distance is shorter: 0.16, 0.36, 0.64 m; docs/safety.md)
    safety_advance_time: ClassVar[float] = 3.0

    def safety_margin(self, world: "World", speeds: np.ndarray) -> np.ndarray:
        """Metres the hull may be from the single integrator the safety layer assumes, at these
        speeds (the turning advance; maacc_mj.safety)."""
        return self.safety_advance_time * np.asarray(speeds, float)

    def containment_speed(self, physics_step: float) -> float:
        """No clamp on the commands: they are not the hull's speed (the autopilot asks the
        propellers, whose limits hold the Otter under 3.1 m/s through the water) and, for
        ``command_kind = "thrust"``, not speeds at all. The walls hold the pontoons at that
        speed (tested at 0.05 s steps); the loop still checks every physics step's position."""
        return math.inf

    # ------------------------------------------------------------------ state
    def reset(self, world: "World") -> None:
        psi = math.radians(self.params.heading)
        self._qpos[:, 2] = psi
        self._ud[:, _HELD] = psi

    @property
    def _velocity_mode(self) -> bool:
        return self.command_kind == "velocity"

    def command(self, world: "World", u: np.ndarray) -> np.ndarray:
        if self.command_kind == "thrust":
            h = self.hull
            u = np.clip(u, h.thrust_min, h.thrust_max)
            self._ud[:, _CMD:_CMD + 2] = u
            self._ctrl[:] = h.shaft_speed(u)
            return u
        vmax = self.agents.max_speed
        if vmax is not None:
            norm = np.linalg.norm(u, axis=1, keepdims=True)
            u = u * np.minimum(1.0, vmax / np.maximum(norm, 1e-300))
        self._ud[:, _CMD:_CMD + 2] = u
        return u

    # ------------------------------------------------------------------ the per-step hook
    def substep(self, world: "World", s: int, steps: int) -> None:
        """Between ``mj_step1`` and ``mj_step2``: the autopilot (every ``1/autopilot_rate`` s),
        the propellers' k n|n| gain, and the forces MuJoCo's fluid model cannot express."""
        if s == 0:
            if len(self._buf_T) < steps:
                self._buf_T = np.zeros((steps, self._n, 2))
            self._start[:, :, 0], self._start[:, :, 1] = self._qpos, self._qvel
            if self._prune:
                self._prune_contacts(world, steps)
            if self._field is not None or self._windm is not None:
                self._prepare(world, steps)
        c = self._c
        e = self._rot = np.exp(-1j * self._psi)  # world → body
        field = self._field is not None
        cur: Any = self._local_current(world, s) if field else self._zwind
        tick = int(round(world.data.time / self._dt))
        if tick % self._every == 0:
            self._observe(tick // self._every, cur)
            if self._velocity_mode:
                self._autopilot(cur if field else complex(self._zwind[0]))
        nu = (self._zvel - cur) * e  # u_r + i v_r: velocity through the water, body frame
        vr = nu.imag
        r = self._r
        # cross-flow drag by strips, and the rest of the linear sway damping
        w = np.multiply.outer(r, self._xs)
        w += vr[:, None]
        w *= np.abs(w)
        YN = w @ self._W  # (n, 2): (Y, −N) of the cross-flow drag
        N = -YN[:, 1]
        Y = c.a * r * nu.real - c.dY * vr - YN[:, 0]
        Xb: Any = 0.0
        extra = field or self._windm is not None
        if extra:
            Xb, Yb, Nb = self._extra_forces(e, nu, cur, s, field)
            Y += Yb
            N += Nb
        # propellers: force = gain · act with gain = k|n|, i.e. Fossen's k n|n|
        n_ = self._act
        gain = np.where(n_ > 0, c.k_pos, c.k_neg)
        gain *= np.abs(n_)
        self._gain[:] = gain
        T = np.multiply(gain, n_, out=self._buf_T[s])
        # sway added inertia: with a = Y_v̇ − X_u̇ missing from MuJoCo's sway inertia, the sway
        # force that gives the full mass matrix's acceleration from this state's forces g:
        # Y_a = a r u_r − a (I g_v − k g_N) / (m I − k² + a I)   (Sherman–Morrison)
        gv = ((self._zpas - self._zbias) * e).imag + Y
        gN = (self._Npas - self._Nbias) + N + c.lever * (T[:, 1] - T[:, 0])
        Y -= c.aI * gv - c.ak * gN
        # the body-frame force (thrust along the hull, the sway remainder) in the world frame;
        # the propellers' yaw moment is MuJoCo's (their actuators act on the yaw hinge)
        if extra:
            self._zapp[:] = (T.sum(axis=1) + Xb + 1j * Y) / e
        else:
            self._zapp[:] = (T.sum(axis=1) + 1j * Y) / e
        self._fapp[:, 2] = N

    # ------------------------------------------------------------------ varying water and air
    def _prepare(self, world: "World", steps: int) -> None:
        """Before an advance: the uniform current, the tide's factor and the wind at each step's
        start (they depend on time only), and room for each boat's current per step."""
        ts = world.data.time + self._dt * np.arange(steps)
        if self._field is not None:
            f = self._field
            self._U = f.uniform_at(ts) @ np.array([1.0, 1j])
            self._S = np.asarray(f.scale(ts), float) if not f.uniform else np.zeros(steps)
            if len(self._buf_C) < steps:
                self._buf_C = np.zeros((steps, self._n), complex)
        if self._windm is not None:
            self._Wt = self._windm.at(ts) @ np.array([1.0, 1j])

    def _local_current(self, world: "World", s: int) -> np.ndarray:
        """(n,) complex: the current at each boat's position at the start of step ``s``."""
        f = self._field
        assert f is not None
        F = f.spatial(self._qpos[:, :2], float(world.data.time))
        cur = self._U[s] + self._S[s] * (F[:, 0] + 1j * F[:, 1])
        self._buf_C[s] = cur
        return cur

    def _extra_forces(self, e: np.ndarray, nu: np.ndarray, cur: Any, s: int,
                      field: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Body-frame (X, Y, N) beyond the uniform-current model: each boat's own current (MuJoCo's
        fluid forces were computed with ``opt.wind`` = 0: add what the local current changes in
        them) and the wind on the above-water hull."""
        n = self._n
        X, Y, N = np.zeros(n), np.zeros(n), np.zeros(n)
        if field:
            a = self._c.a
            nu0 = self._zvel * e  # ground velocity, body frame: what MuJoCo's fluid forces saw
            stokes = self.hull.X_u * cur * e  # the pontoons' linear drag, −X_u (v − V_c) vs −X_u v
            # the pontoons' virtual mass (sway): surge a v r and moment −a u v, at ν_r instead of ν
            X += stokes.real + a * self._r * (nu.imag - nu0.imag)
            Y += stokes.imag
            N -= a * (nu.real * nu.imag - nu0.real * nu0.imag)
        if self._windm is not None:
            air = (self._Wt[s] - self._zvel) * e  # the air's velocity relative to the hull, body frame
            fw = wind_force(self.windage, air)
            X += fw[:, 0]
            Y += fw[:, 1]
            N += fw[:, 2]
        return X, Y, N

    def _observe(self, k: int, cur: Any) -> None:
        """Every autopilot period (tick ``k``): the current observer's update."""
        observe_current(self._obs, self._dt_ap, k, self._rot, self._zvel, self._r,
                        self.hull.thrust(self._act).sum(axis=1), self._that, self._chat, self.hull)

    def _prune_contacts(self, world: "World", steps: int) -> None:
        """Before an advance of ``steps`` steps: hull–wall contacts on only for the boats that
        could reach a wall in that time. MuJoCo tests every hull against every (infinite)
        wall plane each step — three quarters of a 100-boat step — and a boat further than
        1.5 × its top speed through the water plus the current, times the advance, cannot
        touch one (``ClosedLoop`` still checks every step's position)."""
        if isinstance(self._walls, tuple):
            A, b = self._walls
            clearance = (b[None, :] - self._qpos[:, :2] @ A.T).min(axis=1)
        else:  # every land wall box lies behind an edge of the water
            clearance = self._walls.clearance(self._qpos[:, :2])
        reach = (1.5 * 2.0 * self.hull.thrust_max / self.hull.X_u + self._drift_max) * steps * self._dt + self._reach
        near = (clearance < reach)[:, None]
        m = world.model
        ct, ca = np.where(near, self._contact[0], 0), np.where(near, self._contact[1], 0)
        m.geom_contype[self._hull_geoms], m.geom_conaffinity[self._hull_geoms] = ct, ca
        # the broadphase filters bodies by the OR of their geoms' bits (compiled): keep it in step
        m.body_contype[self._bodies], m.body_conaffinity[self._bodies] = ct[:, 0] | ct[:, 1], ca[:, 0] | ca[:, 1]

    def _autopilot(self, cur: Any) -> None:
        known: Any = self._chat if self._mode == "estimated" else cur
        T = autopilot(self._gains, self._aphull, self._dt_ap, self._psi, self._rot, self._zvel, self._r,
                      self._zcmd, known, self._state)
        self._ctrl[:] = self.hull.shaft_speed(T)

    # ------------------------------------------------------------------ accounting
    def account(self, world: "World", log: "StepArrays") -> np.ndarray:
        steps = len(log.t)
        dt = self._dt
        T = self._buf_T[:steps]
        ix = world.index
        # each step's force acted from the state at its start: the previous step's end
        psi = np.concatenate([self._start[None, :, 2, 0], log.qpos[:-1][:, ix.qpos_yaw]])
        vel = np.concatenate([self._start[None, :, :, 1], log.qvel[:-1][:, self._dofs3]])
        e = np.exp(-1j * psi)
        env = world.current
        cur: Any = complex(self._zwind[0])
        if self._field is not None:
            cur = self._buf_C[:steps]
        elif env is not None and not env.steady:
            cur = (env.current_at(log.t - dt) @ np.array([1.0, 1j]))[:, None]
        ur = ((vel[..., 0] + 1j * vel[..., 1] - cur) * e).real
        lr = self.hull.lever * vel[..., 2]
        up = np.stack([ur - lr, ur + lr], axis=-1)  # water-relative surge at the propellers (port +l)
        per_step = np.abs(T * up)
        energy = per_step.sum(axis=0) * dt
        impulse = np.abs(T).sum(axis=0) * dt
        ud = self._ud
        hold = np.hypot(vel[..., 0], vel[..., 1]) < self.params.hold_speed  # (steps, n): holding station
        e_step = per_step.sum(axis=2) * dt
        ud[:, _EHOLD] += np.where(hold, e_step, 0.0).sum(axis=0)
        ud[:, _EMOVE] += np.where(hold, 0.0, e_step).sum(axis=0)
        ud[:, _ENERGY:_ENERGY + 2] += energy
        ud[:, _IMPULSE:_IMPULSE + 2] += impulse
        world.energy.work += energy.sum(axis=1)
        world.energy.force_sq += (T * T).sum(axis=(0, 2)) * dt
        v = log.qvel[:, ix.dof_xy]
        ud[:, _DIST] += np.hypot(v[..., 0], v[..., 1]).sum(axis=0) * dt
        if self.command_kind == "velocity":
            err = v - ud[None, :, _CMD:_CMD + 2]
            ud[:, _TRACK] = np.hypot(err[..., 0], err[..., 1]).mean(axis=0)
        else:
            ud[:, _TRACK] = np.nan
        total = T.sum(axis=2)
        return np.stack([total * e.real, -total * e.imag], axis=-1)

    def thrust_trace(self, world: "World", steps: int) -> np.ndarray:
        """(steps + 1, 2) agent 0's propeller thrusts at the instants of the last advance of
        ``steps`` steps (the thrust of step k acts over [t_k, t_k+1)) and at its end."""
        return np.vstack([self._buf_T[:steps, 0], self.hull.thrust(self._act[:1])])

    def row_metrics(self, world: "World") -> dict[str, np.ndarray]:
        ud = self._ud
        return {
            "boat_heading": self._qpos[:, 2].copy(),
            "boat_yaw_rate": self._qvel[:, 2].copy(),
            "boat_thrust": self.hull.thrust(self._act),
            "boat_thrust_energy": ud[:, _ENERGY:_ENERGY + 2].copy(),
            "boat_thrust_impulse": ud[:, _IMPULSE:_IMPULSE + 2].copy(),
            "boat_distance": ud[:, _DIST].copy(),
            "boat_tracking_error": ud[:, _TRACK].copy(),
            "boat_current": (np.array(self._wind[:2]) if self._field is None
                             else self._field.uniform_at(float(world.data.time))),
            "boat_local_current": self.local_current(world),
            "boat_wind": self.local_wind(world),
            "boat_current_estimate": ud[:, _CHAT:_CHAT + 2].copy(),
            "boat_hold_energy": ud[:, _EHOLD].copy(),
            "boat_move_energy": ud[:, _EMOVE].copy(),
        }

    def local_current(self, world: "World") -> np.ndarray:
        """(n, 2) the current at each boat now (m/s, world frame)."""
        if self._field is not None:
            return self._field.at(self._qpos[:, :2], float(world.data.time))
        return np.broadcast_to(np.array(self._wind[:2]), (self._n, 2)).copy()

    def local_wind(self, world: "World") -> np.ndarray:
        """(n, 2) the wind at each boat now (m/s at 10 m, world frame; uniform)."""
        if self._windm is None:
            return np.zeros((self._n, 2))
        return np.broadcast_to(self._windm.at(float(world.data.time)), (self._n, 2)).copy()

    def summarize(self, m: Any) -> dict[str, Any]:
        N = len(m["t"]) - 1
        te = np.asarray(m["boat_thrust_energy"][N])
        track = np.asarray(m["boat_tracking_error"][1:], float)
        return {"boat": {
            "vehicle": self.name,
            "command_kind": self.command_kind,
            "thrust_energy": te.tolist(),
            "team_thrust_energy": float(te.sum()),
            "thrust_impulse": np.asarray(m["boat_thrust_impulse"][N]).tolist(),
            "distance": np.asarray(m["boat_distance"][N]).tolist(),
            "mean_tracking_error": (np.mean(track, axis=0).tolist() if N > 0 else None),
            "final_heading_deg": np.degrees(ssa(np.asarray(m["boat_heading"][N]))).tolist(),
            **self._summarize_environment(m, N),
        }}

    def _summarize_environment(self, m: Any, N: int) -> dict[str, Any]:
        """Varying water and air: thrust energy holding station vs moving, the current estimate's
        error, the station-keeping cost over the harbour."""
        out: dict[str, Any] = {"current_feedforward": self.params.current_feedforward}
        if "boat_hold_energy" not in m:
            return out
        hold, move = np.asarray(m["boat_hold_energy"][N]), np.asarray(m["boat_move_energy"][N])
        t = np.asarray(m["t"])
        speed = np.hypot(*np.moveaxis(np.asarray(m["velocities"]), -1, 0))
        est = np.asarray(m["boat_current_estimate"]) - np.asarray(m["boat_local_current"])
        late = t >= min(30.0, 0.5 * t[-1])
        out.update({
            "hold_thrust_energy": hold.tolist(), "move_thrust_energy": move.tolist(),
            "team_hold_thrust_energy": float(hold.sum()), "team_move_thrust_energy": float(move.sum()),
            "hold_time_fraction": np.mean(speed[1:] < self.params.hold_speed, axis=0).tolist() if N > 0 else None,
            # the estimator (whatever the feed-forward used): RMS of |V̂_c − V_c| from 30 s (or half-way) on
            "current_estimate_rms_error": np.sqrt(np.mean(np.sum(est[late] ** 2, axis=-1), axis=0)).tolist(),
        })
        sc = getattr(self, "_scenario", None)
        env = sc.environment if sc is not None else None
        if env is not None and (env.has_current or env.has_field or env.wind != (0.0, 0.0)):
            from .station import station_map

            sm = station_map(sc, res=30, samples=4)
            out["station_keeping"] = {"mean_power_W": sm["mean_power"],
                                      "density_weighted_power_W": sm["density_weighted_power"],
                                      "holdable_fraction": sm["holdable_fraction"]}
        return out
