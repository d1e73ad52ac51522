"""The per-muscle ECU gains as a C header for the firmware (``msk tune-force --emit-c gains.h``): one struct
per muscle, indexed like robot.toml and addressed by ECU node/channel, for the laws of Section 5.1 (force state
feedback Eq. 5.9-5.13, PD baseline, actuator position PD; units SI)."""

from __future__ import annotations

from pathlib import Path

from msk.core.errors import InputError
from msk.ecu.gainset import SCHEMA, GainSet
from msk.model.robot import Robot

__all__ = ["c_header", "write_c_header"]


def _c_float(x: float) -> str:
    s = f"{float(x):.9g}"
    if "e" not in s and "." not in s and "inf" not in s and "nan" not in s:
        s += ".0"
    return s + "f"


def _c_string(s: str) -> str:
    """A C string literal (backslash and double quote escaped; ``?`` as ``\\?`` so that no trigraph forms)."""
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"').replace("?", "\\?") + '"'


def c_header(gains: GainSet, robot: Robot) -> str:
    """A C header with the per-muscle gains, indexed like robot.toml and addressed by ECU node/channel."""
    guard = "MSK_FORCE_GAINS_H"
    lines = [
        f"/* Low-level ECU gains for robot \"{gains.robot}\", written by `msk tune-force` (schema {SCHEMA}).",
        " * Laws (x = (i_A, theta_dot, f); clamp |v_A| to voltage_limit; hold for one period):",
        " *   state feedback: v_A = -(k[0] i_A + k[1] theta_dot + k[2] f) + V f_ref",
        " *   PD force:       v_A = pd_kp (f_ref - f) - pd_kd (f[n] - f[n-1]) / MSK_ECU_PERIOD + pd_ff f_ref",
        " *   position PD:    v_A = pos_kp (theta_ref - theta) - pos_kd theta_dot + pos_ff f",
        " * Units: SI (A, rad, rad/s, N, V, s). */",
        f"#ifndef {guard}",
        f"#define {guard}",
        "",
        f"#define MSK_ECU_PERIOD {_c_float(gains.period)}",
        f"#define MSK_NUM_MUSCLES {len(gains.muscles)}",
        "",
        "typedef struct {",
        "    const char *name;",
        "    unsigned char node;     /* CAN node of the ECU */",
        "    unsigned char channel;  /* motor channel on that ECU (0 or 1) */",
        "    float k[3];             /* state feedback [V/A, V s/rad, V/N] */",
        "    float V;                /* pre-filter [V/N] */",
        "    float pd_kp, pd_kd, pd_ff;     /* [V/N], [V s/N], [V/N] */",
        "    float pos_kp, pos_kd, pos_ff;  /* [V/rad], [V s/rad], [V/N] */",
        "    float voltage_limit;    /* [V] */",
        "} msk_muscle_gains_t;",
        "",
        "static const msk_muscle_gains_t MSK_MUSCLE_GAINS[MSK_NUM_MUSCLES] = {",
    ]
    for g in gains.muscles:
        m = robot.muscle(g.name)
        k = ", ".join(_c_float(x) for x in g.k)
        lines.append(f"    {{{_c_string(g.name)}, {m.ecu_node}, {m.ecu_channel}, {{{k}}}, {_c_float(g.V)}, "
                     f"{_c_float(g.pd_kp)}, {_c_float(g.pd_kd)}, {_c_float(g.pd_ff)}, "
                     f"{_c_float(g.position_kp)}, {_c_float(g.position_kd)}, {_c_float(g.position_ff)}, "
                     f"{_c_float(g.voltage_limit)}}},")
    lines += ["};", "", f"#endif /* {guard} */", ""]
    return "\n".join(lines)


def write_c_header(path: str | Path, gains: GainSet, robot: Robot) -> Path:
    """Write :func:`c_header` to ``path``."""
    p = Path(path)
    try:
        p.write_text(c_header(gains, robot))
    except OSError as e:
        raise InputError(f"cannot write the C header {p}: {e.strerror or e}") from e
    return p
