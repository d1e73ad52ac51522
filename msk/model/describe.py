"""Human- and machine-readable summaries of a robot description (used by ``msk robot show``)."""

from __future__ import annotations

from typing import Any

from msk.model.robot import Robot


def describe_robot(robot: Robot) -> dict[str, Any]:
    """A JSON-ready description: joints (kind, ranges), muscles (joints, actuator, limits, ECU), bodies."""
    sk = robot.skeleton
    joints = []
    for j in sk.joints:
        rng = robot.ranges[j.name]
        entry: dict[str, Any] = {"name": j.name, "kind": j.kind, "nq": j.nq, "nv": j.nv}
        if j.is_spherical:
            entry.update(cone=rng.cone, twist=[rng.twist_lower, rng.twist_upper], axis=list(rng.axis))
        else:
            entry.update(range=[rng.lower, rng.upper], axis=list(j.axis))
        entry["range_defaulted"] = rng.defaulted
        joints.append(entry)
    muscles = [{
        "name": m.name, "joints": list(m.joints), "actuator": m.actuator.name,
        "spindle_radius": m.spindle_radius, "stiffness": m.spring.stiffness, "spring": m.spring.kind,
        "force_min": m.force_min, "force_max": m.force_max, "wrap": [w.kind for w in m.wrap],
        "ecu": {"node": m.ecu_node, "channel": m.ecu_channel},
    } for m in robot.muscles]
    bodies = []
    model = sk.model
    for j in range(1, model.njoints):
        inertia = model.inertias[j]
        bodies.append({"joint": model.names[j], "mass": float(inertia.mass),
                       "com": [float(c) for c in inertia.lever]})
    return {"name": robot.name, "path": str(robot.path), "skeleton": str(sk.source), "nq": sk.nq, "nv": sk.nv,
            "joints": joints, "muscles": muscles, "bodies": bodies, "total_mass": sk.total_mass(),
            "friction_presets": sorted(robot.friction), "default_friction": robot.default_friction,
            "rest": rest_dynamics(robot), "notes": robot.notes}


def robot_tables(robot: Robot) -> list[Any]:
    """rich Tables for the joints, the muscles and the moving bodies of a robot."""
    from rich.markup import escape
    from rich.table import Table

    d = describe_robot(robot)
    jt = Table(title=f"{robot.name}: joints ({robot.skeleton.source.name})")
    for c in ("joint", "kind", "nq/nv", "workspace"):
        jt.add_column(c)
    for j in d["joints"]:
        if j["kind"] == "spherical":
            ws = f"cone {j['cone']:.3g} rad, twist [{j['twist'][0]:.3g}, {j['twist'][1]:.3g}] rad"
        else:
            ws = f"[{j['range'][0]:.3g}, {j['range'][1]:.3g}]"
        if j["range_defaulted"]:
            ws += " (default)"
        jt.add_row(j["name"], j["kind"], f"{j['nq']}/{j['nv']}", ws)
    mt = Table(title=f"{robot.name}: muscles (robot.toml order)")
    # Muscle names are never cut short (rich shortens them to "anter…" on a narrow console).
    name_width = max(len(m["name"]) for m in d["muscles"])
    for c in ("#", "muscle", "joints", "actuator", "K [N/m]", "f_min [N]", "f_max [N]", "wrap",
              "ECU node/ch"):
        right = c in ("#", "K [N/m]", "f_min [N]", "f_max [N]")
        mt.add_column(escape(c), justify="right" if right else "left", no_wrap=c == "muscle",
                      min_width=name_width if c == "muscle" else None)
    for i, m in enumerate(d["muscles"]):
        mt.add_row(str(i), m["name"], ", ".join(m["joints"]), m["actuator"], f"{m['stiffness']:.0f}",
                   f"{m['force_min']:g}", f"{m['force_max']:g}", ", ".join(m["wrap"]) or "-",
                   f"{m['ecu']['node']}/{m['ecu']['channel']}")
    bt = Table(title=escape(f"{robot.name}: moving bodies (total {d['total_mass']:.3f} kg)"))
    for c in ("after joint", "mass [kg]", "centre of mass [m] (joint frame)"):
        bt.add_column(escape(c))
    for b in d["bodies"]:
        bt.add_row(b["joint"], f"{b['mass']:.3f}", "(" + ", ".join(f"{c:.4f}" for c in b["com"]) + ")")
    return [jt, mt, bt]


def rest_dynamics(robot: Robot) -> dict[str, Any]:
    """The mass matrix H [kg m^2 (rotational DoF)] and the gravity torque tau_G [Nm] (Eq. 4.16) at the
    neutral pose, with the DoF labels (joint name, and the axis index for a spherical joint)."""
    sk = robot.skeleton
    a = sk.neutral()
    labels = [j.name if j.nv == 1 else f"{j.name}[{k}]" for j in sk.joints for k in range(j.nv)]
    return {"dofs": labels, "H": sk.mass_matrix(a).tolist(), "tau_G": sk.gravity(a).tolist()}


def rest_dynamics_lines(robot: Robot) -> list[str]:
    """:func:`rest_dynamics` as text lines (``msk robot show``)."""
    d = rest_dynamics(robot)
    w = max(len(x) for x in d["dofs"])
    lines = [f"{robot.name}: mass matrix H at the neutral pose [kg m^2], rows/columns "
             + ", ".join(d["dofs"])]
    for lab, row in zip(d["dofs"], d["H"], strict=True):
        lines.append(f"  {lab:<{w}}  " + "  ".join(f"{x:+.4e}" for x in row))
    lines.append(f"{robot.name}: gravity torque tau_G at the neutral pose [Nm]")
    for lab, t in zip(d["dofs"], d["tau_G"], strict=True):
        lines.append(f"  {lab:<{w}}  {t:+.4e}")
    return lines
