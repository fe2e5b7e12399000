"""How a user's robot is driven: the joints its own actuators drive and the force they can give,
default PD gains from the coupled inertia, and whether a PD loop is stable at a physics step.

Host code over a ``mujoco.MjModel`` (NumPy). Units: N m and rad for hinges, N and m for slides.

Stability is predicted from the linearised dynamics at a pose: mass matrix M (armature included,
all dofs, so passive joints couple in), stiffness K (the PD gains on the driven dofs, joint
springs) and damping D (the PD's kd, the joints' damping). One physics step of MuJoCo's integrator
is then a linear map of (q, v); it diverges when that map's spectral radius exceeds 1:

* ``Euler`` (semi-implicit, joint damping implicit): ``v+ = v + h (M + h Dj)^-1 (-K q - D v)``,
  ``q+ = q + h v+``;
* ``implicit`` / ``implicitfast`` (every velocity derivative implicit, the PD's kd included):
  the same with ``(M + h D)^-1``;
* ``RK4``: the degree-4 Taylor polynomial of ``h A``, ``A = [[0, I], [-M^-1 K, -M^-1 D]]``.
"""

import math

import mujoco
import numpy as np

BANDWIDTH = 30.0  # rad/s: default closed-loop bandwidth, the fastest coupled mode (as the SCARA's)
ERROR_AT_LIMIT = 0.1  # rad or m: the tracking error at which default gains ask for the force limit
_JOINT_TRN = (int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_JOINTINPARENT))
_LEARNABLE = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
_GROWTH_TOL = 1e-6  # spectral radius above 1 + this: diverges (rigid modes sit at 1 within ~1e-8)
MAX_SUBSTEPS = 1000  # sim.n_substeps' upper range


def driven_joints(model: mujoco.MjModel) -> list[int]:
    """Ids of the hinge and slide joints that the model's own actuators drive, in model order."""
    driven = {int(model.actuator_trnid[a, 0]) for a in range(model.nu) if model.actuator_trntype[a] in _JOINT_TRN}
    return sorted(j for j in driven if int(model.jnt_type[j]) in _LEARNABLE)


def actuator_limits(model: mujoco.MjModel, joints) -> np.ndarray:
    """[J, 2] (lo, hi) joint force the model's own actuators can apply to each joint (summed over
    the actuators on it; +-inf where any is unlimited or none drives it): an actuator's force is
    ``gain * ctrl`` within ``ctrlrange`` for a motor (fixed gain, no bias), within ``forcerange``
    where force-limited, and reaches the joint times its gear."""
    out = np.zeros((len(joints), 2))
    for i, j in enumerate(joints):
        acts = [a for a in range(model.nu)
                if model.actuator_trntype[a] in _JOINT_TRN and model.actuator_trnid[a, 0] == j]
        if not acts:
            out[i] = (-math.inf, math.inf)
        for a in acts:
            lo, hi = -math.inf, math.inf
            motor = (model.actuator_gaintype[a] == mujoco.mjtGain.mjGAIN_FIXED
                     and model.actuator_biastype[a] == mujoco.mjtBias.mjBIAS_NONE
                     and model.actuator_dyntype[a] == mujoco.mjtDyn.mjDYN_NONE)
            if motor and model.actuator_ctrllimited[a]:
                lo, hi = sorted(model.actuator_gainprm[a, 0] * model.actuator_ctrlrange[a])
            if model.actuator_forcelimited[a]:
                lo, hi = max(lo, model.actuator_forcerange[a, 0]), min(hi, model.actuator_forcerange[a, 1])
            lo, hi = sorted((lo * model.actuator_gear[a, 0], hi * model.actuator_gear[a, 0]))
            out[i] += (lo, hi)
    return np.nan_to_num(out, nan=0.0, posinf=math.inf, neginf=-math.inf)  # nan: a zero gear


def force_limits(model: mujoco.MjModel, joints) -> np.ndarray:
    """[J, 2] (lo, hi) force that reaches each joint: :func:`actuator_limits` within the joint's
    own ``actuatorfrcrange`` where it has one (MuJoCo clips ``qfrc_actuator`` there)."""
    out = actuator_limits(model, joints)
    for i, j in enumerate(joints):
        if model.jnt_actfrclimited[j]:
            lo, hi = model.jnt_actfrcrange[j]
            out[i] = max(out[i, 0], lo), min(out[i, 1], hi)
    return out


def mass_matrix(model: mujoco.MjModel, qpos: np.ndarray) -> np.ndarray:
    """[nv, nv] joint-space inertia (armature included) at the configuration ``qpos`` [nq]."""
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    return full


def default_gains(inertia: np.ndarray, dofs, limits: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Default PD gains ([J] kp, [J] kd) of the driven ``dofs`` from the [nv, nv] mass matrix.

    ``kp = c I w^2`` with I the diagonal inertia and w = :data:`BANDWIDTH`, where c <= 1 slows
    every gain alike until the fastest mode of the coupled system (generalised eigenvalues of K
    against the whole mass matrix, passive joints free) is at w; then kp is capped where a
    tracking error of :data:`ERROR_AT_LIMIT` would ask for more than the joint's force limit
    ``limits`` [J, 2]; ``kd = 2 sqrt(kp I)`` (each joint critically damped on its own), slowed
    alike until no coupled mode decays faster than a critically damped one at the fastest
    coupled frequency (largest eigenvalue of D against M at most 2 sqrt(that of K)).
    """
    dofs = np.asarray(dofs, int)
    diag = inertia[dofs, dofs]
    kp = BANDWIDTH**2 * diag
    fastest = _largest_mode(inertia, dofs, kp)
    kp = kp * min(1.0, BANDWIDTH**2 / fastest) if fastest > 0 else kp
    kp = np.minimum(kp, np.max(np.abs(limits), axis=1) / ERROR_AT_LIMIT)
    kd = 2 * np.sqrt(kp * diag)
    rate = _largest_mode(inertia, dofs, kd)
    return kp, kd * min(1.0, 2 * np.sqrt(_largest_mode(inertia, dofs, kp)) / rate) if rate > 0 else kd


def _largest_mode(inertia: np.ndarray, dofs: np.ndarray, gains: np.ndarray) -> float:
    """Largest lambda with G v = lambda M v, G the [nv, nv] diagonal of ``gains`` at ``dofs``."""
    matrix = np.zeros_like(inertia)
    matrix[dofs, dofs] = gains
    inv = np.linalg.inv(np.linalg.cholesky(inertia))
    return float(np.max(np.linalg.eigvalsh(inv @ matrix @ inv.T)))


class Linearised:
    """The PD-controlled robot linearised at a pose: M, K, D (see the module docstring)."""

    def __init__(self, model: mujoco.MjModel, qpos: np.ndarray, dofs, kp: np.ndarray, kd: np.ndarray):
        self.model, self.dofs = model, np.asarray(dofs, int)
        self.inertia = mass_matrix(model, qpos)
        self.kp, self.kd = np.asarray(kp, float), np.asarray(kd, float)
        nv = model.nv
        spring = np.zeros(nv)
        for j in range(model.njnt):
            if int(model.jnt_type[j]) in _LEARNABLE:
                spring[model.jnt_dofadr[j]] = model.jnt_stiffness[j]
        self.spring, self.damping = np.diag(spring), np.diag(model.dof_damping.astype(float))

    def step_map(self, h: float, scale: float = 1.0) -> np.ndarray:
        """[2 nv, 2 nv] one physics step of length ``h`` on (q, v), with kp x ``scale`` and kd x sqrt(scale)."""
        nv = self.model.nv
        stiffness, pd_damping = self.spring.copy(), np.zeros((nv, nv))
        stiffness[self.dofs, self.dofs] += scale * self.kp
        pd_damping[self.dofs, self.dofs] = math.sqrt(scale) * self.kd
        damping = pd_damping + self.damping
        integrator = int(self.model.opt.integrator)
        eye = np.eye(nv)
        if integrator == int(mujoco.mjtIntegrator.mjINT_RK4):
            minv = np.linalg.inv(self.inertia)
            a = np.block([[np.zeros((nv, nv)), eye], [-minv @ stiffness, -minv @ damping]]) * h
            term, out = np.eye(2 * nv), np.eye(2 * nv)
            for k in range(1, 5):
                term = term @ a / k
                out = out + term
            return out
        implicit = self.damping if integrator == int(mujoco.mjtIntegrator.mjINT_EULER) else damping
        minv = np.linalg.inv(self.inertia + h * implicit)
        a_q, a_v = -minv @ stiffness, -minv @ damping
        return np.block([[eye + h * h * a_q, h * (eye + h * a_v)], [h * a_q, eye + h * a_v]])

    def growth(self, h: float, scale: float = 1.0) -> tuple[float, int]:
        """(spectral radius of one step, the dof that moves most in its fastest-growing mode)."""
        values, vectors = np.linalg.eig(self.step_map(h, scale))
        k = int(np.argmax(np.abs(values)))
        return float(np.abs(values[k])), int(np.argmax(np.abs(vectors[: self.model.nv, k])))

    def stable(self, h: float, scale: float = 1.0) -> bool:
        return self.growth(h, scale)[0] <= 1 + _GROWTH_TOL

    def stable_substeps(self, dt: float, n_substeps: int) -> int | None:
        """The fewest substeps (>= ``n_substeps``) per DMP step ``dt`` that are stable; None above
        :data:`MAX_SUBSTEPS`."""
        hi = n_substeps
        while not self.stable(dt / hi):
            if hi >= MAX_SUBSTEPS:
                return None
            hi = min(2 * hi, MAX_SUBSTEPS)
        lo = max(n_substeps, hi // 2)
        while lo < hi:
            mid = (lo + hi) // 2
            lo, hi = (lo, mid) if self.stable(dt / mid) else (mid + 1, hi)
        return hi

    def stable_scale(self, h: float) -> float:
        """The largest factor of kp (kd x its square root) that is stable at ``h`` (bisection)."""
        lo, hi = 0.0, 1.0
        for _ in range(30):
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if self.stable(h, mid) else (lo, mid)
        return lo
