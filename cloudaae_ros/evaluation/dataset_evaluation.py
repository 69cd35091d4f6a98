# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Evaluation on a BOP dataset (SPEC section 6): ADD, ADD-S, ADD(-S) accuracy, AUC.

Every ground-truth instance of a split is estimated from its ``mask_visib`` mask (all
instances of an image in one ``Estimator.estimate_frame`` call); BOP ``obj_id`` k is
network class k - 1. An instance without an estimate (rejected segment) is a failure:
its ADD and ADD-S are ``inf``.

Per object the table reports (percentages, 0..100):

* ``accuracy``: ADD(-S) below 10% of the diameter (ADD-S for symmetric objects),
* ``auc_adds`` / ``auc_add``: area under the accuracy-threshold curve, 0..0.1 m (YCB-V).

Results are written in the BOP19 CSV format
(``scene_id,im_id,obj_id,score,R,t,time``; R row-major, t in millimetres, time in seconds
per image). No ROS imports here.
"""

from dataclasses import dataclass
import csv
import json
import math
import time
from typing import NamedTuple

import numpy as np

from cloudaae_ros.data.bop_dataset import obj_id_to_class_id
from cloudaae_ros.evaluation.mask_schedule import MaskSchedule
from cloudaae_ros.evaluation.metrics import accuracy_curve, add, adds, auc, is_correct
from cloudaae_ros.inference.results import FrameResult

BOP_HEADER = ('scene_id', 'im_id', 'obj_id', 'score', 'R', 't', 'time')
MAX_THRESHOLD = 0.1  # metres, the YCB-V AUC range
FRACTION = 0.1  # of the diameter, the LineMOD ADD(-S) test


@dataclass(frozen=True, eq=False)
class EvalRecord:
    """One ground-truth instance and its estimate.

    Attributes:
        scene_id: int, BOP scene id.
        im_id: int, BOP image id.
        obj_id: int, BOP object id.
        class_id: int, network class (obj_id - 1).
        R_est: (3, 3) float64 estimated rotation, or None when no estimate.
        t_est: (3,) float64 estimated translation, metres, or None.
        R_gt: (3, 3) float64 ground-truth rotation.
        t_gt: (3,) float64 ground-truth translation, metres.
        score: float in [0, 1], estimator confidence (0 when no estimate).
        time: float, seconds for the whole image (shared by its instances).
        add: float, ADD error, metres (inf when no estimate).
        adds: float, ADD-S error, metres (inf when no estimate).
        symmetric: bool, scored with ADD-S in the accuracy.
        gt_index: int, position in the image's ``scene_gt.json`` list.

    """

    scene_id: int
    im_id: int
    obj_id: int
    class_id: int
    R_est: object
    t_est: object
    R_gt: np.ndarray
    t_gt: np.ndarray
    score: float
    time: float
    add: float
    adds: float
    symmetric: bool
    gt_index: int = 0

    @property
    def estimated(self):
        """Whether the instance has an estimate."""
        return self.R_est is not None

    @property
    def add_s(self):
        """ADD(-S) error, metres: ADD-S if symmetric else ADD."""
        return self.adds if self.symmetric else self.add


@dataclass(frozen=True, eq=False)
class EvaluationResult:
    """Output of :func:`evaluate_dataset`.

    Attributes:
        records: list of :class:`EvalRecord`, one per ground-truth instance.
        frames: int, images evaluated.
        diameters: dict obj_id -> diameter, metres.
        symmetric: dict obj_id -> bool.
        names: dict obj_id -> class name.
        seconds: float, wall time of the whole evaluation.

    """

    records: list
    frames: int
    diameters: dict
    symmetric: dict
    names: dict
    seconds: float

    def table(self):
        """Return :func:`score_records` of this result."""
        return score_records(self.records, self.diameters, self.symmetric, self.names)


def _frame_records(frame, result, seconds, points, symmetric, class_of, rows=None):
    """Return the records of one frame.

    Estimates answer gts by segment index (``rows[i]``: the gt of segment i; None: the
    identity); a depth-only estimate (``segment_index`` -1) answers the unanswered gt of
    its class nearest its translation.
    """
    rows = range(len(frame.gts)) if rows is None else rows
    by_index = {rows[e.segment_index]: e for e in result.estimates if e.segment_index >= 0}
    by_index.update(_match_depth_only(frame, result, by_index, class_of))
    out = []
    for i, gt in enumerate(frame.gts):
        est, pts = by_index.get(i), points[gt.obj_id]
        if est is None:
            R, t, score, e_add, e_adds = None, None, 0.0, math.inf, math.inf
        else:
            R, t = np.asarray(est.R, np.float64), np.asarray(est.t, np.float64).reshape(3)
            score = float(est.score)
            e_add, e_adds = add(R, t, gt.R, gt.t, pts), adds(R, t, gt.R, gt.t, pts)
        out.append(EvalRecord(frame.scene_id, frame.im_id, gt.obj_id,
                              class_of(gt.obj_id), R, t,
                              gt.R, gt.t, score, seconds, e_add, e_adds,
                              symmetric[gt.obj_id], gt.gt_index))
    return out


def _match_depth_only(frame, result, answered, class_of):
    """Return gt index -> depth-only estimate, per class by nearest translation."""
    from scipy.optimize import linear_sum_assignment
    extra = [e for e in result.estimates if e.segment_index < 0]
    out = {}
    for c in {e.class_id for e in extra}:
        ests = [e for e in extra if e.class_id == c]
        gts = [i for i, g in enumerate(frame.gts) if i not in answered and
               class_of(g.obj_id) == c]
        if not gts:
            continue
        cost = np.array([[np.linalg.norm(np.asarray(e.t).reshape(3) - frame.gts[i].t)
                          for i in gts] for e in ests])  # (E, G) metres
        for a, b in zip(*linear_sum_assignment(cost)):
            out[gts[b]] = ests[a]
    return out


class ObjectTables(NamedTuple):
    """Per-object data of a dataset, each a dict keyed by BOP obj_id, filled lazily.

    Attributes:
        points: obj_id -> (N, 3) float model points, metres.
        diameters: obj_id -> diameter, metres.
        symmetric: obj_id -> bool, scored with ADD-S.
        names: obj_id -> class name.

    """

    points: dict
    diameters: dict
    symmetric: dict
    names: dict


def _fill_object_tables(dataset, estimator, obj_ids, tables, class_of):
    """Add the entries of new ``obj_ids`` to ``tables`` (an :class:`ObjectTables`)."""
    points, diameters, symmetric, names = tables
    info = dataset.models_info
    table = estimator.class_table
    for obj_id in obj_ids:
        if obj_id in points:
            continue
        class_id = class_of(obj_id)
        if not 0 <= class_id < len(table):
            raise ValueError(f'BOP obj_id {obj_id} maps to class {class_id}, but the model has '
                             f'classes 0..{len(table) - 1}')
        if obj_id not in info:
            raise ValueError(f'obj_id {obj_id} is not in {dataset.root}/models/models_info.json')
        points[obj_id] = dataset.model_points(obj_id)  # (N, 3) metres
        diameters[obj_id] = float(info[obj_id]['diameter_m'])
        symmetric[obj_id] = bool(table.classes[class_id].symmetric)
        names[obj_id] = table.names[class_id]


def evaluate_dataset(dataset, estimator, max_frames=None, progress=None, tracking=None,
                     frame_rate=30.0, classes=None, masks=None, color=False):
    """Estimate every ground-truth instance of a BOP split and compute its errors.

    Args:
        dataset: :class:`cloudaae_ros.data.bop_dataset.BopDataset`.
        estimator: :class:`cloudaae_ros.inference.estimator.Estimator`.
        max_frames: None (all) or int >= 1, stop after this many images.
        progress: None or callable(done_frames, total_frames), called after each image.
        tracking: None (frame by frame) or an ``inference.tracker.TrackerConfig``: each
            scene's images, in ``im_id`` order, go through one tracker as a stream (the
            node's tracker; stamps ``im_id / frame_rate`` seconds).
        frame_rate: float > 0, images per second of a scene's stream (tracking only).
        classes: dict obj_id -> estimator class id (e.g. mesh-only objects added with
            ``Estimator.set_objects``), or None: obj_id k is class k - 1.
        masks: ``evaluation.mask_schedule.MaskSchedule`` (masks on some images only,
            dropped, spoilt, or cut from boxes), or None: every ground-truth mask of every
            image.
        color: pass each image's ``rgb/`` colour image to the estimator or the tracker
            (``inference.colour_check``); a frame without one raises FileNotFoundError.

    Returns:
        :class:`EvaluationResult`.

    Raises:
        ValueError: bad ``max_frames``, or an obj_id outside the model's classes.

    """
    if max_frames is not None and (isinstance(max_frames, bool) or
                                   not isinstance(max_frames, (int, np.integer)) or
                                   max_frames < 1):
        raise ValueError(f'max_frames must be None or an int >= 1, got {max_frames!r}')
    total = sum(len(dataset.image_ids(s)) for s in dataset.scene_ids())
    total = total if max_frames is None else min(total, int(max_frames))
    if not frame_rate > 0:
        raise ValueError(f'frame_rate must be > 0 images per second, got {frame_rate}')
    class_of = obj_id_to_class_id if classes is None else _class_lookup(classes)
    masks = MaskSchedule() if masks is None else masks
    draws = np.random.default_rng(masks.seed)
    start = time.perf_counter()
    tables = ObjectTables({}, {}, {}, {})
    records, done = [], 0
    tracker, scene, position = None, None, 0
    for frame in dataset.frames():
        _fill_object_tables(dataset, estimator, [g.obj_id for g in frame.gts], tables,
                            class_of)
        position = position + 1 if frame.scene_id == scene else 0
        segments, rows = masks.segments([(class_of(g.obj_id), g.mask_visib)
                                         for g in frame.gts], position, draws, frame.depth,
                                        frame.K, [tables.diameters[g.obj_id] for g in frame.gts])
        if tracking is not None and frame.scene_id != scene:
            from cloudaae_ros.inference.tracker import Tracker
            tracker = Tracker(estimator, tracking)  # a new stream
        scene = frame.scene_id
        t0 = time.perf_counter()
        if tracker is not None:
            result = tracker.update(frame.depth_raw, frame.K, segments,
                                    frame.im_id / frame_rate, depth_scale=frame.depth_scale,
                                    color=_frame_color(frame) if color else None)
        elif segments:
            result = estimator.estimate_frame(frame.depth_raw, frame.K, segments,
                                              depth_scale=frame.depth_scale,
                                              **({'color': _frame_color(frame)} if color else {}))
        else:
            result = FrameResult([], [], {})  # no mask: nothing to estimate
        seconds = time.perf_counter() - t0
        records += _frame_records(frame, result, seconds, tables.points, tables.symmetric,
                                  class_of, rows)
        done += 1
        if progress is not None:
            progress(done, total)
        if done >= total:
            break
    return EvaluationResult(records, done, tables.diameters, tables.symmetric, tables.names,
                            time.perf_counter() - start)


def _frame_color(frame):
    """(H, W, 3) uint8 RGB of a BopFrame; FileNotFoundError naming it when it has none."""
    image = frame.color()
    if image is None:
        raise FileNotFoundError(f'scene {frame.scene_id} image {frame.im_id} has no rgb/'
                                f'{frame.im_id:06d}.png or .jpg (evaluation with colour)')
    return image


def _class_lookup(classes):
    """Return obj_id -> class id from a dict, with a clear error for an unmapped obj_id."""
    def class_of(obj_id):
        if obj_id not in classes:
            raise ValueError(f'BOP obj_id {obj_id} has no object (known obj_ids: '
                             f'{sorted(classes)})')
        return classes[obj_id]
    return class_of


def _row(name, obj_id, recs, diameter, symmetric):
    e_add = np.array([r.add for r in recs], dtype=np.float64)  # (K,) metres
    e_adds = np.array([r.adds for r in recs], dtype=np.float64)
    main = e_adds if symmetric else e_add
    return {'obj_id': obj_id, 'name': name, 'instances': len(recs),
            'estimated': sum(r.estimated for r in recs), 'symmetric': bool(symmetric),
            'diameter': float(diameter),
            'accuracy': float(100.0 * np.mean(is_correct(main, diameter, FRACTION))),
            'accuracy_adds': float(100.0 * np.mean(is_correct(e_adds, diameter, FRACTION))),
            'auc_adds': auc(e_adds, MAX_THRESHOLD), 'auc_add': auc(e_add, MAX_THRESHOLD)}


def score_records(records, diameters, symmetric=None, names=None):
    """Per-object ADD(-S) accuracy and AUCs, plus a mean row.

    Args:
        records: list of :class:`EvalRecord`.
        diameters: dict obj_id -> diameter, metres (> 0).
        symmetric: dict obj_id -> bool (ADD-S in the accuracy); None = the records' flag.
        names: dict obj_id -> display name; None = ``obj_XXXXXX``.

    Returns:
        dict with ``objects``: list of rows sorted by obj_id, each {obj_id, name,
        instances, estimated, symmetric, diameter (m), accuracy (ADD(-S) < 10 % of the
        diameter), accuracy_adds (ADD-S < 10 %), auc_adds, auc_add} (percentages
        0..100); ``mean``: the unweighted mean of the object rows (the paper's mean);
        ``all``: the same numbers pooled over all instances.

    Raises:
        ValueError: no records, or an obj_id without a diameter.

    """
    if not records:
        raise ValueError('no records to score (the dataset has no ground-truth instances)')
    groups = {}
    for r in records:
        groups.setdefault(int(r.obj_id), []).append(r)
    rows = []
    for obj_id in sorted(groups):
        if obj_id not in diameters:
            raise ValueError(f'no diameter for obj_id {obj_id}')
        sym = groups[obj_id][0].symmetric if symmetric is None else symmetric[obj_id]
        name = (names or {}).get(obj_id, f'obj_{obj_id:06d}')
        rows.append(_row(name, obj_id, groups[obj_id], diameters[obj_id], sym))
    keys = ('accuracy', 'accuracy_adds', 'auc_adds', 'auc_add')
    mean = {'name': 'mean', 'instances': len(records),
            'estimated': sum(r.estimated for r in records),
            **{k: float(np.mean([row[k] for row in rows])) for k in keys}}
    return {'objects': rows, 'mean': mean, 'all': _pooled(records, diameters, symmetric)}


def _pooled(records, diameters, symmetric):
    ok = [is_correct(r.adds if (r.symmetric if symmetric is None else symmetric[r.obj_id])
                     else r.add, diameters[r.obj_id], FRACTION) for r in records]
    return {'name': 'all', 'instances': len(records),
            'estimated': sum(r.estimated for r in records),
            'accuracy': float(100.0 * np.mean(ok)),
            'accuracy_adds': float(100.0 * np.mean(
                [is_correct(r.adds, diameters[r.obj_id], FRACTION) for r in records])),
            'auc_adds': auc([r.adds for r in records], MAX_THRESHOLD),
            'auc_add': auc([r.add for r in records], MAX_THRESHOLD)}


def format_table(table):
    """Render a :func:`score_records` table as fixed-width text (one line per object).

    Returns:
        str, with columns object, instances, estimated, ADD(-S) and ADD-S accuracy (%),
        AUC ADD-S, AUC ADD; symmetric objects are marked with ``*``.

    """
    head = f'{"object":22s} {"inst":>5s} {"est":>5s} {"ADD(-S)":>8s} {"ADD-S":>6s} ' \
           f'{"AUC ADD-S":>10s} {"AUC ADD":>8s}'
    lines = [head, '-' * len(head)]
    for row in table['objects'] + [table['mean'], table['all']]:
        name = row['name'] + ('*' if row.get('symmetric') else '')
        if row['name'] == 'mean':
            lines.append('-' * len(head))
        lines.append(f'{name:22s} {row["instances"]:5d} {row["estimated"]:5d} '
                     f'{row["accuracy"]:8.1f} {row["accuracy_adds"]:6.1f} '
                     f'{row["auc_adds"]:10.1f} {row["auc_add"]:8.1f}')
    lines.append('* symmetric: ADD-S in the ADD(-S) column; accuracy at 10% of the diameter, '
                 'AUC over 0..0.1 m; mean = over objects, all = over instances')
    return '\n'.join(lines)


def _floats_text(values):
    return ' '.join(f'{float(v):.9g}' for v in np.asarray(values).reshape(-1))


def write_bop_csv(path, records):
    """Write the BOP19 results CSV: one row per estimated instance.

    Columns: scene_id, im_id, obj_id (ints), score, R (9 floats row-major, space
    separated), t (3 floats, millimetres), time (seconds for the whole image).

    Returns:
        int, rows written (records without an estimate are skipped).

    """
    rows = 0
    with open(path, 'w', newline='', encoding='utf-8') as f:
        f.write(','.join(BOP_HEADER) + '\n')
        for r in records:
            if not r.estimated:
                continue
            f.write(f'{int(r.scene_id)},{int(r.im_id)},{int(r.obj_id)},{float(r.score):.6f},'
                    f'{_floats_text(r.R_est)},{_floats_text(np.asarray(r.t_est) * 1000.0)},'
                    f'{float(r.time):.6f}\n')
            rows += 1
    return rows


class BopCsvRow(NamedTuple):
    """One row of a BOP19 results CSV (t kept in the file's millimetres)."""

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    R: np.ndarray  # (3, 3) float64
    t_mm: np.ndarray  # (3,) float64, millimetres
    time: float  # seconds per image


def _parse_row(fields, where):
    if len(fields) != len(BOP_HEADER):
        raise ValueError(f'{where}: expected {len(BOP_HEADER)} fields, got {len(fields)}')
    try:
        ids = [int(v) for v in fields[:3]]
        score, seconds = float(fields[3]), float(fields[6])
        R = np.array(fields[4].split(), dtype=np.float64)
        t = np.array(fields[5].split(), dtype=np.float64)
    except ValueError as exc:
        raise ValueError(f'{where}: non-numeric field ({exc})') from exc
    if R.size != 9 or t.size != 3:
        raise ValueError(f'{where}: R needs 9 values and t 3, got {R.size} and {t.size}')
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t)) and math.isfinite(score)):
        raise ValueError(f'{where}: R, t and score must be finite')
    return BopCsvRow(*ids, score, R.reshape(3, 3), t, seconds)


def read_bop_csv(path):
    """Read a BOP19 results CSV written by :func:`write_bop_csv` (or any BOP method).

    Returns:
        list of :class:`BopCsvRow` (R (3, 3), t_mm (3,) millimetres).

    Raises:
        FileNotFoundError: the file is missing.
        ValueError: wrong header, field count or non-numeric values (names the line).

    """
    with open(path, newline='', encoding='utf-8') as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None or tuple(h.strip() for h in header) != BOP_HEADER:
            raise ValueError(f'{path}: header must be {",".join(BOP_HEADER)}, got {header}')
        return [_parse_row(fields, f'{path} line {n}')
                for n, fields in enumerate(reader, start=2) if fields]


def plot_curves(path, records, max_threshold=MAX_THRESHOLD, title=None):
    """Write a PNG of accuracy (%) versus threshold (0..max_threshold m), ADD-S and ADD.

    Args:
        path: output PNG path.
        records: list of :class:`EvalRecord` (pooled over all objects).
        max_threshold: float, metres.
        title: optional figure title.

    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    thr = np.linspace(0.0, max_threshold, 201)  # (T,) metres
    fig, ax = plt.subplots(figsize=(5.0, 3.6))
    for key, label in (('adds', 'ADD-S'), ('add', 'ADD')):
        errors = np.array([getattr(r, key) for r in records], dtype=np.float64)
        ax.plot(thr * 100.0, 100.0 * accuracy_curve(errors, thr),
                label=f'{label} (AUC {auc(errors, max_threshold):.1f})')
    ax.set_xlabel('threshold (cm)')
    ax.set_ylabel('accuracy (%)')
    ax.set_xlim(0, max_threshold * 100.0)
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(loc='lower right')
    ax.set_title(title or f'{len(records)} instances')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_summary(path, table, meta=None):
    """Write the JSON summary: ``meta`` (dataset, checkpoint, ...) plus the table.

    Args:
        path: output JSON path.
        table: :func:`score_records` output (percentages, diameters in metres).
        meta: optional JSON-serialisable dict merged at the top level.

    """
    data = {**(meta or {}), 'metrics': {
        'accuracy': 'ADD(-S) < 10% of the diameter, % (ADD-S for symmetric objects)',
        'accuracy_adds': 'ADD-S < 10% of the diameter, % (every object)',
        'auc_adds': 'AUC of ADD-S accuracy over 0..0.1 m, 0..100',
        'auc_add': 'AUC of ADD accuracy over 0..0.1 m, 0..100'}, **table}
    with open(path, 'w', encoding='utf-8') as f:
        json.dump(data, f, indent=1)
        f.write('\n')
