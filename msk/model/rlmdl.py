"""Loader for the Robotics Library's rlmdl XML (thesis Listing B.1) into a Pinocchio model.

Semantics, as in RL's own ``rl::mdl::XmlFactory``:

* ``<world id>`` is the root frame; its ``<g>`` is the base acceleration, so
  gravity is ``-g`` (Listing B.1 gives ``g = (0, 0, 9.81)``: gravity points down -z).
* ``<frame id>`` is a plain frame, ``<body id>`` a frame with a mass ``<m>`` [kg],
  a centre of mass ``<cm>`` [m] and the inertia about the centre of mass
  ``<i>`` (xx, yy, zz, yz, xz, xy) [kg m^2], all in the body's own frame.
* ``<fixed>``: frame b = frame a * Trans(translation) * Rz(z) Ry(y) Rx(x),
  angles in degrees, translation in metres.
* ``<revolute>`` turns frame b about the z axis of frame a, ``<prismatic>``
  slides it along z; optional ``<min>``/``<max>`` are in degrees (revolute) or
  metres.  ``<spherical>`` is a ball joint.

Every rlmdl frame and body keeps its id as a Pinocchio frame name (type BODY for
bodies, OP_FRAME for frames) so that robot.toml can name them; joints keep their
ids as joint names.  The world frame is Pinocchio's ``universe`` and is also
registered under its own id.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from msk.core.errors import RobotDescriptionError

_FRAME_TAGS = ("world", "frame", "body")
_JOINT_TAGS = ("revolute", "prismatic", "spherical")
_EDGE_TAGS = ("fixed",) + _JOINT_TAGS


def rotation_zyx_deg(x: float, y: float, z: float) -> np.ndarray:
    """R = Rz(z) Ry(y) Rx(x) with angles in degrees (rlmdl ``<rotation>``; Eq. A.3-A.6)."""
    ax, ay, az = np.deg2rad([x, y, z])
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


@dataclass
class _Frame:
    id: str
    tag: str
    mass: float = 0.0
    com: np.ndarray = field(default_factory=lambda: np.zeros(3))
    inertia: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))


@dataclass
class _Edge:
    id: str
    tag: str
    a: str
    b: str
    placement: pin.SE3
    limits: tuple[float, float] | None = None


def _float(el: ET.Element | None, tag: str, path: Path, where: str, default: float | None = None) -> float:
    child = el.find(tag) if el is not None else None
    if child is None or child.text is None or not child.text.strip():
        if default is not None:
            return default
        raise RobotDescriptionError(path, where, f"missing <{tag}>")
    try:
        return float(child.text.strip())
    except ValueError:
        raise RobotDescriptionError(path, where, f"<{tag}> is not a number: {child.text.strip()!r}") from None


def _vec3(el: ET.Element | None, path: Path, where: str) -> np.ndarray:
    return np.array([_float(el, c, path, where, 0.0) for c in ("x", "y", "z")])


def _parse_frames(model_el: ET.Element, path: Path) -> dict[str, _Frame]:
    frames: dict[str, _Frame] = {}
    for el in model_el:
        if el.tag not in _FRAME_TAGS:
            continue
        fid = (el.get("id") or "").strip()
        where = f"<{el.tag}>"
        if not fid:
            raise RobotDescriptionError(path, where, "has no id")
        if fid in frames:
            raise RobotDescriptionError(path, f"<{el.tag} id={fid!r}>", "duplicate frame id")
        fr = _Frame(fid, el.tag)
        if el.tag == "body":
            w = f"<body id={fid!r}>"
            fr.mass = _float(el, "m", path, w, 0.0)
            fr.com = _vec3(el.find("cm"), path, w + "/cm")
            i_el = el.find("i")
            names = ("xx", "yy", "zz", "yz", "xz", "xy")
            ixx, iyy, izz, iyz, ixz, ixy = (_float(i_el, n, path, w + "/i", 0.0) for n in names)
            fr.inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
            if fr.mass < 0:
                raise RobotDescriptionError(path, w + "/m", f"negative mass {fr.mass}")
            if fr.mass > 0 and np.min(np.linalg.eigvalsh(fr.inertia)) < -1e-12:
                raise RobotDescriptionError(path, w + "/i", "inertia is not positive semi-definite")
        frames[fid] = fr
    return frames


def _parse_edges(model_el: ET.Element, path: Path, frames: dict[str, _Frame]) -> list[_Edge]:
    edges: list[_Edge] = []
    for el in model_el:
        if el.tag not in _EDGE_TAGS:
            continue
        eid = (el.get("id") or "").strip()
        where = f"<{el.tag} id={eid!r}>"
        fr = el.find("frame")
        a_el = fr.find("a") if fr is not None else None
        b_el = fr.find("b") if fr is not None else None
        a = (a_el.get("idref") or "").strip() if a_el is not None else ""
        b = (b_el.get("idref") or "").strip() if b_el is not None else ""
        if not a or not b:
            raise RobotDescriptionError(path, where, "needs <frame><a idref=.../><b idref=.../></frame>")
        for ref in (a, b):
            if ref not in frames:
                raise RobotDescriptionError(path, where, f"refers to unknown frame {ref!r}")
        placement = pin.SE3.Identity()
        limits = None
        if el.tag == "fixed":
            rot = el.find("rotation")
            r = rotation_zyx_deg(*_vec3(rot, path, where + "/rotation"))
            t = _vec3(el.find("translation"), path, where + "/translation")
            placement = pin.SE3(r, t)
        elif (el.tag in ("revolute", "prismatic") and el.find("min") is not None
              and el.find("max") is not None):
            lo = _float(el, "min", path, where)
            hi = _float(el, "max", path, where)
            if el.tag == "revolute":
                lo, hi = np.deg2rad(lo), np.deg2rad(hi)
            limits = (float(lo), float(hi))
        edges.append(_Edge(eid or f"{el.tag}{len(edges)}", el.tag, a, b, placement, limits))
    return edges


def load_rlmdl(path: str | Path) -> pin.Model:
    """Build a ``pinocchio.Model`` from an rlmdl XML file (Listing B.1 semantics, see module docstring)."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as e:
        raise RobotDescriptionError(path, None, f"skeleton file does not parse: {e}") from e
    model_el = root.find("model") if root.tag == "rlmdl" else None
    if model_el is None:
        raise RobotDescriptionError(path, None, "not an rlmdl file (expected <rlmdl><model>...)")
    frames = _parse_frames(model_el, path)
    worlds = [f for f in frames.values() if f.tag == "world"]
    if len(worlds) != 1:
        raise RobotDescriptionError(path, "<world>", f"expected exactly one <world>, found {len(worlds)}")
    world = worlds[0]
    edges = _parse_edges(model_el, path, frames)

    children: dict[str, list[_Edge]] = {}
    incoming: dict[str, str] = {}
    for e in edges:
        if e.b in incoming:
            raise RobotDescriptionError(path, f"<{e.tag} id={e.id!r}>", f"frame {e.b!r} has two parents")
        incoming[e.b] = e.id
        children.setdefault(e.a, []).append(e)

    model = pin.Model()
    model.name = (model_el.findtext("name") or path.stem).strip()
    world_el = next(el for el in model_el if el.tag == "world")
    g = _vec3(world_el.find("g"), path, "<world>/g")
    r_world = rotation_zyx_deg(*_vec3(world_el.find("rotation"), path, "<world>/rotation"))
    t_world = _vec3(world_el.find("translation"), path, "<world>/translation")
    model.gravity = pin.Motion(np.zeros(3), np.zeros(3))
    model.gravity.linear = -g
    world_placement = pin.SE3(r_world, t_world)
    if world.id != "universe":
        model.addFrame(pin.Frame(world.id, 0, 0, world_placement, pin.FrameType.OP_FRAME))

    visited: set[str] = {world.id}
    # (frame id, parent joint index, parent frame index, placement of this frame in the parent joint frame)
    stack: list[tuple[str, int, int, pin.SE3]] = [(world.id, 0, 0, world_placement)]
    while stack:
        fid, joint_id, parent_frame, placement = stack.pop()
        for e in children.get(fid, []):
            if e.b in visited:
                raise RobotDescriptionError(path, f"<{e.tag} id={e.id!r}>", "kinematic loop")
            visited.add(e.b)
            if e.tag == "fixed":
                child_joint, child_placement = joint_id, placement * e.placement
            else:
                jm = {
                    "revolute": pin.JointModelRZ,
                    "prismatic": pin.JointModelPZ,
                    "spherical": pin.JointModelSpherical,
                }[e.tag]()
                if e.limits is not None:
                    lo, hi = np.array([e.limits[0]]), np.array([e.limits[1]])
                    child_joint = model.addJoint(joint_id, jm, placement, e.id, np.full(1, 1e3),
                                                 np.full(1, 1e3), lo, hi)
                else:
                    child_joint = model.addJoint(joint_id, jm, placement, e.id)
                child_placement = pin.SE3.Identity()
            fr = frames[e.b]
            ftype = pin.FrameType.BODY if fr.tag == "body" else pin.FrameType.OP_FRAME
            frame_id = model.addFrame(pin.Frame(fr.id, child_joint, parent_frame, child_placement, ftype))
            if fr.tag == "body" and fr.mass > 0.0 and child_joint != 0:
                inertia = pin.Inertia(fr.mass, fr.com, fr.inertia)
                model.appendBodyToJoint(child_joint, inertia, child_placement)
            stack.append((fr.id, child_joint, frame_id, child_placement))
    unreached = sorted(set(frames) - visited)
    if unreached:
        raise RobotDescriptionError(path, None, f"frames not connected to <world>: {', '.join(unreached)}")
    return model
