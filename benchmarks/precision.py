# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Benchmark: does the bfloat16 point layer (``precision: bf16``) hold accuracy?

Three checks, fp32 against bf16, in one process on the same data, on ``--device`` (default
cpu; bf16 is a CPU path, so on a GPU both are fp32):

1. gradients of one training step of the bundled model on one batch: cosine similarity
   and relative norm difference of the whole gradient vector;
2. the bundled model's predictions (eval mode) on held-out synthetic batches: rotation
   and translation differences between the two precisions, and each one's errors;
3. training: ``--steps`` steps from the bundled weights with the default recipe, once per
   precision, with the same batches (same seed and start step); then both are scored on
   the held-out batches (synthesis seed ``--val-seed``, never used for training).

Last line: ``grad_cosine=... val_rot_deg_fp32=... val_rot_deg_bf16=... ...``.
"""

import sys
import tempfile
import time

import numpy as np
import torch

from benchmarks.common import machine, parser, result_line
from cloudaae_ros.data.batch_stream import make_batch
from cloudaae_ros.model import checkpoint as ckpt
from cloudaae_ros.model.losses import symmetry_match
from cloudaae_ros.resources import config_path, share_directory
from cloudaae_ros.training.config import batch_to_tensors, load_train_spec
from cloudaae_ros.training.trainer import Trainer


def held_out(trainer, seed, batches):
    """Synthetic validation batches of the trainer's recipe, synthesis seed ``seed``."""
    return [make_batch(trainer.synthesizer, trainer.pose_source, 32, seed, i)
            for i in range(batches)]


def _host(tensor):
    """A tensor on any device as a numpy array (a CUDA tensor is copied to the host first)."""
    return tensor.detach().cpu().numpy()


def score(trainer, batches, bf16):
    """Median symmetric rotation error (deg), mean translation error (mm), Chamfer."""
    net = trainer.net
    net.eval()
    net.bf16_point_mlp = bf16
    rot, trans, cham, preds = [], [], [], []
    with torch.no_grad():
        for batch in batches:
            inputs, target, R, t_res = batch_to_tensors(batch, trainer.device)
            out = net(inputs)
            ids = torch.from_numpy(batch.class_ids).to(trainer.device)
            angle, _ = symmetry_match(out['rotation'], R, ids, trainer.symmetries)
            rot.append(np.degrees(_host(angle)))
            trans.append(_host((out['translation'] - t_res).norm(dim=1)) * 1e3)
            d = torch.cdist(out['reconstruction'], target)
            cham.append(_host(d.min(2).values.mean(1) + d.min(1).values.mean(1)))
            preds.append((_host(out['rotation']), _host(out['translation'])))
    rot, trans, cham = (np.concatenate(v) for v in (rot, trans, cham))
    return {'rot_deg': float(np.median(rot)), 'trans_mm': float(trans.mean()),
            'chamfer_mm': float(cham.mean() * 1e3)}, preds


def gradient_vector(trainer, batch, bf16):
    """The flattened parameter gradient of one training step's loss on ``batch``."""
    trainer.net.train()
    trainer.net.bf16_point_mlp = bf16
    state = {k: v.clone() for k, v in trainer.net.state_dict().items()}
    trainer.opt.zero_grad(set_to_none=True)
    from cloudaae_ros.model.losses import total_loss
    inputs, target, R, t_res = batch_to_tensors(batch, trainer.device)
    ids = torch.from_numpy(batch.class_ids).to(trainer.device)
    loss, _ = total_loss(trainer.net(inputs), target, R, t_res, trainer.spec.loss, ids,
                         trainer.symmetries)
    loss.backward()
    grad = torch.cat([p.grad.reshape(-1) for p in trainer.net.parameters()])
    trainer.net.load_state_dict(state)  # undo the batch-norm running updates
    return grad


def trained(spec_overrides, steps, root):
    """Train ``steps`` steps from the bundled model at the recipe's peak rate; the Trainer.

    The learning rate is held constant (the recipe's cosine would be at its floor if it
    ended after ``steps`` more steps).
    """
    start = int(ckpt.read_config(ckpt.resolve_checkpoint(spec_overrides['init_from']))['step'])
    spec = load_train_spec(str(config_path('train_ycbv.yaml')),
                           {**spec_overrides, 'max_steps': start + steps,
                            'lr_schedule': 'constant'})
    trainer = Trainer(spec, root, log=lambda *_: None)
    t0 = time.perf_counter()
    trainer.run(progress=False)
    return trainer, time.perf_counter() - t0


def main(argv=None):
    """Run the three checks and print the result line."""
    p = parser(__doc__)
    p.add_argument('--steps', type=int, default=200, help='training steps per precision')
    p.add_argument('--val-seed', type=int, default=987, help='held-out synthesis seed')
    p.add_argument('--val-batches', type=int, default=16)
    args = p.parse_args(argv)
    bundled = str(share_directory() / 'models' / 'ycbv_default')
    base = {'init_from': bundled, 'workers': 1, 'checkpoint_every': 1000000,
            'device': args.device}
    with tempfile.TemporaryDirectory(prefix='cloudaae_precision_') as root:
        ref = Trainer(load_train_spec(str(config_path('train_ycbv.yaml')),
                                      {**base, 'precision': 'fp32'}), root + '/ref',
                      log=lambda *_: None)
        if ref.device.type != 'cpu':
            print(f'note: the bf16 point layer is a CPU path; on {ref.device} both runs are '
                  f'fp32 (compare with --device cpu)')
        val = held_out(ref, args.val_seed, args.val_batches)
        g32, g16 = (gradient_vector(ref, val[0], bf16) for bf16 in (False, True))
        cosine = float(torch.nn.functional.cosine_similarity(g32.double(), g16.double(), dim=0))
        rel = float((g32 - g16).norm() / g32.norm())
        s32, p32 = score(ref, val, False)
        s16, p16 = score(ref, val, True)
        d_rot = np.concatenate([np.degrees(np.arccos(np.clip(
            (np.einsum('bij,bij->b', a[0], b[0]) - 1) / 2, -1, 1))) for a, b in zip(p32, p16)])
        d_t = np.concatenate([np.linalg.norm(a[1] - b[1], axis=1) * 1e3
                              for a, b in zip(p32, p16)])
        print(f'bundled model, fp32: {s32}; bf16 point layer: {s16}')
        print(f'bf16 vs fp32 predictions: rotation {np.median(d_rot):.3f} deg median, '
              f'{d_rot.max():.3f} max; translation {np.median(d_t):.4f} mm median, '
              f'{d_t.max():.4f} max')
        print(f'one step gradient: cosine {cosine:.6f}, relative difference {rel:.4f}')
        results = {}
        for name in ('fp32', 'bf16'):
            trainer, seconds = trained({**base, 'precision': name}, args.steps,
                                       f'{root}/{name}')
            results[name], _ = score(trainer, val, name == 'bf16')
            print(f'after {args.steps} steps ({seconds:.0f} s) with {name}: {results[name]}')
    print(f'machine: {machine()}')
    print(result_line(grad_cosine=cosine, grad_rel_diff=rel,
                      pred_rot_diff_deg=float(np.median(d_rot)),
                      val_rot_deg_fp32=results['fp32']['rot_deg'],
                      val_rot_deg_bf16=results['bf16']['rot_deg'],
                      val_chamfer_mm_fp32=results['fp32']['chamfer_mm'],
                      val_chamfer_mm_bf16=results['bf16']['chamfer_mm'],
                      val_trans_mm_fp32=results['fp32']['trans_mm'],
                      val_trans_mm_bf16=results['bf16']['trans_mm']))
    return 0


if __name__ == '__main__':
    sys.exit(main())
