# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Parameters of the pose estimator node and the label map they carry."""

from dataclasses import dataclass, fields

from cloudaae_ros.geometry.backprojection import DEPTH_RANGE, SegmentConfig
from cloudaae_ros.geometry.icp import IcpConfig
from cloudaae_ros.inference.box_segments import box_segment_config
from cloudaae_ros.inference.estimator import EstimatorConfig, REFINEMENTS
from cloudaae_ros.inference.hypotheses import HypothesisConfig
from cloudaae_ros.inference.tracker import TrackerConfig
from cloudaae_ros.ros import parameters
from cloudaae_ros.ros.conversions import CAMERA_MATRICES
from cloudaae_ros.ros.input_qos import INPUT_QOS_CHOICES
from cloudaae_ros.ros.object_params import (parse_network_off, parse_object_entries,
                                            parse_object_symmetries)
from cloudaae_ros.ros.parameters import param, ParameterError
from cloudaae_ros.ros.tf_conversions import check_tf_prefix

#: floor of ``min_segment_points``: the principal axes (a 3x3 covariance) and the Kabsch fit
#: need at least 3 non-collinear points; 10 leaves a margin, so a speck of a few pixels
#: (often nearly collinear, or mostly depth noise) is rejected as too_few_points instead of
#: giving a degenerate fit. The library's SegmentConfig validates the same floor.
MIN_SEGMENT_POINTS = 10
#: prefix of the node parameters that map to TrackerConfig fields (tracking_<field>)
TRACKING_PREFIX = 'tracking_'
#: ``tracking_<name>`` parameters of the node itself (not TrackerConfig fields)
NODE_TRACKING = ('mask_wait',)
#: values of ``segmentation_input``: a label image on ``mask``, or boxes on ``detections_2d``
SEGMENTATION_INPUTS = ('mask', 'boxes')
#: TrackerConfig fields whose node default differs from the library's (the node has a thread
#: for the deferred searches; a plain loop over frames does not)
NODE_TRACKER_DEFAULTS = {'defer_research': True}


def parse_label_map(entries):
    """Parse ``label_map`` entries 'L:class_name'.

    Args:
        entries: iterable of str, e.g. ('1:master_chef_can', '5:mustard_bottle').

    Returns:
        dict label (int >= 1) -> class name (str).

    Raises:
        ParameterError: an entry is not 'L:name' with an integer L >= 1, or L repeats.

    """
    out = {}
    for entry in entries:
        label, sep, name = str(entry).partition(':')
        try:
            value = int(label.strip())
        except ValueError:
            value = 0
        if not sep or value < 1 or not name.strip():
            raise ParameterError(f"parameter 'label_map' entry {entry!r} must be 'L:class_name' "
                                 'with an integer label L >= 1')
        if value in out:
            raise ParameterError(f"parameter 'label_map' maps label {value} twice")
        out[value] = name.strip()
    return out


@dataclass(frozen=True)
class PoseEstimatorParams:
    """Parameters of the pose estimator node (each is a ROS parameter)."""

    checkpoint: str = param('', "Checkpoint directory or training run directory; '' = the "
                            'bundled model (models/ycbv_default).', read_only=True)
    device: str = param('auto', 'Inference device: auto, cpu, cuda or cuda:N (cpu, with a '
                        'warning, when CUDA is absent).', read_only=True)
    refinement: str = param(EstimatorConfig.refinement, "Pose refinement: 'none' (the "
                            "network's pose), 'icp' (the paper's ICP) or 'hypotheses' "
                            '(rotation hypotheses, coarse ICP and verification against the '
                            "depth frame, then the paper's ICP).", choices=REFINEMENTS)
    icp_iterations: int = param(IcpConfig.iterations, "Iterations of the paper's ICP.",
                                range=(1, 100))
    icp_max_distance: float = param(IcpConfig.max_distance, 'First ICP correspondence '
                                    'distance, m (times icp decay 0.9 per iteration).',
                                    range=(0.0001, 0.5))
    num_hypotheses: int = param(HypothesisConfig.num_hypotheses, 'Rotations of the fixed '
                                'near-uniform set tried per segment (refinement hypotheses).',
                                range=(0, 1024))
    inlier_distance: float = param(HypothesisConfig.inlier_distance, 'A segment point is '
                                   'explained within this distance of the posed model, m '
                                   '(verification score).', range=(0.0005, 0.1))
    depth_tolerance: float = param(HypothesisConfig.depth_tolerance, 'A visible model point '
                                   'agrees with the measured depth within this distance, m '
                                   '(verification score).', range=(0.001, 0.2))
    min_segment_points: int = param(SegmentConfig.min_points, 'Segments with fewer valid '
                                    'cleaned points are rejected (too_few_points); at least '
                                    f'{MIN_SEGMENT_POINTS}: fewer give no usable principal '
                                    'axes or fit.', range=(MIN_SEGMENT_POINTS, 1000000))
    segment_erode_px: int = param(SegmentConfig.erode_px, "A mask's outer ring of this many "
                                  'pixels is left out of its segment (there the depth often '
                                  'shows the background), unless too few points would '
                                  'remain; 0 = none, -1 = by refinement: 1 with none and '
                                  'icp, 0 with hypotheses and for boxes (cut from the depth '
                                  'already).', range=(-1, 20))
    segment_min_component: float = param(SegmentConfig.min_component, 'A cleaned segment\'s '
                                         'connected components (touching 1.5 cm voxels) '
                                         'smaller than this fraction of its largest are '
                                         'dropped (a background patch the mask bleeds onto); '
                                         '0 = none, -1 = by refinement: 0.1 with none and '
                                         'icp, 0 with hypotheses.', range=(-1.0, 1.0))
    depth_min: float = param(DEPTH_RANGE[0], 'Nearest valid depth, m.', range=(0.0, 100.0))
    depth_max: float = param(DEPTH_RANGE[1], 'Farthest valid depth, m.', range=(0.001, 100.0))
    sync_slop: float = param(0.01, 'Largest stamp spread of a matched depth / camera_info / '
                             'mask triple, s (0 = exact stamps).', range=(0.0, 1.0))
    sync_max_latency: float = param(1.0, 'Seconds (of stamp time, behind the newest input '
                                    'stamp) a message waits for its partners, e.g. a mask '
                                    'from a slow segmentation network for its depth image; '
                                    'older ones are dropped (sync_dropped_<topic>). Each '
                                    'topic also keeps at most enough messages for this long '
                                    'at 60 Hz.', range=(0.01, 2.0))
    camera_matrix: str = param('P', "Intrinsics of the depth image from camera_info (REP "
                               "104): 'P' = P[:3, :3], for a rectified image (image_rect, "
                               'distortion removed), K when P is all zero; '
                               "'K' = K, for a raw image (image_raw). The node does not "
                               'undistort: K with non-zero distortion D logs a warning.',
                               choices=CAMERA_MATRICES)
    segmentation_input: str = param('mask', "Where the segments come from: 'mask' (a label "
                                    "image on mask) or 'boxes' (vision_msgs/Detection2DArray "
                                    'on detections_2d, matched by stamp as the mask; each box '
                                    "is cut to the object's depth inside it; class by the "
                                    "best hypothesis's class_id, a class name or a label as "
                                    "in label_map).", choices=SEGMENTATION_INPUTS,
                                    read_only=True)
    use_color: bool = param(True, 'Subscribe to color (sensor_msgs/Image rgb8, bgr8, rgba8 '
                            'or bgra8, registered to the depth image: same size and '
                            'intrinsics). A frame takes the colour image of its stamp (within '
                            'sync_slop), waiting at most color_wait for one on its way, and '
                            'colour then settles the poses depth cannot tell apart (symmetry '
                            'twins, near ties); a refused colour image (another encoding, size '
                            'or frame_id) is counted and the frame is posed on depth alone. '
                            'false: no subscription.')
    color_wait: float = param(0.1, 'Seconds a frame being estimated waits at most for the '
                              'colour image of its stamp when it has not come yet (a camera '
                              'driver may deliver it just after the depth image), only while '
                              'the colour stream is live: the last frame found its colour '
                              'image (for the first frame: color has a publisher). A colour '
                              'stream that stops costs one wait, then none; 0 = never wait.',
                              range=(0.0, 1.0))
    label_map: tuple = param((), "Label image values to class names, entries 'L:class_name'; "
                             'labels not listed are ignored (an objects_dir object still '
                             'answers to its obj_id). Empty: label L is class L - 1 for the '
                             'network classes, except the obj_ids of objects_dir.')
    objects_dir: str = param('', 'BOP models folder (obj_XXXXXX.ply in mm + models_info.json '
                             'with its symmetries); label = obj_id unless in label_map. An '
                             "object whose mesh is a network class's own model is that class "
                             '(matched by surface, not by obj_id); the others are posed from '
                             "their meshes, named obj_XXXXXX; '' = none. Changeable at run "
                             'time.')
    objects: tuple = param((), "Mesh-only objects, entries 'name:path:unit' (PLY, OBJ or STL; "
                           'unit m, cm or mm), e.g. bracket:/data/bracket.stl:mm; labelled by '
                           'label_map. Changeable at run time (add, replace, remove); a bad '
                           'mesh is refused and the current objects stay.')
    object_symmetries: tuple = param((), "Symmetries of the objects entries, 'name:spec[,spec]' "
                                     'about the mesh frame axes through its origin; specs '
                                     'continuous_x|y|z (at most one), half_turn_x|y|z, e.g. '
                                     'pipe:continuous_z,half_turn_x. Unlisted objects are '
                                     'asymmetric; objects_dir objects take models_info.json.')
    network_off: tuple = param((), 'Network class names posed from their meshes without the '
                               'network (rotations from the fixed set and principal axes, the '
                               'translation from the segment).')
    split_instances: bool = param(False, 'Split each label into 8-connected components, one '
                                  'pose per component.')
    max_segments: int = param(32, 'Segments estimated per frame at most (label order); the '
                              'rest are rejected (too_many_segments).', range=(1, 1000))
    max_pixels: int = param(8388608, 'Largest accepted image, width * height pixels; larger '
                            'images are refused before they are decoded.',
                            range=(1, 268435456))
    publish_markers: bool = param(True, 'Publish RViz markers on markers.')
    publish_overlay: bool = param(True, 'Publish the overlay image (depth colour map with the '
                                  'posed models) on overlay; drawn only while it has a '
                                  'subscriber.')
    publish_tf: bool = param(True, 'Broadcast each published object on /tf: parent the depth '
                             "image's frame, child <tf_prefix><class>_<id> (the track id with "
                             'tracking, else its index in detections), stamp of the depth '
                             'image.')
    tf_prefix: str = param('', "Put before every child frame id on /tf (e.g. 'cloudaae/'); "
                           "'' = none; no leading '/' and no whitespace.")
    input_qos: str = param('auto', 'Reliability of the depth, camera_info, mask (or '
                           'detections_2d) and color subscriptions: auto = that of their '
                           'publishers (reliable when all are, followed when a publisher with '
                           'another QoS appears), sensor_data = best effort, reliable. '
                           'Keep-last 5 in every case.',
                           choices=INPUT_QOS_CHOICES)
    tracking: bool = param(True, 'Track objects across frames (stable ids, steady object '
                           'frames, a cheap update per tracked object); applies only with '
                           "refinement 'hypotheses', otherwise every frame is estimated on "
                           'its own (logged once).')
    tracking_gate_distance: float = param(TrackerConfig.gate_distance, 'Largest distance of a '
                                          "segment's centroid from a track's predicted "
                                          'centroid, m.', range=(0.001, 2.0))
    tracking_confirm_hits: int = param(TrackerConfig.confirm_hits, 'Hits before a track is '
                                       'confirmed (an unconfirmed track is dropped at its '
                                       'first miss).', range=(1, 100))
    tracking_max_misses: int = param(TrackerConfig.max_misses, 'Consecutive frames without its '
                                     'object before a confirmed track is dropped.',
                                     range=(0, 1000))
    tracking_max_age: float = param(TrackerConfig.max_age, 'Seconds (stamp time) without a '
                                    'hit before a track is dropped, s.', range=(0.01, 600.0))
    tracking_reset_gap: float = param(TrackerConfig.reset_gap, 'A longer gap between frame '
                                      'stamps, or a stamp going back (a bag looped), drops '
                                      'every track (one log line), s.', range=(0.01, 600.0))
    tracking_min_score: float = param(TrackerConfig.min_score, "The cheap path's verification "
                                      'score must reach this, else the full search runs.',
                                      range=(0.0, 1.0))
    tracking_score_drop: float = param(TrackerConfig.score_drop, 'And must not fall more than '
                                       "this below the median of the track's recent scores.",
                                       range=(0.0, 1.0))
    tracking_research_period: int = param(TrackerConfig.research_period, 'Frames between full '
                                          'searches of a track, staggered by id (0 = only '
                                          'when the cheap path fails).', range=(0, 10000))
    tracking_twin_margin: float = param(TrackerConfig.twin_margin, 'Candidates scoring within '
                                        'this of the best are alike (symmetry twins): the one '
                                        "nearest the track's rotation is kept.",
                                        range=(0.0, 1.0))
    tracking_switch_votes: int = param(TrackerConfig.switch_votes, 'Consecutive full searches '
                                       "a different pose must win to replace the track's.",
                                       range=(1, 100))
    tracking_switch_margin: float = param(TrackerConfig.switch_margin, 'A different pose that '
                                          "beats the track's by more than this replaces it on "
                                          'one search.', range=(0.0, 1.0))
    tracking_history: int = param(TrackerConfig.history, 'Verification scores kept per track.',
                                  range=(1, 1000))
    tracking_max_tracks: int = param(TrackerConfig.max_tracks, 'Most tracks kept at once (the '
                                     'longest unseen are dropped first).', range=(1, 10000))
    tracking_velocity: bool = param(TrackerConfig.velocity, "Predict with the track's constant "
                                    'velocity (false: from its last pose).')
    tracking_max_angular_speed: float = param(TrackerConfig.max_angular_speed, 'A faster '
                                              'apparent turn between two estimates (a jump, '
                                              'not motion) gives no velocity, rad/s.',
                                              range=(0.01, 100.0))
    tracking_max_speed: float = param(TrackerConfig.max_speed, 'Likewise for the translation, '
                                      'm/s.', range=(0.001, 100.0))
    tracking_birth_hypotheses: int = param(TrackerConfig.birth_hypotheses, 'Fixed rotations of '
                                           'the search that starts a track (0 = '
                                           'num_hypotheses): a new track can pay for a wider '
                                           'search.', range=(0, 1024))
    tracking_birth_survivors: int = param(TrackerConfig.birth_survivors, 'Hypotheses that '
                                          'search keeps after half its coarse ICP (0 = all).',
                                          range=(0, 1024))
    tracking_track_icp_iterations: int = param(TrackerConfig.track_icp_iterations, 'Iterations '
                                               "of the paper's ICP on the cheap path, after the "
                                               "search's ICP stages (0 = none).", range=(0, 100))
    tracking_depth_only: bool = param(TrackerConfig.depth_only, 'A live track without a '
                                      'segment in a frame (a depth frame without its mask, or '
                                      'a mask that misses it) takes its segment from the depth '
                                      'image around its predicted pose and the cheap path; '
                                      'its pose is published only when it verifies. The node '
                                      'answers depth frames without waiting for their mask '
                                      'while tracks exist.')
    tracking_max_unmasked: float = param(TrackerConfig.max_unmasked, 'Seconds (stamp time) a '
                                         'track whose depth-only updates fail is kept, '
                                         'unpublished, after its last verified pose; then it '
                                         'is dropped, s.', range=(0.01, 600.0))
    tracking_max_mask_delay: float = param(TrackerConfig.max_mask_delay, 'A late mask (its '
                                           'depth frame was answered without it) starts or '
                                           'corrects tracks as of its own stamp, unless it is '
                                           'more than this behind the newest frame, s.',
                                           range=(0.01, 600.0))
    tracking_segment_dilation_px: int = param(TrackerConfig.segment_dilation_px, 'Pixels the '
                                              "predicted silhouette of a track's model is "
                                              'grown by for its depth-only segment.',
                                              range=(0, 100))
    tracking_segment_depth_band: float = param(TrackerConfig.segment_depth_band, 'A measured '
                                               'pixel belongs to the depth-only segment when its '
                                               'depth is within this of the predicted surface, '
                                               'm.', range=(0.0005, 0.5))
    tracking_segment_min_pixels: int = param(TrackerConfig.segment_min_pixels, 'Fewer pixels: '
                                             'no depth-only segment (the object left, is hidden '
                                             'or the prediction is off).', range=(1, 1000000))
    tracking_segment_verify_dilation_px: int = param(
        TrackerConfig.segment_verify_dilation_px, 'Dilation of the second, tight cut around '
        'the refined pose that a depth-only pose is refined again on and verified against, '
        'pixels.', range=(0, 100))
    tracking_segment_verify_band: float = param(TrackerConfig.segment_verify_band, 'Depth band '
                                                'of that second cut, m.', range=(0.0005, 0.5))
    tracking_segment_support_distance: float = param(
        TrackerConfig.segment_support_distance, 'When most of the ring around the silhouette '
        'is one plane (the table), the pixels within this of the plane or behind it are the '
        'support, not the object (0 = keep them), m.', range=(0.0, 0.1))
    tracking_defer_research: bool = param(
        NODE_TRACKER_DEFAULTS['defer_research'], 'Run the scheduled full searches of tracked '
        'objects (tracking_research_period) on a thread of their own, beside the frames, and '
        'apply them to the tracks when done, so that a frame costs the same whichever tracks '
        "are due (false: inside the frame, the library's default).")
    tracking_colour_decay: float = param(TrackerConfig.colour_decay, "With a colour image: "
                                         "weight of a track's past colour evidence about its "
                                         'symmetry twins on each new frame '
                                         '(inference.twin_evidence).', range=(0.0, 0.99))
    tracking_colour_threshold: float = param(TrackerConfig.colour_threshold, 'Summed colour '
                                             'lead of a twin over the pose that moves a track '
                                             'to that twin (colour score units).',
                                             range=(0.001, 2.0))
    tracking_mask_wait: float = param(0.5, 'Seconds a depth frame with tracks waits for its '
                                      'mask when the recent masks came within this of their '
                                      'depth images (masks every frame), so that it takes one '
                                      'masked update instead of a depth-only one and a late '
                                      'correction; 0 = never wait (node only, not a tracker '
                                      'field).', range=(0.0, 1.0))
    min_score: float = param(0.0, 'Estimates whose verification score is below this are '
                             'dropped from every output (poses, pose/<class>, detections, '
                             'markers, overlay) and counted (rejected_low_score); '
                             'label_info.threshold.', range=(0.0, 1.0))
    autostart: bool = param(True, 'Walk the managed (lifecycle) node to active at start-up '
                            '(configure, activate) as a plain node; false: it waits '
                            'unconfigured for a lifecycle manager.', read_only=True)
    diagnostics_period: float = param(1.0, 'Seconds between /diagnostics reports, s.',
                                      range=(0.1, 60.0), read_only=True)

    def __post_init__(self):
        """Validate the fields and their combinations."""
        parameters.check_fields(self)
        if not self.depth_min < self.depth_max:
            raise ParameterError(f"parameters 'depth_min' ({self.depth_min}) and 'depth_max' "
                                 f'({self.depth_max}) must satisfy depth_min < depth_max')
        if -1.0 < self.segment_min_component < 0.0:
            raise ParameterError(f"parameter 'segment_min_component' = "
                                 f'{self.segment_min_component} must be -1 (by refinement) '
                                 'or in [0, 1]')
        try:
            EstimatorConfig(device=self.device)
        except ValueError as exc:
            raise ParameterError(f"parameter 'device': {exc}") from None
        parse_label_map(self.label_map)
        try:
            check_tf_prefix(self.tf_prefix)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"parameter 'tf_prefix': {exc}") from None
        parse_object_entries(self.objects)
        parse_object_symmetries(self.object_symmetries)
        parse_network_off(self.network_off)
        try:
            self.tracker_config()
        except (TypeError, ValueError) as exc:
            raise ParameterError(f'tracking parameters: {exc}') from None

    def tracker_config(self):
        """Return the TrackerConfig of the ``tracking_<field>`` parameters (one per field)."""
        return TrackerConfig(**{f.name: getattr(self, TRACKING_PREFIX + f.name)
                                for f in fields(TrackerConfig)})

    def estimator_config(self):
        """Return the EstimatorConfig of these parameters."""
        segment = SegmentConfig(min_points=self.min_segment_points,
                                depth_range=(self.depth_min, self.depth_max),
                                erode_px=self.segment_erode_px,
                                min_component=self.segment_min_component)
        if self.segmentation_input == 'boxes':
            segment = box_segment_config(segment)
        return EstimatorConfig(
            checkpoint=self.checkpoint, device=self.device, refinement=self.refinement,
            icp=IcpConfig(self.icp_iterations, self.icp_max_distance),
            hypotheses=HypothesisConfig(num_hypotheses=self.num_hypotheses,
                                        inlier_distance=self.inlier_distance,
                                        depth_tolerance=self.depth_tolerance),
            segment=segment,
            network_off=parse_network_off(self.network_off))


def resolve_label_map(label_map, class_table):
    """Map label values to class ids.

    Args:
        label_map: dict label -> class name (from :func:`parse_label_map`).
        class_table: cloudaae_ros.data.object_models.ClassTable.

    Returns:
        dict label -> class id.

    Raises:
        ParameterError: a class name is not in the table.

    """
    try:
        return {label: class_table.id_of(name) for label, name in label_map.items()}
    except KeyError as exc:
        raise ParameterError(f"parameter 'label_map': {exc.args[0]}") from None
