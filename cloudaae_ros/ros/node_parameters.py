# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""Run-time parameter changes of the pose estimator node (a mixin of PoseEstimatorNode).

A change is checked in the parameter callback (:meth:`ParameterChanges._on_set_parameters`:
values, objects and their meshes, the label map; while unconfigured everything waits for
configure) and applied by the worker before its next frame
(:meth:`ParameterChanges._apply_params`: the estimator, the mesh-only objects and their
``pose/<name>`` publishers, the tracker, the labels, the latched info topics). The mixin
uses the node's attributes (params, estimator, outputs, _tracking, _bop_ids, _label_ids,
sync, colors); it holds no state of its own.
"""

from rcl_interfaces.msg import SetParametersResult

from cloudaae_ros.ros import object_params, parameters
from cloudaae_ros.ros.parameters import ParameterError
from cloudaae_ros.ros.pose_estimator_params import parse_label_map


class ParameterChanges:
    """Parameter callback and worker-side application of the pose estimator node."""

    def _labels(self, params, objects=None, bop_ids=None):
        """Return label -> class id for ``params`` (None: label L is class L - 1)."""
        return object_params.estimator_labels(
            self.estimator, parse_label_map(params.label_map),
            self._bop_ids if bop_ids is None else bop_ids, objects)

    def _on_set_parameters(self, params):
        if self.params is None:  # unconfigured: everything is checked by configure
            for p in params:
                self._refused.pop(p.name, None)
            return SetParametersResult(successful=True)
        try:
            new = parameters.apply(self.params, params)
            objects, bop_ids = object_params.wanted_objects(self.estimator, new)
            self._labels(new, objects, bop_ids)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.outputs.add_class_publishers(o.name for o in objects)  # discovered before use
        old, self.params = self.params, new
        self.sync.slop_sec = new.sync_slop
        self.sync.max_age_sec = new.sync_max_latency
        self.colors.slop_sec = new.sync_slop
        self.colors.max_age_sec = new.sync_max_latency
        if (new.min_score, new.refinement) != (old.min_score, old.refinement):
            self.publish_info()
        return SetParametersResult(successful=True)

    def _apply_params(self, params):
        """Bring the estimator, objects, tracker and labels in line with ``params`` (worker)."""
        old, self._applied = self._applied, params  # once, even if it fails: no reload loop
        self._tracking.deferred.idle()  # no search runs on the estimator while it changes
        before = self.estimator
        changed = params.estimator_config() != getattr(self.estimator, 'config', None)
        if changed:
            reconfigure = getattr(self.estimator, 'reconfigure', None)
            self.estimator = reconfigure(params.estimator_config()) if reconfigure \
                else self._factory(params.estimator_config())
            self.outputs.forget_models()  # another estimator may hold other models
        objects_changed = self._apply_objects(params)
        if changed or objects_changed or (params.tracking, params.tracker_config()) != (
                old.tracking, old.tracker_config()):
            self._tracking.rebuild(self.estimator, params)
        try:
            self._label_ids = self._labels(params)
        except ParameterError as exc:  # the objects could not change: labels stay as they are
            self.get_logger().error(f'label_map not applied: {exc}')
        if objects_changed or self.estimator is not before or (
                params.network_off, params.label_map) != (old.network_off, old.label_map):
            self._log_objects(params)
        if objects_changed:
            self._info_version += 1
            self.publish_info()

    def _apply_objects(self, params):
        """Give the estimator the mesh-only objects of ``params`` (worker thread).

        Returns:
            True if the objects changed (class ids of mesh-only objects may have moved).

        """
        try:
            objects, bop_ids = object_params.wanted_objects(self.estimator, params,
                                                            check=False)
        except ParameterError as exc:  # the folder changed since the parameter was accepted
            self.get_logger().error(f'objects not changed: {exc}')
            return False
        if objects == tuple(getattr(self.estimator, 'mesh_objects', ())):
            self._bop_ids = bop_ids
            return False
        try:
            self.estimator.set_objects(objects)  # checks every mesh before changing anything
        except (FileNotFoundError, ValueError) as exc:
            self.get_logger().error(f'objects not changed: {exc}')
            return False
        self._bop_ids = bop_ids
        self.outputs.forget_models()  # class ids of mesh-only objects may have moved
        self.outputs.sync_class_publishers(self.estimator.class_table.names)
        return True

    def _log_objects(self, params):
        """Log the one line listing the objects posed now."""
        self.get_logger().info(object_params.describe_estimator(
            self.estimator, params.network_off, self._label_ids))
