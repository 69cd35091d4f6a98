# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""``python -m cloudaae_ros evaluate``: ADD(-S) and AUC on a BOP dataset, BOP19 CSV.

Writes ``--output`` (BOP19 CSV), a PNG of accuracy versus threshold (default: the CSV
path with ``.png``) and a JSON summary (default: the CSV path with ``.json``), and prints
the per-object table; ``--overlays N`` also draws the first N images (see ``visualize``).
``--sequence`` runs each scene through the tracker; in both modes the temporal measures of
consecutive images (``evaluation.temporal``: flips, rotation change, jitter) are printed
and written under ``temporal`` in the JSON when a scene has consecutive images.
"""

import argparse
from pathlib import Path
import sys

from cloudaae_ros.geometry.backprojection import COMPONENT_AUTO, ERODE_AUTO, SegmentConfig
from cloudaae_ros.inference.box_segments import box_segment_config
from cloudaae_ros.inference.estimator import EstimatorConfig, REFINEMENTS
from cloudaae_ros.inference.tracker import TrackerConfig


def build_parser():
    """Return the argument parser."""
    p = argparse.ArgumentParser(prog='python -m cloudaae_ros evaluate',
                                description='Evaluate pose estimation on a BOP dataset using '
                                'the ground-truth visible masks as segments.')
    p.add_argument('--dataset', required=True, help='BOP dataset root (models/, <split>/)')
    p.add_argument('--split', default='test', help='split folder (default: test)')
    p.add_argument('--checkpoint', default='', help='checkpoint or run directory '
                   '(default: the bundled model)')
    p.add_argument('--refine', default=EstimatorConfig.refinement,
                   help=f'refinement: {" | ".join(REFINEMENTS)} (default: '
                   f'{EstimatorConfig.refinement}, as the node)')
    p.add_argument('--device', default='auto', help='auto, cpu, cuda or cuda:N')
    p.add_argument('--max-frames', type=int, default=None, help='evaluate only the first N '
                   'images')
    p.add_argument('--output', required=True, help='results CSV (BOP19 format)')
    p.add_argument('--plot', default=None, help='accuracy curve PNG (default: next to the '
                   'CSV)')
    p.add_argument('--summary', default=None, help='JSON summary (default: next to the CSV)')
    p.add_argument('--overlays', type=int, default=0, metavar='N', help='also write the '
                   'overlay PNGs (estimates on the depth colour map, ground-truth outlines) of '
                   'the first N images to <output without .csv>_overlays/ (default: 0)')
    p.add_argument('--sequence', action='store_true', help="run each scene's images in im_id "
                   'order through one tracker, as the node does with tracking on (default: '
                   'frame by frame)')
    p.add_argument('--frame-rate', type=float, default=30.0, help='images per second of a '
                   'scene stream with --sequence (stamps im_id / rate; default: 30)')
    p.add_argument('--objects', default=None, metavar='DIR', help='a BOP models folder '
                   '(obj_XXXXXX.ply in mm, models_info.json with its symmetries): its objects '
                   'are posed from their meshes, without training, except those whose mesh is a '
                   "network class's own model (matched by surface, whatever the obj_id), "
                   'which keep the network unless --no-network')
    p.add_argument('--no-network', action='store_true', help='pose every object from its '
                   'mesh, the network classes too (to compare with the network)')
    p.add_argument('--erode-px', type=int, default=ERODE_AUTO, metavar='N',
                   help="leave each mask's outer ring of N px out of its segment (0 = none; "
                   'default -1: by refinement, 1 with none and icp, 0 with hypotheses and '
                   'with --boxes)')
    p.add_argument('--min-component', type=float, default=COMPONENT_AUTO, metavar='F',
                   help='drop the connected components (1.5 cm voxels) of a cleaned segment '
                   "smaller than F times its largest (0 = none; default -1: by refinement, "
                   '0.1 with none and icp, 0 with hypotheses)')
    p.add_argument('--mask-every', type=int, default=1, metavar='N', help='masks on every '
                   "N-th image of a scene only (the first included); the others are depth-only "
                   'frames, answered by the tracks (default: 1, every image)')
    p.add_argument('--mask-drop', type=float, default=0.0, metavar='P', help='drop each mask '
                   'with probability P (default: 0)')
    p.add_argument('--mask-noise', action='store_true', help="spoil each mask as a "
                   "segmentation network's are (boundary moved by up to 4 px, ragged edges, 10 "
                   '%% bleeding a blob of background, 5 %% missing; evaluation.mask_schedule)')
    p.add_argument('--seed', type=int, default=0, help='seed of --mask-drop, --mask-noise '
                   'and --box-jitter (default: 0)')
    p.add_argument('--boxes', action='store_true', help="give boxes instead of masks, as a "
                   "box detector's: each instance's box is its ground-truth mask's, and its "
                   'segment is cut from the depth image in the box (inference.box_segments)')
    p.add_argument('--box-jitter', type=float, default=0.0, metavar='F', help='with --boxes: '
                   'each side of a box moves in or out by up to F/2 of its size, so it grows '
                   'or shrinks by up to F (default: 0)')
    p.add_argument('--color', action='store_true', help="pass each image's rgb/ colour image "
                   '(PNG or JPG, registered to the depth) to the estimator: symmetry twins and '
                   'near ties are re-ranked by colour (inference.colour_check; with --sequence '
                   "the tracker's poses as well)")
    p.add_argument('--quiet', action='store_true', help='no progress lines')
    return p


def _mask_schedule(args):
    """Return the MaskSchedule of --mask-every / --mask-drop / --mask-noise / --seed."""
    from cloudaae_ros.evaluation.mask_schedule import MaskNoise, MaskSchedule
    if args.mask_every < 1:
        raise ValueError(f'--mask-every must be >= 1, got {args.mask_every}')
    if not 0 <= args.mask_drop < 1:
        raise ValueError(f'--mask-drop must be in [0, 1), got {args.mask_drop}')
    return MaskSchedule(args.mask_every, args.mask_drop,
                        MaskNoise() if args.mask_noise else None, args.seed, _boxes(args))


def _boxes(args):
    """Return the BoxSchedule of --boxes / --box-jitter, or None without --boxes."""
    from cloudaae_ros.evaluation.box_schedule import BoxSchedule
    if not 0 <= args.box_jitter < 1:
        raise ValueError(f'--box-jitter must be in [0, 1), got {args.box_jitter}')
    if args.box_jitter and not args.boxes:
        raise ValueError('--box-jitter needs --boxes')
    return BoxSchedule(args.box_jitter) if args.boxes else None


def _segment_config(args):
    """The SegmentConfig of --erode-px / --min-component (boxes are not eroded)."""
    if args.erode_px < ERODE_AUTO:
        raise ValueError(f'--erode-px must be >= 0, or {ERODE_AUTO} (by refinement), got '
                         f'{args.erode_px}')
    if not (args.min_component == COMPONENT_AUTO or 0 <= args.min_component <= 1):
        raise ValueError(f'--min-component must be in [0, 1], or {COMPONENT_AUTO:g} (by '
                         f'refinement), got {args.min_component}')
    segment = SegmentConfig(erode_px=args.erode_px, min_component=args.min_component)
    return box_segment_config(segment) if args.boxes else segment


def _outputs(args):
    out = Path(args.output)
    if out.suffix.lower() != '.csv':
        raise ValueError(f'--output must end in .csv, got {out.name!r}')
    plot = Path(args.plot) if args.plot else out.with_suffix('.png')
    if plot.suffix.lower() != '.png':
        raise ValueError(f'--plot must end in .png, got {plot.name!r}')
    summary = Path(args.summary) if args.summary else out.with_suffix('.json')
    if summary.suffix.lower() != '.json':
        raise ValueError(f'--summary must end in .json, got {summary.name!r}')
    return out, plot, summary


def _progress(quiet):
    def report(done, total):
        if not quiet and (done == total or done % max(1, total // 10) == 0):
            print(f'evaluated {done}/{total} images', file=sys.stderr, flush=True)
    return report


def _segments_used(config):
    """The erosion (px) and small-component fraction the estimator's segments get."""
    from cloudaae_ros.inference.frame_estimation import erode_px, min_component
    return {'erode_px': erode_px(config.segment, config.refinement),
            'min_component': min_component(config.segment, config.refinement)}


def _meta(args, estimator, result):
    times = {}
    for r in result.records:
        times[(r.scene_id, r.im_id)] = r.time
    mean_time = sum(times.values()) / len(times) if times else 0.0
    return {'dataset': str(Path(args.dataset).resolve()), 'split': args.split,
            'checkpoint': str(Path(estimator.checkpoint_dir).resolve()),
            'refine': args.refine, 'sequence': args.sequence,
            'mask_every': args.mask_every, 'mask_drop': args.mask_drop,
            'mask_noise': args.mask_noise, 'seed': args.seed,
            'boxes': args.boxes, 'box_jitter': args.box_jitter,
            'erode_px': args.erode_px, 'min_component': args.min_component,
            'segments_used': _segments_used(estimator.config),
            'objects': args.objects, 'no_network': args.no_network, 'color': args.color,
            'device': str(estimator.device), 'frames': result.frames,
            'seconds': result.seconds, 'seconds_per_image': mean_time,
            'step': estimator.meta.get('step')}


def main(argv=None):
    """Run the evaluation; return 0 (errors raise ValueError / FileNotFoundError)."""
    from cloudaae_ros.data.bop_dataset import BopDataset
    from cloudaae_ros.inference.estimator import Estimator
    from cloudaae_ros import evaluation as ev
    from cloudaae_ros.evaluation.overlay import write_overlays
    args = build_parser().parse_args(argv)
    if args.max_frames is not None and args.max_frames < 1:
        raise ValueError(f'--max-frames must be >= 1, got {args.max_frames}')
    if args.overlays < 0:
        raise ValueError(f'--overlays must be >= 0, got {args.overlays}')
    if args.sequence and args.refine != 'hypotheses':
        raise ValueError('--sequence needs --refine hypotheses (the tracker uses the search)')
    if not args.frame_rate > 0:
        raise ValueError(f'--frame-rate must be > 0, got {args.frame_rate}')
    if args.refine not in REFINEMENTS:
        raise ValueError(f'--refine must be one of {", ".join(REFINEMENTS)}, got '
                         f'{args.refine!r}')
    out, plot, summary = _outputs(args)
    masks, segment = _mask_schedule(args), _segment_config(args)
    dataset = BopDataset(args.dataset, args.split)
    tracking = TrackerConfig() if args.sequence else None
    with Estimator(EstimatorConfig(checkpoint=args.checkpoint, device=args.device,
                                   refinement=args.refine,
                                   segment=segment)) as estimator:
        classes = _objects(estimator, args)
        result = ev.evaluate_dataset(dataset, estimator, args.max_frames,
                                     _progress(args.quiet), tracking, args.frame_rate, classes,
                                     masks, color=args.color)
    table = result.table()
    per_object, pooled = ev.summarize_tracks(ev.tracks_from_records(result.records))
    if pooled.pairs:
        table['temporal'] = {'pooled': pooled.as_dict(), 'objects': {
            str(k): v.as_dict() for k, v in per_object.items()}}
    for path in (out, plot, summary):
        path.parent.mkdir(parents=True, exist_ok=True)
    rows = ev.write_bop_csv(out, result.records)
    ev.plot_curves(plot, result.records, title=f'{Path(args.dataset).name}/{args.split}, '
                   f'refinement {args.refine}')
    ev.write_summary(summary, table, _meta(args, estimator, result))
    print(ev.format_table(table))
    if pooled.pairs:
        mode = 'tracking' if args.sequence else 'frame by frame'
        print(f'temporal measures of consecutive images ({mode}):')
        print(ev.format_summaries(per_object, pooled, result.names))
    print(f'{result.frames} images, {len(result.records)} instances, {rows} estimates '
          f'({len(result.records) - rows} rejected), {result.seconds:.1f} s')
    print(f'wrote {out}, {plot}, {summary}')
    if args.overlays:
        folder = out.with_name(out.stem + '_overlays')
        paths = write_overlays(dataset, _frames(result.records), folder, args.overlays,
                               estimator.class_table.names)
        print(f'wrote {len(paths)} overlays to {folder}')
    return 0


def _objects(estimator, args):
    """Add the mesh-only objects of --objects / --no-network; return obj_id -> class or None.

    An object keeps the network only when its mesh is a network class's own model
    (``data.class_matching``), whatever its obj_id; with --no-network none does. A matched
    object whose models_info.json symmetries differ from its class's is warned about on
    stderr (the class's are used; with --no-network the object's own).
    """
    from dataclasses import replace
    from cloudaae_ros.data.class_matching import match_network_classes, symmetry_warning
    from cloudaae_ros.data.mesh_objects import bop_mesh_objects
    network = estimator.network_classes
    if args.no_network:
        estimator.reconfigure(replace(estimator.config, network_off=tuple(
            estimator.class_table.names[:network])))
    if not args.objects:
        return None
    objects = bop_mesh_objects(args.objects)
    matches = match_network_classes(objects, estimator.class_table.classes[:network],
                                    [estimator.model_points(c) for c in range(network)])
    keep = {} if args.no_network else {k: m.class_id for k, m in matches.items()
                                       if m.class_id is not None}
    mesh = {k: o for k, o in objects.items() if k not in keep}
    ids = estimator.set_objects(list(mesh.values()))
    for match in matches.values():
        text = symmetry_warning(match, 'object' if args.no_network else 'class')
        if text:
            print(f'warning: {text}' + (' (--no-network)' if args.no_network else ''),
                  file=sys.stderr)
    print(_objects_line(args, objects, matches, keep), file=sys.stderr)
    return {**keep, **dict(zip(mesh, ids))}


def _objects_line(args, objects, matches, keep):
    """The log line of --objects: which objects use the network, which are mesh-only."""
    if args.no_network:
        named = [f'{o.name} ({matches[k].info.name}\'s model)' if matches[k].info else o.name
                 for k, o in objects.items()]
        return (f'{len(objects)} objects of {args.objects}, all from their meshes '
                f'(--no-network): {", ".join(named)}')
    network = [f'{objects[k].name} -> {matches[k].info.name} (network)' for k in keep]
    mesh = [o.name for k, o in objects.items() if k not in keep]
    return (f'{len(objects)} objects of {args.objects}: '
            f'{", ".join(network) or "none uses the network"}; '
            f'mesh only: {", ".join(mesh) or "none"}')


def _frames(records):
    """Return dict (scene_id, im_id) -> [FrameEstimate] of the records, in their order."""
    from cloudaae_ros.evaluation.overlay import FrameEstimate
    frames = {}
    for r in records:
        estimates = frames.setdefault((r.scene_id, r.im_id), [])
        if r.estimated:
            estimates.append(FrameEstimate(r.obj_id, r.score, r.R_est, r.t_est))
    return frames
