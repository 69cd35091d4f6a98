# Copyright 2026 cloudaae_ros contributors
# Licensed under the Apache License, Version 2.0
"""The tracker's scheduled full searches, run on a thread of their own beside the frames.

With ``tracking_defer_research`` the tracker leaves the scheduled searches of a mask frame
out of :meth:`~cloudaae_ros.inference.tracker.Tracker.update` (so that frame costs what the
others cost) and hands them out (:meth:`~cloudaae_ros.inference.tracker.Tracker.take_deferred`).
:class:`DeferredSearches` runs each job here: the search itself without any lock
(``run_deferred`` uses no tracker state), then its decision under the tracker's lock
(``apply_deferred``), unless the tracker was rebuilt meanwhile. One job waits at most: a
newer one replaces it (counted), so nothing queues.
"""

import threading
import time


class DeferredSearches:
    """A single-slot worker for the tracker's deferred searches.

    Args:
        lock: threading.Lock guarding the tracker (held by the frames' updates too).
        current: callable () -> the node's Tracker now (a job of another one is dropped).
        record: callable (dict name -> number) adding to the node's counters.
        warn: callable (str) -> None for a search that failed (the tracks stay as they are).

    """

    def __init__(self, lock, current, record, warn):
        """Start idle; the thread starts with the first job."""
        self._lock, self._current, self._record, self._warn = lock, current, record, warn
        self._cv = threading.Condition()
        self._job = None  # (tracker, DeferredSearch)
        self._busy = False
        self._stop = False
        self._thread = None

    def offer(self, tracker, job):
        """Queue ``job`` of ``tracker`` (replacing, and counting, one that has not started)."""
        with self._cv:
            if self._stop:
                return
            if self._job is not None:
                self._record({'deferred_dropped': 1})
            self._job = (tracker, job)
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, daemon=True,
                                                name='pose_estimator_search')
                self._thread.start()
            self._cv.notify_all()

    def idle(self):
        """Drop the waiting job and return once the running one is applied (or dropped)."""
        with self._cv:
            if self._job is not None:
                self._record({'deferred_dropped': 1})
            self._job = None
            self._cv.wait_for(lambda: not self._busy)

    def stop(self):
        """Stop the thread after the running job (the estimator is about to be freed)."""
        with self._cv:
            self._stop, self._job = True, None
            self._cv.notify_all()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join()
        with self._cv:
            self._thread, self._stop = None, False

    def _run(self):
        while True:
            with self._cv:
                self._cv.wait_for(lambda: self._stop or self._job is not None)
                if self._stop:
                    return
                (tracker, job), self._job, self._busy = self._job, None, True
            try:
                self._search(tracker, job)
            finally:
                with self._cv:
                    self._busy = False
                    self._cv.notify_all()

    def _search(self, tracker, job):
        """Run one job and apply it under the tracker's lock; record what it did."""
        t0 = time.perf_counter()
        try:
            found = tracker.run_deferred(job)
        except Exception as exc:  # noqa: BLE001 - a failed search leaves the tracks as they are
            self._record({'deferred_failed': 1})
            self._warn(f'deferred search failed: {type(exc).__name__}: {exc}')
            return
        seconds = time.perf_counter() - t0
        with self._lock:
            if self._current() is not tracker:
                self._record({'deferred_dropped': 1})  # the tracker was rebuilt meanwhile
                return
            changed = tracker.apply_deferred(job, found)
        self._record({'deferred_searches': 1, 'deferred_segments': len(job.segments),
                      'deferred_switched': changed, 'deferred_seconds': seconds})
