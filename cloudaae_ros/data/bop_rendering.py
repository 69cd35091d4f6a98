# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Write rendered YCB-V scenes as a BOP-layout dataset (models, scenes, depth, masks).

Scenes come from :mod:`cloudaae_ros.data.scene_rendering`; this module lays them out as the
BOP toolkit expects: ``models/`` in millimetres with ``models_info.json`` and, per scene,
``scene_camera.json``, ``scene_gt.json``, ``scene_gt_info.json``, ``depth/``, ``mask/``,
``mask_visib/``, plus ``test_targets_bop19.json``.
"""

import json
from pathlib import Path
import time

import cv2
import numpy as np

from cloudaae_ros.data.bop_dataset import obj_id_to_class_id
from cloudaae_ros.data.camera_trajectories import sample_trajectory, TrajectoryConfig
from cloudaae_ros.data.scene_rendering import (load_meshes, RenderConfig, render_frame,
                                               sample_camera, sample_table_layout)


def _table_mesh(config, world_to_cam):
    h = config.table_size / 2
    verts = np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]], dtype=np.float64)
    verts = verts @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
    return verts, np.array([[0, 1, 2], [0, 2, 3]], dtype=np.int64)


def _write_json(path, data):
    Path(path).write_text(json.dumps(data, indent=1) + '\n')


def write_models(root, meshes, obj_ids):
    """Write ``models/obj_XXXXXX.ply`` (millimetres) and ``models/models_info.json``.

    Args:
        root: dataset root folder.
        meshes: list of (vertices (V, 3) metres, triangles) pairs indexed by class id.
        obj_ids: BOP object ids (class id + 1) to write.

    Returns:
        dict, the models_info content (diameter, min_*, size_* in millimetres).

    """
    import open3d as o3d
    from cloudaae_ros.data.object_models import model_diameter
    folder = Path(root) / 'models'
    folder.mkdir(parents=True, exist_ok=True)
    info = {}
    for obj_id in sorted(int(i) for i in obj_ids):
        verts, tris = meshes[obj_id_to_class_id(obj_id)]
        mm = np.asarray(verts, dtype=np.float64) * 1000.0
        mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(mm),
                                         o3d.utility.Vector3iVector(np.asarray(tris, np.int32)))
        o3d.io.write_triangle_mesh(str(folder / f'obj_{obj_id:06d}.ply'), mesh,
                                   write_ascii=False, compressed=True)
        lo, hi = mm.min(axis=0), mm.max(axis=0)
        entry = {'diameter': model_diameter(mm)}
        for k, axis in enumerate('xyz'):
            entry[f'min_{axis}'], entry[f'size_{axis}'] = float(lo[k]), float(hi[k] - lo[k])
        info[str(obj_id)] = entry
    _write_json(folder / 'models_info.json', info)
    return info


def _frame_records(frame, layout, cam_pose, config):
    """Return the scene_gt and scene_gt_info lists and the kept gt indices of one frame."""
    gts, infos, kept = [], [], []
    for i, (cid, T_m2w) in enumerate(layout):
        if frame['visib_fract'][i] < config.min_visib_fract:
            continue
        T = cam_pose @ T_m2w
        gts.append({'obj_id': cid + 1, 'cam_R_m2c': [float(v) for v in T[:3, :3].reshape(-1)],
                    'cam_t_m2c': [float(v) * 1000.0 for v in T[:3, 3]]})
        infos.append({k: frame[k][i] for k in ('bbox_obj', 'bbox_visib', 'px_count_all',
                                               'px_count_valid', 'px_count_visib',
                                               'visib_fract')})
        kept.append(i)
    return gts, infos, kept


def _write_frame(folder, im_id, frame, kept):
    png = [cv2.IMWRITE_PNG_COMPRESSION, 9]
    cv2.imwrite(str(folder / 'depth' / f'{im_id:06d}.png'), frame['depth_mm'], png)
    for gt_idx, i in enumerate(kept):
        name = f'{im_id:06d}_{gt_idx:06d}.png'
        cv2.imwrite(str(folder / 'mask_visib' / name),
                    frame['masks'][i].astype(np.uint8) * 255, png)
        cv2.imwrite(str(folder / 'mask' / name), frame['masks_full'][i].astype(np.uint8) * 255,
                    png)


def _layout_and_path(meshes, frames, config, rng, motion, layouts=20):
    """Return a layout and, with ``motion``, a camera path (F, 4, 4) that sees it (else None).

    A sequence redraws the layout when no path of ``frames`` frames keeps it in view.
    """
    for attempt in range(layouts if motion is not None else 1):
        layout = sample_table_layout(meshes, config, rng)
        if motion is None:
            return layout, None
        try:
            return layout, sample_trajectory(layout, meshes, config, motion, frames, rng,
                                             max_tries=50)
        except RuntimeError:
            if attempt == layouts - 1:
                raise


def _render_scene(folder, scene_id, meshes, frames, config, rng, motion=None):
    """Render and write one scene; return (targets, obj ids, skipped).

    ``motion`` None draws an independent camera per frame, else a TrajectoryConfig path.
    """
    for sub in ('depth', 'mask', 'mask_visib'):
        (folder / sub).mkdir(parents=True, exist_ok=True)
    layout, path = _layout_and_path(meshes, frames, config, rng, motion)
    K = config.camera_matrix()
    cams, gts, infos, targets, skipped = {}, {}, {}, [], 0
    for im_id in range(frames):
        cam_pose = sample_camera(layout, meshes, config, rng) if path is None else path[im_id]
        background = [_table_mesh(config, cam_pose)] if config.table else []
        frame = render_frame([meshes[c] for c, _ in layout], [cam_pose @ T for _, T in layout],
                             K, config, rng, background=background)
        gt, info, kept = _frame_records(frame, layout, cam_pose, config)
        _write_frame(folder, im_id, frame, kept)
        cams[str(im_id)] = {'cam_K': [float(v) for v in K.reshape(-1)], 'depth_scale': 1.0,
                            'cam_R_w2c': [float(v) for v in cam_pose[:3, :3].reshape(-1)],
                            'cam_t_w2c': [float(v) * 1000.0 for v in cam_pose[:3, 3]]}
        gts[str(im_id)], infos[str(im_id)] = gt, info
        skipped += len(layout) - len(kept)
        targets += [{'im_id': im_id, 'inst_count': 1, 'obj_id': g['obj_id'],
                     'scene_id': scene_id} for g in gt]
    for name, data in (('scene_camera', cams), ('scene_gt', gts), ('scene_gt_info', infos)):
        _write_json(folder / f'{name}.json', data)
    return targets, {c + 1 for c, _ in layout}, skipped


def render_bop_dataset(root, num_scenes, frames_per_scene, config, split='test',
                       meshes=None, all_models=False, motion=None):
    """Render a BOP-layout YCB-V-like depth dataset.

    All randomness comes from one ``numpy.random.default_rng(config.seed)``, so the same
    seed and arguments give byte-identical files.

    Args:
        root: output folder (created); existing files of the same names are overwritten.
        num_scenes: number of scenes (scene ids 0 .. num_scenes - 1).
        frames_per_scene: frames (camera poses) per scene (image ids 0 .. M - 1).
        config: RenderConfig.
        split: split folder name, e.g. ``'test'``.
        meshes: list of (vertices (V, 3) metres, triangles) per class id (default: the
            bundled YCB-V meshes from ``load_meshes``).
        all_models: write every model instead of only those that appear.
        motion: None (each frame an independent camera pose), or a TrajectoryConfig: the
            frames of a scene, in im_id order, are consecutive camera frames of one smooth
            hand-held path around the static table (``1 / motion.rate_hz`` s apart).

    Returns:
        dict: ``scenes``, ``frames``, ``instances`` (written), ``skipped_instances``
        (below ``min_visib_fract``), ``obj_ids`` (sorted), ``seconds``, ``seconds_per_frame``.

    """
    if not isinstance(config, RenderConfig):
        raise TypeError('config must be a RenderConfig')
    for name, value in (('num_scenes', num_scenes), ('frames_per_scene', frames_per_scene)):
        if not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f'{name} must be a positive int, got {value!r}')
    if motion is not None and not isinstance(motion, TrajectoryConfig):
        raise TypeError('motion must be None or a TrajectoryConfig')
    if not isinstance(split, str) or not split or '/' in split:
        raise ValueError(f'split must be a non-empty folder name, got {split!r}')
    start = time.perf_counter()
    meshes = load_meshes() if meshes is None else meshes
    rng = np.random.default_rng(config.seed)
    root = Path(root)
    targets, obj_ids, skipped = [], set(), 0
    for scene_id in range(int(num_scenes)):
        folder = root / split / f'{scene_id:06d}'
        t, ids, s = _render_scene(folder, scene_id, meshes, int(frames_per_scene), config, rng,
                                  motion)
        targets, obj_ids, skipped = targets + t, obj_ids | ids, skipped + s
    write_models(root, meshes, range(1, len(meshes) + 1) if all_models else obj_ids)
    _write_json(root / 'test_targets_bop19.json', targets)
    seconds = time.perf_counter() - start
    frames = int(num_scenes) * int(frames_per_scene)
    return {'scenes': int(num_scenes), 'frames': frames, 'instances': len(targets),
            'skipped_instances': skipped, 'obj_ids': sorted(obj_ids), 'seconds': seconds,
            'seconds_per_frame': seconds / frames}
