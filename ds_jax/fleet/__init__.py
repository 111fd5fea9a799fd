"""Quadral-fuzzy fleet (thesis ch.4): F450-class quadrotors on MJX or a kinematic model,
the leader's SR4000-like sensing, courses, and the fuzzy control layer (leader, workers,
self-preservation, formation).

Written for ONE drone / ONE fleet; ``jax.vmap`` batches fleets and parameter sweeps, and
``jax.grad`` flows through the engines' parameters (:class:`FleetParams`) and the
configuration numbers (:class:`FleetConfig`); use ``switch="smooth"`` to differentiate
through the leader's position/avoidance switch.

Frames: world z up (m); velocity commands ``(vx, vy, vz, wz)`` in each drone's heading
frame (x forward, y left, z up; m/s, rad/s); attitudes in rad; fuzzy angles in degrees.

Example::

    import jax.numpy as jnp
    from ds_jax import fleet
    params, cfg = fleet.default_params(), fleet.default_config()
    drones = fleet.DroneObs(pos=jnp.array([[0., 0, 2], [-1.5, 0, 2], [-1.5, 1.5, 2],
                                           [-1.5, -1.5, 2]]),
                            rpy=jnp.zeros((4, 3)), vel=jnp.zeros((4, 4)))
    cmd, info = fleet.fleet_commands(params, cfg, drones, goal=jnp.array([20., 0, 2]),
                                     obstacles=jnp.zeros((0, 3)))
"""

from ._config import (
    ENGINES,
    INFERENCES,
    FleetConfig,
    FleetParams,
    check_config,
    check_params,
    default_config,
    default_params,
    engine,
)
from ._quadrotor import (
    CONTACTS,
    F450,
    MODES,
    Airframe,
    Distances,
    DroneShape,
    FleetModel,
    FleetState,
    LowLevelConfig,
    check_low_level,
    check_state,
    default_low_level,
    drone_shape,
    fleet_distances,
    fleet_model,
    fleet_xml,
    from_qpos_qvel,
    init_state,
    low_level_control,
    make_step,
    mix,
    mixer_matrix,
    observe,
    point_obstacle_distance,
    quat_to_mat,
    quat_to_rpy,
    rollout,
    rotor_positions,
    rpy_to_quat,
    to_qpos_qvel,
)
from ._scene import (
    BOX,
    SPHERE,
    TEMPLATES,
    Course,
    Obstacles,
    check_obstacles,
    empty_obstacles,
    make_obstacles,
    random_course,
    thesis_course,
)
from ._sensing import (
    SR4000,
    DepthScan,
    ObstacleReading,
    SensorSpec,
    cast_obstacles,
    closest_points,
    depth_scan,
    leader_sensing,
    nearest_cloud_points,
    omniscient_reading,
    reading_from_scan,
    sense_core,
)
from ._control import (
    FAR,
    SWITCHES,
    DroneObs,
    LeaderInfo,
    WorkerInfo,
    clip_command,
    delta_a,
    delta_e,
    delta_z,
    heading_to_world,
    leader_command,
    leader_command_core,
    leader_position_control,
    nearest_obstacle,
    obstacle_avoidance,
    obstacle_offsets,
    switch_weight,
    worker_command,
    worker_command_core,
    world_to_heading,
    wrap_deg,
    wrap_pi,
)
from ._formation import (
    ORDERS,
    FleetInfo,
    FormationInfo,
    deviation_angles,
    distance_deviation,
    fleet_commands,
    fleet_commands_core,
    formation_rotation,
    formation_slots,
    formation_slots_core,
    formation_values,
    rot_x,
    rot_y,
    rot_z,
    safe_mode,
)
from ._self_preservation import (
    QUADRANT_ESCAPE_DEG,
    SelfPreservationInfo,
    cube_points,
    possibility_field,
    self_preservation,
    self_preservation_core,
)

from ._sim import (
    SENSINGS,
    Flight,
    FlightConfig,
    FlightLog,
    FlightMetrics,
    FlightSetup,
    cached_flight,
    check_flight_config,
    check_setup,
    default_flight_config,
    deviation_trace,
    make_flight,
    metrics_dict,
)
from ._sweep import AXES, SweepResult, apply_settings, grid_values, plot_heatmaps, sweep
from ._tune import LossWeights, TuneResult, confirm, flight_loss, tune, tuned_settings
from ._learn import (
    CONFIG_BOUNDS,
    FITNESS_V1,
    RESERVED_SEEDS,
    UNIVERSE_BOUNDS,
    FitnessTerms,
    FitnessWeights,
    LearnConfig,
    LearnResult,
    ParamSpace,
    export_learned,
    fitness_terms,
    learn,
    learn_setup,
    learned_sp_memory,
    load_learned,
    make_space,
    params_to_theta,
    split_seeds,
    theta_to_params,
)
from .study import learned_params

__all__ = sorted(name for name in dir() if not name.startswith("_"))
