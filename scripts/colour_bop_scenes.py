#!/usr/bin/env python3
# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Write colour images for a rendered BOP set, from the model colours at the ground truth.

Example: ``colour_bop_scenes.py --dataset data/demo_scenes``. Writes
``<split>/<scene>/rgb/<im_id:06d>.jpg`` for every frame (``data.scene_colours``: each
object's coloured model points at its ground-truth pose, Lambertian shading from the depth
image's normals, a plain lightly textured table, gain and noise). An image that exists is
kept unless ``--force``; each frame's Generator is seeded by (seed, scene id, image id), so
an image does not depend on which others were written.
"""

import argparse
from pathlib import Path
import sys

import cv2
import numpy as np

try:
    from cloudaae_ros.data.bop_dataset import BopDataset
    from cloudaae_ros.data.model_colours import load_object_colours
    from cloudaae_ros.data.scene_colours import frame_colour_image
    from cloudaae_ros.resources import data_path
except ImportError:  # run from the source tree without installing
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from cloudaae_ros.data.bop_dataset import BopDataset
    from cloudaae_ros.data.model_colours import load_object_colours
    from cloudaae_ros.data.scene_colours import frame_colour_image
    from cloudaae_ros.resources import data_path


def parse_args(argv=None):
    """Parse the command line.

    Args:
        argv: argument list (default: ``sys.argv[1:]``).

    Returns:
        argparse.Namespace.

    """
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--dataset', required=True, help='BOP dataset root folder')
    p.add_argument('--split', default='test', help='split folder name')
    p.add_argument('--seed', type=int, default=0, help='seed of the per-frame generators')
    p.add_argument('--quality', type=int, default=95, help='JPEG quality, 1..100')
    p.add_argument('--colours', default=None,
                   help='object colour file (default: the bundled data/ycbv/object_colours.npz)')
    p.add_argument('--force', action='store_true', help='overwrite existing rgb/ images')
    return p.parse_args(argv)


def frame_rng(seed, scene_id, im_id):
    """The Generator of one frame: seeded by (seed, scene id, image id), all >= 0."""
    return np.random.default_rng([int(seed), int(scene_id), int(im_id)])


def colour_dataset(root, split='test', seed=0, quality=95, colours=None, force=False):
    """Write the colour image of every frame of a BOP split.

    Args:
        root: dataset root folder.
        split: split folder name.
        seed: int >= 0, seed of the per-frame generators (:func:`frame_rng`).
        quality: JPEG quality, 1..100.
        colours: object colour file, or None for the bundled one.
        force: overwrite existing images.

    Returns:
        (written, kept, total bytes of the split's rgb/ JPEGs written or kept).

    Raises:
        ValueError: a bad seed or quality, or a frame's object without colours.

    """
    if isinstance(quality, bool) or not isinstance(quality, int) or not 1 <= quality <= 100:
        raise ValueError(f'--quality must be an int in 1..100, got {quality!r}')
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f'--seed must be an int >= 0, got {seed!r}')
    object_colours = load_object_colours(colours or data_path('ycbv', 'object_colours.npz'))
    dataset = BopDataset(root, split)
    written = kept = size = 0
    for scene_id in dataset.scene_ids():
        folder = Path(dataset.scene_dir(scene_id)) / 'rgb'
        for im_id in dataset.image_ids(scene_id):
            path = folder / f'{im_id:06d}.jpg'
            if path.is_file() and not force:
                kept += 1
                size += path.stat().st_size
                continue
            frame = dataset.load_frame(scene_id, im_id)
            rgb = frame_colour_image(frame, object_colours, frame_rng(seed, scene_id, im_id))
            folder.mkdir(exist_ok=True)
            if not cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1]),
                               [cv2.IMWRITE_JPEG_QUALITY, int(quality)]):
                raise OSError(f'could not write {path}')
            written += 1
            size += path.stat().st_size
    return written, kept, size


def main(argv=None):
    """Run the script; return the exit status."""
    args = parse_args(argv)
    try:
        written, kept, size = colour_dataset(args.dataset, args.split, args.seed, args.quality,
                                             args.colours, args.force)
    except (ValueError, FileNotFoundError, OSError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    print(f'{written} images written, {kept} kept (exist; --force overwrites), '
          f'{size / 1000:.0f} kB of rgb/ in {args.dataset}/{args.split}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
