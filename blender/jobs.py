"""Long jobs behind a modal operator: progress, cancel, and the result applied on the main thread.

A :class:`Job` is one run of a long step (Track, Initialise, Automatic Start, Rehearse).
The operator reads everything the job needs from the scene on the main thread, builds the
job, and hands it to :meth:`JobOperator.run_job`:

* under ``bpy.app.background`` (or without a window: no timers, no modal handlers) the job
  runs blocking, in the operator's own call;
* otherwise it starts, a window timer ticks the modal operator every :data:`TIMER_STEP_S`,
  each tick moves the job on (:meth:`Job.tick`) and shows its progress (window-manager
  progress, the status bar's text, redrawn panels), ESC (or the panel's Stop button,
  ``mocap.stop_job``) cancels it, and when it is done :meth:`JobOperator.job_done` applies
  the result to the scene and reports.

Two kinds of job:

* a **thread job** (``threaded`` True, :class:`Job` itself): :meth:`Job.work` runs on a
  worker thread and must never touch bpy data (bpy is not thread-safe): only numpy /
  OpenCV on what the main thread read.  It reports progress with :meth:`Job.step` (which
  raises :class:`Cancelled` once the job is cancelled, so the work stops at its next step
  boundary), can send items to the main thread with :meth:`Job.post` (handled by
  :meth:`Job.on_item` when the queue is drained), and its return value is ``job.result``.
  While it runs the UI stays usable (the modal operator passes events through).
* a **step job** (:class:`StepJob`, ``threaded`` False) for work that is bpy itself (a
  render): a generator run on the main thread, one step per timer tick, yielding
  ``(fraction, text)`` between steps.  Cancelling closes the generator at its next yield
  (its ``finally`` blocks clean up).  Its steps block the UI while they run, so the modal
  operator swallows input events in between (nothing may edit the data the steps hold)
  except ESC.

A cancelled or failed job leaves the scene as it was: nothing is applied before
``job_done``, which sees ``job.cancelled`` / ``job.error`` (a Track job keeps the frames
tracked so far: its ``job_done`` keys them).

One job runs at a time: :func:`active_job` is the running one (None when none), what the
polls refuse on and the panels draw a Stop button for.
"""
import queue
import threading
import time
import traceback

import bpy

from ..core.errors import MocapInputError

#: seconds between two ticks of a running job's modal operator
TIMER_STEP_S = 0.1

_ACTIVE = {"job": None}


def active_job():
    """The job of the running modal operator, or None."""
    return _ACTIVE["job"]


def busy_message():
    """The poll message while a job runs (``"Tracking is running"``), else None."""
    job = active_job()
    return None if job is None else f"{job.label} is running"


def poll_job_free(cls, context, ready=None, allow=(), need_settings=False):
    """The poll shared by the operators that must wait for a running job: False, with the
    reason as the poll message, while a job runs, when ``need_settings`` and the scene has
    no add-on settings, or when ``ready(scene) -> (ok, why)`` says not ok for a reason
    other than those in ``allow``."""
    busy = busy_message()
    if busy:
        cls.poll_message_set(busy)
        return False
    if need_settings and getattr(context.scene, "mocap", None) is None:
        cls.poll_message_set("Add-on settings missing")
        return False
    if ready is not None:
        ok, why = ready(context.scene)
        if not ok and why not in allow:
            cls.poll_message_set(why)
            return False
    return True


class Cancelled(BaseException):
    """Raised by :meth:`Job.step` in a cancelled job's work.  A BaseException (like
    KeyboardInterrupt), so an ``except Exception`` in the code it passes through does not
    swallow it."""


class Job:
    """A long job; subclass it and define :meth:`work` (worker thread, no bpy), or give
    ``work`` (a callable ``work(job)``).  ``label`` names it in the UI ("Tracking").
    ``scene``: the scene it was read from, kept by name and session id (:func:`job_scene`)."""

    threaded = True

    def __init__(self, work=None, label="Job", scene=None):
        self._work = work
        self.label = label
        self.scene_name, self.scene_uid = scene_key(scene)
        self._init_job()

    def _init_job(self):
        self.queue = queue.Queue()
        self.cancel_event = threading.Event()
        self.thread = None
        self.fraction = 0.0           #: progress in [0, 1]
        self.text = ""                #: what it is doing
        self.result = None            #: work's return value, once done
        self.error = None             #: (exception, traceback text) when the work failed
        self.done = False
        self.started = 0.0            #: time.perf_counter() when the work started

    # ------------------------------------------------------------------ worker side
    @property
    def cancelled(self):
        return self.cancel_event.is_set()

    def work(self):
        return self._work(self)

    def step(self, fraction=None, text=None):
        """Progress from the work (``fraction`` in [0, 1], ``text``); raises
        :class:`Cancelled` when the job was cancelled.  The work calls it at its step
        boundaries."""
        if fraction is not None:
            self.fraction = min(1.0, max(0.0, float(fraction)))
        if text is not None:
            self.text = str(text)
        if self.cancel_event.is_set():
            raise Cancelled()

    def progress(self, lo=0.0, hi=1.0):
        """A ``progress(fraction, text)`` callback for a core function (the contract of
        ``studio.take.make_take``'s ``progress``): its fraction mapped to ``lo..hi`` of the
        job, and :meth:`step` called (so it raises :class:`Cancelled` in a cancelled job)."""
        def callback(fraction, text=None):
            self.step(lo + (hi - lo) * min(1.0, max(0.0, float(fraction))), text)
        return callback

    def post(self, item):
        """Send ``item`` (a tuple) to the main thread: :meth:`on_item` handles it in :meth:`drain`."""
        self.queue.put(item)

    def run(self):
        """The worker body: :meth:`work`, then ``("result", value)`` or ``("error",
        exception, traceback text)`` (nothing for a cancelled job), then ``("done",)``."""
        self.started = time.perf_counter()
        try:
            self.queue.put(("result", self.work()))
        except Cancelled:
            pass
        except Exception as e:     # reported on the main thread
            self.queue.put(("error", e, traceback.format_exc()))
        finally:
            self.queue.put(("done",))

    # ------------------------------------------------------------------ main thread side
    def start(self):
        self.thread = threading.Thread(target=self.run, name=f"mocap-{self.label.lower()}", daemon=True)
        self.thread.start()
        return self

    def cancel(self):
        """Ask the work to stop at its next step boundary."""
        self.cancel_event.set()

    def on_item(self, item):
        """Handle an item :meth:`post`-ed by the work (main thread); returns how much news it
        was (drain's count).  Default: none expected."""
        raise ValueError(f"{type(self).__name__}: unexpected item {item[0]!r}")

    def drain(self):
        """Consume the queue (never blocks); returns the sum of :meth:`on_item`'s counts."""
        n = 0
        while True:
            try:
                item = self.queue.get_nowait()
            except queue.Empty:
                return n
            if item[0] == "result":
                self.result = item[1]
            elif item[0] == "error":
                self.error = (item[1], item[2])
            elif item[0] == "done":
                self.done = True
            else:
                n += self.on_item(item) or 0

    def tick(self):
        """One timer tick of the modal operator: take in the worker's news; True once done."""
        self.drain()
        return self.done

    def wait(self, timeout=None):
        """Wait for the worker to end (``timeout`` seconds at most), then drain."""
        if self.thread is not None:
            self.thread.join(timeout)
        self.drain()

    def run_blocking(self):
        """Run the whole job in the calling thread (background mode)."""
        self.run()
        self.drain()
        return self

    def finish(self):
        """After ``done``: the worker thread has ended."""
        if self.thread is not None:
            self.thread.join()

    def abort(self):
        """Cancel and wait for the work to stop (Blender ends the modal operator)."""
        self.cancel()
        self.finish()
        self.drain()

    def status_text(self):
        """The status bar's line while it runs."""
        text = f"Mocap: {self.label}"
        if self.text:
            text += f": {self.text}"
        return text + f", {100 * self.fraction:.0f}% (ESC to stop)"


class StepJob(Job):
    """A job whose work is bpy: ``steps(job)`` is a generator run on the main thread, one
    step per :meth:`tick`, yielding ``(fraction, text)`` between steps; its return value is
    ``job.result``.  Cancelling closes it at its next yield."""

    threaded = False

    def __init__(self, steps, label="Job", scene=None):
        super().__init__(None, label, scene)
        self._steps = steps
        self._gen = None

    def start(self):
        self.started = time.perf_counter()
        self._gen = self._steps(self)
        return self

    def _close(self):
        if self._gen is not None:
            self._gen.close()       # GeneratorExit at the yield: its finally blocks run
            self._gen = None

    def tick(self):
        """Run one step (main thread); True once done (finished, failed or cancelled)."""
        if self.done:
            return True
        if self._gen is None:
            self.start()
        if self.cancelled:
            self._close()
            self.done = True
            return True
        try:
            fraction, text = next(self._gen)
            self.fraction, self.text = min(1.0, max(0.0, float(fraction))), str(text)
        except StopIteration as stop:
            self.result, self.done, self._gen = stop.value, True, None
        except Exception as e:
            self.error, self.done, self._gen = (e, traceback.format_exc()), True, None
        return self.done

    def run_blocking(self):
        self.start()
        while not self.tick():
            pass
        return self

    def finish(self):
        pass

    def abort(self):
        self.cancel()
        self._close()
        self.done = True


def scene_key(scene):
    """``(name, session_uid)`` of ``scene`` (``("", None)`` for None): what a job keeps of
    it, no bpy reference (the data may be reallocated while the job runs)."""
    if scene is None:
        return "", None
    return scene.name, getattr(scene, "session_uid", None)


def job_scene(job, context):
    """The scene ``job`` was read from (the user may have switched scenes, or renamed this
    one, while it ran), else ``context.scene`` for a job read from none; None when that
    scene was deleted."""
    if job.scene_uid is not None:
        return next((s for s in bpy.data.scenes if s.session_uid == job.scene_uid), None)
    if not job.scene_name:
        return context.scene
    return bpy.data.scenes.get(job.scene_name)


def tag_redraw(context):
    for area in context.screen.areas if getattr(context, "screen", None) else ():
        area.tag_redraw()


def _status(context, text):
    workspace = getattr(context, "workspace", None)
    if workspace is not None:
        workspace.status_text_set(text)


class JobOperator:
    """Mixin for an operator that runs a :class:`Job` (``class MOCAP_OT_x(JobOperator,
    bpy.types.Operator)``).  ``execute`` reads the UI state, builds the job and returns
    ``self.run_job(context, job)``; the operator defines :meth:`job_done` (apply the result
    on the main thread and report) and optionally :meth:`job_update` (each tick with news)."""

    #: the events that cancel the running job
    job_cancel_events = frozenset({'ESC'})
    _job = None
    _timer = None

    def job_blocking(self, context):
        """Whether the job runs blocking: background mode, or no window to tick in."""
        return bool(bpy.app.background) or getattr(context, "window", None) is None

    def run_job(self, context, job):
        """Run ``job``: blocking (then :meth:`job_done`), or start it modal."""
        if self.job_blocking(context):
            job.run_blocking()
            return self.job_done(context, job)
        if active_job() is not None:
            self.report({'ERROR'}, busy_message() + ": stop it first")
            return {'CANCELLED'}
        self._job = job
        _ACTIVE["job"] = job
        wm = context.window_manager
        wm.progress_begin(0, 100)
        job.start()
        self._timer = wm.event_timer_add(TIMER_STEP_S, window=context.window)
        wm.modal_handler_add(self)
        self._shown = None
        _status(context, job.status_text())
        tag_redraw(context)
        return {'RUNNING_MODAL'}

    def start_job(self, context, make):
        """``execute``'s usual body: ``make()`` builds the job (a MocapInputError is reported
        on the operator and cancels), then :meth:`run_job`."""
        try:
            job = make()
        except MocapInputError as e:      # FootageError is one
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        return self.run_job(context, job)

    def job_ended_badly(self, job, what, stopped=None):
        """``job_done``'s usual start: a cancelled job reported as stopped (``stopped``: the
        message, default "<what> stopped: nothing changed"), a failed one by
        :func:`report_job_error`; returns ``{'CANCELLED'}`` then, else None."""
        if job.cancelled:
            self.report({'INFO'}, stopped or f"{what} stopped: nothing changed")
            return {'CANCELLED'}
        if job.error is not None:
            report_job_error(self, job, what)
            return {'CANCELLED'}
        return None

    def job_update(self, context, job):
        """Each tick that brought news (main thread): e.g. counters the panel shows."""

    def job_done(self, context, job):
        """The job ended (finished, failed or cancelled; main thread): apply and report.
        Returns ``{'FINISHED'}`` or ``{'CANCELLED'}``."""
        raise NotImplementedError

    def modal(self, context, event):
        try:
            return self._job_modal(context, event)
        except BaseException:
            # a failing tick ends the modal operator without its cancel(): stop the job and
            # unregister it, or every poll would refuse until Blender restarts
            self._job.abort()
            self._end_job(context)
            raise

    def _job_modal(self, context, event):
        job = self._job
        if event.type in self.job_cancel_events and event.value == 'PRESS':
            if not job.cancelled:
                job.cancel()
                self.report({'INFO'}, f"Stopping {job.label.lower()} after the current step...")
            return {'RUNNING_MODAL'}
        if event.type != 'TIMER':
            # a thread job leaves the UI usable; between a step job's steps nothing may
            # edit the data they hold
            return {'PASS_THROUGH'} if job.threaded else {'RUNNING_MODAL'}
        done = job.tick()
        shown = (job.fraction, job.text)
        if shown != self._shown:
            self._shown = shown
            self.job_update(context, job)
            context.window_manager.progress_update(int(round(100 * job.fraction)))
            _status(context, job.status_text())
            tag_redraw(context)
        if not done:
            return {'RUNNING_MODAL'}
        job.finish()
        self._end_job(context)
        return self.job_done(context, job)

    def _end_job(self, context):
        if self._timer is None:
            return                      # ended already (or never started modal)
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        self._timer = None
        wm.progress_end()
        if _ACTIVE["job"] is self._job:
            _ACTIVE["job"] = None
        _status(context, None)
        tag_redraw(context)

    def cancel(self, context):
        # Blender ends the modal operator (e.g. a file is loaded): stop the job, apply nothing.
        if self._job is not None:
            self._job.abort()
        self._end_job(context)


def report_job_error(op, job, what):
    """Report a failed job on ``op``: a MocapInputError's message as it is (it names the
    file / camera / frame), anything else as ``"<what> failed: ..."`` with its traceback on
    the console."""
    exc, tb = job.error
    if isinstance(exc, MocapInputError):
        op.report({'ERROR'}, str(exc))
    else:
        print(tb)
        op.report({'ERROR'}, f"{what} failed: {type(exc).__name__}: {exc}")
