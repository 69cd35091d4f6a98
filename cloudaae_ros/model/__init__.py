# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Model stage: the CloudAAE network, its losses, checkpoints and device choice.

Checkpoints are safetensors weights plus a JSON config, written atomically.
"""

from cloudaae_ros.model.device import (  # noqa: F401
    resolve_device)

from cloudaae_ros.model.network import (  # noqa: F401
    NetworkConfig, knn_indices, EdgeConv, CloudAAE, ClassOutput, PoseHead, six_d_to_matrix,
    ROTATIONS)

from cloudaae_ros.model.losses import (  # noqa: F401
    LossConfig, SymmetryTensors, nearest_indices, chamfer_distance, geodesic_loss,
    symmetric_rotation_loss, symmetric_translation_target, symmetry_match,
    translation_loss, total_loss, ROTATION_LOSSES)

from cloudaae_ros.model.checkpoint import (  # noqa: F401
    CheckpointError, save_checkpoint, resolve_checkpoint, read_config, load_weights,
    load_training_state, apply_weights, average_weights, write_latest, list_checkpoints,
    prune_checkpoints,
    WEIGHTS, CONFIG, STATE, LATEST, FORMAT)
