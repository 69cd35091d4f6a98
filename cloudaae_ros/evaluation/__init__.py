# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Evaluation stage: pose metrics, evaluation on BOP datasets, pictures of the poses.

ADD, ADD-S, ADD(-S), accuracy curves and AUC (bop_toolkit argument order), BOP19 CSV, the
temporal measures of a sequence (motion-compensated rotation change, flips, jitter), and
the overlay (posed models drawn on the depth colour map) of the node and ``visualize``, and
the mask schedules (masks on some images, dropped, spoilt as a segmentation network's).
"""

from cloudaae_ros.evaluation.metrics import (add, adds, add_or_adds, add_batch,  # noqa: F401
                                             adds_batch, is_correct, accuracy_curve, auc)

from cloudaae_ros.evaluation.dataset_evaluation import (EvalRecord, ObjectTables,  # noqa: F401
                                                        EvaluationResult, evaluate_dataset,
                                                        score_records, format_table, write_bop_csv,
                                                        BopCsvRow, read_bop_csv, plot_curves,
                                                        write_summary, BOP_HEADER, MAX_THRESHOLD,
                                                        FRACTION)

from cloudaae_ros.evaluation.mask_schedule import (MaskNoise, MaskSchedule,  # noqa: F401
                                                   perturb_mask)

from cloudaae_ros.evaluation.box_schedule import (BoxSchedule, jitter_box,  # noqa: F401
                                                  mask_to_box)

from cloudaae_ros.evaluation.overlay import (OverlayPose, class_rgb, class_bgr,  # noqa: F401
                                             depth_colormap, draw_overlay, PALETTE, OUTLINE_BGR,
                                             FrameEstimate, estimates_by_frame,
                                             check_frames_in_dataset, frame_overlay,
                                             write_overlays)

from cloudaae_ros.evaluation.temporal import (PairChanges, TemporalSummary,  # noqa: F401
                                              InstanceTrack, rotation_angle_deg,
                                              motion_compensated_changes, summarize_changes,
                                              track_changes, summarize_tracks,
                                              tracks_from_records, format_summaries,
                                              FLIP_DEG, LARGE_DEG)
