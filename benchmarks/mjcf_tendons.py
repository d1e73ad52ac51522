"""MuJoCo MJCF of an msk robot: its skeleton, and every muscle as a spatial tendon through its anchors and
around its wrap obstacle, pulled by a motor (benchmarks/bench_sim_mujoco.py, issue 18; benchmark-only, msk
never imports it nor mujoco).

Written from the robot as msk loads it (the Pinocchio model of any URDF or MJCF skeleton plus robot.toml),
so it works for every robot msk can load:

* one MuJoCo body per skeleton joint, placed as the Pinocchio joint placement, with the link's inertia
  (mass, centre of mass, rotational inertia about it) and the joint (``ball``, ``hinge``, ``slide``);
  joint limits 0.2 rad outside the workspace ranges (the stops of msk's plant, ``PlantOptions.limit_margin``);
* one site per anchor (the anchor point in the frame of its body's parent joint);
* a wrapping geom per wrap obstacle: a ``sphere``, or a ``cylinder`` along the obstacle's axis (MuJoCo wraps
  around cylinders as infinite, as msk does), without collisions (contacts are disabled);
* a ``<spatial>`` tendon per muscle (origin site, wrap geom, insertion site) and a ``<motor>`` on it.

MuJoCo chooses the wrap side itself (no side sites), which, like msk's exact shortest path
(msk.model.wrapping), takes the shorter way round; tests/benchmarks/test_mjcf_tendons.py checks the tendon
lengths against msk's path lengths.
"""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

import numpy as np


def _v(x) -> str:  # type: ignore[no-untyped-def]
    return " ".join(repr(float(a)) for a in np.asarray(x, dtype=float).ravel())


def _quat_wxyz(R: np.ndarray) -> str:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return _v([w, x, y, z])


def robot_to_mjcf(robot, timestep: float = 1e-3, limit_margin: float = 0.2) -> str:  # type: ignore[no-untyped-def]
    """The MJCF text of ``robot`` (an msk Robot) with its muscles as spatial tendons (see module docstring)."""
    sk = robot.skeleton
    model = sk.model
    by_index = {j.index: j for j in sk.joints}
    sites: dict[int, list[str]] = {}
    geoms: dict[int, list[str]] = {}

    def frame_of(body: str) -> tuple[int, object]:
        fr = model.frames[sk.frame_id(body)]
        return int(fr.parentJoint), fr.placement

    tendons, motors = [], []
    for mu in robot.muscles:
        for tag, anchor in (("o", mu.origin), ("i", mu.insertion)):
            j, pl = frame_of(anchor.body)
            p = pl.act(np.asarray(anchor.point, dtype=float))
            sites.setdefault(j, []).append(f'<site name="{mu.name}.{tag}" pos="{_v(p)}" size="0.003"/>')
        path = [f'<site site="{mu.name}.o"/>']
        for w in mu.wrap[:1]:
            j, pl = frame_of(w.body)
            c = pl.act(np.asarray(w.center, dtype=float))
            if w.kind == "sphere":
                g = f'<geom name="{mu.name}.wrap" type="sphere" size="{w.radius!r}" pos="{_v(c)}"'
            else:
                ax = pl.rotation @ np.asarray(w.axis, dtype=float)
                g = (f'<geom name="{mu.name}.wrap" type="cylinder" size="{w.radius!r} 0.05" pos="{_v(c)}" '
                     f'zaxis="{_v(ax)}"')
            geoms.setdefault(j, []).append(g + ' contype="0" conaffinity="0" group="3" mass="0"/>')
            path.append(f'<geom geom="{mu.name}.wrap"/>')
        path.append(f'<site site="{mu.name}.i"/>')
        tendons.append(f'<spatial name={quoteattr(mu.name)} width="0.002">' + "".join(path) + "</spatial>")
        motors.append(f'<motor name={quoteattr(mu.name)} tendon={quoteattr(mu.name)} gear="1"/>')

    children: dict[int, list[int]] = {}
    for j in range(1, model.njoints):
        children.setdefault(int(model.parents[j]), []).append(j)

    def body(j: int, indent: str) -> list[str]:
        jj = by_index[j]
        pl = model.jointPlacements[j]
        ine = model.inertias[j]
        I = np.asarray(ine.inertia)
        out = [f'{indent}<body name={quoteattr(jj.name)} pos="{_v(pl.translation)}" quat="{_quat_wxyz(pl.rotation)}">']
        rng = robot.ranges[jj.name]
        if jj.is_spherical:
            jt = f'type="ball" limited="true" range="0 {rng.cone + limit_margin!r}"'
        else:
            kind = "hinge" if jj.kind == "revolute" else "slide"
            jt = (f'type="{kind}" axis="{_v(jj.axis)}" limited="true" '
                  f'range="{rng.lower - limit_margin!r} {rng.upper + limit_margin!r}"')
        out.append(f'{indent}  <joint name={quoteattr(jj.name)} {jt}/>')
        mass = max(float(ine.mass), 1e-9)
        full = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
        out.append(f'{indent}  <inertial pos="{_v(ine.lever)}" mass="{mass!r}" fullinertia="{_v(full)}"/>')
        out += [indent + "  " + s for s in sites.get(j, []) + geoms.get(j, [])]
        for c in children.get(j, []):
            out += body(c, indent + "  ")
        out.append(f"{indent}</body>")
        return out

    g = np.asarray(model.gravity.linear, dtype=float)
    lines = [f"<mujoco model={quoteattr(robot.name + '_tendons')}>",
             '  <compiler angle="radian" inertiafromgeom="false"/>',
             f'  <option timestep="{timestep!r}" gravity="{_v(g)}"><flag contact="disable"/></option>',
             "  <worldbody>"]
    lines += ["    " + s for s in sites.get(0, []) + geoms.get(0, [])]
    for c in children.get(0, []):
        lines += body(c, "    ")
    lines += ["  </worldbody>", "  <tendon>"] + ["    " + t for t in tendons] + ["  </tendon>", "  <actuator>"]
    lines += ["    " + m for m in motors] + ["  </actuator>", "</mujoco>", ""]
    return "\n".join(lines)
