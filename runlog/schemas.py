"""JSON schemas of the run log (docs/LOG.md): aerotool topics, Foxglove, MAVLink.

`schema_for_topic(topic) -> (name, schema dict)`; which schema says what: docs/DEVNOTES.md
"runlog/". Pure except that a MAVLink schema imports the generated dialect on first use.
"""

from __future__ import annotations

import copy
import functools

__all__ = [
    "TRUTH", "OFFBOARD_STATUS", "FOXGLOVE_LOG", "FRAME_TRANSFORM", "SCENE_UPDATE",
    "LOG_LEVELS", "TOPIC_SCHEMAS", "schema_for_topic", "mavlink_schema", "generic_schema",
    "TRUTH_FIELDS", "OFFBOARD_STATUS_FIELDS", "OFFBOARD_STATUS_SHAPES",
]

# ---------------------------------------------------------------------------------------------
# building blocks



def _vec(n: int, desc: str) -> dict:
    return {"type": "array", "items": {"type": ["number", "null"]}, "minItems": n, "maxItems": n,
            "description": desc}


def _num(desc: str) -> dict:
    return {"type": ["number", "null"], "description": desc}


def _strict(title: str, desc: str, props: dict) -> dict:
    return {"title": title, "description": desc, "type": "object", "properties": props,
            "required": list(props), "additionalProperties": False}


# ---------------------------------------------------------------------------------------------
# aerotool topics (docs/LOG.md, field names fixed)

TRUTH = _strict("aerotool.Truth", "Plant ground truth, every control period (NED, body FRD)", {
    "t_s": _num("simulated time since plant boot, s"),
    "position_ned_m": _vec(3, "centre of mass x, NED m"),
    "velocity_ned_m_s": _vec(3, "xdot, NED m/s"),
    "quaternion_wxyz": _vec(4, "rotation R body FRD -> NED, (w, x, y, z)"),
    "body_rates_frd_rad_s": _vec(3, "omega, body FRD rad/s"),
    "tool_tip_ned_m": _vec(3, "y = x + R d, NED m"),
    "tool_tip_velocity_ned_m_s": _vec(3, "ydot, NED m/s"),
    "contact_force_ned_n": _vec(3, "f_e: force of the environment (surface and ground) on the "
                                   "tool tip, NED N"),
    "h_m": _num("signed distance of the tool tip to the surface, m (> 0 free side, < 0 "
                "penetration)"),
    "surface_normal_ned": _vec(3, "unit normal grad h at the tool tip, toward the free side"),
    "in_contact": {"type": "boolean", "description": "tool tip touching the surface"},
    "collision": {"type": "boolean", "description": "any part other than the tool tip touching "
                                                    "the surface or the ground"},
    "body_contact_force_ned_n": _vec(3, "force of the work surface on the body's contact points "
                                        "(arm ends, centre of mass), NED N"),
    "ground_force_ned_n": _vec(3, "force of the ground on the feet and arm ends, NED N (on the "
                                  "tool tip it is part of contact_force_ned_n)"),
    "saturated_steps": _vec(4, "physics steps since boot with the roll, pitch, yaw torque and "
                               "the collective thrust at their limit (cumulative counts)"),
})

OFFBOARD_STATUS = _strict("aerotool.OffboardStatus", "The controller, every control step", {
    "t_s": _num("time of the telemetry sample the step answered, s"),
    "phase": {"type": "string", "description": "task phase: takeoff, goto, approach, force, "
                                               "retreat, hold, land, abort, ..."},
    "law": {"type": ["string", "null"], "description": "normal-direction law in force: approach "
                                                       "(14) or force (15)"},
    "force_desired_n": _num("f_d, N"),
    "force_normal_n": _num("f_h from the force sensor, N (THEORY 3.4 sign: > 0 pushing)"),
    "q_l_m": _vec(2, "surface coordinates of the tool tip (plane m; sphere rad; cylinder rad, m)"),
    "q_d_m": _vec(2, "desired surface coordinates, same units as q_l_m"),
    "nu": _vec(3, "nu = Sigma omega, rad/s"),
    "thrust_n": _num("lambda, N"),
    "rates_sp_frd_rad_s": _vec(3, "body-rate setpoint sent, FRD rad/s"),
})

TRUTH_FIELDS = tuple(TRUTH["properties"])
OFFBOARD_STATUS_FIELDS = tuple(OFFBOARD_STATUS["properties"])
"""The /offboard/status fields in order: the one declaration of the record (OFFBOARD_STATUS) is
what the controller builds (offboard.status), the fused loop's records and the log check."""
OFFBOARD_STATUS_SHAPES = {k: v.get("maxItems", 0) if v["type"] == "array" else 0
                          for k, v in OFFBOARD_STATUS["properties"].items()}
"""Each status field's length (0: a scalar or a string), from OFFBOARD_STATUS."""

# ---------------------------------------------------------------------------------------------
# Foxglove well-known schemas (same shapes as foxglove/schemas jsonschema/)


def _time(desc: str) -> dict:
    return {"type": "object", "title": "time", "description": desc, "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}


def _duration(desc: str) -> dict:
    return {"type": "object", "title": "duration", "description": desc, "properties": {
        "sec": {"type": "integer"},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}


def _vector3(desc: str, title: str = "foxglove.Vector3") -> dict:
    return {"title": title, "description": desc, "type": "object", "properties": {
        k: {"type": "number", "description": f"{k} coordinate"} for k in "xyz"}}


def _quaternion(desc: str) -> dict:
    return {"title": "foxglove.Quaternion", "description": desc, "type": "object",
            "properties": {k: {"type": "number", "description": f"{k} value"} for k in "xyzw"}}


def _color(desc: str) -> dict:
    return {"title": "foxglove.Color", "description": desc, "type": "object", "properties": {
        k: {"type": "number", "description": f"{k} value between 0 and 1"} for k in "rgba"}}


def _pose(desc: str) -> dict:
    return {"title": "foxglove.Pose", "description": desc, "type": "object", "properties": {
        "position": _vector3("Point denoting position in 3D space"),
        "orientation": _quaternion("Quaternion denoting orientation in 3D space")}}


def _array(items: dict, desc: str) -> dict:
    return {"type": "array", "items": items, "description": desc}


def _enum(title: str, desc: str, names: tuple[str, ...]) -> dict:
    return {"title": title, "description": desc,
            "oneOf": [{"title": n, "const": i} for i, n in enumerate(names)]}


LOG_LEVEL_NAMES = ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL")
LOG_LEVELS = {"unknown": 0, "debug": 1, "info": 2, "warning": 3, "warn": 3, "error": 4,
              "fatal": 5, "critical": 5}
"""foxglove.LogLevel values by (lower-case) name."""

FOXGLOVE_LOG = {
    "title": "foxglove.Log", "description": "A log message", "type": "object", "properties": {
        "timestamp": _time("Timestamp of log message"),
        "level": _enum("foxglove.LogLevel", "Log level", LOG_LEVEL_NAMES),
        "message": {"type": "string", "description": "Log message"},
        "name": {"type": "string", "description": "Process or node name (aerotool: the event "
                                                  "kind, e.g. mode, arming, contact, failsafe, "
                                                  "outcome)"},
        "file": {"type": "string", "description": "Filename (aerotool: the process that logged "
                                                  "it)"},
        "line": {"type": "integer", "minimum": 0, "description": "Line number in the file"}}}

FRAME_TRANSFORM = {
    "title": "foxglove.FrameTransform",
    "description": "A transform between two reference frames in 3D space", "type": "object",
    "properties": {
        "timestamp": _time("Timestamp of transform"),
        "parent_frame_id": {"type": "string", "description": "Name of the parent frame"},
        "child_frame_id": {"type": "string", "description": "Name of the child frame"},
        "translation": _vector3("Translation component of the transform"),
        "rotation": _quaternion("Rotation component of the transform")}}

_PRIMITIVES = {
    "arrows": ("foxglove.ArrowPrimitive", {
        "pose": _pose("Position of the arrow's tail and orientation (identity: along +x)"),
        "shaft_length": {"type": "number"}, "shaft_diameter": {"type": "number"},
        "head_length": {"type": "number"}, "head_diameter": {"type": "number"},
        "color": _color("Color of the arrow")}),
    "cubes": ("foxglove.CubePrimitive", {
        "pose": _pose("Position of the center of the cube and orientation of the cube"),
        "size": _vector3("Size of the cube along each axis"),
        "color": _color("Color of the cube")}),
    "spheres": ("foxglove.SpherePrimitive", {
        "pose": _pose("Position of the center of the sphere and orientation of the sphere"),
        "size": _vector3("Size (diameter) of the sphere along each axis"),
        "color": _color("Color of the sphere")}),
    "cylinders": ("foxglove.CylinderPrimitive", {
        "pose": _pose("Center of the cylinder; the flat faces are perpendicular to the z-axis"),
        "size": _vector3("Size of the cylinder's bounding box"),
        "bottom_scale": {"type": "number"}, "top_scale": {"type": "number"},
        "color": _color("Color of the cylinder")}),
    "lines": ("foxglove.LinePrimitive", {
        "type": _enum("foxglove.LineType", "Drawing primitive to use for lines",
                      ("LINE_STRIP", "LINE_LOOP", "LINE_LIST")),
        "pose": _pose("Origin of lines relative to reference frame"),
        "thickness": {"type": "number"}, "scale_invariant": {"type": "boolean"},
        "points": _array(_vector3("A point in 3D space", "foxglove.Point3"), "Points"),
        "color": _color("Solid color of the whole line"),
        "colors": _array(_color("A color in RGBA format"), "Per-point colors"),
        "indices": _array({"type": "integer", "minimum": 0}, "Indices into points")}),
    "triangles": ("foxglove.TriangleListPrimitive", {
        "pose": _pose("Origin of triangles relative to reference frame"),
        "points": _array(_vector3("A point in 3D space", "foxglove.Point3"), "Vertices"),
        "color": _color("Solid color of the whole shape"),
        "colors": _array(_color("A color in RGBA format"), "Per-vertex colors"),
        "indices": _array({"type": "integer", "minimum": 0}, "Indices into points")}),
    "texts": ("foxglove.TextPrimitive", {
        "pose": _pose("Position of the center of the text box"),
        "billboard": {"type": "boolean"}, "font_size": {"type": "number"},
        "scale_invariant": {"type": "boolean"}, "color": _color("Color of the text"),
        "text": {"type": "string"}}),
}

SCENE_UPDATE = {
    "title": "foxglove.SceneUpdate", "description": "An update to the entities displayed in a 3D "
                                                    "scene", "type": "object",
    "properties": {
        "deletions": _array({
            "title": "foxglove.SceneEntityDeletion", "type": "object", "properties": {
                "timestamp": _time("Only matching entities earlier than this are deleted"),
                "type": _enum("foxglove.SceneEntityDeletionType", "Type of deletion",
                              ("MATCHING_ID", "ALL")),
                "id": {"type": "string"}}}, "Scene entities to delete"),
        "entities": _array({
            "title": "foxglove.SceneEntity", "type": "object", "properties": {
                "timestamp": _time("Timestamp of the entity"),
                "frame_id": {"type": "string", "description": "Frame of reference"},
                "id": {"type": "string", "description": "Identifier of the entity"},
                "lifetime": _duration("Zero: visible until replaced or deleted"),
                "frame_locked": {"type": "boolean"},
                "metadata": _array({"title": "foxglove.KeyValuePair", "type": "object",
                                    "properties": {"key": {"type": "string"},
                                                   "value": {"type": "string"}}},
                                   "Additional metadata"),
                **{k: _array({"title": t, "type": "object", "properties": p}, f"{t} list")
                   for k, (t, p) in _PRIMITIVES.items()},
                "models": _array({"title": "foxglove.ModelPrimitive", "type": "object"},
                                 "Model primitives")}}, "Scene entities to add or replace")}}


def generic_schema(title: str) -> dict:
    """A permissive object schema for a topic without a contract."""
    return {"title": title, "type": "object"}


# ---------------------------------------------------------------------------------------------
# MAVLink

_INT_TYPES = {"int8_t", "uint8_t", "int16_t", "uint16_t", "int32_t", "uint32_t", "int64_t",
              "uint64_t", "uint8_t_mavlink_version"}


@functools.lru_cache(maxsize=None)
def _mavlink_classes() -> dict:
    from aerotool.wire import dialect

    mav = dialect.module()
    return {cls.msgname: cls for cls in mav.mavlink_map.values()}


def mavlink_schema(name: str) -> dict:
    """The schema of one MAVLink message (title `mavlink.<NAME>`): its fields with JSON types.

    Unknown names (or a dialect that cannot be generated) give a permissive object schema.
    """
    title = f"mavlink.{name}"
    try:
        cls = _mavlink_classes().get(name)
    except Exception:  # noqa: BLE001 - no dialect: the log must still be written
        cls = None
    if cls is None:
        return generic_schema(title)
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    props = {}
    for fname, ftype in zip(cls.fieldnames, cls.fieldtypes):
        n = lengths.get(fname, 0)
        if ftype == "char":
            props[fname] = {"type": "string"}
            continue
        scalar = {"type": ["integer", "null"]} if ftype in _INT_TYPES else {
            "type": ["number", "null"]}
        props[fname] = ({"type": "array", "items": scalar, "maxItems": n} if n else scalar)
    return {"title": title, "description": f"MAVLink {name} (id {cls.id}), pymavlink field names",
            "type": "object", "properties": props, "required": list(cls.fieldnames)}


# ---------------------------------------------------------------------------------------------

TOPIC_SCHEMAS = {
    "/truth": TRUTH,
    "/offboard/status": OFFBOARD_STATUS,
    "/events": FOXGLOVE_LOG,
    "/tf": FRAME_TRANSFORM,
    "/scene": SCENE_UPDATE,
}
"""Schemas of the fixed topics of docs/LOG.md."""


def schema_for_topic(topic: str) -> tuple[str, dict]:
    """(schema name, schema) for a topic: docs/LOG.md topics, /mavlink/{in,out}/<NAME>, else generic.

    Topics ending in /tf or /scene (e.g. /offboard/tf) get the Foxglove schema of that kind.
    """
    s = TOPIC_SCHEMAS.get(topic)
    if s is None:
        parts = topic.split("/")
        if len(parts) == 4 and parts[0] == "" and parts[1] == "mavlink" and parts[2] in (
                "in", "out") and parts[3]:
            s = mavlink_schema(parts[3])
        elif topic.endswith("/tf"):
            s = FRAME_TRANSFORM
        elif topic.endswith("/scene"):
            s = SCENE_UPDATE
        elif topic.endswith("/events"):
            s = FOXGLOVE_LOG
        else:
            s = generic_schema("aerotool." + (".".join(p for p in parts if p) or "topic"))
    return s["title"], copy.deepcopy(s)
