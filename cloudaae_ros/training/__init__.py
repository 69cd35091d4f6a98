# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Training stage: the recipe file and the training loop.

The loop synthesises batches in worker processes, writes checkpoints, stops early by the
paper's rule and runs under DDP.
"""

from cloudaae_ros.training.config import (  # noqa: F401
    TrainConfig, TrainSpec, load_train_spec, build_pose_source, portable_table,
    checkpoint_config, batch_to_tensors, learning_rate_at, SECTIONS, POSE_SOURCE_KEYS,
    LR_SCHEDULES)

from cloudaae_ros.training.trainer import (  # noqa: F401
    distributed_context, EarlyStopping, Trainer)
