"""blender.jobs, the long jobs' worker thread / main-thread steps, progress and cancel behind a
modal operator (bpy in background).

Background bpy has no window: an operator's job runs blocking there.  The modal path is
driven here by hand: :func:`modal_operator` gives a plain object with an operator class's
methods (its execute, job_done, job_update, JobOperator's run_job / modal / cancel) that
does not run blocking, :class:`FakeContext` records what the window manager and the status
bar are told, and the timer's ticks are ``op.modal(ctx, Event('TIMER'))`` calls.
:class:`StepGate` holds a job's worker at a given step, so a test can cancel it exactly
there.  The operators' own modal tests (Track, Initialise, Automatic Start, Rehearse) use
these helpers from their test files.
"""
import threading
import time

import pytest

bpy = pytest.importorskip("bpy")


# ------------------------------------------------------------------ helpers (also used elsewhere)
class FakeWindowManager:
    def __init__(self):
        self.progress = []
        self.timers = []
        self.handlers = []

    def progress_begin(self, lo, hi):
        self.progress.append(("begin", lo, hi))

    def progress_update(self, value):
        self.progress.append(("update", value))

    def progress_end(self):
        self.progress.append(("end",))

    def event_timer_add(self, step, window=None):
        assert step > 0 and window is not None
        timer = object()
        self.timers.append(timer)
        return timer

    def event_timer_remove(self, timer):
        self.timers.remove(timer)

    def modal_handler_add(self, op):
        self.handlers.append(op)
        return True


class FakeWorkspace:
    def __init__(self):
        self.status = []

    def status_text_set(self, text):
        self.status.append(text)


class FakeContext:
    """What JobOperator and the operators use of a window's context."""

    def __init__(self, scene):
        self.scene = scene
        self.window = object()
        self.window_manager = FakeWindowManager()
        self.workspace = FakeWorkspace()
        self.screen = None
        self.mode = 'OBJECT'


class Event:
    def __init__(self, type, value='NOTHING'):
        self.type, self.value = type, value


ESC = Event('ESC', 'PRESS')
TIMER = Event('TIMER')


def modal_operator(cls, **props):
    """An object with the methods of operator class ``cls`` (a JobOperator) and ``props`` as
    its properties, whose jobs run modal (the timer ticked by hand); ``op.reports`` collects
    its reports."""
    from markerless_mocap.blender.jobs import JobOperator
    ns = {}
    for klass in reversed([k for k in cls.__mro__ if k.__module__ not in ("bpy_types", "builtins")
                           and not k.__module__.startswith("bpy")]):    # the mixins' methods too
        ns.update({k: v for k, v in vars(klass).items()
                   if (callable(v) or k in ("bl_label", "job_what")) and not k.startswith("__")
                   and not isinstance(v, (classmethod, staticmethod))})
    ns["job_cancel_events"] = cls.job_cancel_events
    ns["job_blocking"] = lambda self, context: False
    ns["report"] = lambda self, kind, msg: self.reports.append((set(kind), msg))
    op = type("Modal" + cls.__name__, (JobOperator,), ns)()
    op.reports = []
    op.__dict__.update(props)
    return op


def tick_until_done(op, ctx, timeout=600):
    """Tick ``op``'s modal handler until it ends; returns its last return value."""
    t0 = time.perf_counter()
    while True:
        ret = op.modal(ctx, TIMER)
        if ret != {'RUNNING_MODAL'}:
            return ret
        assert time.perf_counter() - t0 < timeout, "job did not end"
        time.sleep(0.01)


def assert_ended(ctx):
    """The modal operator cleaned up: no job registered, timer removed, progress ended,
    status bar text cleared."""
    from markerless_mocap.blender.jobs import active_job
    assert active_job() is None
    assert ctx.window_manager.timers == []
    assert ctx.window_manager.progress[0][0] == "begin" and ctx.window_manager.progress[-1] == ("end",)
    assert ctx.workspace.status[-1] is None


class StepGate:
    """Holds a thread job's worker in its ``n``-th :meth:`Job.step` call (before the cancel
    check) until :meth:`release`: the test then knows exactly where the work is."""

    def __init__(self, monkeypatch, n):
        from markerless_mocap.blender import jobs
        self.reached, self._go, self.calls, self.texts = threading.Event(), threading.Event(), 0, []
        original = jobs.Job.step

        def step(job, fraction=None, text=None):
            self.calls += 1
            self.texts.append(text)
            if self.calls == n:
                self.reached.set()
                assert self._go.wait(120)
            return original(job, fraction, text)
        monkeypatch.setattr(jobs.Job, "step", step)

    def wait(self):
        assert self.reached.wait(300), "the worker never reached the step"

    def release(self):
        self._go.set()


def scene_state(scene):
    """A comparable picture of what the operators could change: objects and their mocap
    custom properties, actions and their keys, the frame, the scene's mocap settings."""
    def props(idb):
        return {k: (list(v) if hasattr(v, "__len__") and not isinstance(v, str) else v)
                for k, v in idb.items() if k.startswith("mocap")}
    m = scene.mocap
    return {
        "objects": sorted((o.name, o.type, repr(props(o))) for o in bpy.data.objects),
        "actions": sorted((a.name, sum(len(fc.keyframe_points) for fc in _fcurves(a))) for a in bpy.data.actions),
        "scenes": sorted(s.name for s in bpy.data.scenes),
        "frame": scene.frame_current,
        "settings": (m.initialised, m.body_object.name if m.body_object else None, m.tracked_frames,
                     m.last_residual, m.lost_frames),
    }


def _fcurves(action):
    from markerless_mocap.blender.anim_export import action_fcurves
    return action_fcurves(action)


# ------------------------------------------------------------------ the jobs
def test_thread_job_reports_progress_returns_its_result_off_the_main_thread(addon):
    from markerless_mocap.blender.jobs import Job
    main = threading.current_thread()
    seen = []

    def work(job):
        seen.append(threading.current_thread() is not main)
        for i in range(4):
            job.step(i / 4, f"part {i}")
        return "result"
    job = Job(work, label="Test").start()
    job.wait(60)
    assert job.done and job.error is None and job.result == "result" and not job.cancelled
    assert seen == [True] and job.fraction == 0.75 and job.text == "part 3"
    assert job.status_text() == "Mocap: Test: part 3, 75% (ESC to stop)"


def test_cancel_stops_the_work_at_its_next_step_even_through_except_exception(addon, monkeypatch):
    from markerless_mocap.blender.jobs import Job
    gate = StepGate(monkeypatch, 2)
    after = []

    def work(job):
        job.step(0.0, "one")
        try:
            job.step(0.5, "two")          # the gate holds it here; cancelled meanwhile
        except Exception:                 # a careless handler does not swallow the cancel
            after.append("swallowed")
        after.append("went on")
        return "result"
    job = Job(work).start()
    gate.wait()
    job.cancel()
    gate.release()
    job.wait(60)
    assert job.done and job.cancelled and job.result is None and job.error is None and after == []


def test_a_failed_work_is_kept_with_its_traceback(addon):
    from markerless_mocap.blender.jobs import Job
    from markerless_mocap.core.errors import MocapInputError

    def work(job):
        raise MocapInputError("cam02 has no frame 7")
    job = Job(work).run_blocking()
    assert job.done and isinstance(job.error[0], MocapInputError) and "Traceback" in job.error[1]


def test_step_job_runs_one_step_per_tick_and_a_cancel_closes_it(addon):
    from markerless_mocap.blender.jobs import StepJob
    log = []

    def steps(job):
        try:
            for i in range(3):
                yield i / 3, f"step {i}"
                log.append(i)
            return "summary"
        finally:
            log.append("cleaned up")
    job = StepJob(steps, label="Steps").start()
    assert not job.tick() and (job.fraction, job.text) == (0.0, "step 0") and log == []
    assert not job.tick() and log == [0]
    job.cancel()
    assert job.tick() and job.done and job.result is None and log == [0, "cleaned up"]
    job = StepJob(steps).run_blocking()
    assert job.result == "summary" and job.error is None

    def failing(job):
        yield 0.0, "x"
        raise RuntimeError("render failed")
    job = StepJob(failing).run_blocking()     # a step that raises: kept as the error
    assert job.done and isinstance(job.error[0], RuntimeError) and job.result is None


# ------------------------------------------------------------------ the modal operator
class _Recorder:
    """A fake operator class: its job_done records what it was given."""
    job_cancel_events = frozenset({'ESC'})

    def execute(self, context):
        return self.run_job(context, self.make(self))

    def job_update(self, context, job):
        self.updates.append(job.fraction)

    def job_done(self, context, job):
        self.done_with = job
        return {'CANCELLED'} if job.cancelled or job.error else {'FINISHED'}


def _recorder(make):
    op = modal_operator(_Recorder, make=make, updates=[])
    return op


def test_modal_thread_job_ticks_passes_events_through_and_cleans_up(addon, scene, monkeypatch):
    from markerless_mocap.blender import jobs
    gate = StepGate(monkeypatch, 3)

    def work(job):
        for i in range(4):
            job.step(i / 4, f"part {i}")
        return 42
    op = _recorder(lambda op: jobs.Job(work, label="Test job", scene=scene))
    ctx = FakeContext(scene)
    assert op.execute(ctx) == {'RUNNING_MODAL'}
    assert jobs.active_job() is op._job and jobs.busy_message() == "Test job is running"
    assert ctx.window_manager.handlers == [op] and len(ctx.window_manager.timers) == 1
    assert not bpy.ops.mocap.track.poll()                   # one job at a time
    gate.wait()
    assert op.modal(ctx, Event('MOUSEMOVE')) == {'PASS_THROUGH'}     # the UI stays usable
    assert op.modal(ctx, TIMER) == {'RUNNING_MODAL'}
    assert ctx.workspace.status[-1].startswith("Mocap: Test job: part 1, 25%")
    gate.release()
    assert tick_until_done(op, ctx) == {'FINISHED'}
    assert op.done_with.result == 42 and op.updates[-1] == 0.75
    assert ("update", 75) in ctx.window_manager.progress
    assert_ended(ctx)
    assert jobs.job_scene(op.done_with, ctx) == scene
    scene.name = "renamed meanwhile"
    assert jobs.job_scene(op.done_with, ctx) == scene


def test_esc_cancels_the_modal_job_between_steps(addon, scene, monkeypatch):
    from markerless_mocap.blender import jobs
    gate = StepGate(monkeypatch, 2)
    after = []

    def work(job):
        job.step(0.0, "reading")
        job.step(0.5, "fitting")
        after.append("fitted")
        return 1
    op = _recorder(lambda op: jobs.Job(work, label="Fit"))
    ctx = FakeContext(scene)
    assert op.execute(ctx) == {'RUNNING_MODAL'}
    gate.wait()
    assert op.modal(ctx, ESC) == {'RUNNING_MODAL'}
    assert op._job.cancelled and any("Stopping fit" in m for _, m in op.reports)
    gate.release()
    assert tick_until_done(op, ctx) == {'CANCELLED'}
    assert op.done_with.cancelled and op.done_with.result is None and after == []
    assert_ended(ctx)


def test_blender_ending_the_modal_operator_stops_the_worker(addon, scene, monkeypatch):
    from markerless_mocap.blender import jobs
    gate = StepGate(monkeypatch, 1)
    op = _recorder(lambda op: jobs.Job(lambda job: job.step(0.0, "x") or 1))
    ctx = FakeContext(scene)
    assert op.execute(ctx) == {'RUNNING_MODAL'}
    gate.wait()
    threading.Timer(0.2, gate.release).start()
    op.cancel(ctx)                                # e.g. a file is loaded: nothing applied
    assert not op._job.thread.is_alive() and op._job.cancelled and op._job.result is None
    assert not hasattr(op, "done_with")
    assert_ended(ctx)


def test_a_failing_tick_still_ends_the_job(addon, scene):
    from markerless_mocap.blender import jobs
    op = _recorder(lambda op: jobs.Job(lambda job: 1))
    op.job_update = lambda context, job: 1 / 0          # a bug in the operator's update
    ctx = FakeContext(scene)
    assert op.execute(ctx) == {'RUNNING_MODAL'}
    op._job.wait(60)
    with pytest.raises(ZeroDivisionError):
        op.modal(ctx, TIMER)
    assert_ended(ctx)
    op.cancel(ctx)                                      # harmless afterwards
    assert ctx.window_manager.progress.count(("end",)) == 1


def test_modal_step_job_holds_input_between_steps(addon, scene):
    from markerless_mocap.blender import jobs
    log = []

    def steps(job):
        try:
            yield 0.0, "building"
            log.append("built")
            yield 0.5, "rendering"
            log.append("rendered")
        finally:
            log.append("removed")
    op = _recorder(lambda op: jobs.StepJob(steps, label="Render"))
    ctx = FakeContext(scene)
    assert op.execute(ctx) == {'RUNNING_MODAL'}
    assert op.modal(ctx, Event('LEFTMOUSE', 'PRESS')) == {'RUNNING_MODAL'}     # swallowed
    assert op.modal(ctx, TIMER) == {'RUNNING_MODAL'} and log == []
    assert op.modal(ctx, TIMER) == {'RUNNING_MODAL'} and log == ["built"]
    assert op.modal(ctx, ESC) == {'RUNNING_MODAL'}
    assert tick_until_done(op, ctx) == {'CANCELLED'} and log == ["built", "removed"]
    assert_ended(ctx)


def test_background_runs_the_job_blocking(addon, scene):
    from markerless_mocap.blender import jobs
    op = _recorder(lambda op: jobs.Job(lambda job: 7))
    op.job_blocking = lambda context: jobs.JobOperator.job_blocking(op, context)
    assert op.job_blocking(FakeContext(scene)) is True          # bpy.app.background
    assert op.execute(FakeContext(scene)) == {'FINISHED'} and op.done_with.result == 7
    assert jobs.active_job() is None


# ------------------------------------------------------------------ the panel and the Stop button
def test_main_panel_shows_the_running_job_and_its_stop_button(addon, scene, monkeypatch):
    from test_operators_footage import StubLayout
    from markerless_mocap.blender import jobs
    from markerless_mocap.panels import main as panels

    def draw():
        log = []
        panels.MOCAP_PT_main.draw(type("P", (), {"layout": StubLayout(log)})(), type("Ctx", (), {"scene": scene})())
        return log
    assert ("operator", "mocap.stop_job") not in draw()
    assert not bpy.ops.mocap.stop_job.poll()
    gate = StepGate(monkeypatch, 2)

    def work(job):
        job.step(0.0, "reading")
        job.step(0.5, "fitting")
        return 1
    op = _recorder(lambda op: jobs.Job(work, label="Initialise"))
    ctx = FakeContext(scene)
    assert op.execute(ctx) == {'RUNNING_MODAL'}
    gate.wait()
    op.modal(ctx, TIMER)
    log = draw()
    assert ("operator", "mocap.stop_job") in log and ("progress", "Initialise: reading") in log
    assert bpy.ops.mocap.stop_job() == {'FINISHED'}        # the Stop button cancels it
    assert op._job.cancelled
    gate.release()
    assert tick_until_done(op, ctx) == {'CANCELLED'}
    assert ("operator", "mocap.stop_job") not in draw()
    # a step job (its steps hold the UI) is stopped with Esc: no button that could not be clicked
    op = _recorder(lambda op: jobs.StepJob(lambda job: (s for s in [(0.0, "building"), (0.5, "rendering")]),
                                           label="Rehearse"))
    ctx = FakeContext(scene)
    assert op.execute(ctx) == {'RUNNING_MODAL'}
    op.modal(ctx, TIMER)
    log = draw()
    assert ("label", "Press Esc to stop") in log and ("operator", "mocap.stop_job") not in log
    assert ("progress", "Rehearse: building") in log
    assert tick_until_done(op, ctx) == {'FINISHED'}
    assert ("label", "Press Esc to stop") not in draw()
