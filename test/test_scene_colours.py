# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Colour images of rendered depth scenes (data.scene_colours, scripts/colour_bop_scenes.py).

On a synthetic plane: an object pixel has its model's colour times the shading and gain,
a mask pixel off the model and a pixel outside every mask the table's colour, a depth hole
its neighbours' colour and a large invalid region black; the image is the same for a seed.
On the bundled rendered sets: object pixels have the colour of the nearby model points
within the shading bounds, and BopDataset reads their committed rgb/ images, which the
script reproduces.
"""

import importlib.util
import json
from pathlib import Path
import shutil

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

from cloudaae_ros.data import scene_colours as sc
from cloudaae_ros.data.bop_dataset import BopDataset
from cloudaae_ros.data.model_colours import load_object_colours
from cloudaae_ros.data.object_models import default_class_table
from cloudaae_ros.resources import data_path

ROOT = Path(__file__).resolve().parents[1]
K = np.array([[100.0, 0, 40.0], [0, 100.0, 30.0], [0, 0, 1]])  # 80 x 60 image
EXACT = sc.SceneColourConfig(noise=0.0, blur_px=0.0, texture=0.0)
RED, BLUE = np.array([0.8, 0.1, 0.1]), np.array([0.1, 0.2, 0.9])


@pytest.fixture(scope='module')
def object_colours():
    """The bundled classes' coloured points: name -> (points (N, 3) m, colours (N, 3))."""
    return load_object_colours(data_path('ycbv', 'object_colours.npz'))


def _plane_scene():
    """(depth (60, 80) m, instance): a plane at 1 m, a 2-colour square patch on it.

    The patch spans x in [-0.1, 0.1] m (u 30..50), y in [-0.1, 0.1] (v 20..40) of the
    camera frame: red for x < 0, blue for x >= 0; its object frame is the camera frame
    moved 1 m along z (R = I, t = (0, 0, 1)). The mask covers u 25..55, v 20..40: 5
    columns each side lie on the plane away from the model.
    """
    depth = np.full((60, 80), 1.0)
    g = np.linspace(-0.1, 0.1, 81)
    x, y = np.meshgrid(g, g)
    points = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], 1)
    colours = np.where((points[:, 0] < 0)[:, None], RED, BLUE)
    mask = np.zeros((60, 80), bool)
    mask[20:41, 25:56] = True
    return depth, sc.ColouredInstance(mask, np.eye(3), np.array([0, 0, 1.0]), points, colours)


def _plane_shade(config):
    """Shading of the fronto-parallel plane (normal (0, 0, -1)) under the config's light."""
    light = np.asarray(config.light) / np.linalg.norm(config.light)
    return config.ambient + config.diffuse * max(0.0, -light[2])


def _gain_bounds(pixel, colour, config):
    """Whether each channel of pixel (0..255) is colour * shade * a gain within bounds."""
    expect = np.asarray(colour) * _plane_shade(config) * 255.0
    return np.all((pixel >= np.floor(expect * (1 - config.gain)) - 1) &
                  (pixel <= np.ceil(expect * (1 + config.gain)) + 1))


def test_object_pixels_have_the_model_colour_shaded():
    depth, instance = _plane_scene()
    image = sc.colour_image(depth, K, [instance], np.random.default_rng(3), EXACT)
    assert image.shape == (60, 80, 3) and image.dtype == np.uint8
    assert _gain_bounds(image[30, 33], RED, EXACT) and _gain_bounds(image[30, 47], BLUE, EXACT)
    # the gain is one per channel for the whole image: red / blue pixels in the same ratio
    left, right = image[22:38, 32:38].reshape(-1, 3), image[22:38, 43:49].reshape(-1, 3)
    assert np.ptp(left, axis=0).max() <= 1 and np.ptp(right, axis=0).max() <= 1
    # with the default noise and blur the colour stays within those bounds plus the noise
    noisy = sc.colour_image(depth, K, [instance], np.random.default_rng(3))
    config = sc.SceneColourConfig()
    expect = RED * _plane_shade(config) * 255.0
    patch = noisy[24:37, 32:37].reshape(-1, 3).astype(float)
    assert np.all(patch >= expect * (1 - config.gain) - 5 * config.noise)
    assert np.all(patch <= expect * (1 + config.gain) + 5 * config.noise)


def test_background_outside_the_model_and_invalid_depth():
    depth, instance = _plane_scene()
    depth[0:15, 0:20] = 0.0  # a large invalid region: nothing seen
    depth[45, 60] = 0.0  # a hole (dropout) in the table
    image = sc.colour_image(depth, K, [instance], np.random.default_rng(5), EXACT)
    assert np.all(image[0:14, 0:19] == 0)  # black beyond fill_px of valid depth
    table = image[45:55, 5:20].reshape(-1, 3).astype(float)  # outside every mask
    assert np.ptp(table, axis=0).max() <= 1  # plain (texture 0 here)
    # mask pixels that lie off the model (u 25..29) get the table's colour, not red
    np.testing.assert_allclose(image[30, 26].astype(float), table[0], atol=1.0)
    assert not _gain_bounds(image[30, 26], RED, EXACT)
    # the hole takes its neighbours' colour
    np.testing.assert_allclose(image[45, 60].astype(float), image[45, 62].astype(float),
                               atol=1.0)
    # a textured table varies a little, by at most the texture amplitude
    config = sc.SceneColourConfig(noise=0.0, blur_px=0.0, texture=0.05)
    textured = sc.colour_image(depth, K, [instance], np.random.default_rng(5), config)
    region = textured[45:58, 0:20].reshape(-1, 3).astype(float)
    spread = np.ptp(region, axis=0) / np.maximum(region.mean(0), 1.0)
    assert spread.max() > 0.005 and spread.max() < 2 * 0.05 + 0.02


def test_the_image_is_deterministic_for_a_seed():
    depth, instance = _plane_scene()
    a = sc.colour_image(depth, K, [instance], np.random.default_rng(11))
    b = sc.colour_image(depth, K, [instance], np.random.default_rng(11))
    c = sc.colour_image(depth, K, [instance], np.random.default_rng(12))
    np.testing.assert_array_equal(a, b)
    assert np.abs(a.astype(int) - c).max() > 3


def test_depth_normals_face_the_camera():
    depth = np.full((40, 50), 1.0)
    normals = sc.depth_normals(depth, K)
    np.testing.assert_allclose(normals[20, 25], [0, 0, -1], atol=1e-6)
    tilted = 1.0 + 0.002 * np.arange(50)[None, :].repeat(40, 0)  # z grows with u
    n = sc.depth_normals(tilted, K)[20, 25]
    assert n[2] < 0 and n[0] > 0.1 and abs(np.linalg.norm(n) - 1) < 1e-5
    assert np.all(sc.depth_normals(np.zeros((4, 5)), K) == 0)
    shade = sc.lambert_shading(normals, (0, 0, -1), 0.3, 0.5)
    np.testing.assert_allclose(shade[20, 25], 0.8, atol=1e-6)
    np.testing.assert_allclose(sc.lambert_shading(normals, (0, 0, 1), 0.3, 0.5)[20, 25], 0.3)


def _far_from_valid_depth(depth, px=1):
    """(H, W) bool: no valid depth within ``px`` pixels (a square window)."""
    valid = (depth > 0).astype(np.uint8)
    return cv2.dilate(valid, np.ones((2 * px + 1, 2 * px + 1), np.uint8)) == 0


def _nearby_colour_bounds(frame, owner_gt, image, object_colours, config):
    """Share of an object's pixels within the shading bounds of its nearby model colours."""
    names = default_class_table().names
    points = sc.camera_points(frame.depth, frame.K)
    model, colours = object_colours[names[owner_gt.obj_id - 1]]
    v, u = np.nonzero(owner_gt.mask_visib & (frame.depth > 0))
    local = (points[v, u] - owner_gt.t) @ owner_gt.R
    dist, _ = cKDTree(model).query(local)
    v, u, local = v[dist < 0.004], u[dist < 0.004], local[dist < 0.004]
    near = cKDTree(model).query_ball_point(local, 0.008)
    pixel = image[v, u].astype(float) / 255.0
    ok = []
    for k, idx in enumerate(near):
        c = colours[idx]
        low = c.min(0) * config.ambient * (1 - config.gain) - 4 * config.noise / 255
        high = c.max(0) * (config.ambient + config.diffuse) * (1 + config.gain) + \
            4 * config.noise / 255
        ok.append(np.all((pixel[k] >= low - 0.03) & (pixel[k] <= high + 0.03)))
    return np.mean(ok), len(ok)


def test_rendered_frame_has_the_model_colours_near_each_pixel(object_colours):
    frame = BopDataset(data_path('demo_sequence')).load_frame(0, 12)
    config = sc.SceneColourConfig()
    image = sc.frame_colour_image(frame, object_colours, np.random.default_rng(0))
    assert image.shape == frame.depth.shape + (3,)
    unseen = _far_from_valid_depth(frame.depth)
    assert unseen.sum() > 100 and np.all(image[unseen] == 0)  # beyond the table: black
    for gt in frame.gts:
        share, count = _nearby_colour_bounds(frame, gt, image, object_colours, config)
        assert count > 100 and share > 0.9, (gt.obj_id, share, count)
    # the colours differ between objects: the cracker box (obj 2) is redder than the can (1)
    by_obj = {g.obj_id: image[g.mask_visib].reshape(-1, 3).mean(0) for g in frame.gts}
    assert by_obj[2][0] - by_obj[2][2] > by_obj[1][0] - by_obj[1][2] + 30


def test_input_validation(object_colours):
    depth, instance = _plane_scene()
    rng = np.random.default_rng(0)
    with pytest.raises(TypeError, match='rng must be a numpy.random.Generator'):
        sc.colour_image(depth, K, [instance], 0)
    with pytest.raises(TypeError, match='depth must be float metres'):
        sc.colour_image(depth.astype(np.uint16), K, [instance], rng)
    with pytest.raises(ValueError, match=r'depth must be a non-empty \(H, W\)'):
        sc.colour_image(depth[..., None], K, [instance], rng)
    with pytest.raises(ValueError, match='depth must be finite and >= 0'):
        sc.colour_image(-depth, K, [instance], rng)
    with pytest.raises(ValueError, match='K needs positive fx and fy'):
        sc.colour_image(depth, np.diag([0.0, 1, 1]), [instance], rng)
    with pytest.raises(TypeError, match='instance 0 must be a ColouredInstance'):
        sc.colour_image(depth, K, [(instance.mask, instance.R)], rng)
    bad = sc.ColouredInstance(instance.mask[:10], instance.R, instance.t, instance.points,
                              instance.colours)
    with pytest.raises(ValueError, match=r'instance 0: mask has shape \(10, 80\)'):
        sc.colour_image(depth, K, [bad], rng)
    bad = sc.ColouredInstance(instance.mask, instance.R[:2], instance.t, instance.points,
                              instance.colours)
    with pytest.raises(ValueError, match=r'R must be finite \(3, 3\)'):
        sc.colour_image(depth, K, [bad], rng)
    bad = sc.ColouredInstance(instance.mask, instance.R, instance.t, instance.points,
                              instance.colours[:5])
    with pytest.raises(ValueError, match='points and colours must both be'):
        sc.colour_image(depth, K, [bad], rng)
    bad = sc.ColouredInstance(instance.mask, instance.R, instance.t, instance.points,
                              instance.colours * 255)
    with pytest.raises(ValueError, match=r'colours in \[0, 1\]'):
        sc.colour_image(depth, K, [bad], rng)
    with pytest.raises(TypeError, match='config must be a SceneColourConfig'):
        sc.colour_image(depth, K, [instance], rng, config={'noise': 0})
    for kwargs, message in (({'grow_px': -1}, 'grow_px must be an int >= 0'),
                            ({'fill_px': 1.5}, 'fill_px must be an int >= 0'),
                            ({'light': (0, 0, 0)}, 'light must be 3 finite numbers'),
                            ({'tolerance': 0}, 'tolerance and edge_threshold must be > 0'),
                            ({'gain': 1.0}, r'gain and texture must be in \[0, 1\)'),
                            ({'ambient': 0, 'diffuse': 0}, 'positive sum'),
                            ({'blur_px': -1}, 'noise, smooth_px and blur_px must be >= 0')):
        with pytest.raises(ValueError, match=message):
            sc.SceneColourConfig(**kwargs)
    with pytest.raises(ValueError, match=r'normals must be \(H, W, 3\)'):
        sc.lambert_shading(np.zeros((4, 3)), (0, 0, -1))
    with pytest.raises(ValueError, match='light must be a'):
        sc.lambert_shading(np.zeros((4, 4, 3)), (0, 0, 0))
    with pytest.raises(ValueError, match='smooth_px must be >= 0 and edge_threshold > 0'):
        sc.depth_normals(depth, K, smooth_px=-1)
    with pytest.raises(ValueError, match=r'shape must be \(H, W\) with H, W >= 1'):
        sc.background_colours((0, 5), rng)
    with pytest.raises(ValueError, match=r'points must be \(H, W, 3\)'):
        sc.object_albedo(np.zeros((4, 4)), [instance])
    frame = BopDataset(data_path('demo_scenes')).load_frame(0, 0)
    with pytest.raises(TypeError, match='frame must be a BopFrame'):
        sc.frame_colour_image('frame', object_colours, rng)
    with pytest.raises(TypeError, match='object_colours must be a dict'):
        sc.frame_colour_image(frame, list(object_colours.items()), rng)
    with pytest.raises(ValueError, match=r"no colours for class 'tuna_fish_can' \(obj_id 6\)"):
        sc.frame_colour_image(frame, {}, rng)
    with pytest.raises(ValueError, match='but there are only 1 class names'):
        sc.frame_colour_image(frame, object_colours, rng, class_names=['master_chef_can'])


@pytest.mark.parametrize('name', ['demo_scenes', 'demo_sequence'])
def test_bop_dataset_reads_the_committed_colour_images(name):
    dataset = BopDataset(data_path(name))
    count = 0
    for frame in dataset.frames():
        colour = frame.color()
        assert colour is not None and colour.dtype == np.uint8
        assert colour.shape == frame.depth.shape + (3,)
        unseen = _far_from_valid_depth(frame.depth, 3)  # JPEG rings 1..2 px into it
        assert not unseen.any() or colour[unseen].mean() < 3.0
        inside = np.any([g.mask_visib for g in frame.gts], axis=0) & (frame.depth > 0)
        assert np.abs(colour[inside].mean(0) - colour[~inside & (frame.depth > 0)].mean(0)
                      ).max() > 5  # the objects are not the table's colour
        count += 1
    assert count == {'demo_scenes': 6, 'demo_sequence': 30}[name]


def _script():
    spec = importlib.util.spec_from_file_location('colour_bop_scenes',
                                                  ROOT / 'scripts' / 'colour_bop_scenes.py')
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    return script


def _one_frame_copy(tmp_path, im_id=7):
    """A BOP copy of data/demo_sequence holding its frame ``im_id`` only (no rgb/)."""
    src = Path(data_path('demo_sequence'))
    scene, out = src / 'test' / '000000', tmp_path / 'test' / '000000'
    for sub in ('depth', 'mask_visib'):
        (out / sub).mkdir(parents=True)
    for name in ('scene_camera', 'scene_gt', 'scene_gt_info'):
        data = json.loads((scene / f'{name}.json').read_text())
        (out / f'{name}.json').write_text(json.dumps({str(im_id): data[str(im_id)]}))
    shutil.copy(scene / 'depth' / f'{im_id:06d}.png', out / 'depth')
    for mask in (scene / 'mask_visib').glob(f'{im_id:06d}_*.png'):
        shutil.copy(mask, out / 'mask_visib')
    shutil.copytree(src / 'models', tmp_path / 'models')
    return tmp_path


def test_script_writes_keeps_and_reproduces_the_committed_image(tmp_path, capsys):
    script, root = _script(), _one_frame_copy(tmp_path)
    path = root / 'test' / '000000' / 'rgb' / '000007.jpg'
    assert script.main(['--dataset', str(root), '--quality', '85']) == 0
    assert '1 images written, 0 kept' in capsys.readouterr().out and path.is_file()
    made = path.stat().st_mtime_ns
    assert script.main(['--dataset', str(root)]) == 0  # idempotent: kept
    assert '0 images written, 1 kept' in capsys.readouterr().out
    assert path.stat().st_mtime_ns == made
    # the image is the committed one (the README's command, seed 0, quality 85)
    committed = BopDataset(data_path('demo_sequence')).load_frame(0, 7).color()
    ours = BopDataset(root).load_frame(0, 7).color()
    assert np.abs(ours.astype(int) - committed).mean() < 0.5
    assert script.main(['--dataset', str(root), '--force', '--seed', '4']) == 0
    assert '1 images written' in capsys.readouterr().out
    other = cv2.imread(str(path))[..., ::-1]
    assert np.abs(other.astype(int) - committed).mean() > 1.0  # another seed, another image
    assert script.main(['--dataset', str(root), '--quality', '0']) == 2
    assert '--quality must be an int in 1..100' in capsys.readouterr().err
    assert script.main(['--dataset', str(tmp_path / 'none')]) == 2
    assert 'BOP dataset root not found' in capsys.readouterr().err
