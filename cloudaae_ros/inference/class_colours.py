# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Colour for an estimator's classes, and the estimator's colour hook.

:func:`class_colour_model` gives each class of an ``Estimator`` its
``colour_check.ColourModel`` (cached): the bundled classes from ``object_colours.npz``
beside the class table's ``points_file`` (``data.model_colours``), mesh-only objects from
their meshes; a class without colour is posed on depth alone, said once.
:func:`rerank_by_colour` is what ``Estimator.estimate_segments`` calls after the search.
"""

from dataclasses import replace
import logging
from pathlib import Path
import threading

import numpy as np
from scipy.spatial import cKDTree

from cloudaae_ros.inference.colour_check import ColourConfig, ColourImage, ColourModel, \
    rerank_pose

LOGGER = logging.getLogger(__name__)

_models, _warned, _lock = {}, set(), threading.Lock()


def _model_points_agree(points, reference, tolerance=0.003):
    """True if the median distance from ``reference`` to ``points`` is below tolerance (m).

    ``reference`` (the class's sparse model points, e.g. 2048) are looked up among the dense
    colour ``points`` (16,384): the other way round the spacing of a large model's sparse
    points alone (the pitcher: 3.1 mm median) would fail the check.
    """
    dist = cKDTree(np.asarray(points, np.float64)).query(np.asarray(reference, np.float64))[0]
    return float(np.median(dist)) <= tolerance


def _load_class_colours(estimator, class_id, neighbours):
    """The ColourModel of a class of ``estimator``, or None (see :func:`class_colour_model`)."""
    from cloudaae_ros.data.mesh_objects import UNITS
    from cloudaae_ros.data.model_colours import colour_file, load_mesh_colours, \
        load_object_colours
    info = estimator.class_table.classes[class_id]
    base = estimator.network_classes
    if class_id >= base:
        obj = estimator.mesh_objects[class_id - base]
        sampled = load_mesh_colours(obj.path, UNITS[obj.unit])
    else:
        sampled = None
        path = colour_file(estimator.class_table.points_file) \
            if estimator.class_table.points_file else None
        if path is not None and path.is_file():
            sampled = load_object_colours(path).get(info.name)
        elif Path(info.model).suffix.lower() in ('.ply', '.obj') and Path(info.model).is_file():
            sampled = load_mesh_colours(info.model)
    if sampled is None:
        return None
    if not _model_points_agree(sampled[0], estimator.model_points(class_id)):
        LOGGER.warning('the colour points of class %s are not its model (median distance '
                       'above 3 mm): posed on depth alone', info.name)
        return None
    return ColourModel(sampled[0], sampled[1], neighbours)


def class_colour_model(estimator, class_id, config=ColourConfig()):
    """The ColourModel of one of an estimator's classes (cached), or None without colour.

    The bundled classes take theirs from ``object_colours.npz`` beside the class table's
    ``points_file`` (by class name, checked against the class's model points); a mesh-only
    object from its mesh (texture or vertex colours); a class without colour is posed on
    depth alone, said once.

    Args:
        estimator: inference.estimator.Estimator.
        class_id: int, the class.
        config: ColourConfig (its ``neighbours``).

    Returns:
        ColourModel or None.

    """
    info = estimator.class_table.classes[int(class_id)]
    source = info.model if int(class_id) >= estimator.network_classes \
        else (estimator.class_table.points_file, info.model)
    key = (info.name, source, config.neighbours)
    with _lock:
        if key in _models:
            return _models[key]
    model = _load_class_colours(estimator, int(class_id), config.neighbours)
    with _lock:
        _models[key] = model
        if model is None and key not in _warned:
            _warned.add(key)
            LOGGER.warning('class %s has no colour model: it is posed on depth alone',
                           info.name)
    return model


def rerank_by_colour(estimator, image, observed, R, t, alternatives, rows,
                     config=ColourConfig()):
    """Re-rank each searched segment's pose by colour, in place (the estimator's hook).

    Args:
        estimator: inference.estimator.Estimator (class table, twins, models).
        image: ColourImage of the frame, or None (nothing changes).
        observed: list of (class_id, (M, 3) float metres camera frame) per segment.
        R: (S, 3, 3) float64 poses after the search, changed in place; t: (S, 3) metres.
        alternatives: dict position -> list of (R, t) near ties (the search's).
        rows: positions to re-rank.
        config: ColourConfig.

    Returns:
        dict position -> ColourChoice (the rows whose class has colour).

    """
    if image is None:
        return {}
    out = {}
    for i in rows:
        class_id, points = observed[i]
        model = class_colour_model(estimator, class_id, config)
        if model is None:
            continue
        R[i], t[i], out[i] = rerank_pose(image, points, model, estimator.twins(class_id),
                                         R[i], t[i], alternatives.get(i, ()), config)
    return out


def keep_depth_choice(estimator, observed, depth_choice, frame, choices, estimates,
                      config=ColourConfig()):
    """Undo the colour choices that depth tells apart from the depth choice.

    Colour decides only among poses depth cannot separate: a twin of an object that is
    only nearly symmetric (the large marker about its axis) can fit the depth worse once
    refined. Each segment whose pose colour replaced keeps it unless the depth choice
    verifies more than ``depth_margin`` better (:func:`depth_separates`).

    Args:
        estimator: inference.estimator.Estimator.
        observed: list of (class_id, (M, 3) float metres) per segment.
        depth_choice: (R (S, 3, 3), t (S, 3) metres) of the search before colour, or None
            (no colour: nothing to undo).
        frame: verification.FrameTensors of the segments, or None.
        choices: dict position -> ColourChoice (:func:`rerank_by_colour`); an undone one
            becomes reason 'separable'.
        estimates: list of PoseEstimate (``segment_index`` = position), after ICP.

    Returns:
        list of PoseEstimate, in the order of ``estimates``.

    """
    rows = [e.segment_index for e in estimates if depth_choice is not None and
            getattr(choices.get(e.segment_index), 'reason', '') == 'colour']
    if not rows:
        return estimates
    back = depth_separates(estimator, observed, depth_choice[0], depth_choice[1], frame,
                           [e for e in estimates if e.segment_index in rows],
                           config.depth_margin)
    for i in back:
        choices[i] = replace(choices[i], reason='separable')
    return [back.get(e.segment_index, e) for e in estimates]


def depth_separates(estimator, observed, R_depth, t_depth, frame, estimates, margin,
                    icp=None):
    """The depth choices that verify more than ``margin`` better than colour's poses.

    The depth choices come out of the search (or the tracker's ICP stages) already refined,
    so they are scored as they are: one batched verification, no ICP. Only those that win
    are refined (rarely: the colour choice is usually a twin depth cannot see).

    Args:
        estimator: inference.estimator.Estimator.
        observed: list of (class_id, (M, 3) float metres) per segment.
        R_depth: (S, 3, 3) and t_depth: (S, 3) metres, the depth choice of each segment.
        frame: verification.FrameTensors of the segments, or None.
        estimates: list of PoseEstimate colour chose (``segment_index`` = position),
            after ICP and their final score.
        margin: score margin, in [0, 1].
        icp: IcpConfig of the winners' ICP (None: the estimator's).

    Returns:
        dict position -> PoseEstimate of the depth choice, for the segments depth wins.

    """
    rows = [e.segment_index for e in estimates]
    if not rows:
        return {}
    explained = [estimator.score(observed[i][0], observed[i][1], R_depth[i], t_depth[i])
                 for i in rows]
    scores = estimator.search.score_poses(
        [observed[i] for i in rows], R_depth[rows], t_depth[rows],
        None if frame is None else frame.subset(rows), explained)  # (len(rows),)
    won = [e.segment_index for e, sc in zip(estimates, scores) if e.score < sc - margin]
    if not won:
        return {}
    back, _failed = estimator.finish_poses(observed, R_depth, t_depth, frame, won, icp)
    return {e.segment_index: e for e in back}


def colour_image(color, K, shape, config=ColourConfig()):
    """A ColourImage of an estimator's ``color`` argument, or None when it is None.

    Args:
        color: (H, W, 3) uint8 RGB registered to the depth image, or None.
        K: (3, 3) intrinsics.
        shape: (H, W) of the depth image.
        config: ColourConfig (its ``image_sigma``).

    Returns:
        ColourImage, or None.

    """
    if color is None or isinstance(color, ColourImage):
        return color
    return ColourImage(color, K, shape, config.image_sigma)
