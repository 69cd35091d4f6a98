# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Hand-held camera paths around a static table layout, for rendered video sequences.

:func:`sample_trajectory` draws a smooth, wobbly arc around a layout of
:func:`~cloudaae_ros.data.scene_rendering.sample_table_layout` (its :class:`TrajectoryConfig`
bounds the camera's speed and turn rate per frame); each camera pose is then rendered by
:func:`~cloudaae_ros.data.scene_rendering.render_frame`, as the still frames are
(:mod:`cloudaae_ros.data.bop_rendering` writes both as BOP datasets).
"""

from dataclasses import dataclass

import numpy as np

from cloudaae_ros.data.scene_rendering import sees_layout
from cloudaae_ros.geometry.rotations import axis_angle_to_matrix


@dataclass(frozen=True)
class TrajectoryConfig:
    """Hand-held camera motion around a static table: a smooth, wobbly arc.

    The camera orbits the layout centre (azimuth in one direction) while its elevation,
    distance, roll and look-at point drift along slow sinusoids with random phases; frames
    are spaced so that each step moves the camera centre by at most ``speed / rate_hz`` and
    turns it by at most ``angular_speed_deg / rate_hz`` (the tighter one is met).

    Attributes:
        speed: maximum camera-centre speed, metres per second.
        angular_speed_deg: maximum camera rotation speed, degrees per second.
        rate_hz: frame rate, frames per second.
        elevation_amp_deg: amplitude of the elevation drift, degrees.
        distance_amp: amplitude of the distance drift, metres.
        look_jitter: amplitude of the look-at point drift on the table, metres.
        wobble_per_rad: drift frequencies are drawn in (0.5, 1) times this, cycles per
            radian of azimuth travelled.
        whole_in_view: every object stays whole in the image in every frame (as the still
            frames); False asks only that every object origin projects into the image
            (objects may be cut by the border: long paths).

    """

    speed: float = 0.5
    angular_speed_deg: float = 30.0
    rate_hz: float = 30.0
    elevation_amp_deg: float = 8.0
    distance_amp: float = 0.08
    look_jitter: float = 0.03
    wobble_per_rad: float = 1.0
    whole_in_view: bool = True

    def __post_init__(self):
        """Validate every field; raise ``ValueError`` naming the bad one."""
        for name in ('speed', 'angular_speed_deg', 'rate_hz'):
            if not float(getattr(self, name)) > 0.0:
                raise ValueError(f'{name} must be > 0, got {getattr(self, name)!r}')
        for name in ('elevation_amp_deg', 'distance_amp', 'look_jitter', 'wobble_per_rad'):
            if not float(getattr(self, name)) >= 0.0:
                raise ValueError(f'{name} must be >= 0, got {getattr(self, name)!r}')


def _look_at(eye, target, roll):
    """World-to-camera rotations: (N, 3) eyes, (N, 3) targets (m), (N,) roll (rad) -> (N, 3, 3)."""
    z = target - eye
    z /= np.linalg.norm(z, axis=-1, keepdims=True)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    R = np.stack([x, np.cross(z, x), z], axis=1)  # (N, 3, 3) rows = camera axes in world
    return axis_angle_to_matrix(np.stack([0 * roll, 0 * roll, roll], axis=-1)) @ R


def _wobbly_arc(target, dist, elev, phi0, config, motion, rng):
    """Return a function of azimuth travel u (S,) rad -> (eye (S, 3), R (S, 3, 3))."""
    freq = motion.wobble_per_rad * rng.uniform(0.5, 1.0, size=5) * 2 * np.pi  # rad per rad
    phase, sign = rng.uniform(0, 2 * np.pi, size=5), rng.choice([-1.0, 1.0])
    lo, hi = np.deg2rad(config.elevation_deg)
    amp = min(np.deg2rad(motion.elevation_amp_deg), (hi - lo) / 2)
    elev = float(np.clip(elev, lo + amp, hi - amp))  # the drift stays within elevation_deg

    def path(u):
        w = np.sin(freq * u[:, None] + phase)  # (S, 5) slow drifts in [-1, 1]
        e = elev + amp * w[:, 0]
        d, a = dist + motion.distance_amp * w[:, 1], phi0 + sign * u
        look = target + motion.look_jitter * np.stack([w[:, 2], w[:, 3], 0 * u], axis=-1)
        eye = look + d[:, None] * np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a),
                                            np.sin(e)], axis=-1)
        return eye, _look_at(eye, look, np.deg2rad(config.roll_deg) * 0.5 * w[:, 4])
    return path


def _frame_params(path, frames, motion, step=2.5e-4):
    """Azimuth travel (frames,) rad of frames spaced at the speed limits along ``path``."""
    need, span = (frames - 1) / float(motion.rate_hz), 0.0
    while True:
        span = max(2 * span, 1.5 * need * np.deg2rad(motion.angular_speed_deg) + 0.05)
        u = np.arange(0.0, span, step)  # (S,) dense azimuth travel, rad
        eye, R = path(u)
        dt = np.linalg.norm(np.diff(eye, axis=0), axis=1) / motion.speed  # (S-1,) seconds
        tr = np.einsum('sij,sij->s', R[1:], R[:-1])  # trace(R_{s+1} R_s^T)
        ang = np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))  # (S-1,) rad
        dt = np.maximum(dt, ang / np.deg2rad(motion.angular_speed_deg))
        clock = np.concatenate([[0.0], np.cumsum(dt)])  # (S,) seconds at the limits
        if clock[-1] >= need:
            return np.interp(np.arange(frames) / float(motion.rate_hz), clock, u)


def sample_trajectory(layout, meshes, config, motion, frames, rng, max_tries=200):
    """Draw a smooth hand-held camera path around the layout, every object in view.

    Args:
        layout: list of (class_id, (4, 4) model-to-world) as from ``sample_table_layout``.
        meshes: list of (vertices (V, 3) metres, triangles) pairs indexed by class id.
        config: RenderConfig (camera fields: z_range, elevation_deg, roll_deg, image).
        motion: TrajectoryConfig (speed limits, frame rate, drift amplitudes).
        frames: int >= 1, number of consecutive camera frames.
        rng: numpy.random.Generator.
        max_tries: paths drawn before giving up.

    Returns:
        (frames, 4, 4) float64 world-to-camera transforms, metres (OpenCV camera axes),
        consecutive frames ``1 / rate_hz`` seconds apart.

    Raises:
        RuntimeError: no path keeps every object in view and within ``z_range``.

    """
    if not isinstance(motion, TrajectoryConfig):
        raise TypeError('motion must be a TrajectoryConfig')
    if not isinstance(rng, np.random.Generator):
        raise TypeError('rng must be a numpy.random.Generator')
    if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1:
        raise ValueError(f'frames must be a positive int, got {frames!r}')
    centres = np.array([T[:3, 3] for _, T in layout])  # (N, 3) world, metres
    verts = np.concatenate([meshes[c][0] @ T[:3, :3].T + T[:3, 3] for c, T in layout])
    target, (zmin, zmax) = centres.mean(axis=0), config.z_range
    spread = float(np.linalg.norm(centres - target, axis=1).max())
    slack = spread + motion.distance_amp + motion.look_jitter
    for _ in range(max_tries):
        dist = rng.uniform(zmin + slack, max(zmin + slack, zmax - slack))
        elev = np.deg2rad(rng.uniform(*config.elevation_deg))
        path = _wobbly_arc(target, dist, elev, rng.uniform(0, 2 * np.pi), config,
                           motion, rng)
        eye, R = path(_frame_params(path, int(frames), motion))
        inside = verts if motion.whole_in_view else centres
        if all(sees_layout(R[f], eye[f], centres, inside, config) for f in range(int(frames))):
            T = np.repeat(np.eye(4)[None], int(frames), axis=0)
            T[:, :3, :3], T[:, :3, 3] = R, -np.einsum('fij,fj->fi', R, eye)
            return T
    raise RuntimeError('no camera path sees every object within z_range; widen z_range, '
                       'shrink layout_radius or the drift amplitudes, or set '
                       'whole_in_view=False')
