"""Quadrotor physics of the quadral-fuzzy fleet (thesis ch.4): MuJoCo/MJX model, low-level
velocity controller, kinematic surrogate, collision checks and divergence guard.

The thesis flew V-REP's stock quadricopter; it gives no airframe numbers. We use the
0.5 kg F450-class airframe of Luukkonen (2011), *Modelling and control of quadcopter*,
Aalto University, Table 1 (after Bresciani 2008): m = 0.468 kg, arm l = 0.225 m,
Ixx = Iyy = 4.856e-3, Izz = 8.801e-3 kg m², thrust k = 2.980e-6 N s², rotor drag torque
b = 1.140e-7 N m s² (so torque/thrust = b/k = 0.03826 m) and linear drag A = 0.25 kg/s on
each axis. That size (0.7 m across the rotor tips) matches the 1.5 m formation spacing and
the 0.2 m body radius of ``FleetConfig`` better than a 9 cm Crazyflie, and it is the class
that could lift an SR4000-like sensor. Our own choices, not in the source: rotor thrust
limit 2.295 N (thrust/weight 2, ω_max ≈ 878 rad/s), prop radius 0.127 m (10 in), the
collision shape (a 0.1 m hub sphere and four 0.127 m rotor spheres) and all gains.

Frames and units (as ``_config.py``): world right-handed, z up, metres; body x forward,
y left, z up; quaternions ``(w, x, y, z)`` body→world (MuJoCo's order); linear velocity
in the world frame (m/s), angular velocity in the body frame (rad/s, MuJoCo's free-joint
convention). Commands ``(vx, vy, vz, ωz)`` are in the drone's *heading frame* (the world
frame turned by the yaw: x forward horizontal, y left, z up), m/s and rad/s. Rotors in
X configuration at angles 45°, 135°, 225°, 315° from body x (front-left, back-left,
back-right, front-right), spins s = (+1, −1, +1, −1): rotor j's reaction torque about body
z is ``s_j · c_tau · f_j``.

Drone 0 of a fleet is the leader; drones 1…n−1 are the workers (order of
``FleetConfig.vd_cruiser``: middle, left, right).

Two physics modes behind one interface (:func:`make_step`):

- ``"mjx"``: ``mjx.step`` of the MJCF fleet (free joint per drone, four site motors per
  drone) under the low-level controller of :func:`low_level_control` at every physics
  step. ``contacts="mjx"`` keeps MuJoCo contacts (collisions are physical events, flags
  from ``data.contact``); ``contacts="distance"`` turns contacts off (``DisableBit.CONTACT``)
  and flags collisions with the analytic sphere checks of :func:`fleet_distances` (much
  cheaper, the route for big GPU batches).
- ``"kinematic"``: the heading-frame velocity command is tracked through a first-order lag
  (``tau_vel``, ``tau_wz``) and integrated; level attitude. Differentiable: ``jax.grad``
  through :func:`rollout` works. Collisions from :func:`fleet_distances`.

Everything is written for ONE fleet (leading axis n_drones on every state field) and
``jax.vmap``-able over fleets; obstacles may differ per fleet (pass them to ``step``).
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._scene import BOX, SPHERE, Obstacles, check_obstacles, empty_obstacles

MODES = ("mjx", "kinematic")
CONTACTS = ("distance", "mjx")
FAR = 1.0e6  # m; clearance reported when there is nothing to hit (finite: grads stay finite)
#: Divergence limits: a fleet whose state leaves these (or is not finite) is frozen.
POS_LIMIT = 1.0e4  # m
VEL_LIMIT = 1.0e3  # m/s
ANGVEL_LIMIT = 1.0e4  # rad/s
PARK = (0.0, 0.0, -1.0e3)  # m; where MJX puts unused obstacle geoms
N_ROTORS = 4
SPINS = (1.0, -1.0, 1.0, -1.0)


def _import_mjx():
    """``mujoco.mjx``, imported without its stdout chatter (mujoco-mjx 4.2 prints "Failed to
    import warp" when the optional Warp backend is absent; we use the JAX backend)."""
    import contextlib
    import io

    with contextlib.redirect_stdout(io.StringIO()):
        from mujoco import mjx
    return mjx


# --------------------------------------------------------------------------- parameters


class Airframe(NamedTuple):
    """Physical numbers of one quadrotor (Python floats; written into the MJCF).

    Defaults (:data:`F450`): Luukkonen 2011 Table 1 (mass, inertia, arm, kf, kb, drag);
    ``f_max``, ``prop_radius``, ``hub_radius`` are ours (see the module docstring).
    """

    mass: float = 0.468  # kg
    inertia: tuple = (4.856e-3, 4.856e-3, 8.801e-3)  # kg m², principal, body axes
    arm: float = 0.225  # m, centre to rotor axis
    kf: float = 2.980e-6  # N s², rotor thrust f = kf ω²
    kb: float = 1.140e-7  # N m s², rotor drag torque = kb ω²
    drag: float = 0.25  # kg/s, linear drag force -drag·v (each axis)
    f_max: float = 2.295  # N, per-rotor thrust limit (thrust/weight 2)
    prop_radius: float = 0.127  # m, collision sphere at each rotor (10 in prop)
    hub_radius: float = 0.1  # m, collision sphere at the centre
    gravity: float = 9.81  # m/s²

    @property
    def c_tau(self) -> float:
        """Rotor torque/thrust ratio kb/kf (m)."""
        return self.kb / self.kf

    @property
    def radius(self) -> float:
        """Horizontal radius of the collision shape (m): arm + prop radius."""
        return self.arm + self.prop_radius


F450 = Airframe()


class LowLevelConfig(NamedTuple):
    """Numbers of the low-level controller and of the kinematic surrogate (pytree of
    arrays: vmap or differentiate them). The airframe fields are the controller's *model*
    of the drone (normally the :class:`Airframe` the MJCF was built from).

    Gains (ours): the attitude loop is a critically damped PD with ω_n = 20 rad/s
    (``k_att`` = ω_n², ``k_rate`` = 2ω_n on roll/pitch); yaw is rate-controlled
    (``k_rate[2]`` = 8 /s). The velocity loop is P with ``k_vel`` = (3, 3, 4) /s plus drag
    feed-forward; tilt is limited to ``max_tilt`` = 35° (≤ 7 m/s² horizontal). The
    kinematic lags ``tau_vel`` = (0.31, 0.31, 0.22) s and ``tau_wz`` = 0.125 s are
    least-squares first-order fits to the MJX closed loop's unit step responses at
    dt = 2 ms (rms misfit 0.05 m/s on vx/vy, < 1e-3 on vz and ωz). 5 % settling: MJX
    0.65 s (vx, vy), 0.66 s (vz), 0.38 s (ωz); kinematic 3τ = 0.93, 0.66, 0.38 s.
    """

    mass: jax.Array  # () kg
    inertia: jax.Array  # (3,) kg m²
    arm: jax.Array  # () m
    c_tau: jax.Array  # () m
    f_max: jax.Array  # () N per rotor
    drag: jax.Array  # () kg/s
    gravity: jax.Array  # () m/s²
    k_vel: jax.Array  # (3,) 1/s, world-velocity P gains (x, y, z)
    k_att: jax.Array  # () 1/s², attitude stiffness
    k_rate: jax.Array  # (3,) 1/s, body-rate damping (roll, pitch, yaw-rate)
    max_tilt: jax.Array  # () rad
    tau_vel: jax.Array  # (3,) s, kinematic lag of (vx, vy, vz)
    tau_wz: jax.Array  # () s, kinematic lag of ωz


def _fdtype(dtype=None):
    return dtype or (jnp.float64 if jax.config.jax_enable_x64 else jnp.float32)


def default_low_level(airframe: Airframe = F450, dtype=None) -> LowLevelConfig:
    """The default :class:`LowLevelConfig` for ``airframe``."""
    dtype = _fdtype(dtype)

    def a(v):
        return jnp.asarray(v, dtype)

    return LowLevelConfig(
        mass=a(airframe.mass), inertia=a(airframe.inertia), arm=a(airframe.arm),
        c_tau=a(airframe.c_tau), f_max=a(airframe.f_max), drag=a(airframe.drag),
        gravity=a(airframe.gravity), k_vel=a([3.0, 3.0, 4.0]), k_att=a(400.0),
        k_rate=a([40.0, 40.0, 8.0]), max_tilt=a(np.deg2rad(35.0)),
        tau_vel=a([0.31, 0.31, 0.22]), tau_wz=a(0.125))


def check_low_level(cfg) -> LowLevelConfig:
    """Validates a :class:`LowLevelConfig` (shapes; values when concrete); returns it."""
    if not isinstance(cfg, LowLevelConfig):
        raise TypeError(f"cfg: expected a LowLevelConfig (see default_low_level()), got "
                        f"{type(cfg).__name__}")
    for name in LowLevelConfig._fields:
        v = getattr(cfg, name)
        want = (3,) if name in ("inertia", "k_vel", "k_rate", "tau_vel") else ()
        if np.shape(v) != want:
            raise ValueError(f"cfg.{name}: expected shape {want}, got {np.shape(v)}")
        if isinstance(v, jax.core.Tracer):
            continue
        arr = np.asarray(v, float)
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"cfg.{name}: expected finite values, got {arr}")
        if name != "drag" and not np.all(arr > 0):
            raise ValueError(f"cfg.{name}: expected > 0, got {arr}")
        if name == "drag" and not np.all(arr >= 0):
            raise ValueError(f"cfg.drag: expected >= 0, got {arr}")
    return cfg


# --------------------------------------------------------------------------- rotations


def quat_to_mat(q):
    """Rotation matrix (3, 3) of a unit quaternion ``q (4,)`` (w, x, y, z), body→world."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
    ])


def quat_to_rpy(q):
    """(roll, pitch, yaw) rad of ``q (4,)`` for R = Rz(yaw)·Ry(pitch)·Rx(roll)
    (``ds_jax.tank._geometry.rotation``)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    roll = jnp.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = jnp.arcsin(jnp.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return jnp.stack([roll, pitch, yaw])


def rpy_to_quat(rpy):
    """Quaternion (w, x, y, z) of R = Rz(yaw)·Ry(pitch)·Rx(roll), ``rpy (3,)`` rad."""
    hr, hp, hy = rpy[0] / 2, rpy[1] / 2, rpy[2] / 2
    cr, sr, cp, sp, cy, sy = (jnp.cos(hr), jnp.sin(hr), jnp.cos(hp), jnp.sin(hp),
                              jnp.cos(hy), jnp.sin(hy))
    return jnp.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                      cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])


def _yaw_of(q):
    w, x, y, z = q[0], q[1], q[2], q[3]
    return jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def _yaw_quat(yaw):
    z = jnp.zeros_like(yaw)
    return jnp.stack([jnp.cos(yaw / 2), z, z, jnp.sin(yaw / 2)])


def heading_to_world(v, yaw):
    """Rotates heading-frame ``v (3,)`` into the world frame (about +z by ``yaw``)."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    return jnp.stack([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])


def world_to_heading(v, yaw):
    """Rotates world ``v (3,)`` into the heading frame of ``yaw``."""
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    return jnp.stack([c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]])


def _safe_norm(v, axis=-1):
    s = jnp.sum(v * v, axis=axis)
    return jnp.where(s > 0, jnp.sqrt(jnp.where(s > 0, s, 1.0)), 0.0)


# --------------------------------------------------------------------------- mixer


def rotor_positions(arm):
    """Rotor positions (4, 3) in the body frame (X configuration, see module docstring)."""
    ang = jnp.pi / 4 + jnp.arange(N_ROTORS) * (jnp.pi / 2)
    arm = jnp.asarray(arm)
    return jnp.stack([arm * jnp.cos(ang), arm * jnp.sin(ang), jnp.zeros_like(ang)], -1)


def mixer_matrix(arm, c_tau):
    """A (4, 4) with ``(T, τx, τy, τz) = A @ f`` for rotor thrusts ``f (4,)`` N.

    Rows: T = Σf; τx = Σ y_j f_j; τy = −Σ x_j f_j; τz = c_tau Σ s_j f_j (body frame).
    """
    p = rotor_positions(arm)
    s = jnp.asarray(SPINS, p.dtype)
    return jnp.stack([jnp.ones_like(s), p[:, 1], -p[:, 0], c_tau * s])


def mix(cfg: LowLevelConfig, wrench):
    """Rotor thrusts (4,) N for a body wrench ``(T [N], τx, τy, τz [N m])``, clipped to
    ``[0, f_max]``. The rows of :func:`mixer_matrix` are orthogonal, so the inverse is
    ``Aᵀ diag(1/|row|²)``."""
    a = mixer_matrix(cfg.arm, cfg.c_tau)
    f = a.T @ (wrench / jnp.sum(a * a, axis=1))
    return jnp.clip(f, 0.0, cfg.f_max)


# --------------------------------------------------------------------------- controller


def _vee(m):
    return jnp.stack([m[2, 1], m[0, 2], m[1, 0]])


def low_level_control(cfg: LowLevelConfig, quat, vel, angvel, cmd):
    """Rotor thrusts (4,) N that track a heading-frame velocity command (ONE drone).

    velocity command → desired acceleration ``a = k_vel (v_d − v) + (drag/m) v_d`` (P on
    world velocity plus drag feed-forward) → thrust vector ``f = m (a + g e_z)`` with the
    tilt limited to ``max_tilt`` → desired attitude (body z along f, heading kept) →
    geometric attitude PD (Lee et al. 2010 error ``e_R = ½ vee(R_dᵀR − RᵀR_d)``) plus a
    yaw-rate loop → body torques → :func:`mix`.

    Args:
        cfg: controller numbers.
        quat: (4,) body→world (w, x, y, z).
        vel: (3,) world linear velocity, m/s.
        angvel: (3,) body angular velocity, rad/s.
        cmd: (4,) heading-frame (vx, vy, vz) m/s and ωz rad/s.
    """
    r = quat_to_mat(quat)
    yaw = jnp.arctan2(r[1, 0], r[0, 0])
    v_d = heading_to_world(cmd[:3], yaw)
    acc = cfg.k_vel * (v_d - vel) + (cfg.drag / cfg.mass) * v_d
    ez = jnp.asarray([0.0, 0.0, 1.0], acc.dtype)
    f = cfg.mass * (acc + cfg.gravity * ez)
    fz = jnp.maximum(f[2], 0.2 * cfg.mass * cfg.gravity)
    fxy = f[:2]
    nxy = _safe_norm(fxy)
    lim = fz * jnp.tan(cfg.max_tilt)
    scale = jnp.where(nxy > lim, lim / jnp.where(nxy > 0, nxy, 1.0), 1.0)
    f = jnp.concatenate([fxy * scale, fz[None]])
    b3 = f / jnp.sqrt(jnp.sum(f * f))
    thrust = f @ r[:, 2]
    b1c = jnp.stack([jnp.cos(yaw), jnp.sin(yaw), jnp.zeros_like(yaw)])
    b2 = jnp.cross(b3, b1c)
    b2 = b2 / jnp.sqrt(jnp.sum(b2 * b2))
    b1 = jnp.cross(b2, b3)
    rd = jnp.stack([b1, b2, b3], axis=1)
    e_r = 0.5 * _vee(rd.T @ r - r.T @ rd)
    w_d = r.T @ (rd @ jnp.stack([0.0 * cmd[3], 0.0 * cmd[3], cmd[3]]))
    e_w = angvel - w_d
    j = cfg.inertia
    tau = j * (-cfg.k_att * e_r - cfg.k_rate * e_w) + jnp.cross(angvel, j * angvel)
    return mix(cfg, jnp.concatenate([thrust[None], tau]))


# --------------------------------------------------------------------------- state


class FleetState(NamedTuple):
    """State of ONE fleet of n drones (add a leading batch axis with ``jax.vmap``).

    Collision fields describe the last :func:`make_step` call (OR / min over its physics
    substeps); ``diverged`` is sticky: once set, the fleet no longer moves.
    """

    pos: jax.Array  # (n, 3) m, world
    quat: jax.Array  # (n, 4) body→world (w, x, y, z)
    vel: jax.Array  # (n, 3) m/s, world
    angvel: jax.Array  # (n, 3) rad/s, body
    time: jax.Array  # () s
    hit_drone: jax.Array  # (n,) bool, touches another drone of the fleet
    hit_obstacle: jax.Array  # (n,) bool, touches an obstacle
    hit_floor: jax.Array  # (n,) bool, touches the floor (model built with floor=True)
    clearance_drone: jax.Array  # (n,) m, signed distance to the nearest other drone
    clearance_obstacle: jax.Array  # (n,) m, signed distance to the nearest obstacle
    diverged: jax.Array  # () bool


def observe(state: FleetState):
    """What the fleet controllers read: ``pos (n, 3)`` m, ``rpy (n, 3)`` rad and the
    heading-frame velocity ``(n, 4)`` = (vx, vy, vz m/s, ωz rad/s); ωz is the world-frame
    yaw rate."""
    rpy = jax.vmap(quat_to_rpy)(state.quat)
    vh = jax.vmap(world_to_heading)(state.vel, rpy[:, 2])
    wz = jax.vmap(lambda q, w: quat_to_mat(q)[2] @ w)(state.quat, state.angvel)
    return state.pos, rpy, jnp.concatenate([vh, wz[:, None]], axis=1)


# --------------------------------------------------------------------------- collisions


class DroneShape(NamedTuple):
    """Collision shape of a drone: a union of spheres (body frame)."""

    offset: jax.Array  # (S, 3) m, sphere centres in the body frame
    radius: jax.Array  # (S,) m


def drone_shape(airframe: Airframe = F450, dtype=None) -> DroneShape:
    """Hub sphere + one sphere per rotor (S = 5)."""
    dtype = _fdtype(dtype)
    p = np.asarray(rotor_positions(airframe.arm), float)
    off = np.concatenate([np.zeros((1, 3)), p])
    rad = np.asarray([airframe.hub_radius] + [airframe.prop_radius] * N_ROTORS)
    return DroneShape(jnp.asarray(off, dtype), jnp.asarray(rad, dtype))


def point_obstacle_distance(p, obstacles: Obstacles):
    """Signed distance (K,) m from point ``p (3,)`` to each obstacle surface (negative
    inside); padding slots give ``FAR``."""
    d = p[None, :] - obstacles.center
    # box: q = |p - c| - h; outside part |max(q, 0)|, inside part min(max_i q_i, 0)
    q = jnp.abs(d) - obstacles.half_size
    out = _safe_norm(jnp.maximum(q, 0.0))
    box = out + jnp.minimum(jnp.max(q, axis=1), 0.0)
    sph = _safe_norm(d) - obstacles.half_size[:, 0]
    sd = jnp.where(obstacles.kind == SPHERE, sph, box)
    return jnp.where(obstacles.mask, sd, FAR)


class Distances(NamedTuple):
    """Result of :func:`fleet_distances` (one fleet)."""

    drone: jax.Array  # (n,) m, signed clearance to the nearest other drone (FAR if n = 1)
    obstacle: jax.Array  # (n,) m, signed clearance to the nearest obstacle (FAR if none)
    floor: jax.Array  # (n,) m, lowest point of the drone above z = 0


def fleet_distances(shape: DroneShape, pos, quat, obstacles: Obstacles) -> Distances:
    """Analytic clearances of a fleet's sphere-union drones (``pos (n, 3)``,
    ``quat (n, 4)``) to each other, to ``obstacles`` and to the floor z = 0."""
    rot = jax.vmap(quat_to_mat)(quat)  # (n, 3, 3)
    c = pos[:, None, :] + jnp.einsum("nij,sj->nsi", rot, shape.offset)  # (n, S, 3)
    n, s = c.shape[0], c.shape[1]
    flat = c.reshape(n * s, 3)
    sd = jax.vmap(point_obstacle_distance, (0, None))(flat, obstacles)  # (n S, K)
    sd = sd.reshape(n, s, -1) - shape.radius[None, :, None]
    d_obs = jnp.min(sd, axis=(1, 2), initial=FAR)
    diff = c[:, None, :, None, :] - c[None, :, None, :, :]  # (n, n, S, S, 3)
    dist = _safe_norm(diff) - shape.radius[None, None, :, None] - shape.radius[None, None,
                                                                               None, :]
    dmin = jnp.min(dist, axis=(2, 3))
    dmin = jnp.where(jnp.eye(n, dtype=bool), FAR, dmin)
    d_drone = jnp.min(dmin, axis=1)
    d_floor = jnp.min(c[:, :, 2] - shape.radius[None, :], axis=1)
    return Distances(d_drone, d_obs, d_floor)


# --------------------------------------------------------------------------- the model


def _fmt(v):
    return " ".join(f"{float(x):.9g}" for x in np.atleast_1d(v))


def fleet_xml(n_drones: int = 4, obstacles: Obstacles | None = None, *, capacity=None,
              airframe: Airframe = F450, dt: float = 0.002, floor: bool = True) -> str:
    """MJCF of a fleet of ``n_drones`` quadrotors and a scene of obstacle slots.

    Primitive geoms only: per drone a hub sphere and four rotor spheres (collision,
    ``condim=1``: frictionless, a crash is an event, not a sliding contact), a box and two
    capsules (visual only), four rotor sites with motors ``gear="0 0 1 0 0 ±c_tau"`` and
    ``ctrlrange="0 f_max"`` (ctrl = rotor thrust, N). Per obstacle slot one box and one
    sphere geom at the world body (group 2); the unused one (and padding) is parked at
    ``PARK``. ``<option jacobian="sparse">`` (DESIGN: the dense default deadlocks MJX on
    this CPU for batches >= 256). Geom groups: 0 floor, 1 drones, 2 obstacles.
    """
    if obstacles is None:
        obstacles = empty_obstacles(capacity or 1)
    kind = np.asarray(obstacles.kind)
    center = np.asarray(obstacles.center, float)
    half = np.asarray(obstacles.half_size, float)
    mask = np.asarray(obstacles.mask, bool)
    af = airframe
    ix, iy, iz = af.inertia
    out = [
        '<mujoco model="ds_jax_fleet">',
        '  <compiler angle="radian" autolimits="true"/>',
        (f'  <option timestep="{dt:.9g}" gravity="0 0 {-af.gravity:.9g}" jacobian="sparse"'
         ' integrator="Euler"/>'),
        '  <size memory="8M"/>',
        '  <asset>',
        '    <material name="floor" rgba="0.6 0.6 0.6 1"/>',
        '    <material name="obstacle" rgba="0.8 0.4 0.2 1"/>',
        '    <material name="leader" rgba="0.1 0.3 0.9 1"/>',
        '    <material name="worker" rgba="0.2 0.7 0.3 1"/>',
        '  </asset>',
        '  <default>',
        '    <geom contype="0" conaffinity="0" condim="1"/>',
        '    <default class="drone"><geom contype="1" conaffinity="3" group="1"/></default>',
        ('    <default class="obstacle"><geom contype="2" conaffinity="0" group="2"'
         ' material="obstacle"/></default>'),
        '  </default>',
        '  <worldbody>',
    ]
    if floor:
        out.append('    <geom name="floor" type="plane" size="0 0 1" contype="2"'
                   ' conaffinity="0" group="0" material="floor"/>')
    for k in range(len(kind)):
        use_box = bool(mask[k] and kind[k] == BOX)
        use_sph = bool(mask[k] and kind[k] == SPHERE)
        bpos = center[k] if use_box else PARK
        bsize = half[k] if use_box else (1e-3, 1e-3, 1e-3)
        spos = center[k] if use_sph else PARK
        ssize = half[k, 0] if use_sph else 1e-3
        out.append(f'    <geom name="obs{k}_box" class="obstacle" type="box" '
                   f'pos="{_fmt(bpos)}" size="{_fmt(bsize)}"/>')
        out.append(f'    <geom name="obs{k}_sphere" class="obstacle" type="sphere" '
                   f'pos="{_fmt(spos)}" size="{_fmt(ssize)}"/>')
    rp = np.asarray(rotor_positions(af.arm), float)
    for i in range(n_drones):
        mat = "leader" if i == 0 else "worker"
        out.append(f'    <body name="drone{i}" pos="0 {2.0 * i:.9g} 1">')
        out.append(f'      <freejoint name="drone{i}"/>')
        out.append(f'      <inertial pos="0 0 0" mass="{af.mass:.9g}" '
                   f'diaginertia="{ix:.9g} {iy:.9g} {iz:.9g}"/>')
        out.append(f'      <geom name="drone{i}_hub" class="drone" type="sphere" '
                   f'size="{af.hub_radius:.9g}" material="{mat}"/>')
        for j in range(N_ROTORS):
            out.append(f'      <geom name="drone{i}_rotor{j}" class="drone" type="sphere" '
                       f'pos="{_fmt(rp[j])}" size="{af.prop_radius:.9g}" rgba="0 0 0 0.2"/>')
        out.append(f'      <geom name="drone{i}_frame" type="box" size="0.06 0.06 0.025" '
                   f'group="3" material="{mat}"/>')
        for a, b in ((0, 2), (1, 3)):
            out.append(f'      <geom type="capsule" fromto="{_fmt(rp[a])} {_fmt(rp[b])}" '
                       f'size="0.01" group="3" material="{mat}"/>')
        for j in range(N_ROTORS):
            out.append(f'      <site name="drone{i}_rotor{j}" pos="{_fmt(rp[j])}" '
                       'size="0.01"/>')
        if i == 0:
            out.append('      <site name="leader_sensor" pos="0 0 0" size="0.02"/>')
        out.append('    </body>')
    out.append('  </worldbody>')
    out.append('  <actuator>')
    for i in range(n_drones):
        for j in range(N_ROTORS):
            out.append(f'    <motor name="drone{i}_rotor{j}" site="drone{i}_rotor{j}" '
                       f'gear="0 0 1 0 0 {SPINS[j] * af.c_tau:.9g}" '
                       f'ctrlrange="0 {af.f_max:.9g}"/>')
    out.append('  </actuator>')
    out.append('</mujoco>')
    return "\n".join(out) + "\n"


class FleetModel:
    """Static description of one fleet + scene (no evolving state is stored here).

    Attributes:
        n_drones, dt, capacity, floor, airframe: structure and numbers (Python).
        xml: the MJCF text (linear drag is set after compilation on ``dof_damping``).
        mj_model: ``mujoco.MjModel`` (classic MuJoCo; contacts on).
        obstacles: the obstacles the model was built with (default scene of ``step``).
        shape: :class:`DroneShape` of the collision spheres.
        drone_geoms (n, 5), obstacle_box_geoms (K,), obstacle_sphere_geoms (K,), floor_geom
        (int or -1): geom ids.
    """

    def __init__(self, n_drones, obstacles, airframe, dt, floor):
        import mujoco

        self.n_drones = int(n_drones)
        self.dt = float(dt)
        self.floor = bool(floor)
        self.airframe = airframe
        self.capacity = obstacles.capacity
        self.obstacles = obstacles
        self.xml = fleet_xml(self.n_drones, obstacles, airframe=airframe, dt=dt, floor=floor)
        m = mujoco.MjModel.from_xml_string(self.xml)
        for i in range(self.n_drones):  # linear drag on the free joint's translation dofs
            adr = m.jnt_dofadr[m.joint(f"drone{i}").id]
            m.dof_damping[adr:adr + 3] = airframe.drag
            m.dof_damping[adr + 3:adr + 6] = 0.0
        self.mj_model = m

        def gid(name):
            return m.geom(name).id

        self.drone_geoms = np.asarray(
            [[gid(f"drone{i}_hub")] + [gid(f"drone{i}_rotor{j}") for j in range(N_ROTORS)]
             for i in range(self.n_drones)])
        self.obstacle_box_geoms = np.asarray([gid(f"obs{k}_box") for k in range(self.capacity)])
        self.obstacle_sphere_geoms = np.asarray(
            [gid(f"obs{k}_sphere") for k in range(self.capacity)])
        self.floor_geom = gid("floor") if floor else -1
        drone_of = np.full(m.ngeom, -1)
        for i in range(self.n_drones):
            drone_of[self.drone_geoms[i]] = i
        group = np.full(m.ngeom, -1)  # 0 drone, 1 obstacle, 2 floor
        group[self.drone_geoms.ravel()] = 0
        group[self.obstacle_box_geoms] = 1
        group[self.obstacle_sphere_geoms] = 1
        if floor:
            group[self.floor_geom] = 2
        self.geom_drone = drone_of
        self.geom_group = group
        self.shape = drone_shape(airframe)
        self._mjx = {}

    def mjx_model(self, contacts: str = "distance"):
        """The ``mjx.Model`` (cached); ``contacts="distance"`` disables MuJoCo contacts."""
        if contacts not in CONTACTS:
            raise ValueError(f"contacts: expected one of {CONTACTS}, got {contacts!r}")
        if contacts not in self._mjx:
            import mujoco

            mjx = _import_mjx()
            m = mujoco.MjModel.from_xml_string(self.xml)
            m.dof_damping[:] = self.mj_model.dof_damping
            if contacts == "distance":
                m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
            with jax.numpy_rank_promotion("allow"):
                self._mjx[contacts] = mjx.put_model(m)
        return self._mjx[contacts]

    def __repr__(self):
        return (f"FleetModel(n_drones={self.n_drones}, capacity={self.capacity}, "
                f"dt={self.dt}, floor={self.floor})")


def fleet_model(n_drones: int = 4, obstacles: Obstacles | None = None, *,
                capacity: int | None = None, airframe: Airframe = F450, dt: float = 0.002,
                floor: bool = True) -> FleetModel:
    """Builds the MuJoCo/MJX model of a fleet plus a scene's obstacles.

    Args:
        n_drones: drones per fleet (1 leader + workers), >= 1.
        obstacles: concrete :class:`Obstacles` written into the model (its capacity fixes
            the model's K); None: ``capacity`` empty slots.
        capacity: K when ``obstacles`` is None (default 1).
        airframe: physical numbers (default :data:`F450`).
        dt: physics timestep, s (> 0; 0.002 s default, ≤ 0.01 s keeps the 20 rad/s
            attitude loop stable).
        floor: add the z = 0 ground plane (collisions and the ``hit_floor`` flag).

    Example:
        >>> fm = fleet_model(4, capacity=2)
        >>> fm.mj_model.nu, fm.mj_model.nq
        (16, 28)
    """
    if not isinstance(n_drones, (int, np.integer)) or n_drones < 1:
        raise ValueError(f"n_drones: expected an int >= 1, got {n_drones!r}")
    if not isinstance(dt, (int, float, np.floating)) or not np.isfinite(dt) or dt <= 0:
        raise ValueError(f"dt: expected a finite float > 0 (seconds), got {dt!r}")
    if dt > 0.01:
        raise ValueError(f"dt: expected <= 0.01 s (the attitude loop needs it), got {dt}")
    if not isinstance(airframe, Airframe):
        raise TypeError(f"airframe: expected an Airframe, got {type(airframe).__name__}")
    if obstacles is None:
        if capacity is not None and (not isinstance(capacity, (int, np.integer))
                                     or capacity < 1):
            raise ValueError(f"capacity: expected an int >= 1, got {capacity!r}")
        obstacles = empty_obstacles(capacity or 1)
    else:
        if isinstance(obstacles, Obstacles) and np.ndim(obstacles.kind) != 1:
            raise ValueError("obstacles: expected ONE scene (kind of shape (K,)), got shape "
                             f"{np.shape(obstacles.kind)}")
        check_obstacles(obstacles)
        if any(isinstance(x, jax.core.Tracer) for x in obstacles):
            raise ValueError("obstacles: fleet_model needs concrete arrays (it writes MJCF)")
        if capacity is not None and capacity != obstacles.capacity:
            raise ValueError(f"capacity: {capacity} differs from the obstacles' "
                             f"{obstacles.capacity}")
    return FleetModel(n_drones, obstacles, airframe, dt, floor)


# --------------------------------------------------------------------------- state helpers


def _zeros_flags(n, dtype):
    f = jnp.zeros((n,), bool)
    return {"hit_drone": f, "hit_obstacle": f, "hit_floor": f,
            "clearance_drone": jnp.full((n,), FAR, dtype),
            "clearance_obstacle": jnp.full((n,), FAR, dtype)}


def init_state(model: FleetModel, pos, yaw=None, dtype=None) -> FleetState:
    """A fleet at rest, level, at ``pos (n, 3)`` m with headings ``yaw (n,)`` rad (0)."""
    dtype = _fdtype(dtype)
    n = model.n_drones
    pos = np.asarray(pos, float)
    if pos.shape != (n, 3):
        raise ValueError(f"pos: expected shape ({n}, 3) for a fleet of {n} drones, got "
                         f"{pos.shape}")
    yaw = np.zeros(n) if yaw is None else np.asarray(yaw, float)
    if yaw.shape != (n,):
        raise ValueError(f"yaw: expected shape ({n},), got {yaw.shape}")
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(yaw))):
        raise ValueError("pos, yaw: expected finite values")
    q = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], -1)
    z3 = jnp.zeros((n, 3), dtype)
    return FleetState(pos=jnp.asarray(pos, dtype), quat=jnp.asarray(q, dtype), vel=z3,
                      angvel=z3, time=jnp.zeros((), dtype), diverged=jnp.zeros((), bool),
                      **_zeros_flags(n, dtype))


def to_qpos_qvel(state: FleetState):
    """MuJoCo ``qpos (7n,)`` and ``qvel (6n,)`` of one fleet state."""
    qpos = jnp.concatenate([state.pos, state.quat], axis=1).reshape(-1)
    qvel = jnp.concatenate([state.vel, state.angvel], axis=1).reshape(-1)
    return qpos, qvel


def from_qpos_qvel(qpos, qvel, template: FleetState) -> FleetState:
    """Fleet state with pose/velocity from MuJoCo ``qpos``/``qvel``; other fields from
    ``template``."""
    n = template.pos.shape[0]
    qp = jnp.reshape(qpos, (n, 7))
    qv = jnp.reshape(qvel, (n, 6))
    return template._replace(pos=qp[:, :3], quat=qp[:, 3:], vel=qv[:, :3], angvel=qv[:, 3:])


def check_state(model: FleetModel, state, lead: tuple = ()) -> FleetState:
    """Validates a :class:`FleetState` for ``model`` (shapes; finiteness when concrete)."""
    if not isinstance(state, FleetState):
        raise TypeError(f"state: expected a FleetState (see init_state()), got "
                        f"{type(state).__name__}")
    n = model.n_drones
    want = {"pos": (n, 3), "quat": (n, 4), "vel": (n, 3), "angvel": (n, 3), "time": (),
            "hit_drone": (n,), "hit_obstacle": (n,), "hit_floor": (n,),
            "clearance_drone": (n,), "clearance_obstacle": (n,), "diverged": ()}
    for name, shape in want.items():
        got = tuple(np.shape(getattr(state, name)))
        if got != (*lead, *shape):
            if got[len(lead):len(lead) + 1] != shape[:1] and name == "pos":
                raise ValueError(f"state.pos: fleet size mismatch: the model has {n} drones,"
                                 f" the state has shape {got}")
            raise ValueError(f"state.{name}: expected shape {(*lead, *shape)}, got {got}")
    for name in ("pos", "quat", "vel", "angvel", "time"):
        v = getattr(state, name)
        if isinstance(v, jax.core.Tracer):
            continue
        if not np.all(np.isfinite(np.asarray(v, float))):
            raise ValueError(f"state.{name}: expected finite values (a diverged fleet is "
                             "frozen by step; do not feed NaN)")
    return state


def _check_cmd(model, cmd, lead=()):
    n = model.n_drones
    got = tuple(np.shape(cmd))
    if got != (*lead, n, 4):
        raise ValueError(f"cmd: expected shape {(*lead, n, 4)} ((vx, vy, vz, wz) per drone "
                         f"of a {n}-drone fleet), got {got}")
    if not isinstance(cmd, jax.core.Tracer) and not np.all(np.isfinite(np.asarray(cmd,
                                                                                   float))):
        raise ValueError("cmd: expected finite values")


# --------------------------------------------------------------------------- steps


def _obstacle_geoms(mx, model: FleetModel, obs: Obstacles):
    """``mx`` with the obstacle slots' geom_pos/geom_size set from ``obs``."""
    park = jnp.asarray(PARK, mx.geom_pos.dtype)
    tiny = jnp.full((3,), 1e-3, mx.geom_size.dtype)
    is_box = (obs.mask & (obs.kind == BOX))[:, None]
    is_sph = (obs.mask & (obs.kind == SPHERE))[:, None]
    c = obs.center.astype(mx.geom_pos.dtype)
    h = obs.half_size.astype(mx.geom_size.dtype)
    gp = mx.geom_pos.at[model.obstacle_box_geoms].set(jnp.where(is_box, c, park[None]))
    gs = mx.geom_size.at[model.obstacle_box_geoms].set(jnp.where(is_box, h, tiny[None]))
    gp = gp.at[model.obstacle_sphere_geoms].set(jnp.where(is_sph, c, park[None]))
    rad = jnp.concatenate([h[:, :1], jnp.zeros_like(h[:, 1:])], axis=1)
    gs = gs.at[model.obstacle_sphere_geoms].set(jnp.where(is_sph, rad, tiny[None]))
    return mx.replace(geom_pos=gp, geom_size=gs)


def _mjx_contact_flags(model: FleetModel, d):
    """(hit_drone, hit_obstacle, hit_floor) (n,) from the penetrating MJX contacts."""
    con = d._impl.contact
    n = model.n_drones
    pen = con.dist < 0
    g1, g2 = con.geom[:, 0], con.geom[:, 1]
    drone_of = jnp.asarray(model.geom_drone)
    group = jnp.asarray(model.geom_group)
    ids = jnp.arange(n)
    oh1 = drone_of[g1][:, None] == ids[None, :]
    oh2 = drone_of[g2][:, None] == ids[None, :]
    gr1, gr2 = group[g1][:, None], group[g2][:, None]
    p = pen[:, None]

    def hit(kind):
        return jnp.any(p & ((oh1 & (gr2 == kind)) | (oh2 & (gr1 == kind))), axis=0)

    return hit(0), hit(1), hit(2)


def _finite_ok(s: FleetState):
    ok = (jnp.all(jnp.isfinite(s.pos)) & jnp.all(jnp.isfinite(s.quat))
          & jnp.all(jnp.isfinite(s.vel)) & jnp.all(jnp.isfinite(s.angvel)))
    ok &= (jnp.max(jnp.abs(s.pos)) < POS_LIMIT) & (jnp.max(jnp.abs(s.vel)) < VEL_LIMIT)
    return ok & (jnp.max(jnp.abs(s.angvel)) < ANGVEL_LIMIT)


def _kinematic_drone(cfg, dt, pos, quat, vel, angvel, cmd):
    yaw = _yaw_of(quat)
    v_d = heading_to_world(cmd[:3], yaw)
    av = 1.0 - jnp.exp(-dt / cfg.tau_vel)
    aw = 1.0 - jnp.exp(-dt / cfg.tau_wz)
    vel = vel + av * (v_d - vel)
    wz = angvel[2] + aw * (cmd[3] - angvel[2])
    pos = pos + dt * vel
    yaw = yaw + dt * wz
    zero = jnp.zeros_like(wz)
    return pos, _yaw_quat(yaw), vel, jnp.stack([zero, zero, wz])


def make_step(mode: str, model: FleetModel, cfg: LowLevelConfig | None = None, *,
              contacts: str = "distance", substeps: int = 1):
    """Builds ``step(state, cmd, obstacles=None) -> state`` for ONE fleet.

    ``step`` holds ``cmd (n, 4)`` (heading-frame vx, vy, vz m/s, ωz rad/s per drone) for
    ``substeps`` physics steps of ``model.dt`` (the low-level controller runs at every
    physics step) and returns the new :class:`FleetState` with the collision fields of
    these substeps (OR of the flags, min of the clearances). ``obstacles`` (capacity
    ``model.capacity``) replaces the model's scene, so a vmapped step may fly every fleet
    through its own course; None uses ``model.obstacles``. A fleet whose new state is not
    finite or exceeds :data:`POS_LIMIT`/:data:`VEL_LIMIT`/:data:`ANGVEL_LIMIT` keeps its
    previous state and gets ``diverged = True`` (sticky; other fleets of a batch are
    unaffected).

    ``step(state, cmd, obstacles=None, cfg=None)``: ``cfg`` overrides the controller /
    kinematic-lag numbers for this call (a pytree argument: vmap it to sweep gains, or
    differentiate through it). ``step`` validates shapes (and values when called with
    concrete arrays) and calls a jitted core; it is pure and may be wrapped in
    ``jax.jit``/``jax.vmap``/``lax.scan``. ``step.core(state, cmd, obstacles, cfg)`` is the
    unchecked jitted core; ``step.cfg`` the default cfg.

    Args:
        mode: ``"mjx"`` or ``"kinematic"``.
        model: from :func:`fleet_model`.
        cfg: default :class:`LowLevelConfig` of ``step`` (None: :func:`default_low_level`
            of the model's airframe).
        contacts: ``"distance"`` (analytic sphere checks; MuJoCo contacts off) or
            ``"mjx"`` (MuJoCo contacts on, flags from the penetrating entries of
            ``data.contact``, which MuJoCo computes at the start of each physics step,
            i.e. one step before the analytic check would see them; mjx mode only). The
            clearance fields always come from :func:`fleet_distances` after each step.
        substeps: physics steps per call (static int >= 1).

    Example:
        >>> fm = fleet_model(4, capacity=1)
        >>> step = make_step("kinematic", fm)
        >>> s = init_state(fm, [[0, 0, 2], [-1.5, 0, 2], [-1.5, 1.5, 2], [-1.5, -1.5, 2]])
        >>> s = step(s, jnp.tile(jnp.asarray([1.0, 0, 0, 0]), (4, 1)))
    """
    if mode not in MODES:
        raise ValueError(f"mode: expected one of {MODES}, got {mode!r}")
    if not isinstance(model, FleetModel):
        raise TypeError(f"model: expected a FleetModel (see fleet_model()), got "
                        f"{type(model).__name__}")
    if contacts not in CONTACTS:
        raise ValueError(f"contacts: expected one of {CONTACTS}, got {contacts!r}")
    if mode == "kinematic" and contacts == "mjx":
        raise ValueError("contacts: the kinematic mode has no MuJoCo contacts; use "
                         "contacts='distance'")
    if not isinstance(substeps, (int, np.integer)) or substeps < 1:
        raise ValueError(f"substeps: expected an int >= 1, got {substeps!r}")
    cfg0 = default_low_level(model.airframe) if cfg is None else check_low_level(cfg)
    dt = model.dt
    shape = model.shape
    floor = model.floor

    if mode == "mjx":
        mjx = _import_mjx()
        mx0 = model.mjx_model(contacts)
        with jax.numpy_rank_promotion("allow"):
            d0 = mjx.make_data(mx0)

    def physics(state, cmd, obs, mx, cfg):
        if mode == "kinematic":
            p, q, v, w = jax.vmap(_kinematic_drone, (None, None, 0, 0, 0, 0, 0))(
                cfg, dt, state.pos, state.quat, state.vel, state.angvel, cmd)
            new = state._replace(pos=p, quat=q, vel=v, angvel=w)
            flags = None
        else:
            ctrl = jax.vmap(low_level_control, (None, 0, 0, 0, 0))(
                cfg, state.quat, state.vel, state.angvel, cmd)
            qpos, qvel = to_qpos_qvel(state)
            d = d0.replace(qpos=qpos.astype(d0.qpos.dtype), qvel=qvel.astype(d0.qvel.dtype),
                           ctrl=ctrl.reshape(-1).astype(d0.ctrl.dtype))
            with jax.numpy_rank_promotion("allow"):  # MJX broadcasts implicitly inside
                d = mjx.step(mx, d)
            new = from_qpos_qvel(d.qpos.astype(state.pos.dtype),
                                 d.qvel.astype(state.pos.dtype), state)
            flags = _mjx_contact_flags(model, d) if contacts == "mjx" else None
        new = new._replace(time=state.time + dt)
        dist = fleet_distances(shape, new.pos, new.quat, obs)
        if flags is None:
            hit_floor = (dist.floor < 0) if floor else jnp.zeros_like(dist.floor, bool)
            flags = (dist.drone < 0, dist.obstacle < 0, hit_floor)
        return new, flags, dist

    def core(state: FleetState, cmd, obstacles: Obstacles, cfg: LowLevelConfig):
        _trace_count[0] += 1
        mx = _obstacle_geoms(mx0, model, obstacles) if mode == "mjx" else None

        def body(carry, _):
            s, hd, ho, hf, cd, co = carry
            new, (fd, fo, ff), dist = physics(s, cmd, obstacles, mx, cfg)
            ok = _finite_ok(new) & ~s.diverged
            new = jax.tree.map(lambda a, b: jnp.where(ok, a, b), new, s)
            new = new._replace(diverged=s.diverged | ~ok)
            return (new, hd | (fd & ok), ho | (fo & ok), hf | (ff & ok),
                    jnp.minimum(cd, jnp.where(ok, dist.drone, FAR)),
                    jnp.minimum(co, jnp.where(ok, dist.obstacle, FAR))), None

        n = state.pos.shape[0]
        f = jnp.zeros((n,), bool)
        big = jnp.full((n,), FAR, state.pos.dtype)
        init = (state, f, f, f, big, big)
        (s, hd, ho, hf, cd, co), _ = jax.lax.scan(body, init, None, length=substeps)
        frozen = state.diverged
        return s._replace(
            hit_drone=jnp.where(frozen, state.hit_drone, hd),
            hit_obstacle=jnp.where(frozen, state.hit_obstacle, ho),
            hit_floor=jnp.where(frozen, state.hit_floor, hf),
            clearance_drone=jnp.where(frozen, state.clearance_drone, cd),
            clearance_obstacle=jnp.where(frozen, state.clearance_obstacle, co))

    _trace_count = [0]
    core_jit = jax.jit(core)

    def step(state: FleetState, cmd, obstacles: Obstacles | None = None,
             cfg: LowLevelConfig | None = None) -> FleetState:
        check_state(model, state)
        _check_cmd(model, cmd)
        obstacles = model.obstacles if obstacles is None else obstacles
        check_obstacles(obstacles, capacity=model.capacity)
        cfg = cfg0 if cfg is None else check_low_level(cfg)
        return core_jit(state, jnp.asarray(cmd, state.pos.dtype), obstacles, cfg)

    step.core = core_jit
    step.cfg = cfg0
    step.trace_count = _trace_count
    step.model = model
    step.mode = mode
    step.contacts = contacts
    step.substeps = substeps
    return step


@functools.partial(jax.jit, static_argnums=0)
def _rollout(core, state, cmds, obstacles, cfg):
    def body(s, c):
        s = core(s, c, obstacles, cfg)
        return s, s

    return jax.lax.scan(body, state, cmds)


def rollout(step, state: FleetState, cmds, obstacles: Obstacles | None = None,
            cfg: LowLevelConfig | None = None):
    """Runs ``step`` over a command sequence with ``lax.scan`` (ONE fleet; vmap for many).

    Args:
        step: from :func:`make_step`.
        state: initial :class:`FleetState`.
        cmds: (T, n, 4) commands, one per ``step`` call.
        obstacles: scene (default ``step.model.obstacles``).
        cfg: controller numbers (default ``step.cfg``).

    Returns:
        ``(final_state, trajectory)``: the trajectory is a :class:`FleetState` whose fields
        have a leading (T,) axis (the state after each call, collision flags per call).
    """
    if not callable(getattr(step, "core", None)):
        raise TypeError("step: expected a function from make_step()")
    model = step.model
    check_state(model, state)
    t = np.shape(cmds)[0] if np.ndim(cmds) == 3 else None
    if t is None:
        raise ValueError(f"cmds: expected shape (T, {model.n_drones}, 4), got "
                         f"{np.shape(cmds)}")
    _check_cmd(model, cmds, lead=(t,))
    obstacles = model.obstacles if obstacles is None else obstacles
    check_obstacles(obstacles, capacity=model.capacity)
    cfg = step.cfg if cfg is None else check_low_level(cfg)
    return _rollout(step.core, state, jnp.asarray(cmds, state.pos.dtype), obstacles, cfg)
