"""The rigid skeleton: Pinocchio model, joint bookkeeping and the dynamics terms the controllers need.

Configuration ``alpha`` is Pinocchio's ``q`` (a spherical joint holds a unit
quaternion in Pinocchio's order x, y, z, w; see :mod:`msk.model.quaternion`),
velocity ``v`` is Pinocchio's tangent vector (a spherical joint's three entries
are the angular velocity in the joint's moving frame, as in Section 4.1.2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from numba import njit
from numpy.typing import ArrayLike, NDArray

from msk.core.errors import RobotDescriptionError
from msk.model import quaternion as quat

Array = NDArray[np.float64]

# Pinocchio joint short names -> msk joint kind and (for 1-dof joints) the local axis.
_REVOLUTE_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0),
                  "JointModelRZ": (0.0, 0.0, 1.0)}
_PRISMATIC_AXES = {"JointModelPX": (1.0, 0.0, 0.0), "JointModelPY": (0.0, 1.0, 0.0),
                   "JointModelPZ": (0.0, 0.0, 1.0)}


@dataclass(frozen=True)
class Joint:
    """One skeleton joint as msk sees it.

    ``kind`` is ``revolute``, ``prismatic`` or ``spherical``; ``idx_q``/``nq`` and
    ``idx_v``/``nv`` locate it in ``alpha`` and ``v``; ``axis`` is the motion axis
    of a 1-dof joint in its own frame; ``lower``/``upper`` its position limits
    from the skeleton file [rad or m] (``None`` if the file gives none).
    """

    name: str
    kind: str
    index: int
    idx_q: int
    nq: int
    idx_v: int
    nv: int
    axis: tuple[float, float, float]
    lower: float | None
    upper: float | None

    @property
    def is_spherical(self) -> bool:
        return self.kind == "spherical"


def _joint_kind(jm: pin.JointModel) -> tuple[str, tuple[float, float, float]]:
    name = jm.shortname()
    if name in _REVOLUTE_AXES:
        return "revolute", _REVOLUTE_AXES[name]
    if name in _PRISMATIC_AXES:
        return "prismatic", _PRISMATIC_AXES[name]
    if name == "JointModelRevoluteUnaligned":
        return "revolute", tuple(float(a) for a in jm.extract().axis)  # type: ignore[return-value]
    if name == "JointModelPrismaticUnaligned":
        return "prismatic", tuple(float(a) for a in jm.extract().axis)  # type: ignore[return-value]
    if name == "JointModelSpherical":
        return "spherical", (0.0, 0.0, 1.0)
    raise ValueError(name)


def load_skeleton_model(path: str | Path) -> pin.Model:
    """Load a skeleton file into Pinocchio: rlmdl XML (Listing B.1), URDF or MJCF, chosen by content."""
    path = Path(path)
    if not path.is_file():
        raise RobotDescriptionError(path, None, "skeleton file not found")
    suffix = path.suffix.lower()
    try:
        head = path.read_text(errors="replace")[:4096]
    except OSError as e:
        raise RobotDescriptionError(path, None, f"cannot read skeleton file: {e}") from e
    if "<rlmdl" in head:
        from msk.model.rlmdl import load_rlmdl

        return check_model(load_rlmdl(path), path)
    model = None
    try:
        if suffix == ".urdf" or "<robot" in head:
            _check_urdf_numbers(path)
            model = pin.buildModelFromUrdf(str(path))
        elif "<mujoco" in head:
            root = _check_mjcf_numbers(path)
            model = pin.buildModelFromMJCF(str(path))
            model.gravity.linear = _mjcf_gravity(root, path)
    except RobotDescriptionError:
        raise
    except Exception as e:  # Pinocchio raises ValueError/RuntimeError with C++ text
        raise RobotDescriptionError(path, None, f"skeleton file does not parse: {e}") from e
    if model is None:
        raise RobotDescriptionError(path, None, "unknown skeleton format (expected rlmdl XML, URDF or MJCF)")
    return check_model(model, path)


#: URDF attributes that hold numbers (urdfdom only prints an error for a bad one and goes on).
_URDF_NUMBERS = {"mass": ("value",), "inertia": ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"),
                 "origin": ("xyz", "rpy"), "axis": ("xyz",), "limit": ("lower", "upper", "effort", "velocity")}


def _check_urdf_numbers(path: Path) -> None:
    """Every number of a URDF's links and joints parses and is finite; every <inertial> has a <mass>."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise RobotDescriptionError(path, None, f"not valid XML: {e}") from None
    for owner in list(root.iter("link")) + list(root.iter("joint")):
        oname = owner.get("name", "?")
        for el in owner.iter():
            for attr in _URDF_NUMBERS.get(el.tag, ()):
                text = el.get(attr)
                if text is not None and not _finite_numbers(text):
                    raise RobotDescriptionError(path, f"{owner.tag} {oname!r} <{el.tag} {attr}>",
                                                f"expected finite numbers, got {text!r}")
        if owner.tag == "link":
            for inertial in owner.findall("inertial"):
                if inertial.find("mass") is None or inertial.find("mass").get("value") is None:  # type: ignore[union-attr]
                    raise RobotDescriptionError(path, f"link {oname!r} <inertial>", "has no <mass value=...>")
                if inertial.find("inertia") is None:
                    raise RobotDescriptionError(path, f"link {oname!r} <inertial>", "has no <inertia .../>")


def _finite_numbers(text: str) -> bool:
    """Whether an XML attribute holds one or more whitespace-separated finite numbers."""
    try:
        vals = [float(x) for x in text.split()]
    except ValueError:
        return False
    return bool(vals) and all(np.isfinite(vals))


#: MJCF attributes that hold numbers (Pinocchio skips some, e.g. a NaN ``<option gravity>``).
_MJCF_NUMBERS = ("pos", "quat", "euler", "axisangle", "xyaxes", "zaxis", "axis", "range", "mass", "diaginertia",
                 "fullinertia", "gravity", "size", "fromto", "armature", "damping", "stiffness", "ref",
                 "springref", "timestep")


def _mjcf_gravity(root: Any, path: Path) -> np.ndarray:
    """An MJCF file's ``<option gravity>`` [m/s^2] (``root``: its parsed XML), MuJoCo's default (0, 0, -9.81)
    without one.  Pinocchio's MJCF parser ignores the attribute (Pinocchio 4.1.0 loads ``gravity="0 0 9.81"``
    as -9.81 z), so msk reads it itself."""
    g = np.array([0.0, 0.0, -9.81])
    for opt in root.iter("option"):
        if opt.get("gravity") is not None:
            vals = [float(x) for x in opt.get("gravity", "").split()]
            if len(vals) != 3:
                raise RobotDescriptionError(path, "<option> gravity", f"expected 3 numbers, got {len(vals)}")
            g = np.array(vals)
    return g


def _check_mjcf_numbers(path: Path) -> Any:
    """Every numeric attribute of an MJCF file parses and is finite; returns the parsed XML root."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise RobotDescriptionError(path, None, f"not valid XML: {e}") from None
    for el in root.iter():
        for attr in _MJCF_NUMBERS:
            text = el.get(attr)
            if text is not None and not _finite_numbers(text):
                label = f"<{el.tag} name={el.get('name')!r}>" if el.get("name") else f"<{el.tag}>"
                raise RobotDescriptionError(path, f"{label} {attr}", f"expected finite numbers, got {text!r}")
    return root


def check_model(model: pin.Model, path: str | Path) -> pin.Model:
    """Refuse a skeleton whose physics is impossible: every moving body has a finite mass > 0, a finite
    centre of mass and a rotational inertia that is symmetric positive definite and whose principal moments
    obey the triangle inequality (I1 <= I2 + I3); joint axes are finite and non-zero; position limits are
    not reversed; gravity is finite."""
    src = Path(path)
    g = np.asarray(model.gravity.linear, dtype=float)
    if not np.all(np.isfinite(g)):
        raise RobotDescriptionError(src, "gravity", f"must be finite, got {g.tolist()}")
    for j in range(1, model.njoints):
        jm = model.joints[j]
        jname = model.names[j]
        short = jm.shortname()
        if short in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
            axis = np.asarray(jm.extract().axis, dtype=float)
            if not np.all(np.isfinite(axis)) or np.linalg.norm(axis) < 1e-9:
                raise RobotDescriptionError(src, f"joint {jname!r}: axis",
                                            f"must be a finite, non-zero vector, got {axis.tolist()}")
        if short != "JointModelSpherical" and jm.nq == 1:
            lo = float(model.lowerPositionLimit[jm.idx_q])
            hi = float(model.upperPositionLimit[jm.idx_q])
            if np.isfinite(lo) and np.isfinite(hi) and hi < lo:
                raise RobotDescriptionError(src, f"joint {jname!r}: range",
                                            f"lower limit {lo:g} is above the upper limit {hi:g}")
        inertia = model.inertias[j]
        mass = float(inertia.mass)
        where = f"body of joint {jname!r}"
        if not np.isfinite(mass) or mass <= 0:
            raise RobotDescriptionError(src, f"{where}: mass", f"must be a finite number > 0 kg, got {mass:g}")
        lever = np.asarray(inertia.lever, dtype=float)
        if not np.all(np.isfinite(lever)):
            raise RobotDescriptionError(src, f"{where}: centre of mass", f"must be finite, got {lever.tolist()}")
        rot = np.asarray(inertia.inertia, dtype=float)
        if not np.all(np.isfinite(rot)):
            raise RobotDescriptionError(src, f"{where}: inertia", "must be finite")
        ev = np.linalg.eigvalsh(0.5 * (rot + rot.T))
        if ev[0] <= 0:
            raise RobotDescriptionError(src, f"{where}: inertia",
                                        f"must be positive definite, got principal moments {ev.tolist()} kg m^2")
        if ev[2] > (ev[0] + ev[1]) * (1 + 1e-6):
            raise RobotDescriptionError(src, f"{where}: inertia",
                                        f"principal moments {ev.tolist()} kg m^2 break the triangle inequality "
                                        "(each must be at most the sum of the other two)")
    return model


# ---- compiled per-step forms (the host loop's: one call per operation, no array overhead) -----------------
# ``jt`` is a skeleton's joint table (:attr:`Skeleton.joint_table`): one row (spherical 0/1, idx_q, idx_v) per
# joint.  A 1-dof joint is a vector space (q + v dt, q1 - q0); a spherical joint's quaternion (x, y, z, w)
# follows Pinocchio's SO(3) operations (exp3 / log3 of pinocchio/spatial/explog-quaternion.hxx, the product
# of Eigen's quaternions, first-order renormalisation), so the results equal ``pin.integrate`` /
# ``pin.difference`` to rounding.

_EPS = float(np.finfo(float).eps)
_EXP3_PREC = _EPS ** 0.25          # Pinocchio's TaylorSeriesExpansion<double>::precision<3>()
_LOG3_PREC = _EPS ** (1.0 / 3.0)   # precision<2>()


@njit(cache=True)
def normalize_into(jt: NDArray[np.int64], a: Array) -> None:
    """:meth:`Skeleton.normalize` in place: every spherical quaternion to unit norm (Eq. A.44), on the
    hemisphere w >= 0 (Section 5.2)."""
    for j in range(jt.shape[0]):
        if jt[j, 0]:
            iq = jt[j, 1]
            n = math.sqrt(a[iq] * a[iq] + a[iq + 1] * a[iq + 1] + a[iq + 2] * a[iq + 2] + a[iq + 3] * a[iq + 3])
            for i in range(4):
                a[iq + i] /= n
            if a[iq + 3] < 0:
                for i in range(4):
                    a[iq + i] *= -1.0


@njit(cache=True)
def integrate_into(jt: NDArray[np.int64], q: Array, v: Array, dt: float, out: Array) -> None:
    """:meth:`Skeleton.integrate`: out = q (+) v dt on the configuration manifold [rad] (the exact exponential
    map, Pinocchio's ``integrate``; ``out`` may be ``q``)."""
    for j in range(jt.shape[0]):
        iq, iv = jt[j, 1], jt[j, 2]
        if jt[j, 0]:
            wx, wy, wz = v[iv] * dt, v[iv + 1] * dt, v[iv + 2] * dt
            t2 = wx * wx + wy * wy + wz * wz
            if t2 > _EXP3_PREC:
                t = math.sqrt(t2 + _EPS * _EPS)
                ha = 0.5 * t
                s = math.sin(ha)
                pw, px, py, pz = math.cos(ha), s * (wx / t), s * (wy / t), s * (wz / t)
            else:
                h = t2 / 4
                c = 0.5 * (1.0 - h / 6.0 + h * h / 120.0)
                pw, px, py, pz = 1.0 - h / 2 + h * h / 24, c * wx, c * wy, c * wz
            x, y, z, w = q[iq], q[iq + 1], q[iq + 2], q[iq + 3]
            rw = w * pw - x * px - y * py - z * pz
            rx = w * px + x * pw + y * pz - z * py
            ry = w * py + y * pw + z * px - x * pz
            rz = w * pz + z * pw + x * py - y * px
            k = (3.0 - (rx * rx + ry * ry + rz * rz + rw * rw)) / 2.0
            out[iq], out[iq + 1], out[iq + 2], out[iq + 3] = rx * k, ry * k, rz * k, rw * k
        else:
            out[iq] = q[iq] + v[iv] * dt


@njit(cache=True)
def difference_into(jt: NDArray[np.int64], q0: Array, q1: Array, out: Array) -> None:
    """:meth:`Skeleton.difference`: the tangent vector out with q1 = q0 (+) out (moving frame) [rad]."""
    for j in range(jt.shape[0]):
        iq, iv = jt[j, 1], jt[j, 2]
        if jt[j, 0]:
            # conj(q0) * q1, then Pinocchio's log3
            x0, y0, z0, w0 = -q0[iq], -q0[iq + 1], -q0[iq + 2], q0[iq + 3]
            x1, y1, z1, w1 = q1[iq], q1[iq + 1], q1[iq + 2], q1[iq + 3]
            w = w0 * w1 - x0 * x1 - y0 * y1 - z0 * z1
            x = w0 * x1 + x0 * w1 + y0 * z1 - z0 * y1
            y = w0 * y1 + y0 * w1 + z0 * x1 - x0 * z1
            z = w0 * z1 + z0 * w1 + x0 * y1 - y0 * x1
            n2 = x * x + y * y + z * z
            n = math.sqrt(n2 + _EPS * _EPS)
            s = 1.0 if w >= 0.0 else -1.0
            w, x, y, z = s * w, s * x, s * y, s * z
            if n2 < _LOG3_PREC:
                yx = n / w
                th = 2.0 * (1.0 - n2 / (w * w) / 3.0) * yx
                h = th * th / 4.0
                inv_sinc = 2.0 * (1.0 + h / 6.0 + 7.0 / 360.0 * h * h)
            else:
                th2 = math.atan2(n, w)
                inv_sinc = 2.0 * th2 / math.sin(th2)
            out[iv], out[iv + 1], out[iv + 2] = inv_sinc * x, inv_sinc * y, inv_sinc * z
        else:
            out[iv] = q1[iq] - q0[iq]


@njit(cache=True)
def error_into(jt: NDArray[np.int64], a: Array, r: Array, cross: float, out: Array) -> None:
    """:meth:`Skeleton.error` (``cross`` +1, moving frame) or :meth:`Skeleton.error_fixed` (-1): dq of Eq. 5.23
    with Eq. 5.19 for the spherical joints [rad] (the same operations as :meth:`Skeleton._error`)."""
    for j in range(jt.shape[0]):
        iq, iv = jt[j, 1], jt[j, 2]
        if jt[j, 0]:
            x, y, z, w = a[iq], a[iq + 1], a[iq + 2], a[iq + 3]
            xr, yr, zr, wr = r[iq], r[iq + 1], r[iq + 2], r[iq + 3]
            s = 1.0 if w >= 0.0 else -1.0
            sr = 1.0 if wr >= 0.0 else -1.0
            w, x, y, z = s * w, s * x, s * y, s * z
            wr, xr, yr, zr = sr * wr, sr * xr, sr * yr, sr * zr
            out[iv] = w * xr - wr * x + cross * (yr * z - zr * y)
            out[iv + 1] = w * yr - wr * y + cross * (zr * x - xr * z)
            out[iv + 2] = w * zr - wr * z + cross * (xr * y - yr * x)
        else:
            out[iv] = r[iq] - a[iq]


class Skeleton:
    """A fixed-base tree of revolute, prismatic and spherical joints, with its dynamics (Eq. 4.12-4.17)."""

    def __init__(self, model: pin.Model, source: str | Path = "<model>") -> None:
        self.model = model
        self.data = model.createData()
        self.source = Path(source)
        joints = []
        for j in range(1, model.njoints):
            jm = model.joints[j]
            try:
                kind, axis = _joint_kind(jm)
            except ValueError:
                raise RobotDescriptionError(
                    self.source, f"joint {model.names[j]!r}",
                    f"joint type {jm.shortname()} is not supported (msk handles revolute, prismatic and "
                    "spherical joints on a fixed base; give a continuous joint limits, remove a free joint)",
                ) from None
            lo = hi = None
            if kind != "spherical":
                lo_v = float(model.lowerPositionLimit[jm.idx_q])
                hi_v = float(model.upperPositionLimit[jm.idx_q])
                if np.isfinite(lo_v) and np.isfinite(hi_v) and hi_v > lo_v and (hi_v - lo_v) < 1e6:
                    lo, hi = lo_v, hi_v
            joints.append(Joint(model.names[j], kind, j, jm.idx_q, jm.nq, jm.idx_v, jm.nv, axis, lo, hi))
        self.joints: tuple[Joint, ...] = tuple(joints)
        self._by_name = {j.name: j for j in joints}
        # per-step helpers (the host loop's): the spherical joints' q offsets, (spherical, idx_q, idx_v) of
        # every joint, the strictly lower triangle of H (CRBA fills the upper one)
        self._sph_q = tuple(j.idx_q for j in joints if j.is_spherical)
        self._jinfo = tuple((j.is_spherical, j.idx_q, j.idx_v) for j in joints)
        #: the joint table of the compiled per-step forms (:func:`integrate_into` ...): (spherical, idx_q, idx_v)
        self.joint_table = np.array([(int(j.is_spherical), j.idx_q, j.idx_v) for j in joints],
                                    dtype=np.int64).reshape(-1, 3)
        self._lower = np.tril_indices(model.nv, -1)

    # ---- bookkeeping -------------------------------------------------------------------------------
    @property
    def nq(self) -> int:
        return int(self.model.nq)

    @property
    def nv(self) -> int:
        return int(self.model.nv)

    def joint(self, name: str) -> Joint:
        """The joint called ``name``; raises KeyError with the valid names."""
        try:
            return self._by_name[name]
        except KeyError:
            raise KeyError(f"unknown joint {name!r}; the skeleton has {', '.join(self._by_name)}") from None

    def has_frame(self, name: str) -> bool:
        return name == "base" or self.model.existFrame(name)

    def frame_id(self, name: str) -> int:
        """Pinocchio frame index of ``name``; ``base`` names the fixed root (``universe``)."""
        if name == "base":
            return 0
        if not self.model.existFrame(name):
            raise KeyError(name)
        return int(self.model.getFrameId(name))

    def frame_names(self) -> list[str]:
        return ["base"] + [f.name for f in self.model.frames[1:]]

    def neutral(self) -> Array:
        """The zero configuration: revolute angles 0, spherical joints at the identity quaternion."""
        return np.array(pin.neutral(self.model))

    def normalize(self, alpha: ArrayLike) -> Array:
        """Normalise every spherical quaternion (Eq. A.44), put it on the hemisphere w >= 0 (Section 5.2)."""
        a = np.array(alpha, dtype=float)
        for iq in self._sph_q:
            qv = a[iq:iq + 4]
            x, y, z, w = qv.tolist()
            qv /= math.sqrt(x * x + y * y + z * z + w * w)   # the norm summed as normalize_into sums it: same bits
            if qv[3] < 0:
                qv *= -1.0
        return a

    def total_mass(self) -> float:
        return float(sum(self.model.inertias[i].mass for i in range(1, self.model.njoints)))

    # ---- dynamics (Eq. 4.12-4.14) ----------------------------------------------------------------
    def mass_matrix(self, alpha: ArrayLike) -> Array:
        """Joint-space inertia H(alpha) of Eq. 4.14 [kg m^2], symmetric (nv x nv)."""
        h = np.array(pin.crba(self.model, self.data, np.asarray(alpha, dtype=float)))
        lo = self._lower
        h[lo] = h.T[lo]                          # the upper triangle mirrored (CRBA fills only that)
        return h

    def coriolis(self, alpha: ArrayLike, v: ArrayLike) -> Array:
        """Coriolis and centrifugal vector C(alpha, v) v of Eq. 4.14 [Nm]."""
        a, vv = np.asarray(alpha, dtype=float), np.asarray(v, dtype=float)
        return np.array(pin.nonLinearEffects(self.model, self.data, a, vv)) - self.gravity(a)

    def coriolis_matrix(self, alpha: ArrayLike, v: ArrayLike) -> Array:
        """Coriolis matrix C(alpha, v) with dH/dt - 2C skew-symmetric (Eq. 4.13) [kg m^2/s]."""
        return np.array(pin.computeCoriolisMatrix(self.model, self.data, np.asarray(alpha, float),
                                                  np.asarray(v, float)))

    def gravity(self, alpha: ArrayLike) -> Array:
        """Gravity torques tau_G(alpha) of Eq. 4.14 [Nm]."""
        return np.array(pin.computeGeneralizedGravity(self.model, self.data, np.asarray(alpha, dtype=float)))

    def inverse_dynamics(self, alpha: ArrayLike, v: ArrayLike, a: ArrayLike) -> Array:
        """tau = H(alpha) a + C(alpha, v) v + tau_G(alpha) (Eq. 4.12/4.14) by RNEA [Nm]."""
        return np.array(pin.rnea(self.model, self.data, np.asarray(alpha, float), np.asarray(v, float),
                                 np.asarray(a, float)))

    def forward_dynamics(self, alpha: ArrayLike, v: ArrayLike, tau: ArrayLike) -> Array:
        """Joint accelerations a = H^-1 (tau - C v - tau_G) (Eq. 4.14 solved for a) by ABA [rad/s^2]."""
        return np.array(pin.aba(self.model, self.data, np.asarray(alpha, float), np.asarray(v, float),
                                np.asarray(tau, float)))

    # ---- configuration space ---------------------------------------------------------------------
    def integrate(self, alpha: ArrayLike, v: ArrayLike, dt: float = 1.0) -> Array:
        """alpha (+) v dt on the configuration manifold (the exact exponential map; quaternions stay unit)."""
        return np.array(pin.integrate(self.model, np.asarray(alpha, float), np.asarray(v, float) * dt))

    def difference(self, alpha0: ArrayLike, alpha1: ArrayLike) -> Array:
        """Tangent vector v with alpha1 = alpha0 (+) v (Pinocchio's ``difference``; moving frame)."""
        return np.array(pin.difference(self.model, np.asarray(alpha0, float), np.asarray(alpha1, float)))

    def A(self, alpha: ArrayLike) -> Array:
        """A(alpha) of Eq. 4.15-4.16 (nq x nv): d(alpha)/dt = A(alpha) v.

        1 for a revolute or prismatic joint, 1/2 U(Q)^T (Eq. A.43) for a spherical one, with its rows
        permuted from the thesis' (eta, eps) order into Pinocchio's (x, y, z, w).
        """
        a = np.asarray(alpha, dtype=float)
        out = np.zeros((self.nq, self.nv))
        for j in self.joints:
            if j.is_spherical:
                qt = quat.to_thesis(a[j.idx_q:j.idx_q + 4])
                block = 0.5 * quat.U(qt).T  # rows (eta, e1, e2, e3)
                out[j.idx_q:j.idx_q + 3, j.idx_v:j.idx_v + 3] = block[1:4]
                out[j.idx_q + 3, j.idx_v:j.idx_v + 3] = block[0]
            else:
                out[j.idx_q, j.idx_v] = 1.0
        return out

    def error(self, alpha: ArrayLike, alpha_ref: ArrayLike) -> Array:
        """Joint-space error dq (nv) of Eq. 5.23 in the moving frame, the one the controllers use.

        ``q_ref - q`` for 1-dof joints; for a spherical joint the moving-frame form of Eq. 5.19
        (:func:`msk.model.quaternion.error_moving`), consistent with ``v``.
        """
        return self._error(alpha, alpha_ref, 1.0)

    def error_fixed(self, alpha: ArrayLike, alpha_ref: ArrayLike) -> Array:
        """dq of Eq. 5.23 with Eq. 5.19 taken literally (fixed-frame form), as run logs record it."""
        return self._error(alpha, alpha_ref, -1.0)

    def _error(self, alpha: ArrayLike, alpha_ref: ArrayLike, cross: float) -> Array:
        """Eq. 5.23 with Eq. 5.19 for the spherical joints: ``cross`` +1 the moving-frame form
        (:func:`msk.model.quaternion.error_moving`), -1 the fixed-frame one (:func:`~msk.model.quaternion.error_fixed`),
        written out on Python floats (the same operations as those functions, without their array overhead)."""
        a = np.asarray(alpha, dtype=float).tolist()
        r = np.asarray(alpha_ref, dtype=float).tolist()
        out = np.empty(self.nv)
        for sph, iq, iv in self._jinfo:
            if sph:
                # hemisphere representatives (eta >= 0) in the thesis' order, then Eq. 5.19
                x, y, z, w = a[iq:iq + 4]
                xr, yr, zr, wr = r[iq:iq + 4]
                s, sr = (1.0 if w >= 0.0 else -1.0), (1.0 if wr >= 0.0 else -1.0)
                w, x, y, z = s * w, s * x, s * y, s * z
                wr, xr, yr, zr = sr * wr, sr * xr, sr * yr, sr * zr
                out[iv] = w * xr - wr * x + cross * (yr * z - zr * y)
                out[iv + 1] = w * yr - wr * y + cross * (zr * x - xr * z)
                out[iv + 2] = w * zr - wr * z + cross * (xr * y - yr * x)
            else:
                out[iv] = r[iq] - a[iq]
        return out

    def angle_errors(self, alpha: ArrayLike, alpha_ref: ArrayLike) -> dict[str, float]:
        """Geodesic angle error [rad] of every spherical joint, 2 atan2(|eps|, |eta|) of Q~ o Q_ref."""
        a, r = np.asarray(alpha, dtype=float), np.asarray(alpha_ref, dtype=float)
        return {
            j.name: quat.geodesic_angle(quat.to_thesis(a[j.idx_q:j.idx_q + 4]),
                                        quat.to_thesis(r[j.idx_q:j.idx_q + 4]))
            for j in self.joints if j.is_spherical
        }

    # ---- kinematics --------------------------------------------------------------------------------
    def frame_placement(self, alpha: ArrayLike, name: str) -> pin.SE3:
        """Placement of frame ``name`` in the base frame at ``alpha`` (``base`` = the fixed root)."""
        fid = self.frame_id(name)
        pin.forwardKinematics(self.model, self.data, np.asarray(alpha, dtype=float))
        return pin.updateFramePlacement(self.model, self.data, fid).copy()

    def point_in_base(self, alpha: ArrayLike, frame: str, point: ArrayLike) -> Array:
        """A point given in frame ``frame`` [m], expressed in the base frame [m] (for muscle anchors)."""
        return np.asarray(self.frame_placement(alpha, frame).act(np.asarray(point, dtype=float)))
