# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Composite test shapes: asymmetric, valid surfaces; the BOP set script and its mask noise."""

import importlib.util
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from cloudaae_ros.data.bop_dataset import BopDataset
from cloudaae_ros.data.composite_shapes import (inside_shape, perturb_mask, Primitive,
                                                primitives_mesh, shape_mesh, SHAPES)
from cloudaae_ros.data.object_models import model_diameter, sample_mesh_surface
from cloudaae_ros.geometry.rotations import random_rotations

ROOT = Path(__file__).resolve().parents[1]
BOX = (Primitive('box', (0, 0, 0), (12, 7, 3)),)  # a symmetric control


def _self_distance(prims_or_name):
    """Smallest mean nearest distance / diameter of the shape and the shape rotated.

    Rotations: 300 random ones turning by >= 45 degrees, and the half turns about the three
    principal axes, all about the centroid (a symmetry maps the centroid onto itself).
    """
    verts, tris = (shape_mesh(prims_or_name) if isinstance(prims_or_name, str)
                   else primitives_mesh(prims_or_name))
    pts = sample_mesh_surface(verts, tris, 3000, np.random.default_rng(0)).astype(np.float64)
    q = pts - pts.mean(0)
    rots = random_rotations(600, np.random.default_rng(1))
    angle = np.arccos(np.clip((np.trace(rots, axis1=1, axis2=2) - 1) / 2, -1, 1))  # (600,)
    _, _, axes = np.linalg.svd(q, full_matrices=False)
    half_turns = np.stack([2 * np.outer(a, a) - np.eye(3) for a in axes])
    rots = np.concatenate([rots[angle >= np.pi / 4][:300], half_turns])
    tree = cKDTree(q)
    dist = [tree.query(q @ R.T)[0].mean() for R in rots]  # mean over points, per rotation
    return min(dist) / model_diameter(pts)


@pytest.mark.parametrize('name', list(SHAPES))
def test_shapes_are_not_symmetric(name):
    # Every shape stays > 2.5 % of its diameter (ADD-S-like) from itself rotated.
    assert _self_distance(name) > 0.025


def test_self_distance_finds_a_symmetry():
    # A box, whose half turns are symmetries, is at the sampling floor (~1.2 %).
    assert _self_distance(BOX) < 0.015


@pytest.mark.parametrize('name', list(SHAPES))
def test_shape_meshes_are_valid_outward_surfaces(name):
    verts, tris = shape_mesh(name)
    assert verts.dtype == np.float64 and tris.dtype == np.int64 and tris.shape[1] == 3
    assert np.all(np.isfinite(verts)) and tris.min() >= 0 and tris.max() < len(verts)
    assert len(np.unique(tris)) == len(verts)  # no unused vertex
    tri = verts[tris]  # (T, 3, 3)
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area = 0.5 * np.linalg.norm(cross, axis=1)  # (T,)
    assert area.min() > 1e-9  # no degenerate triangle (the smallest are ~1e-7 m^2)
    normal, centre = cross / (2 * area[:, None]), tri.mean(1)
    assert np.all(inside_shape(name, centre - 1e-4 * normal))  # outward winding
    # Faces inside the union (0.5 mm out: cylinders are 24+-gon prisms, 0.14 mm inside).
    hidden = inside_shape(name, centre + 5e-4 * normal)
    assert area[hidden].sum() < 0.02 * area.sum()
    assert 0.06 <= model_diameter(verts) <= 0.21
    assert np.allclose((verts.min(0) + verts.max(0)) / 2, 0, atol=1e-9)
    v2, t2 = shape_mesh(name)
    assert np.array_equal(verts, v2) and np.array_equal(tris, t2)  # deterministic


def test_hidden_faces_are_removed():
    # Two boxes sharing a face: the shared face is dropped from both, so the surface is that
    # of one 4 x 2 x 2 box (area 40 cm^2), not of two cubes (48 cm^2).
    verts, tris = primitives_mesh((Primitive('box', (0, 0, 0), (2, 2, 2)),
                                   Primitive('box', (2, 0, 0), (2, 2, 2))), cell=0.004)
    tri = verts[tris]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    assert area.sum() == pytest.approx(40e-4, rel=1e-9)


def test_shape_errors():
    with pytest.raises(KeyError, match='unknown shape'):
        shape_mesh('teapot')
    with pytest.raises(ValueError, match='cell must be > 0'):
        shape_mesh('hook', cell=0)
    with pytest.raises(ValueError, match='kind must be'):
        Primitive('sphere', (0, 0, 0), (1, 1, 1))
    with pytest.raises(ValueError, match='sizes must be > 0'):
        Primitive('box', (0, 0, 0), (1, 0, 1))
    with pytest.raises(TypeError, match='non-empty sequence of Primitive'):
        primitives_mesh(())


def _band(clean, px):
    """(H, W) bool: pixels within ``px`` px (Chebyshev) of the clean mask's boundary."""
    k = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
    m = clean.astype(np.uint8)
    return cv2.dilate(m, k).astype(bool) & ~cv2.erode(m, k).astype(bool)


def test_perturb_mask_stays_within_the_band():
    clean = np.zeros((80, 100), bool)
    cv2.circle(clean.view(np.uint8), (40, 40), 20, 1, -1)
    clean[50:70, 55:95] = True
    rng = np.random.default_rng(5)
    changed = 0
    for _ in range(20):
        noisy = perturb_mask(clean, rng, 2)
        diff = noisy ^ clean
        assert not np.any(diff & ~_band(clean, 2))
        changed += int(diff.any())
    assert changed == 20
    assert np.array_equal(perturb_mask(clean, rng, 0), clean)
    thin = np.zeros((20, 20), bool)
    thin[5:15, 9:11] = True  # an erosion would empty it: dilated instead
    assert all(perturb_mask(thin, np.random.default_rng(s), 2).sum() > thin.sum()
               for s in range(6))
    a = perturb_mask(clean, np.random.default_rng(9), 2)
    assert np.array_equal(a, perturb_mask(clean, np.random.default_rng(9), 2))
    with pytest.raises(TypeError, match='numpy.random.Generator'):
        perturb_mask(clean, 3, 2)
    with pytest.raises(ValueError, match='max_px must be an int >= 0'):
        perturb_mask(clean, rng, -1)
    with pytest.raises(ValueError, match=r'shape \(H, W\)'):
        perturb_mask(clean[None], rng, 2)


def _script():
    spec = importlib.util.spec_from_file_location('render_shapes_bop',
                                                  ROOT / 'scripts' / 'render_shapes_bop.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_script_renders_a_mesh_only_bop_set(tmp_path, capsys):
    script = _script()
    out = tmp_path / 'shapes'
    assert script.main(['--output', str(out), '--scenes', '2', '--objects', '3', '4',
                        '--scale', '0.5', '--seed', '3', '--keep-exact-masks']) == 0
    assert 'objects 10' in capsys.readouterr().out
    info = json.loads((out / 'models' / 'models_info.json').read_text())
    assert info and all(int(k) > 21 for k in info)
    assert not any(k.startswith('symmetries') for v in info.values() for k in v)
    dataset = BopDataset(str(out), 'test')
    frames = list(dataset.frames())
    gts = [g for f in frames for g in f.gts]
    assert len(frames) == 2 and len(gts) >= 6
    assert {g.obj_id for g in gts} <= set(range(101, 101 + len(SHAPES)))
    assert {g.obj_id for g in gts} <= {int(k) for k in info}
    changed = 0
    for frame in frames:
        folder = out / 'test' / f'{frame.scene_id:06d}'
        for idx, gt in enumerate(frame.gts):
            exact = cv2.imread(str(folder / 'mask_visib_exact' / f'{frame.im_id:06d}_'
                                   f'{idx:06d}.png'), cv2.IMREAD_UNCHANGED) > 0
            diff = gt.mask_visib ^ exact
            assert not np.any(diff & ~_band(exact, 2))  # errors of at most 2 px
            changed += int(diff.any())
    assert changed == len(gts)
    assert script.main(['--output', str(tmp_path / 'bad'), '--first-obj-id', '21']) == 2
    assert '--first-obj-id must be > 21' in capsys.readouterr().err
