# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""A test scene: YCB-V objects standing on a table seen from 45 degrees above, ray cast."""

import numpy as np

from cloudaae_ros.data.scene_rendering import render_frame, RenderConfig


def look_at(eye, target=(0.0, 0.0, 0.0)):
    """(R (3, 3), t (3,)) world -> camera of a camera at ``eye`` looking at ``target``."""
    eye = np.asarray(eye, np.float64)
    z = np.asarray(target, np.float64) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    return R, -R @ eye


class TableScene:
    """Objects standing on a table seen from 45 degrees above, rendered by ray casting."""

    def __init__(self, meshes):
        """Keep the class meshes (``scene_rendering.load_meshes()``); place the camera."""
        self.meshes = meshes
        self.config = RenderConfig(noise_sigma_base=0.0005, noise_sigma_quad=0.0,
                                   dropout_prob=0.0, edge_dropout_prob=0.0, mask_jitter_px=0,
                                   mask_boundary_noise=0.0)
        self.K = np.asarray(self.config.K, np.float64).reshape(3, 3)
        self.R, self.t = look_at((0.0, -0.6, 0.6))
        side = np.array([[-0.6, -0.6, 0], [0.6, -0.6, 0], [0.6, 0.6, 0], [-0.6, 0.6, 0]])
        self.table = [(side @ self.R.T + self.t, np.array([[0, 1, 2], [0, 2, 3]]))]

    def pose(self, class_id, xy):
        """(4, 4) camera-frame pose of the class standing at world ``xy`` (metres)."""
        lift = -self.meshes[class_id][0][:, 2].min()
        T = np.eye(4)
        T[:3, :3] = self.R
        T[:3, 3] = self.R @ np.array([xy[0], xy[1], lift]) + self.t
        return T

    def render(self, objects, seed=0):
        """Render [(class_id, (x, y))]; return (depth metres, exact visible masks, poses)."""
        poses = [self.pose(c, xy) for c, xy in objects]
        out = render_frame([self.meshes[c] for c, _ in objects], poses, self.K, self.config,
                           np.random.default_rng(seed), self.table)
        return out['depth_m'], out['masks_exact'], poses
