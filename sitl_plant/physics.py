"""The plant's physics: quadrotor rigid body + rigid tool + surface contact + ground + actuators.

Pure core: `Physics` is the named view over the kernels' arrays (`S` state, `P` constants, `EV`
events; sitl_plant.kernels holds the only arithmetic). Conventions docs/THEORY.md 0;
the model (equations, contact, ground, actuators, RK4 and the substep rule): docs/DEVNOTES.md
"The physics model" and "Body and tool contact points".
"""

from __future__ import annotations

import math


from aerotool.mission import jit
from aerotool.mission.model import G_M_S2
from aerotool.mission.surfaces import make_surface

from . import kernels as K
from .px4 import rotor_torque_bound_nm
from .kernels import LANDED_RATE_RAD_S, LANDED_SPEED_M_S

__all__ = ["Physics", "LANDED_SPEED_M_S", "LANDED_RATE_RAD_S", "EVENT_KINDS"]

EVENT_KINDS = {K.EV_COLL_BODY: "collision", K.EV_COLL_GROUND: "collision",
               K.EV_HARD: "hard_landing", K.EV_CONTACT: "contact", K.EV_LOST: "contact_lost",
               K.EV_SATURATED: "saturation"}
"""Physics event kind per kernel event code."""

_SURFACE_KINDS = {"plane": K.SURFACE_PLANE, "sphere": K.SURFACE_SPHERE, "cylinder": K.SURFACE_CYLINDER}


def _sym3_max_eig(a):
    """Largest eigenvalue of a symmetric 3x3 matrix (nested lists), by cyclic Jacobi (init only)."""
    a = [list(map(float, row)) for row in a]
    for _ in range(50):
        off = a[0][1] ** 2 + a[0][2] ** 2 + a[1][2] ** 2
        if off < 1e-30:
            break
        for p, q in ((0, 1), (0, 2), (1, 2)):
            if abs(a[p][q]) < 1e-300:
                continue
            theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q])
            t = math.copysign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
            c = 1.0 / math.sqrt(t * t + 1.0)
            sn = t * c
            for k in range(3):          # columns p, q
                akp, akq = a[k][p], a[k][q]
                a[k][p], a[k][q] = c * akp - sn * akq, sn * akp + c * akq
            for k in range(3):          # rows p, q
                apk, aqk = a[p][k], a[q][k]
                a[p][k], a[q][k] = c * apk - sn * aqk, sn * apk + c * aqk
    return max(a[0][0], a[1][1], a[2][2])


def _lever_bound(points, inertia):
    """lambda_max(J^-1/2 sum_i (|b_i|^2 I - b_i b_i^T) J^-1/2): the angular part of the contact
    mobility of a set of body points b_i (FRD m), 1/(kg m^2) * m^2."""
    s = [[0.0] * 3 for _ in range(3)]
    for b in points:
        bb = b[0] * b[0] + b[1] * b[1] + b[2] * b[2]
        for i in range(3):
            for j in range(3):
                s[i][j] += (bb if i == j else 0.0) - b[i] * b[j]
    r = [1.0 / math.sqrt(j) for j in inertia]
    return _sym3_max_eig([[s[i][j] * r[i] * r[j] for j in range(3)] for i in range(3)])


def _vector(name: str):
    """A property over the BODY field `name` (a vector): a list of floats; assigning writes it."""
    doc = K.BODY.fields[K.BODY.names.index(name)]

    def get(self):
        v = getattr(self._s, name)
        return v.tolist() if self._np else [float(c) for c in v]

    def set(self, value):
        getattr(self._s, name)[:] = [float(c) for c in value]
    return property(get, set, doc=f"{doc.doc}, {doc.unit}" if doc.unit else doc.doc)


def _scalar(name: str, kind):
    """A property over the BODY scalar `name` as `kind` (float, bool, int); assigning writes it."""
    doc = K.BODY.fields[K.BODY.names.index(name)]

    def get(self):
        return kind(getattr(self._s, name))

    def set(self, value):
        setattr(self._s, name, kind(value))
    return property(get, set, doc=f"{doc.doc}, {doc.unit}" if doc.unit else doc.doc)


class Physics:
    """Rigid quadrotor + tool + contact + ground + actuators (the module docstring has the model).

    State (properties over the kernel array S: lists of floats, read them after the step, set
    them with `reset`; setting one writes S):
      pos [3] centre of mass, world NED m;  vel [3] NED m/s;
      quat [4] (w, x, y, z) body FRD -> NED, normalised;  omega [3] body FRD rad/s;
      thrust_n: actual collective thrust after clamp and motor lag, N, in [0, max_thrust_n];
      torque_frd_nm [3]: actual control torque after clamp and lag, body FRD N m;
      external_force_ned_n [3]: extra force on the centre of mass (disturbance, wind), world NED
        N; set it (assign, or write into the array view it returns) before `step`; default 0.
    Derived after every step and after `reset` (consistent with the state at that instant):
      tip_ned_m [3], tip_vel_ned_m_s [3]: y = x + R d, ydot = xdot + R (omega x d);
      contact_force_ned_n [3]: f_e, force of the environment ON the tool tip, world NED N;
      contact_force_frd_n [3]: R^T f_e, the same in body FRD (the force sensor's frame), N;
      contact_torque_frd_nm [3]: tau_c = d x R^T f_e, body FRD N m;
      h_m: signed distance of the tip to the surface (> 0 free side), m; normal_ned [3]: grad h;
      in_contact: h_m < 0 (the tip penetrates the compliant surface);
      on_ground: any landing-gear foot touches the ground (z > 0); feet_in_contact: how many;
      landed: >= 3 feet touch and |xdot| < LANDED_SPEED_M_S and |omega| < LANDED_RATE_RAD_S;
      collision: the body sphere (radius arm_radius_m about the CoM) touches the work surface
        (h at the CoM < arm_radius_m), or an arm end or the CoM touches the ground;
      ground_force_ned_n [3]: force of the ground on the feet and arm ends, world NED N (on the
        tool tip it is part of contact_force_ned_n);
      body_contact_force_ned_n [3]: force of the work surface on the body's contact points (the
        four arm ends and the centre of mass), world NED N;
      specific_force_frd_m_s2 [3]: R^T (xddot - g e3), what an accelerometer measures (at rest
        on the ground (0, 0, -g));
      substeps: how many RK4 substeps the last step used.
    events: list of (kind, text), appended once when each starts; the owner drains it. Kinds:
      "collision", "hard_landing" (touch-down with vertical speed > hard_landing_speed_m_s),
      "contact" (tool tip touches the surface), "contact_lost".
    """

    def __init__(self, mission):
        self.mission = mission
        v = mission.vehicle
        s = mission.surface
        gr = mission.ground
        self.mass_kg = m = float(v.mass_kg)
        self.inertia_kg_m2 = tuple(float(c) for c in v.inertia_kg_m2)
        self.tip_offset_frd_m = d = tuple(float(c) for c in mission.tool.tip_offset_frd_m)
        self.max_thrust_n = float(v.max_thrust_n)
        self.max_torque_nm = tuple(float(c) for c in v.max_torque_nm)
        self.motor_time_constant_s = float(v.motor_time_constant_s)
        self.drag_n_s_m = float(v.drag_n_s_m)
        self.angular_damping_nm_s_rad = float(v.angular_damping_nm_s_rad)
        self.arm_radius_m = float(v.arm_radius_m)
        self.landing_gear_height_m = lg = float(v.landing_gear_height_m)
        self.hard_landing_speed_m_s = float(gr.hard_landing_speed_m_s)
        self.dt_s = 1.0 / mission.plant.physics_rate_hz
        self.surface = make_surface(s)
        a = self.arm_radius_m / math.sqrt(2.0)
        corners = ((a, a), (a, -a), (-a, -a), (-a, a))
        self.feet_frd_m = tuple((cx, cy, lg) for cx, cy in corners)
        self.arm_ends_frd_m = tuple((cx, cy, 0.0) for cx, cy in corners)
        self._tool = (float(s.stiffness_n_m), float(s.damping_n_s_m),
                      float(s.friction_coefficient), float(s.stick_velocity_m_s))
        self._ground = (float(gr.stiffness_n_m), float(gr.damping_n_s_m),
                        float(gr.friction_coefficient), float(gr.stick_velocity_m_s))
        self._np = jit.ENABLED              # numpy record tables (compiled) or __slots__ rows
        self.S = K.BODY.table(1, self._np)
        """The state: a one-row table of sitl_plant.kernels.BODY (the kernels' argument)."""
        self.EV = K.EVENT.table(K.EV_MAX, self._np)
        self.P = K.BODY_PARAMS.table(1, self._np)
        """The constants: a one-row table of sitl_plant.kernels.BODY_PARAMS."""
        self._s = K.BODY.view(self.S) if self._np else self.S[0]
        P = K.BODY_PARAMS.view(self.P) if self._np else self.P[0]
        jx, jy, jz = self.inertia_kg_m2
        P.mass_kg = m
        P.inv_mass_1_kg = 1.0 / m
        P.g_m_s2 = G_M_S2
        P.inertia_kg_m2[:] = (jx, jy, jz)
        P.inv_inertia[:] = (1.0 / jx, 1.0 / jy, 1.0 / jz)
        P.gyro_c[:] = (jz - jy, jx - jz, jy - jx)
        P.tip_offset_frd_m[:] = d
        surf = self.surface
        if surf.kind not in _SURFACE_KINDS:
            raise ValueError(f"physics: surface kind {surf.kind!r} has no contact model")
        P.surface_kind = _SURFACE_KINDS[surf.kind]
        if surf.kind == "plane":
            P.surface[:] = (*surf.n, surf.c)
        else:
            P.surface[:] = (*surf.center, surf.r)
        P.tool_contact[:] = self._tool
        P.ground_contact[:] = self._ground
        P.points_frd_m[:] = [c for b in self.feet_frd_m + self.arm_ends_frd_m for c in b]
        P.sxy_m = a
        P.landing_gear_m = lg
        P.ground_reach_m = math.sqrt(2.0 * a * a + lg * lg)
        # contact mobility bounds (1/kg) for the substep rule (module docstring)
        P.mobility_tool = 1.0 / m + _lever_bound([d], self.inertia_kg_m2)
        P.lever_feet = _lever_bound(self.feet_frd_m, self.inertia_kg_m2)
        P.lever_all = _lever_bound(self.feet_frd_m + self.arm_ends_frd_m, self.inertia_kg_m2)
        P.tip_reach_m = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        P.arm_radius_m = self.arm_radius_m
        P.hard_landing_m_s = self.hard_landing_speed_m_s
        P.max_thrust_n = self.max_thrust_n
        self.rate_controller = mission.plant.rate_controller
        if mission.plant.rate_controller == "px4":   # the rotors bound the torque, not a clamp
            self.max_torque_nm = tuple(b * (1.0 + 1e-9) for b in rotor_torque_bound_nm(mission))
        P.max_torque_nm[:] = self.max_torque_nm
        P.motor_tau_s = self.motor_time_constant_s
        P.drag_n_s_m = self.drag_n_s_m
        P.angular_damping_nm_s_rad = self.angular_damping_nm_s_rad
        self._p = P
        self.ground_rest_z_m = -lg + m * G_M_S2 / (4.0 * self._ground[0])
        """CoM z (NED m) of the vehicle resting level on its four feet with zero thrust."""
        self.events = []
        p = mission.plant
        half = 0.5 * p.start_yaw_rad
        q0 = (math.cos(half), 0.0, 0.0, math.sin(half))
        if p.start == "ground":
            pos0 = (p.start_position_ned_m[0], p.start_position_ned_m[1], self.ground_rest_z_m)
        else:
            pos0 = p.start_position_ned_m
        self.reset(pos0, q0)

    # ------------------------------------------------------------------ the named view of S
    pos = _vector("pos")
    vel = _vector("vel")
    quat = _vector("quat")
    omega = _vector("omega")
    thrust_n = _scalar("thrust_n", float)
    torque_frd_nm = _vector("torque_frd_nm")
    tip_ned_m = _vector("tip_ned_m")
    tip_vel_ned_m_s = _vector("tip_vel_ned_m_s")
    h_m = _scalar("h_m", float)
    normal_ned = _vector("normal_ned")
    contact_force_ned_n = _vector("contact_force_ned_n")
    contact_force_frd_n = _vector("contact_force_frd_n")
    contact_torque_frd_nm = _vector("contact_torque_frd_nm")
    ground_force_ned_n = _vector("ground_force_ned_n")
    body_contact_force_ned_n = _vector("body_contact_force_ned_n")
    specific_force_frd_m_s2 = _vector("specific_force_frd_m_s2")
    in_contact = _scalar("in_contact", bool)
    on_ground = _scalar("on_ground", bool)
    feet_in_contact = _scalar("feet_in_contact", int)
    landed = _scalar("landed", bool)
    collision = _scalar("collision", bool)
    substeps = _scalar("substeps", int)

    @property
    def external_force_ned_n(self):
        """Extra force on the centre of mass, world NED N: the state's own vector (a numpy view
        or a list), written in place by assigning into it."""
        return self._s.external_force_ned_n

    @external_force_ned_n.setter
    def external_force_ned_n(self, value) -> None:
        self._s.external_force_ned_n[:] = [float(c) for c in value]

    @property
    def params(self):
        """The constants by name (a view of the BODY_PARAMS row: mass_kg, max_torque_nm, ...;
        vectors written in place)."""
        return self._p

    # ------------------------------------------------------------------ state
    def reset(self, pos, quat, vel=(0.0, 0.0, 0.0), omega=(0.0, 0.0, 0.0)) -> None:
        """Set the state (NED m, wxyz body -> NED, NED m/s, FRD rad/s); actuators to zero.

        The quaternion is normalised, `events` emptied and the derived quantities recomputed;
        the contacts present at the reset state produce no events.
        """
        qw, qx, qy, qz = (float(c) for c in quat)
        nq = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        if not nq > 0.0:
            raise ValueError("reset: the quaternion must be non-zero")
        s = self._s
        self.pos = pos
        self.vel = vel
        s.quat[:] = (qw / nq, qx / nq, qy / nq, qz / nq)
        self.omega = omega
        s.thrust_n = 0.0
        s.torque_frd_nm[:] = (0.0, 0.0, 0.0)
        self.events = []
        s.substeps = 1
        s.lag_dt_s = -1.0
        s.lag_a = 0.0
        s.in_contact_prev = s.on_ground_prev = s.collision_prev = False
        K.derive_at(self.S, self.P, self.dt_s, self.EV)

    # ------------------------------------------------------------------ step
    def step(self, thrust_cmd_n: float, tau_cmd_frd_nm, dt_s: float) -> None:
        """Advance the state by dt_s seconds (normally 1 / physics_rate_hz).

        thrust_cmd_n: commanded collective thrust lambda, N (clamped to [0, max_thrust_n]);
        tau_cmd_frd_nm: commanded body torque, FRD N m (each clamped to +-max_torque_nm[i]).
        The lagged actuator values are held over the step; RK4 with automatic substeps.
        """
        t0, t1, t2 = tau_cmd_frd_nm
        nev = K.physics_step(self.S, self.P, float(thrust_cmd_n), float(t0), float(t1),
                             float(t2), float(dt_s), self.EV, 0, 0)
        if nev:
            self.events.extend((kind, text) for _, kind, text in self.decode_events(nev))

    @property
    def saturation_steps(self) -> dict:
        """Physics steps with each axis (roll, pitch, yaw torque, thrust) at its limit so far."""
        v = self._s.saturated_steps
        return {f"saturated_steps_{a}": int(v[i]) for i, a in enumerate(K.SAT_AXES)}

    def decode_events(self, nev: int) -> list:
        """(j, kind, text) of the first nev rows of EV, as the kernels wrote them."""
        if nev > K.EV_MAX:
            raise RuntimeError("more physics events in one period than the kernel holds")
        out = []
        for k in range(nev):
            e = self.EV[k]
            j, code = int(e.j), int(e.code)
            a, b, c = (float(x) for x in e.values)
            if code == K.EV_COLL_BODY:
                # "collision: " / "hard landing: " start the STATUSTEXT the offboard aborts on
                # (wire.wire.collision_reason); enough digits that the numbers disagree
                text = (f"collision: body sphere touches the surface: h at the centre of mass "
                        f"{a:.6f} m < arm radius {self.arm_radius_m:g} m "
                        f"({(self.arm_radius_m - a) * 1e3:.3g} mm deep)")
            elif code == K.EV_COLL_GROUND:
                text = "collision: arm or body touches the ground"
            elif code == K.EV_HARD:
                text = (f"hard landing: touch-down at {a:.2f} m/s > "
                        f"{self.hard_landing_speed_m_s:g} m/s")
            elif code == K.EV_CONTACT:
                text = f"tool tip touches the surface at ({a:.3f}, {b:.3f}, {c:.3f}) m NED"
            elif code == K.EV_SATURATED:
                axis = K.SAT_AXES[int(a)]
                if self.rate_controller == "px4":
                    text = (f"{axis} saturated: PX4's allocator could not give the "
                            + ("thrust (cut to make room for torque)" if axis == "thrust" else
                               "torque (unallocated, the rate integrator is clipped)"))
                else:
                    unit = "N" if axis == "thrust" else "N m"
                    text = f"{axis} saturated: {b:.3f} {unit} commanded, limit {c:.3f} {unit}"
            else:
                text = "tool tip left the surface"
            out.append((j, EVENT_KINDS[code], text))
        return out

    # ------------------------------------------------------------------ helpers (not per step)
    def mechanical_energy_j(self) -> float:
        """Kinetic + gravitational (z = 0 reference) + contact-spring energy, J (for tests)."""
        m = self.mass_kg
        vx, vy, vz = self.vel
        wx, wy, wz = self.omega
        jx, jy, jz = self.inertia_kg_m2
        e = (0.5 * m * (vx * vx + vy * vy + vz * vz)
             + 0.5 * (jx * wx * wx + jy * wy * wy + jz * wz * wz) - m * G_M_S2 * self.pos[2])
        if self.h_m < 0.0:
            e += 0.5 * self._tool[0] * self.h_m * self.h_m
        pz = self.pos[2]
        r = self.rotation()
        for b in self.feet_frd_m + self.arm_ends_frd_m:
            z = pz + r[2][0] * b[0] + r[2][1] * b[1] + r[2][2] * b[2]
            if z > 0.0:
                e += 0.5 * self._ground[0] * z * z
        tip_z = self.tip_ned_m[2]
        if tip_z > 0.0:                                  # the tool tip in the ground
            e += 0.5 * self._ground[0] * tip_z * tip_z
        for b in self.arm_ends_frd_m + ((0.0, 0.0, 0.0),):   # the body in the surface
            y = tuple(self.pos[i] + r[i][0] * b[0] + r[i][1] * b[1] + r[i][2] * b[2]
                      for i in range(3))
            h = self.surface.h_n(*y)[0]
            if h < 0.0:
                e += 0.5 * self._tool[0] * h * h
        return e

    def rotation(self):
        """R (body FRD -> NED) as three row tuples (not for the hot path)."""
        qw, qx, qy, qz = self.quat
        return ((1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy - qw * qz),
                 2.0 * (qx * qz + qw * qy)),
                (2.0 * (qx * qy + qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz),
                 2.0 * (qy * qz - qw * qx)),
                (2.0 * (qx * qz - qw * qy), 2.0 * (qy * qz + qw * qx),
                 1.0 - 2.0 * (qx * qx + qy * qy)))
