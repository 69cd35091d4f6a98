# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""A CUDA device on a CPU-only machine: tensors that behave as if on the GPU (test helper).

Inside :func:`fake_cuda` (a context manager; :func:`install` for a whole process):

- ``torch.cuda.is_available()`` is True, ``device_count()`` is ``devices``;
  ``synchronize``, ``set_device`` and ``empty_cache`` are recorded in ``FakeCuda.calls``;
- a tensor is "on cuda:N" when its storage was made there: by a ``device=`` argument
  naming CUDA, by ``.to('cuda')`` / ``.cuda()`` (also through ``Module.to``), or as the
  result of an op on such tensors (and a CUDA parameter's ``.grad``). It lives in CPU
  memory but reports ``device`` cuda:N and ``is_cuda`` True, so the code takes its CUDA
  branches (no Numba kernels, dense searches, the unfused layers, fused Adam on CUDA);
- the real errors: an op that mixes CUDA tensors with CPU tensors (other than 0-dim ones,
  which PyTorch takes as scalars) or with another CUDA index raises RuntimeError
  ``Expected all tensors to be on the same device``; indexing a CPU tensor with a CUDA
  index raises RuntimeError; ``.numpy()`` (and so ``np.asarray``) of a CUDA tensor raises
  TypeError ``can't convert cuda:0 device type tensor to numpy``; ``.cpu()`` /
  ``.to('cpu')`` copy out of the "device";
- for tests of the failure paths: ``fail_on_move`` (an exception) is raised by every copy
  onto the device, and ``forget_cpu`` makes ``.cpu()`` leave a tensor on the device (as if
  the call were missing).

A storage is recognised by its StorageImpl, held by a weak reference, so a freed
storage's address is never mistaken for a live CUDA one. The record is the module's: a
tensor put on the device under one ``fake_cuda`` block is on it in the next (outside every
block it is a plain CPU tensor).
"""

from contextlib import contextmanager
import threading

import torch
from torch.multiprocessing.reductions import StorageWeakRef
from torch.overrides import TorchFunctionMode

_T = torch.Tensor
_GETTERS = {_T.device.__get__: 'device', _T.is_cuda.__get__: 'is_cuda',
            _T.grad.__get__: 'grad'}
_MOVES = {_T.to, _T.cuda, _T.cpu, _T.type_as}
_COPY_INTO = {_T.copy_, _T.data.__set__, _T.__setitem__}
_METADATA = {torch._has_compatible_shallow_copy_type}  # compares no values: any devices
_STORAGES = {}  # StorageImpl address -> (StorageWeakRef, cuda index)
_LOCK = threading.Lock()
_PURGE_AT = 4096


def _cuda_index(device):
    """CUDA index of a device-like argument, or None for a CPU (or no) device."""
    if isinstance(device, int) and not isinstance(device, bool):
        return device
    if isinstance(device, str):
        device = torch.device(device) if device.startswith(('cuda', 'cpu')) else None
    if isinstance(device, torch.device) and device.type == 'cuda':
        return device.index or 0
    return None


def _is_device(value):
    return isinstance(value, torch.device) or (
        isinstance(value, str) and value.split(':')[0] in ('cuda', 'cpu'))


def _tensors(value, out):
    """Append every tensor in nested tuples, lists and dicts of ``value`` to ``out``."""
    if isinstance(value, torch.Tensor):
        out.append(value)
    elif isinstance(value, (tuple, list)):
        for v in value:
            _tensors(v, out)
    elif isinstance(value, dict):
        for v in value.values():
            _tensors(v, out)
    return out


class FakeCuda(TorchFunctionMode):
    """The torch function mode behind :func:`fake_cuda` (see the module docstring)."""

    def __init__(self, devices=1):
        """Pretend ``devices`` CUDA devices."""
        super().__init__()
        self.devices = devices
        self.calls = []  # ('synchronize', device), ('set_device', index), ...
        self.fail_on_move = None  # an exception raised by every copy onto the device
        self.forget_cpu = False  # True: ``.cpu()`` leaves the tensor on the device

    # -- which storages are on the device ---------------------------------------------
    def index_of(self, tensor):
        """CUDA index of ``tensor``'s storage, or None when it is a CPU tensor."""
        try:
            key = tensor.untyped_storage()._cdata
        except (RuntimeError, NotImplementedError):
            return None
        with _LOCK:
            entry = _STORAGES.get(key)
            if entry is None or entry[0].expired():
                return None
            return entry[1]

    def place(self, tensor, index):
        """Record ``tensor``'s storage as living on cuda:``index``; return the tensor."""
        global _STORAGES, _PURGE_AT
        ref = StorageWeakRef(tensor.untyped_storage())
        with _LOCK:
            _STORAGES[ref.cdata] = (ref, index)
            if len(_STORAGES) > _PURGE_AT:  # forget freed storages (their refs free them)
                _STORAGES = {k: v for k, v in _STORAGES.items() if not v[0].expired()}
                _PURGE_AT = max(4096, 2 * len(_STORAGES))
        return tensor

    # -- dispatch ----------------------------------------------------------------------
    def __torch_function__(self, func, types, args=(), kwargs=None):
        """Run ``func`` on the CPU, enforcing CUDA's device rules (see the module)."""
        kwargs = dict(kwargs or {})
        if func in _GETTERS:
            return self._getter(_GETTERS[func], func, args[0])
        if func in (_T.numpy, _T.__array__) and self.index_of(args[0]) is not None:
            raise TypeError(f"can't convert cuda:{self.index_of(args[0])} device type "
                            'tensor to numpy. Use Tensor.cpu() to copy the tensor to host '
                            'memory first.')
        if func in _MOVES:
            return self._move(func, args, kwargs)
        if func is _T.get_device and self.index_of(args[0]) is not None:
            return self.index_of(args[0])
        if func in _METADATA:
            return func(*args, **kwargs)
        if func is _T.copy_ and self.fail_on_move is not None and \
                self.index_of(args[0]) is not None:
            raise self.fail_on_move
        target = _cuda_index(kwargs.get('device'))
        if target is not None:
            kwargs['device'] = 'cpu'
        found = _tensors(args, []) + _tensors(kwargs, [])
        index = self._check(func, found, target)
        out = func(*args, **kwargs)
        if index is not None and func not in _COPY_INTO:
            for t in _tensors(out, []):
                if self.index_of(t) is None:
                    self.place(t, index)
        return out

    def _getter(self, name, func, tensor):
        index = self.index_of(tensor)
        if name == 'device':
            return func(tensor) if index is None else torch.device('cuda', index)
        if name == 'is_cuda':
            return index is not None
        grad = func(tensor)
        if grad is not None and index is not None and self.index_of(grad) is None:
            self.place(grad, index)  # the autograd engine made it: on the parameter's device
        return grad

    def _check(self, func, tensors, target):
        """The device the op runs on (a CUDA index or None); raise on mixed devices."""
        indices = {self.index_of(t) for t in tensors}
        if func in (_T.__getitem__, _T.__setitem__) and tensors:
            own = self.index_of(tensors[0])
            if own is None and any(i is not None for i in indices):
                raise RuntimeError('indices should be either on cpu or on the same device as '
                                   'the indexed tensor (cpu)')
            return own if func is _T.__getitem__ else None
        cuda = {i for i in indices if i is not None}
        if target is not None:
            cuda.add(target)
        if func in _COPY_INTO:
            return None
        cpu = [t for t in tensors if self.index_of(t) is None and t.dim() > 0]
        if len(cuda) > 1 or (cuda and cpu):
            names = sorted(f'cuda:{i}' for i in cuda) + (['cpu'] if cpu else [])
            raise RuntimeError(f'Expected all tensors to be on the same device, but found at '
                               f'least two devices, {names[0]} and {names[1]}! '
                               f'({getattr(func, "__name__", func)})')
        return next(iter(cuda)) if cuda else None

    def _move(self, func, args, kwargs):
        """``.to`` / ``.cuda`` / ``.cpu`` / ``.type_as``: copy between CPU and "device"."""
        self_t, rest = args[0], list(args[1:])
        source = self.index_of(self_t)
        if func is _T.cpu:
            target, rest = (source if self.forget_cpu else None), []
        elif func is _T.cuda:
            target = _cuda_index(rest[0] if rest else kwargs.pop('device', None))
            target = 0 if target is None else target
            rest = []
            kwargs.pop('device', None)
        elif func is _T.type_as:
            target = self.index_of(rest[0])
            rest = [rest[0].dtype]
        else:
            target, given = source, False
            for k, v in enumerate(rest):
                if isinstance(v, torch.Tensor):
                    target, given, rest[k] = self.index_of(v), True, v.dtype
                elif _is_device(v) or (k == 0 and isinstance(v, int)
                                       and not isinstance(v, bool)):
                    target, given, rest[k] = _cuda_index(v), True, 'cpu'
            if 'device' in kwargs:
                target, given, kwargs['device'] = _cuda_index(kwargs['device']), True, 'cpu'
            if not given:
                target = source
        if target is not None and target >= self.devices:
            raise RuntimeError(f'CUDA error: invalid device ordinal (cuda:{target})')
        if target is not None and target != source and self.fail_on_move is not None:
            raise self.fail_on_move
        kwargs.pop('non_blocking', None)
        moved = source != target
        copy = kwargs.pop('copy', False) or moved
        out = _T.to(self_t, *rest, copy=copy, **kwargs) if (rest or kwargs or copy) \
            else self_t
        if target is not None and self.index_of(out) is None:
            self.place(out, target)
        return out


@contextmanager
def fake_cuda(monkeypatch=None, devices=1):
    """Pretend a CUDA machine for the duration of a with block; yields the FakeCuda mode.

    Args:
        monkeypatch: pytest's monkeypatch for the ``torch.cuda`` functions (None: they are
            patched and restored here).
        devices: the device count reported.

    """
    mode = FakeCuda(devices)
    patches = _cuda_functions(mode)
    saved = {name: getattr(torch.cuda, name) for name in patches}
    for name, fn in patches.items():
        if monkeypatch is not None:
            monkeypatch.setattr(torch.cuda, name, fn)
        else:
            setattr(torch.cuda, name, fn)
    try:
        with mode:
            yield mode
    finally:
        if monkeypatch is None:
            for name, fn in saved.items():
                setattr(torch.cuda, name, fn)


def install(devices=1):
    """Pretend a CUDA machine for the rest of the process (e.g. a benchmark's subprocess)."""
    mode = FakeCuda(devices)
    for name, fn in _cuda_functions(mode).items():
        setattr(torch.cuda, name, fn)
    mode.__enter__()
    return mode


def _cuda_functions(mode):
    def record(name):
        def fn(*args, **kwargs):
            mode.calls.append((name,) + args)
        return fn
    return {'is_available': lambda: True, 'device_count': lambda: mode.devices,
            'synchronize': record('synchronize'), 'set_device': record('set_device'),
            'empty_cache': record('empty_cache'), 'current_device': lambda: 0,
            'get_device_name': lambda *_a: 'fake CUDA device (CPU memory)'}
