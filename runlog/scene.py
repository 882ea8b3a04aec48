"""Foxglove 3D helpers: pure functions returning the JSON dicts of /tf and /scene (docs/LOG.md).

Frames `world` (NED), `base_link` (body FRD) and the z-up viewing root `map`: docs/DEVNOTES.md
"runlog/". Inputs are plain floats / tuples or mission sections (duck-typed); no I/O.
`SceneDeriver` turns /truth samples into the /tf and /scene messages merge adds to a log.
"""

from __future__ import annotations

import math

import orjson

__all__ = [
    "stamp", "frame_transform", "view_frame_transform", "surface_entity", "ground_entity",
    "vehicle_entity", "force_arrow_entity", "scene_update", "plane_basis", "WORLD", "BASE_LINK",
    "MAP", "SceneDeriver",
]

WORLD, BASE_LINK, MAP = "world", "base_link", "map"
_SQRT_HALF = math.sqrt(0.5)


def stamp(t_ns: int) -> dict:
    """foxglove time {sec, nsec} of a log time in ns."""
    t_ns = int(t_ns)
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _v(x: float, y: float, z: float) -> dict:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _q(w: float, x: float, y: float, z: float) -> dict:
    return {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}


def _color(r: float, g: float, b: float, a: float = 1.0) -> dict:
    return {"r": r, "g": g, "b": b, "a": a}


_IDENTITY = (1.0, 0.0, 0.0, 0.0)


def _pose(p=(0.0, 0.0, 0.0), q_wxyz=_IDENTITY) -> dict:
    return {"position": _v(*p), "orientation": _q(*q_wxyz)}


def _quat_from_columns(a, b, c) -> tuple[float, float, float, float]:
    """(w, x, y, z) of the rotation whose matrix has columns a, b, c (right-handed, orthonormal)."""
    m00, m10, m20 = a
    m01, m11, m21 = b
    m02, m12, m22 = c
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        w, x, y, z = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        w, x, y, z = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        w, x, y, z = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    return w, x, y, z


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(a):
    s = math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    return (a[0] / s, a[1] / s, a[2] / s)


def plane_basis(normal_ned) -> tuple[tuple, tuple, tuple]:
    """(n, t1, t2) of a plane as in THEORY 2.4: t1 = n x a / |n x a| (a = e3, or e1 if
    |n.e3| > 0.9), t2 = n x t1. A right-handed orthonormal frame."""
    n = _unit(tuple(float(c) for c in normal_ned))
    a = (1.0, 0.0, 0.0) if abs(n[2]) > 0.9 else (0.0, 0.0, 1.0)
    t1 = _unit(_cross(n, a))
    t2 = _cross(n, t1)
    return n, t1, t2


def _entity(t_ns: int, frame_id: str, eid: str, *, frame_locked: bool = False,
            metadata: dict | None = None, **prims) -> dict:
    e = {"timestamp": stamp(t_ns), "frame_id": frame_id, "id": eid,
         "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": frame_locked,
         "metadata": [{"key": k, "value": str(v)} for k, v in (metadata or {}).items()]}
    for k in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts",
              "models"):
        e[k] = prims.get(k, [])
    return e


# ---------------------------------------------------------------------------------------------


def frame_transform(t_ns: int, position_ned_m, quaternion_wxyz, *, parent: str = WORLD,
                    child: str = BASE_LINK) -> dict:
    """foxglove.FrameTransform world -> base_link: the body FRD pose in NED.

    `quaternion_wxyz` rotates body FRD -> world NED (docs/LOG.md); Foxglove's rotation is the child's
    orientation in the parent, which is that same quaternion (reordered x, y, z, w).
    """
    w, x, y, z = quaternion_wxyz
    return {"timestamp": stamp(t_ns), "parent_frame_id": parent, "child_frame_id": child,
            "translation": _v(*position_ned_m), "rotation": _q(w, x, y, z)}


def view_frame_transform(t_ns: int) -> dict:
    """The fixed foxglove.FrameTransform map (ENU, z up) -> world (NED)."""
    return {"timestamp": stamp(t_ns), "parent_frame_id": MAP, "child_frame_id": WORLD,
            "translation": _v(0.0, 0.0, 0.0), "rotation": _q(0.0, _SQRT_HALF, _SQRT_HALF, 0.0)}


def surface_entity(surface, t_ns: int = 0, *, center_hint_ned_m=None, extent_m: float = 6.0,
                   thickness_m: float = 0.02) -> dict:
    """The work surface in frame `world`: a plane as a large thin cube whose front face is the
    plane (the cube lies on the material side h < 0), a sphere, or a vertical cylinder.

    `surface` has the fields of mission.model.Surface. For a plane the square is centred at the
    foot of `center_hint_ned_m` on the plane (default: the plane's point)."""
    colour = _color(0.55, 0.62, 0.72, 0.65)
    meta = {"kind": surface.kind}
    if surface.kind == "plane":
        n, t1, t2 = plane_basis(surface.normal_ned)
        p = tuple(float(c) for c in surface.point_ned_m)
        hint = p if center_hint_ned_m is None else tuple(float(c) for c in center_hint_ned_m)
        off = sum(n[i] * (hint[i] - p[i]) for i in range(3))
        foot = tuple(hint[i] - off * n[i] for i in range(3))
        centre = tuple(foot[i] - 0.5 * thickness_m * n[i] for i in range(3))
        cube = {"pose": _pose(centre, _quat_from_columns(n, t1, t2)),
                "size": _v(thickness_m, extent_m, extent_m), "color": colour}
        return _entity(t_ns, WORLD, "surface", metadata=meta, cubes=[cube])
    if surface.kind == "sphere":
        d = 2.0 * float(surface.radius_m)
        sph = {"pose": _pose(surface.center_ned_m), "size": _v(d, d, d), "color": colour}
        return _entity(t_ns, WORLD, "surface", metadata=meta, spheres=[sph])
    if surface.kind == "cylinder":
        d = 2.0 * float(surface.radius_m)
        cx, cy = float(surface.center_ned_m[0]), float(surface.center_ned_m[1])
        cyl = {"pose": _pose((cx, cy, -0.5 * extent_m)), "size": _v(d, d, extent_m),
               "bottom_scale": 1.0, "top_scale": 1.0, "color": colour}
        return _entity(t_ns, WORLD, "surface", metadata=meta, cylinders=[cyl])
    raise ValueError(f"unknown surface kind {surface.kind!r}")


def ground_entity(t_ns: int = 0, *, extent_m: float = 20.0) -> dict:
    """The ground D = 0 as a thin square in frame `world` (just below z = 0, NED down)."""
    cube = {"pose": _pose((0.0, 0.0, 0.005)), "size": _v(extent_m, extent_m, 0.01),
            "color": _color(0.35, 0.38, 0.35, 1.0)}
    return _entity(t_ns, WORLD, "ground", cubes=[cube])


def vehicle_entity(vehicle, tool, t_ns: int = 0) -> dict:
    """The quadrotor (body, four arms in X, rotor discs) and the tool (a line from the centre of
    mass to the tip d, a ball at the tip), in frame `base_link` (FRD), frame-locked."""
    r = float(vehicle.arm_radius_m)
    k = r * _SQRT_HALF
    tips = [(k, k, 0.0), (-k, -k, 0.0), (k, -k, 0.0), (-k, k, 0.0)]
    arms = {"type": 2, "pose": _pose(), "thickness": 0.02, "scale_invariant": False,
            "points": [_v(*p) for tip in tips for p in ((0.0, 0.0, 0.0), tip)],
            "color": _color(0.1, 0.1, 0.1), "colors": [], "indices": []}
    rd = 0.9 * r
    rotors = [{"pose": _pose((tip[0], tip[1], -0.02)), "size": _v(rd, rd, 0.01),
               "bottom_scale": 1.0, "top_scale": 1.0,
               "color": _color(0.2, 0.5, 0.9, 0.5) if i < 2 else _color(0.9, 0.5, 0.2, 0.5)}
              for i, tip in enumerate(tips)]
    body = {"pose": _pose(), "size": _v(0.16, 0.10, 0.06), "color": _color(0.15, 0.15, 0.2)}
    d = tuple(float(c) for c in tool.tip_offset_frd_m)
    tool_line = {"type": 0, "pose": _pose(), "thickness": 0.015, "scale_invariant": False,
                 "points": [_v(0.0, 0.0, 0.0), _v(*d)], "color": _color(1.0, 0.55, 0.0),
                 "colors": [], "indices": []}
    tip = {"pose": _pose(d), "size": _v(0.035, 0.035, 0.035), "color": _color(0.9, 0.1, 0.1)}
    return _entity(t_ns, BASE_LINK, "vehicle", frame_locked=True,
                   metadata={"tool_tip_offset_frd_m": list(d)}, cubes=[body],
                   cylinders=rotors, lines=[arms, tool_line], spheres=[tip])


def force_arrow_entity(t_ns: int, tip_ned_m, force_ned_n, *, scale_m_per_n: float = 0.05,
                       lifetime_ns: int = 0) -> dict:
    """An arrow at the tool tip along the contact force f_e (environment on the tool), in `world`.
    Length scale_m_per_n per newton; a zero force gives a zero-length arrow."""
    fx, fy, fz = (float(c) for c in force_ned_n)
    mag = math.sqrt(fx * fx + fy * fy + fz * fz)
    if mag < 1e-12:
        q = _IDENTITY
    else:
        u = (fx / mag, fy / mag, fz / mag)
        axis = (0.0, -u[2], u[1])  # e1 x u
        s = math.sqrt(axis[1] * axis[1] + axis[2] * axis[2])
        if s < 1e-12:
            q = _IDENTITY if u[0] > 0 else (0.0, 0.0, 0.0, 1.0)
        else:
            ang = math.atan2(s, u[0])
            h = math.sin(0.5 * ang) / s
            q = (math.cos(0.5 * ang), 0.0, axis[1] * h, axis[2] * h)
    arrow = {"pose": _pose(tip_ned_m, q), "shaft_length": mag * scale_m_per_n,
             "shaft_diameter": 0.01, "head_length": 0.03, "head_diameter": 0.025,
             "color": _color(0.9, 0.1, 0.6)}
    e = _entity(t_ns, WORLD, "contact_force", arrows=[arrow], metadata={"force_n": f"{mag:.3f}"})
    e["lifetime"] = stamp(lifetime_ns)
    return e


def scene_update(mission, t_ns: int = 0) -> dict:
    """foxglove.SceneUpdate with the static scene of a mission: surface, ground, vehicle + tool.

    Publish it on /scene at the start and then now and then (e.g. 1 Hz) so that a viewer that
    seeks still has it; the vehicle follows /tf (frame_transform), the rest is in `world`."""
    hint = getattr(mission.task, "start_tip_ned_m", None)
    return {"deletions": [],
            "entities": [surface_entity(mission.surface, t_ns, center_hint_ned_m=hint),
                         ground_entity(t_ns),
                         vehicle_entity(mission.vehicle, mission.tool, t_ns)]}


class SceneDeriver:
    """Foxglove 3D topics derived from /truth at merge time (runlog.reader.merge; off the
    simulation's hot path): /tf world -> base_link every `tf_period_ns`, /scene (surface, ground, vehicle + tool) and the
    fixed /tf map -> world every `scene_period_ns`, and a contact-force arrow on /scene every
    `arrow_period_ns` while in contact (it expires after 1.5 periods)."""

    def __init__(self, mission, tf_period_ns: int = 20_000_000,
                 scene_period_ns: int = 1_000_000_000, arrow_period_ns: int = 100_000_000):
        self.mission = mission
        self.periods = (tf_period_ns, scene_period_ns, arrow_period_ns)
        self.next = [0, 0, 0]

    def after_truth(self, t_ns: int, data: bytes) -> list[tuple[str, dict]]:
        """The (topic, message) pairs due at the /truth sample (JSON bytes) of log time t_ns."""
        tf_p, sc_p, ar_p = self.periods
        out: list[tuple[str, dict]] = []
        due = [t_ns >= n for n in self.next]
        if not any(due):
            return out
        try:
            m = orjson.loads(data)
            pos, quat = m["position_ned_m"], m["quaternion_wxyz"]
            if None in pos or None in quat:
                return out
        except (orjson.JSONDecodeError, KeyError, TypeError):
            return out
        if due[1]:
            out.append(("/tf", view_frame_transform(t_ns)))
            out.append(("/scene", scene_update(self.mission, t_ns)))
            self.next[1] = t_ns + sc_p
        if due[0]:
            out.append(("/tf", frame_transform(t_ns, pos, quat)))
            self.next[0] = t_ns + tf_p
        if due[2]:
            tip, fe = m.get("tool_tip_ned_m"), m.get("contact_force_ned_n")
            if m.get("in_contact") and tip and fe and None not in tip and None not in fe:
                out.append(("/scene", {"deletions": [], "entities": [force_arrow_entity(
                    t_ns, tip, fe, lifetime_ns=ar_p * 3 // 2)]}))
            self.next[2] = t_ns + ar_p
        return out
