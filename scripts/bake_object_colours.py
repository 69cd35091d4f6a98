# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Write data/ycbv/object_colours.npz from the textured YCB-V models.

Usage: python scripts/bake_object_colours.py TEXTURED_DIR [--output PATH] [--count N]

TEXTURED_DIR holds ``<ycb_name>/textured.obj`` (+ ``textured.mtl``, ``texture_map.png``)
for the 21 YCB-V objects (from the public repository wkentaro/morefusion, CC BY 4.0); the
class names and their order come from the bundled class table, the YCB-V folder names
from ``data/ycbv/meshes/`` (the same meshes, geometry only).
"""

import argparse
from pathlib import Path

from cloudaae_ros.data.model_colours import bake_object_colours, DEFAULT_COUNT
from cloudaae_ros.data.object_models import default_class_table
from cloudaae_ros.resources import data_path


def main(argv=None):
    """Bake the colour file; print where it went and its size."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('textured', help='folder of <ycb_name>/textured.obj')
    p.add_argument('--output', default=str(data_path('ycbv', 'object_colours.npz')))
    p.add_argument('--count', type=int, default=DEFAULT_COUNT)
    args = p.parse_args(argv)
    table = default_class_table()
    meshes = {}
    for info in table.classes:
        folder = Path(args.textured) / Path(info.model).stem  # 002_master_chef_can, ...
        meshes[info.name] = folder / 'textured.obj'
    out = bake_object_colours(meshes, args.output, args.count)
    print(f'wrote {out} ({out.stat().st_size / 1e6:.2f} MB, {len(meshes)} objects x '
          f'{args.count} points)')


if __name__ == '__main__':
    main()
