"""One tank end to end (thesis ch.3 §4), as one pure function vmapped over tanks.

``make_tank_pipeline(setup)`` returns ``run(key, case) -> TankResult`` for ONE simulated
tank: the robot at its observation point measures the inside of the sphere with the five
Table 1 sources (the ToF, scanning range finder and laser on the pitch platform, §4.1-4.2),
the points are weighted by the Table 2 relevance FIS and fused (eq.1), the sphere is fitted
(eq.5-9 corrected, ``robust``), the courses follow from eq.10-11 with the measured seam
height z4, the predicted grid (Alg.1 corrected) is built on the estimated sphere, voxels
holding a fused point are *observed*, and every voxel gets its fuzzy confidence (§4.6).

``jax.jit(jax.vmap(run))(keys, cases)`` runs a batch of tanks (different radii, centres,
placements, noise and outlier rates) in one program; sizes are fixed by the static
:class:`TankSetup` (grid and fusion capacities cover the largest tank of the batch).

Simulation assumptions (the thesis's virtual tank is not published; stated here once):

* the true bottom seam lies ``seam_fraction · r`` below the centre (0.6575: the seam 6.0 m
  below the centre of the 18.25 m sphere, the 5-course layout whose eq.10 heights are
  h5 = 3.125, h4 = 3.244, h3 = 5.512 m), and the weld beads of that layout are in the scans;
* the measured z4 is the true seam height plus the ToF's Table 1 error at the robot-seam
  distance (the observation-point search locates the seam with the ToF, §4.1);
* a voxel is observed when at least one fused point falls in its lattice cell.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ._confidence import confidence_engine, voxel_confidence_core
from ._fusion import fuse_points_core, relevance
from ._grid import grid_capacity, predicted_grid_core, voxel_of_core
from ._layout import Layout, course_layout_core, sphere_type_code, weld_capacity, weld_set_core
from ._sensors import MOUNTS, SENSORS, decimate, scan_all, sensor_pose, shell_pose, sigma
from ._sphere import fit_sphere_core

SEAM_FRACTION = 6.0 / 9.125


class TankSetup(NamedTuple):
    """Static configuration of a tank batch (Python values; hashable)."""

    sensors: tuple[str, ...] = tuple(SENSORS)
    decimation: int = 4  # pixel-grid decimation of the imaging sensors (1 = data-sheet grid)
    pitches_deg: tuple[float, ...] = (0.0, -5.0, -10.0, -15.0)  # platform sweep (§4.1: 15°)
    fuse_cell: float = 0.1  # eq.1 neighbourhood: points in one cell are fused [m]
    fuse_capacity: int = 65_536
    vs: float = 0.2  # voxel size = NDT probe size [m] (7926 voxels on the 10 m tank)
    max_radius: float = 9.125  # sizes the grid and weld capacities [m]
    neighbourhood: float = 1.0  # confidence neighbourhood radius [m]
    seam_fraction: float = SEAM_FRACTION
    weld_width: float = 0.03  # [m]
    weld_height: float = 0.004  # [m]
    fit_method: str = "robust"

    @property
    def grid_capacity(self) -> int:
        return grid_capacity(self.max_radius, self.vs)

    @property
    def max_beads(self) -> int:
        return weld_capacity(self.max_radius)


class TankCase(NamedTuple):
    """One simulated tank and robot placement (arrays; batch on the leading axis)."""

    center: jax.Array  # (3,) sphere centre [m]
    radius: jax.Array  # () [m]
    polar: jax.Array  # () robot's polar angle from the bottom [rad]
    azimuth: jax.Array  # () [rad]
    heading: jax.Array  # () [rad] about the inward normal
    noise: jax.Array  # () multiple of the Table 1 errors (1 = data sheet)
    outlier_rate: jax.Array  # () fraction of rays replaced by a range in front of the wall


class TankResult(NamedTuple):
    """What one tank's pipeline estimates (shapes for one tank; C = grid capacity)."""

    center: jax.Array  # (3,) estimated centre [m]
    radius: jax.Array  # () estimated radius [m]
    radius_error: jax.Array  # () estimated - true [m]
    center_error: jax.Array  # () |estimated - true| [m]
    n_points: jax.Array  # () valid measured points
    n_fused: jax.Array  # () fused points (eq.1)
    fused_overflow: jax.Array  # () bool: fusion capacity exceeded
    z4: jax.Array  # () measured bottom-seam height [m]
    layout: Layout  # eq.10-11 on the estimate
    n_voxels: jax.Array  # () voxels of the predicted grid
    grid_points: jax.Array  # (C, 3)
    grid_mask: jax.Array  # (C,)
    observed: jax.Array  # (C,) bool
    observed_share: jax.Array  # () observed / all voxels
    confidence: jax.Array  # (C,) in [0, 1]; 1 = observed, 0 = padding
    valid: jax.Array  # () bool: the fit is usable (finite, radius > 0, >= 4 inliers, the
    #                   grid fits its capacity); False marks a tank whose numbers are void


def tank_case(radius, *, center=None, polar=None, azimuth=0.0, heading=0.0, noise=1.0,
              outlier_rate=0.0) -> TankCase:
    """A :class:`TankCase` with defaults: the sphere resting on z = 0 (centre (0, 0, r)),
    the robot 3.930 m up the shell from the bottom (the thesis's distance to its
    observation point, ch.3 Table 3)."""
    r = float(radius)
    if not (np.isfinite(r) and r > 0):
        raise ValueError(f"radius: expected a positive finite radius [m], got {radius!r}")
    c = np.array([0.0, 0.0, r]) if center is None else np.asarray(center, float)
    if c.shape != (3,) or not np.all(np.isfinite(c)):
        raise ValueError(f"center: expected a finite (3,) point [m], got {center!r}")
    pol = min(3.930 / r, 0.5 * math.pi) if polar is None else float(polar)
    if not 0.0 <= pol < math.pi:
        raise ValueError(f"polar: expected an angle in [0, π) [rad], got {polar!r}")
    if not (np.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise: expected a non-negative multiple of the errors, got {noise!r}")
    if not 0.0 <= outlier_rate <= 1.0:
        raise ValueError(f"outlier_rate: expected a fraction in [0, 1], got {outlier_rate!r}")
    f = jnp.asarray
    return TankCase(center=f(c), radius=f(r), polar=f(pol), azimuth=f(float(azimuth)),
                    heading=f(float(heading)), noise=f(float(noise)),
                    outlier_rate=f(float(outlier_rate)))


def stack_cases(cases) -> TankCase:
    """Stack single :class:`TankCase` values into a batch (leading axis)."""
    return jax.tree.map(lambda *a: jnp.stack(a), *cases)


def _check_setup(setup: TankSetup):
    if not isinstance(setup, TankSetup):
        raise TypeError(f"setup: expected a TankSetup, got {type(setup).__name__}")
    for name in setup.sensors:
        if name not in SENSORS:
            raise ValueError(f"setup.sensors: unknown source {name!r}; expected {list(SENSORS)}")
    if int(setup.decimation) < 1:
        raise ValueError(f"setup.decimation: expected >= 1, got {setup.decimation!r}")
    for name in ("fuse_cell", "vs", "max_radius", "neighbourhood", "seam_fraction"):
        v = getattr(setup, name)
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"setup.{name}: expected a positive number, got {v!r}")
    if not setup.seam_fraction < 1:
        raise ValueError(f"setup.seam_fraction: expected < 1, got {setup.seam_fraction!r}")
    if not setup.pitches_deg:
        raise ValueError("setup.pitches_deg: expected at least one platform pitch")


def make_tank_pipeline(setup: TankSetup = TankSetup()):
    """``run(key, case) -> TankResult`` for one tank (pure; ``jax.vmap`` it over tanks)."""
    _check_setup(setup)
    specs = {n: (decimate(SENSORS[n], setup.decimation)
                 if SENSORS[n].n_h * SENSORS[n].n_v > 1 and n != "scanning_range_finder"
                 else SENSORS[n]) for n in setup.sensors}
    cap = setup.grid_capacity
    beads = setup.max_beads
    conf_params = confidence_engine().params
    tof = SENSORS["wide_range_tof"]

    def run(key, case: TankCase) -> TankResult:
        k_scan, k_z4, k_fit = jax.random.split(key, 3)
        c, r = case.center, case.radius
        dt = c.dtype
        # the true tank: its 5-course layout and weld beads (simulation truth)
        z4_true = c[2] - setup.seam_fraction * r
        true_layout = course_layout_core(c, r, z4_true, sphere_type_code(2 * r))
        welds, _ = weld_set_core(true_layout, setup.weld_width, setup.weld_height, 3.0, 3.0,
                                 max_beads=beads)
        # ch.3 §4.2: multi-measuring from the observation point, platform swept (§4.1)
        pos, rpy = shell_pose(c, r, case.polar, case.azimuth, case.heading)
        pitches = jnp.deg2rad(jnp.asarray(setup.pitches_deg, dt))
        scan, source = scan_all(k_scan, pos, rpy, c, r, pitches, welds,
                                sensors=setup.sensors, specs=specs, noise=case.noise,
                                outlier_rate=case.outlier_rate)
        # Table 2 relevance by source and range; eq.1 fusion
        rel = jnp.where(scan.valid, relevance(source, scan.range), 1.0)
        fused = fuse_points_core(scan.points, rel, scan.valid, setup.fuse_cell,
                                 capacity=setup.fuse_capacity)
        # eq.5-9 (corrected): sphere from the fused points, weighted by δ_T
        fit = fit_sphere_core(fused.points, fused.weight, fused.mask, k_fit,
                              method=setup.fit_method)
        # §4.1 / eq.10-11: the seam measured by the ToF, then the courses on the estimate
        o_tof, _ = sensor_pose(pos, rpy, MOUNTS["wide_range_tof"])
        d_seam = jnp.abs(z4_true - o_tof[2]) + jnp.sqrt(jnp.sum((pos - o_tof) ** 2))
        z4 = z4_true + sigma(tof, d_seam) * case.noise * jax.random.normal(k_z4, (), dt)
        layout = course_layout_core(fit.center, fit.radius, z4, sphere_type_code(2 * fit.radius))
        # Alg.1 (corrected) on the estimated sphere; observed voxels hold a fused point
        grid = predicted_grid_core(fit.center, fit.radius, setup.vs, capacity=cap)
        idx = voxel_of_core(fit.center, fit.radius, setup.vs, fused.points, capacity=cap)
        observed = jnp.zeros(cap, bool).at[idx].max(fused.mask) & grid.mask
        n_vox = jnp.sum(grid.mask)
        conf = voxel_confidence_core(grid.points, grid.mask, observed, fit.radius,
                                     setup.neighbourhood, conf_params)
        return TankResult(
            center=fit.center, radius=fit.radius, radius_error=fit.radius - r,
            center_error=jnp.sqrt(jnp.sum((fit.center - c) ** 2)),
            n_points=jnp.sum(scan.valid), n_fused=fused.n_fused,
            fused_overflow=fused.overflow, z4=z4, layout=layout, n_voxels=n_vox,
            grid_points=grid.points, grid_mask=grid.mask, observed=observed,
            observed_share=jnp.sum(observed) / jnp.maximum(n_vox, 1), confidence=conf,
            valid=(jnp.all(jnp.isfinite(fit.center)) & jnp.isfinite(fit.radius)
                   & (fit.radius > 0) & (jnp.sum(fit.inliers) >= 4) & (grid.n <= cap)))

    return run
