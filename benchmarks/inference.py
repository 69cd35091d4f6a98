# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Benchmark: inference with the bundled model on segments of the real YCB-V models.

Renders one 640x480 frame with six YCB-V objects (ray-cast meshes, realistic noise),
then times the network at batch 1, ICP per object, the whole frame (back-projection,
one batched forward pass, refinement) and the ``hypotheses`` refinement per object
(hypotheses, batched coarse ICP, verification, final ICP and score: everything after the
network). Baselines in the same process: Open3D's ICP loop, the gather-based EdgeConv and
the plain ``icp`` refinement (paper's ICP and score). The same frame is then estimated with
every class posed from its mesh (``EstimatorConfig.network_off`` = all the network's
classes: the start from the segment, the search, ICP and score), and ``Estimator.set_objects``
is timed for one mesh-only object of 50k+ triangles and for the six composite test shapes.
Colour: the first image of each bundled real video (``data/ycbv_real_video``, 13 objects, with
their ``rgb/`` images) is estimated with and without its colour image, alternately, in the
same run (``color_vs_depth``: median time per frame with colour / without).
Last line: ``forward_ms_per_object=... icp_ms_per_object=... frame6_ms=...
verify_ms_per_object=... verify_vs_icp_path=... mesh_only_ms_per_object=...
mesh_only_vs_network=... set_objects_50k_s=... set_objects_shapes_s=...
color_frame_ms=... depth_frame_ms=... color_vs_depth=...``.
"""

from dataclasses import replace
from pathlib import Path
import sys
import tempfile
import time

import numpy as np
import torch

from benchmarks.common import machine, parser, result_line, timed
from reference_ops import edge_conv_naive
from cloudaae_ros.geometry.backprojection import prepare_segment
from cloudaae_ros.data.bop_dataset import BopDataset, frame_segments
from cloudaae_ros.inference.estimator import Estimator, EstimatorConfig
from cloudaae_ros.inference.frame_estimation import erode_px, min_component
from cloudaae_ros.model.device import synchronize
from cloudaae_ros.geometry.icp import refine_pose, refine_pose_open3d
from cloudaae_ros.data.bop_rendering import render_bop_dataset
from cloudaae_ros.data.composite_shapes import shape_mesh, SHAPES
from cloudaae_ros.data.mesh_objects import MeshObject
from cloudaae_ros.data.scene_rendering import RenderConfig


def six_object_frame(root):
    """Render and load one frame with six objects."""
    render_bop_dataset(root, 1, 1, RenderConfig(objects_per_scene=(6, 6), seed=3))
    return next(iter(BopDataset(root, 'test').frames()))


def naive_forward(net, x):
    """Encoder with the gather-based EdgeConv (reference), then the pose heads."""
    h, feats = x, []
    for layer in net.edges:
        h = edge_conv_naive(layer, h)
        feats.append(h)
    h = net.point_mlp(torch.cat(feats, -1))
    h = net.point_bn(h.reshape(-1, h.shape[-1])).reshape(h.shape)
    z = torch.relu(h).mean(1)
    return net._heads(z, x)  # the pose heads, as Estimator.predict (no decoder)


def forward_costs(est, class_id, segment, repeats):
    """Seconds of one network pass at batch 1: ``Estimator.predict`` and the reference.

    ``predict`` returns host arrays (it waits for the device); the gather-based reference
    returns device tensors, so each of its runs ends with a synchronisation: on a GPU the
    clock would otherwise stop at the last kernel launch.

    Args:
        est: Estimator.
        class_id: class of ``segment``.
        segment: PreparedSegment (``points`` (n, 3) float32 metres).
        repeats: timed runs of each (after 3 warm-up runs).

    Returns:
        (predict seconds, reference seconds), medians.

    """
    points = segment.points
    forward = timed(lambda: est.predict(points[None], [class_id]), repeats, warmup=3)
    one_hot = np.eye(est.network_classes, dtype=np.float32)[[class_id] * len(points)]
    x = torch.from_numpy(np.concatenate([points - points.mean(0), one_hot], 1)[None]).to(
        est.device)

    def reference():
        naive_forward(est.net, x)
        synchronize(est.device)
    with torch.no_grad():
        naive = timed(reference, repeats, warmup=3)
    return forward, naive


def refinement_costs(est, frame, segs, prepared, repeats):
    """Seconds per object after the network: ``hypotheses`` and ``icp`` refinement."""
    segments = [(c, s.points, s.cleaned) for c, s in prepared]
    tensors = est._frame_tensors(frame.depth_raw, frame.K, [m for _c, m in segs],
                                 frame.depth_scale)
    out = []
    for refinement in ('hypotheses', 'icp'):
        est.reconfigure(replace(est.config, refinement=refinement))
        times = []
        for _ in range(repeats + 1):
            timings = est.estimate_segments(segments, tensors).timings
            times.append(timings['hypotheses'] + timings['icp'])
        out.append(float(np.median(times[1:])) / len(segments))
    est.reconfigure(replace(est.config, refinement='hypotheses'))
    return out


def mesh_only_cost(est, frame, segs, repeats):
    """Seconds per object of the whole frame: network classes, then all from their meshes."""
    def run():
        est.estimate_frame(frame.depth_raw, frame.K, segs, depth_scale=frame.depth_scale)
    network = timed(run, repeats) / len(segs)
    names = tuple(est.class_table.names[:est.network_classes])
    est.reconfigure(replace(est.config, network_off=names))
    mesh = timed(run, repeats) / len(segs)
    est.reconfigure(replace(est.config, network_off=()))
    return network, mesh


def colour_cost(est, repeats):
    """Seconds per real frame without and with its colour image (alternating, medians).

    Returns:
        (depth-only seconds, with-colour seconds), medians over ``repeats`` passes of the
        first image of each scene of ``data/ycbv_real_video``.

    """
    from cloudaae_ros.resources import data_path
    data = BopDataset(data_path('ycbv_real_video'))
    frames = [data.load_frame(s, data.image_ids(s)[0]) for s in data.scene_ids()]
    inputs = [(f.depth_raw, f.K, frame_segments(f), f.depth_scale, f.color()) for f in frames]
    depth, colour = [], []
    for k in range(repeats + 1):
        for runs, with_colour in ((depth, False), (colour, True)):
            t0 = time.perf_counter()
            for raw, K, segs, scale, rgb in inputs:
                est.estimate_frame(raw, K, segs, depth_scale=scale,
                                   color=rgb if with_colour else None)
            if k:  # the first pass warms up (colour models are built on first use)
                runs.append((time.perf_counter() - t0) / len(inputs))
    return float(np.median(depth)), float(np.median(colour))


def _write_ply(path, vertices, triangles):
    """Write a mesh, vertices (V, 3) metres, to a PLY in millimetres; return the path."""
    import open3d as o3d
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices * 1000.0),
                                     o3d.utility.Vector3iVector(triangles.astype(np.int32)))
    o3d.io.write_triangle_mesh(str(path), mesh)
    return str(path)


def set_objects_cost(est, folder):
    """Seconds of ``set_objects``: one 50k+ triangle mesh, then the six composite shapes.

    Returns:
        (seconds one big mesh, its triangle count, seconds all shapes). The estimator keeps
        no mesh-only object afterwards.

    """
    verts, tris = shape_mesh('hook', cell=0.0014)
    big = MeshObject('hook_fine', _write_ply(Path(folder) / 'hook_fine.ply', verts, tris))
    shapes = [MeshObject(n, _write_ply(Path(folder) / f'{n}.ply', *shape_mesh(n)))
              for n in SHAPES]
    out = []
    for objects in ([big], shapes):
        t0 = time.perf_counter()
        est.set_objects(objects)
        out.append(time.perf_counter() - t0)
        est.set_objects([])
    return out[0], len(tris), out[1]


def main(argv=None):
    """Run the benchmark and print the result line."""
    p = parser(__doc__)
    p.add_argument('--checkpoint', default='', help='default: the bundled model')
    p.add_argument('--threads', type=int, default=2, help='torch and estimator threads')
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    est = Estimator(EstimatorConfig(checkpoint=args.checkpoint, device=args.device,
                                    threads=args.threads))
    with tempfile.TemporaryDirectory() as tmp:
        frame = six_object_frame(tmp)
    segs = frame_segments(frame)
    rng = np.random.default_rng(0)
    cfg = replace(est.config.segment, n=est.num_points,  # the segments the estimator makes
                  erode_px=erode_px(est.config.segment, est.config.refinement),
                  min_component=min_component(est.config.segment, est.config.refinement))
    prepared = [(c, prepare_segment(frame.depth_raw, frame.K, m, cfg, rng,
                                    depth_scale=frame.depth_scale)) for c, m in segs]
    forward, naive = forward_costs(est, *prepared[0], args.repeats * 4)
    R, t = est.predict(np.stack([s.points for _, s in prepared]), [c for c, _ in prepared])

    def icp(fn):
        for i, (c, s) in enumerate(prepared):
            fn(est.model_points(c), s.cleaned, R[i], t[i], est.config.icp)
    icp_fast = timed(lambda: icp(refine_pose), args.repeats) / len(prepared)
    verify, icp_path = refinement_costs(est, frame, segs, prepared, args.repeats)
    icp_o3d = timed(lambda: icp(refine_pose_open3d), 1) / len(prepared)
    frame_s = timed(lambda: est.estimate_frame(frame.depth_raw, frame.K, segs,
                                               depth_scale=frame.depth_scale), args.repeats)
    network_obj, mesh_obj = mesh_only_cost(est, frame, segs, args.repeats)
    with tempfile.TemporaryDirectory() as tmp:
        add_big, big_tris, add_shapes = set_objects_cost(est, tmp)
    depth_real, colour_real = colour_cost(est, args.repeats)
    print(f'machine: {machine(args.device)}; device {est.device}; {len(segs)} objects')
    print(f'forward batch 1: {forward * 1e3:.2f} ms (gather-based EdgeConv: '
          f'{naive * 1e3:.2f} ms)')
    print(f'ICP per object: {icp_fast * 1e3:.2f} ms (Open3D loop: {icp_o3d * 1e3:.2f} ms)')
    print(f'frame of {len(segs)}: {frame_s * 1e3:.1f} ms')
    print(f'refinement per object: hypotheses {verify * 1e3:.1f} ms, icp {icp_path * 1e3:.1f} ms')
    print(f'frame per object: network classes {network_obj * 1e3:.1f} ms, posed from their '
          f'meshes (network_off) {mesh_obj * 1e3:.1f} ms')
    print(f'set_objects: one mesh of {big_tris} triangles {add_big:.2f} s, the {len(SHAPES)} '
          f'composite shapes {add_shapes:.2f} s')
    print(f'real frame (ycbv_real_video, first image of each video): depth only '
          f'{depth_real * 1e3:.1f} ms, with its colour image {colour_real * 1e3:.1f} ms')
    print(result_line(forward_ms_per_object=forward * 1e3, icp_ms_per_object=icp_fast * 1e3,
                      frame6_ms=frame_s * 1e3, forward_speedup_vs_naive=naive / forward,
                      icp_speedup_vs_open3d=icp_o3d / icp_fast,
                      verify_ms_per_object=verify * 1e3, verify_vs_icp_path=verify / icp_path,
                      mesh_only_ms_per_object=mesh_obj * 1e3,
                      mesh_only_vs_network=mesh_obj / network_obj,
                      set_objects_50k_s=add_big, set_objects_shapes_s=add_shapes,
                      color_frame_ms=colour_real * 1e3, depth_frame_ms=depth_real * 1e3,
                      color_vs_depth=colour_real / depth_real))
    return 0


if __name__ == '__main__':
    sys.exit(main())
