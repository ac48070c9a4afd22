# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The operator that runs a job in steps (Bind, Fit Frames, Generate Cage): modal in the UI,
with a progress bar and Esc to cancel; run to its end by execute() in scripts and background
runs.

A job has `done`, `total` (or the operator its own percent()), `finish()` (writes the result)
and `cancel()` (nothing written, everything as it was); the operator's step_job() advances it.
"""

import bpy

from ...core.errors import ComputationCancelled
from .. import state
from . import common

# Seconds between two timer events of a modal operator: its steps run on these events.
TIMER_SECONDS = 0.01


def progress_begin(window_manager) -> None:
    window_manager.progress_begin(0, 100)


def progress_end(window_manager) -> None:
    window_manager.progress_end()


class BackgroundProgress:
    """The console lines of a job run in the background: "LABEL: N% (DETAIL)", one each time
    another tenth is reached (a pipeline's log shows progress without a line per step)."""

    def __init__(self, label: str):
        self.label = label
        self._tenth = -1

    def __call__(self, percent: int, detail: str) -> None:
        if bpy.app.background and percent // 10 != self._tenth:
            self._tenth = percent // 10
            print(f"{self.label}: {percent}% ({detail})", flush=True)


def _redraw_sidebars(context) -> None:
    screen = getattr(context, "screen", None)
    for area in screen.areas if screen is not None else ():
        if area.type == "VIEW_3D":
            area.tag_redraw()


class JobOperator:
    """Mixin of the operators that run a job; subclasses define:

    - start_job(context) -> the job (raises to refuse: nothing started);
    - step_job(context, interactive) -> bool, one step (interactive: in the modal loop);
    - finish_job(context) -> result set, after the progress bar ended: self._job.finish() and
      the reports;
    - failure_line(error) -> str, the one report line of an error;
    - CANCELLED_LINE, reported when Esc cancels (or the job raises ComputationCancelled);
    and may override percent(), cancel_job(job) and start_modal(context).
    """

    CANCELLED_LINE = "cancelled"

    _job = None
    _timer = None
    _progress_open = False
    _owner = None  # the active object's session_uid when the job started

    def _begin(self, context) -> None:
        owner = context.active_object
        self._owner = owner.session_uid if owner is not None else None
        state.job_errors.pop((self._owner, self.bl_label), None)
        self._job = self.start_job(context)
        progress_begin(context.window_manager)
        self._progress_open = True
        state.jobs[self._owner] = state.JobProgress(self.bl_label)

    def percent(self) -> int:
        """The job's progress in percent: its done of total steps."""
        job = self._job
        return int(100 * job.done / max(job.total, 1))

    def cancel_job(self, job) -> None:
        """Stop the job: nothing of it is written."""
        job.cancel()

    def start_modal(self, context) -> None:
        """Called once the job runs modally, before its first step (a worker thread starts)."""

    def progress(self, context) -> int:
        """Show the job's progress (the progress bar, and the panels); returns it in percent."""
        percent = self.percent()
        context.window_manager.progress_update(percent)
        running = state.jobs.get(self._owner)
        if running is not None and running.percent != percent:
            running.percent = percent
            _redraw_sidebars(context)
        return percent

    def _end(self, context) -> None:
        """Remove the modal timer and end the progress bar, whichever of them are running."""
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
            self._timer = None
        if self._progress_open:
            self._progress_open = False
            progress_end(context.window_manager)
        if state.jobs.pop(self._owner, None) is not None:
            _redraw_sidebars(context)

    def _fail(self, context, error: BaseException) -> set:
        """Every failure path: end the progress bar, cancel the job, report one line (a
        warning when the job was cancelled)."""
        self._end(context)
        job, self._job = self._job, None
        if job is not None:
            self.cancel_job(job)
        if isinstance(error, ComputationCancelled):
            self.report({"WARNING"}, self.CANCELLED_LINE)
            return {"CANCELLED"}
        line = common.one_line(self.failure_line(error))
        state.job_errors[(self._owner, self.bl_label)] = line
        return common.refuse(self, line)

    def _finish(self, context) -> set:
        self._end(context)
        result = self.finish_job(context)
        self._job = None
        return result

    def execute(self, context):
        try:
            self._begin(context)
            while not self.step_job(context, interactive=False):
                pass
            return self._finish(context)
        except Exception as error:
            return self._fail(context, error)

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        try:
            self._begin(context)
            self.start_modal(context)
        except Exception as error:
            return self._fail(context, error)
        window_manager = context.window_manager
        self._timer = window_manager.event_timer_add(TIMER_SECONDS, window=context.window)
        window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type == "ESC":
            self._end(context)
            job, self._job = self._job, None
            self.cancel_job(job)
            self.report({"WARNING"}, self.CANCELLED_LINE)
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            if self.step_job(context, interactive=True):
                return self._finish(context)
        except Exception as error:
            return self._fail(context, error)
        return {"RUNNING_MODAL"}
