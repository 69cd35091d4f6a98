# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The training loop: on-line batches, Adam, checkpoints, resume, DDP, early stopping."""

import os
from pathlib import Path
import time

import torch

from cloudaae_ros.model import checkpoint as ckpt
from cloudaae_ros.data.batch_stream import BatchStream
from cloudaae_ros.model.device import keep_freed_memory
from cloudaae_ros.model.fused_ops import compile_model
from cloudaae_ros.model.kernels import HAVE_NUMBA
from cloudaae_ros.model.losses import SymmetryTensors, total_loss
from cloudaae_ros.model.network import CloudAAE, NetworkConfig
from cloudaae_ros.data.object_models import load_object_models, stack_model_points
from cloudaae_ros.data.synthesis import Synthesizer
from cloudaae_ros.training.config import (batch_to_tensors, build_pose_source, checkpoint_config,
                                          learning_rate_at, resolve_device, resolve_precision,
                                          training_threads, TrainSpec)


def distributed_context():
    """Return (rank, world_size, local_rank) from torchrun's environment (0, 1, 0 alone)."""
    world = int(os.environ.get('WORLD_SIZE', '1'))
    return int(os.environ.get('RANK', '0')), world, int(os.environ.get('LOCAL_RANK', '0'))


def _head_tensors(source, own, num_classes):
    """Map a shared pose head's tensors onto a per-class head (warm start).

    The shared head is ``X_head.<i>`` (hidden layers, then the output layer); a per-class
    head keeps the same hidden layers under ``X_head.hidden.<i>`` and stacks one output
    layer per class in ``X_head.out.linear``: each class starts from the shared output
    where the output size is the same (translation; a rotation of the same representation).

    Returns:
        dict of own tensor names -> tensors taken from ``source``.

    """
    found = {}
    for name, value in source.items():
        head, _, rest = name.partition('.')
        if not head.endswith('_head') or not rest.split('.')[0].isdigit():
            continue
        hidden = f'{head}.hidden.{rest}'
        if hidden in own and own[hidden].shape == value.shape:
            found[hidden] = value
            continue
        out = f'{head}.out.linear.{rest.split(".")[1]}'
        if out in own and len(own[out]) == num_classes * len(value) \
                and own[out].shape[1:] == value.shape[1:]:
            found[out] = value.repeat(num_classes, *(1,) * (value.ndim - 1))
    return found


class EarlyStopping:
    """The paper's rule: stop when an epoch's mean loss fails to beat the best by a margin."""

    def __init__(self, epoch_samples, min_improvement, patience):
        """Track epochs of ``epoch_samples`` samples."""
        self.epoch_samples, self.min_improvement, self.patience = \
            epoch_samples, min_improvement, patience
        self.best, self.stale, self._sum, self._n, self._seen = None, 0, 0.0, 0, 0

    def update(self, loss, samples):
        """Add a step's loss; return True when training should stop."""
        self._sum += loss * samples
        self._n += samples
        if self._n < self.epoch_samples:
            return False
        epoch = self._sum / self._n
        self._sum, self._n = 0.0, 0
        if self.best is None or epoch < self.best * (1.0 - self.min_improvement):
            self.best, self.stale = epoch, 0
        else:
            self.stale += 1
        return self.stale >= self.patience


class Trainer:
    """Run a TrainSpec into an output directory of checkpoints and TensorBoard logs."""

    def __init__(self, spec, output_dir, resume=False, log=print):
        """Build network, optimiser and data; load the latest checkpoint if ``resume``."""
        if not isinstance(spec, TrainSpec):
            raise TypeError('spec must be a TrainSpec')
        self.spec, self.output_dir, self.log = spec, Path(output_dir), log
        self.rank, self.world, local = distributed_context()
        self.device = resolve_device(spec.train.device)
        self._owns_group = False
        if self.world > 1:
            self._join_group(local)
        keep_freed_memory()
        threads = training_threads(spec.train, self.device,
                                   int(os.environ.get('LOCAL_WORLD_SIZE', '1')))
        if threads:
            torch.set_num_threads(threads)
        torch.manual_seed(spec.train.seed)
        self.net = CloudAAE(spec.network).to(self.device)
        self.precision = resolve_precision(spec.train.precision, self.device)
        self.net.bf16_point_mlp = self.precision == 'bf16'
        # fused: one pass over the parameters per step instead of one per tensor and term
        # (the same Adam; 33 -> 9 ms a step for the 7M parameters on one core).
        self.opt = torch.optim.Adam(self.net.parameters(), lr=spec.train.learning_rate,
                                    fused=True)
        existing = [] if resume else ckpt.list_checkpoints(self.output_dir)
        if existing:
            raise ValueError(
                f'{self.output_dir} already holds checkpoints of a run (newest '
                f'{existing[-1].name}); resume it (--resume) or choose another output '
                f'directory')
        self.step, self.samples = 0, 0
        self.warmup_from = 0  # the step at which Adam's moments started empty
        if spec.train.init_from:
            self._warm_start(spec.train.init_from)
        if resume:
            self._resume()
        self.symmetries = SymmetryTensors.from_table(spec.classes, device=self.device)
        self.model = self._wrap_model()
        models = load_object_models(spec.classes)
        self.synthesizer = Synthesizer(stack_model_points(models), spec.synthesis)
        self.pose_source = build_pose_source(spec.pose_source, len(spec.classes))
        self.stop_requested = False
        self.last_checkpoint = None
        self.last_terms = {}
        self.data_wait = 0.0

    def _join_group(self, local):
        """Join torchrun's process group (one GPU per process: cuda:LOCAL_RANK).

        NCCL binds each rank to the current CUDA device, so the device is set before the
        group is made (otherwise every rank of a machine starts on GPU 0). The group is
        destroyed by :meth:`close` when this trainer made it.
        """
        if self.device.type == 'cuda':
            self.device = torch.device('cuda', local)
            torch.cuda.set_device(self.device)
        if not torch.distributed.is_initialized():
            torch.distributed.init_process_group(
                'nccl' if self.device.type == 'cuda' else 'gloo')
            self._owns_group = True

    def close(self):
        """Destroy the process group this trainer made (:meth:`run` ends with this)."""
        if self._owns_group and torch.distributed.is_initialized():
            torch.distributed.destroy_process_group()
        self._owns_group = False

    def _wrap_model(self):
        """Return the module the step calls: DDP first (when world > 1), then compiled.

        Compiling the DDP wrapper (not the bare network under it) keeps both: DDP's
        gradient hooks and the compiled graph.
        """
        model = self.net
        if self.world > 1:  # on CUDA: the one device of this rank, gradients stay on it
            ids = [self.device.index] if self.device.type == 'cuda' else None
            model = torch.nn.parallel.DistributedDataParallel(
                model, device_ids=ids, output_device=ids[0] if ids else None)
        return compile_model(model) if self.spec.train.compile else model

    def _resume(self):
        runs = ckpt.list_checkpoints(self.output_dir)
        if not runs:
            self.log(f'no checkpoint in {self.output_dir}; starting from step 0')
            return
        directory = ckpt.resolve_checkpoint(self.output_dir)
        config = ckpt.read_config(directory)
        ckpt.apply_weights(self.net, ckpt.load_weights(directory, self.device), directory)
        state = ckpt.load_training_state(directory)
        self.step, self.samples = int(config['step']), int(config['samples'])
        self.warmup_from = self.step  # no saved moments: Adam starts again here
        if state is not None:
            self.opt.load_state_dict(state['optimizer'])
            torch.set_rng_state(state['torch_rng'])
            self.warmup_from = int(state.get('warmup_from', 0))
        self.last_checkpoint = directory
        self.log(f'resumed from step {self.step}')

    def _warm_start(self, path):
        """Initialise from the tensors of a checkpoint that match by name and shape."""
        directory = ckpt.resolve_checkpoint(path)
        source = ckpt.load_weights(directory, self.device)
        own = self.net.state_dict()
        matched = {k: v for k, v in source.items() if k in own and own[k].shape == v.shape}
        matched.update(_head_tensors(source, own, self.spec.network.num_classes))
        if not matched:
            raise ckpt.CheckpointError(f'init_from {directory}: no tensor matches the network')
        self.net.load_state_dict({**own, **matched}, strict=True)
        config = ckpt.read_config(directory)
        if len(matched) == len(own) == len(source) and \
                NetworkConfig.from_dict(config.get('network', {})) == self.spec.network:
            self.step, self.samples = int(config['step']), int(config['samples'])
            self.warmup_from = self.step  # fresh Adam moments: warm up from here
        self.log(f'warm start from {directory}: {len(matched)}/{len(own)} tensors; '
                 f'step {self.step}, samples {self.samples}')

    def save(self):
        """Write a checkpoint of the current step (rank 0 only); return its path."""
        if self.rank != 0:
            return None
        name = f'ckpt-{self.step:08d}'
        target = self.output_dir / name
        if not target.exists():
            state = {'optimizer': self.opt.state_dict(), 'torch_rng': torch.get_rng_state(),
                     'warmup_from': self.warmup_from}
            ckpt.save_checkpoint(target, self.net, checkpoint_config(
                self.spec, self.step, self.samples), state)
        ckpt.write_latest(self.output_dir, name)
        ckpt.prune_checkpoints(self.output_dir, self.spec.train.keep_last)
        self.last_checkpoint = target
        return target

    def train_step(self, batch):
        """One optimiser step on a SyntheticBatch; returns the loss terms."""
        self.model.train()
        inputs, target, R, t_res = batch_to_tensors(batch, self.device)
        outputs = self.model(inputs)
        class_ids = torch.from_numpy(batch.class_ids).to(self.device)
        loss, terms = total_loss(outputs, target, R, t_res, self.spec.loss, class_ids,
                                 self.symmetries)
        for group in self.opt.param_groups:
            group['lr'] = learning_rate_at(self.spec.train, self.step, self.warmup_from)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        return terms

    def run(self, progress=True, on_step=None):
        """Train until ``max_steps``, early stop, or :meth:`request_stop`; then :meth:`close`.

        Args:
            progress: show a tqdm bar (rank 0).
            on_step: optional callback ``f(trainer, terms, samples_per_s)`` after each step.

        Returns:
            dict summary: steps, samples, seconds, last terms, last checkpoint, reason.

        """
        cfg = self.spec.train
        self.output_dir.mkdir(parents=True, exist_ok=True)
        writer, bar = self._monitors(progress)
        stopper = EarlyStopping(cfg.epoch_samples, cfg.min_improvement, cfg.patience) \
            if cfg.early_stopping else None
        if self.rank == 0:
            self.log(f'training on {self.device}: precision {self.precision}, '
                     f'{torch.get_num_threads()} intra-op threads, {cfg.workers} synthesis '
                     f'workers')
            if self.device.type == 'cpu' and not HAVE_NUMBA:
                self.log('warning: Numba is not installed: the fused CPU operations run as '
                         'PyTorch expressions, several times slower (pip install numba)')
        stream = BatchStream(self.synthesizer, self.pose_source, cfg.batch_size, cfg.seed,
                             self.step, self.rank, cfg.workers, cfg.prefetch)
        start, reason, rate = time.perf_counter(), 'max_steps', 0.0
        try:
            while self.step < cfg.max_steps:
                rate = self._step(stream, writer, bar, on_step)
                early = stopper is not None and stopper.update(
                    self.last_terms['total'], cfg.batch_size * self.world)
                # Collective on every step: all ranks leave the loop after the same step.
                early, stop = self._any_rank(early, self.stop_requested)
                if stop or early:
                    reason = 'stopped' if stop else 'early_stopping'
                    break
        finally:
            stream.close()
            self.save()
            if bar is not None:
                bar.close()
            if writer is not None:
                writer.close()
            self.close()
        return {'steps': self.step, 'samples': self.samples, 'reason': reason,
                'seconds': time.perf_counter() - start, 'terms': self.last_terms,
                'checkpoint': str(self.last_checkpoint), 'samples_per_s': rate}

    def _step(self, stream, writer, bar, on_step):
        """Fetch a batch, train on it, report, checkpoint; return samples per second."""
        cfg = self.spec.train
        t0 = time.perf_counter()
        _, batch = next(stream)
        self.data_wait = time.perf_counter() - t0  # > 0: workers are too few
        self.last_terms = self.train_step(batch)
        self.step += 1
        self.samples += cfg.batch_size * self.world
        rate = cfg.batch_size * self.world / max(time.perf_counter() - t0, 1e-9)
        self._report(writer, bar, rate)
        if on_step is not None:
            on_step(self, self.last_terms, rate)
        if self.step % cfg.checkpoint_every == 0:
            self.save()
        return rate

    def _any_rank(self, *flags):
        """Return, per flag, whether it is set on any rank (a collective under DDP)."""
        if self.world == 1:
            return tuple(bool(f) for f in flags)
        value = torch.tensor([1.0 if f else 0.0 for f in flags], device=self.device)
        torch.distributed.all_reduce(value, op=torch.distributed.ReduceOp.MAX)
        return tuple(bool(v > 0) for v in value.tolist())

    def _monitors(self, progress):
        if self.rank != 0:
            return None, None
        from torch.utils.tensorboard import SummaryWriter
        from tqdm import tqdm
        writer = SummaryWriter(str(self.output_dir / 'tensorboard'), purge_step=self.step)
        bar = tqdm(total=self.spec.train.max_steps, initial=self.step, unit='step',
                   dynamic_ncols=True) if progress else None
        return writer, bar

    def _report(self, writer, bar, rate):
        terms = self.last_terms
        if bar is not None:
            bar.update(1)
            bar.set_postfix(cd=f"{terms['chamfer']:.4f}", rot=f"{terms['rotation']:.3f}",
                            t=f"{terms['translation']:.4f}", sps=f'{rate:.0f}')
        if writer is not None and self.step % self.spec.train.log_every == 0:
            for key, value in terms.items():
                writer.add_scalar(f'loss/{key}', value, self.step)
            writer.add_scalar('learning_rate', self.opt.param_groups[0]['lr'], self.step)
            writer.add_scalar('samples_per_s', rate, self.step)
            writer.add_scalar('data_wait_s', self.data_wait, self.step)

    def request_stop(self):
        """Ask the loop to stop after the current step (a final checkpoint is written)."""
        self.stop_requested = True
