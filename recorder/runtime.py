"""Recorder process shell: Zenoh subscriptions in, one Rerun recording out."""

from __future__ import annotations

import json
import logging
import threading
import time
from datetime import timedelta

import numpy as np

from swarmcore.batchcodec import decode_frame
from swarmcore.codec import RecordingReport, decode_event, decode_progress, decode_summary, encode_recording, run_tag
from swarmcore.keys import Keys
from swarmcore.liveliness import Presence
from swarmcore.process import fetch_spec, lower_priority
from swarmcore.rejects import RejectCounter
from swarmcore.seal import Seal
from swarmcore.specs import RecorderSpec
from swarmcore.transport import Transport, direct, open_session

log = logging.getLogger(__name__)
NICENESS = 10  # [nice] once joined; per process group (see swarmcore.process.lower_priority)
FLUSH_PERIOD_S = 0.5  # [s] how often received frames are written (at once when the run's end shows)
VIEWER_FLUSH_TIMEOUT_S = 10.0  # [s] at the end, for a live viewer to take the rest (the file does not wait)
DRAIN_TIMEOUT_S = 5.0  # [s] after the summary, with the plant gone, how long to wait for frames still in flight
RESEND_CHUNK = 500  # frames asked of the plant per query (its limit)
RESEND_TIMEOUT_S = 60.0  # [s] one re-send query; a starved plant may be slow, and a gap is asked again
REPORT_REPEAT_S = 1.0  # [s] the report is put again this often until the orchestrator says it has it
REPORT_WAIT_S = 60.0  # [s] longest wait for that word (the recording is closed already)


def spans(ticks: list[int], *, limit: int) -> list[tuple[int, int]]:
    """Sorted ticks as (first, last) runs of consecutive ticks, none longer than ``limit``."""
    out: list[tuple[int, int]] = []
    for k in sorted(ticks):
        if out and k == out[-1][1] + 1 and k - out[-1][0] < limit:
            out[-1] = (out[-1][0], k)
        else:
            out.append((k, k))
    return out


def sinks_for(spec: RecorderSpec) -> tuple[list, str | None]:
    """The file, and the live viewer if there is one: a viewer that is gone costs the live view only.

    Also the URL streamed to, None if none: nothing listening at the viewer's address when the recorder
    starts, the run is recorded to the file only, with a warning (Rerun's gRPC sink to nobody held the
    recorder's start for 5 s, and so tick 0, and its close for 5 s more)."""
    import rerun as rr

    from orchestrator.viewer import nothing_listens_at

    sinks = [rr.FileSink(spec.path)]
    if spec.viewer_url is not None and nothing_listens_at(spec.viewer_url):
        log.warning("recorder: the live viewer at %s did not take the whole run (nothing listens there at the "
                    "start); recording to the file only", spec.viewer_url)
        return sinks, None
    if spec.viewer_url is not None:
        sinks.append(rr.GrpcSink(spec.viewer_url))
    return sinks, spec.viewer_url


def open_recording(spec: RecorderSpec, *, scenario):
    """The run's Rerun recording with its sinks (:func:`sinks_for`) and its static part written.

    Returns
    -------
    (the ``rerun.RecordingStream``, its :class:`recorder.writer.RunWriter`, the live viewer's URL or None)
    """
    import rerun as rr

    from recorder.layout import default_blueprint
    from recorder.writer import RunWriter

    rec = rr.RecordingStream(spec.application_id, recording_id=spec.recording_id,
                             batcher_config=rr.ChunkBatcherConfig(flush_tick=timedelta(seconds=1.0)))
    writer = RunWriter(rec=rec, scenario=scenario)
    sinks, viewer_url = sinks_for(spec)
    rec.set_sinks(*sinks, default_blueprint=default_blueprint(bounds=writer.world_bounds()))
    writer.write_static(spec.scenario_toml, name=spec.recording_name or None)
    return rec, writer, viewer_url


def close_recording(rec, *, viewer_url: str | None) -> None:
    """Flush every sink and close them; an unreachable viewer is a warning, the file is complete anyway.

    A live viewer gets up to VIEWER_FLUSH_TIMEOUT_S to take the rest, unless nothing listens at its
    address at the end: then nobody can, and the file is closed without that wait (a ``--viewer connect``
    run to no viewer ended 10 s later for it). Rerun's gRPC client still tries once more as it closes
    (up to 5 s, its own fixed time)."""
    from orchestrator.viewer import nothing_listens_at

    if viewer_url is not None and nothing_listens_at(viewer_url):
        log.warning("recorder: the live viewer at %s did not take the whole run (nothing listens there at the "
                    "end); the file is complete", viewer_url)
        rec.flush(timeout_sec=0.0)  # started, not waited for: disconnect() below waits for the file
    else:
        try:
            rec.flush(timeout_sec=VIEWER_FLUSH_TIMEOUT_S)
        except RuntimeError as exc:  # raised for the gRPC sink only; the file sink is flushed before it
            log.warning("recorder: the live viewer at %s did not take the whole run (%s); the file is complete",
                        viewer_url, str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    rec.disconnect()


def deliver_report(session, *, keys: Keys, report: RecordingReport, ticks: int, seal: Seal, taken: threading.Event,
                   stop: threading.Event) -> bool:
    """Put the report until the orchestrator's ``report-taken`` token shows (``taken``); True if it did.

    One put is lost if this recorder's link to the orchestrator is down at that moment (a starved
    recorder misses its lease, and its links come back a moment later, or many seconds later behind
    a connection flood), so the report goes again every ``REPORT_REPEAT_S`` for up to ``REPORT_WAIT_S``.
    The orchestrator out of sight meanwhile is no reason to stop: that is what a lapsed link looks
    like too (giving up on it lost the report of a completed run). An orchestrator that is gone for
    good stops this recorder (SIGTERM, also as its parent's death signal): after ``stop``, one put
    and no wait.
    """
    deadline = time.monotonic() + REPORT_WAIT_S
    while True:
        session.put(keys.recording(), encode_recording(report, ticks=ticks, seal=seal, key=keys.recording()))
        if stop.is_set():
            return taken.is_set()
        if taken.wait(REPORT_REPEAT_S):  # the event is the synchronization; the timeout repeats the put
            return True
        if time.monotonic() >= deadline:
            return False


def run_recorder(*, run: str, transport: Transport, stop: threading.Event, seal: Seal,
                 spec_timeout_s: float = 30.0) -> int:
    """Record the run until its summary arrives (or ``stop``); returns 0 if no tick is missing."""
    import zenoh

    keys, tag = Keys(run), run_tag(run)
    presence = Presence(keys)
    lock = threading.Lock()
    frames: list[bytes] = []
    events: list[dict] = []
    summary: list[str] = []
    wake = threading.Event()  # the run's end shows (the summary, the plant's last tick): look now, not later
    with open_session(transport) as session:
        watcher = presence.subscribe(session)
        spec = fetch_spec(session, key=keys.config("recorder"), presence=presence, parse=RecorderSpec.from_json,
                          seal=seal, timeout_s=spec_timeout_s, stop=stop)
        scenario = spec.model()
        rejects = RejectCounter(log, where="recorder")

        def on_frame(sample) -> None:
            with lock:
                frames.append(sample.payload.to_bytes())

        def on_event(sample) -> None:
            event = rejects.decoded(decode_event, sample.payload.to_bytes(), what="event", sender="eventlog",
                                    robots=scenario.swarm.robots, ticks=scenario.swarm.ticks, seal=seal,
                                    key=keys.eventlog())
            if event is not None:
                with lock:
                    events.append(event)

        def on_summary(sample) -> None:
            doc = rejects.decoded(decode_summary, sample.payload.to_bytes(), what="summary", sender="summary",
                                  robots=scenario.swarm.robots, ticks=scenario.swarm.ticks, seal=seal,
                                  key=keys.summary())
            if doc is not None:
                with lock:
                    summary.append(doc)
                wake.set()

        sent: list[int] = [-1]  # the plant's progress: ticks below it are complete, their frames sent

        def on_progress(sample) -> None:
            progress = rejects.decoded(decode_progress, sample.payload.to_bytes(), what="progress", sender="progress",
                                       ticks=scenario.swarm.ticks, seal=seal, key=keys.progress())
            if progress is not None:
                sent[0] = max(sent[0], progress.tick)
                if sent[0] == scenario.swarm.ticks:  # every frame is out: the plant waits for `recorded`
                    wake.set()

        taken = threading.Event()  # the orchestrator has this recorder's report

        def on_taken(sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                taken.set()

        subs = [session.liveliness().declare_subscriber(keys.report_taken(), on_taken, history=True),
                session.declare_subscriber(keys.frame(), direct(on_frame)),
                session.declare_subscriber(keys.progress(), on_progress),
                session.declare_subscriber(keys.eventlog(), on_event),
                session.declare_subscriber(keys.summary(), on_summary)]
        alive = session.liveliness().declare_token(keys.alive("recorder"))
        # joined: tick 0 waits for this token, not for the recording, which is opened only now (the frames
        # wait in `frames` meanwhile; drain() writes them after the static part). Importing Rerun and opening
        # its sinks took about half a second, which every run's tick 0 waited for when it came first
        # (docs/testing.md, "Suite time"); still at the start's priority, or a busy run's end would wait for it
        rec, writer, viewer_url = open_recording(spec, scenario=scenario)
        # from now on off the critical path, let the plant and agents run first
        lower_priority(NICENESS)

        def drain() -> None:
            with lock:
                batch, new_events = frames[:], events[:]
                frames.clear()
                events.clear()
            decoded = [rejects.decoded(decode_frame, data, robots=scenario.swarm.robots, tag=tag) for data in batch]
            writer.write_frames([f for f in decoded if f is not None])
            for event in new_events:
                writer.write_event(event)

        resent: set[int] = set()  # ticks missing from the stream, recorded from the plant's re-sent frames

        def ask_again(ticks: list[int]) -> None:
            """Frames the plant sent while this recorder was not there (a restart), or lost: ask for them."""
            for first, last in spans(ticks, limit=RESEND_CHUNK):
                log.info("recorder: asking the plant again for ticks %d-%d", first, last)
                for reply in session.get(f"{keys.resend()}?from={first};to={last}", timeout=RESEND_TIMEOUT_S,
                                         consolidation=zenoh.ConsolidationMode.NONE):
                    if reply.ok is not None:
                        on_frame(reply.ok)
                    if stop.is_set():
                        return
                drain()
                resent.update(k for k in range(first, last + 1) if writer.seen[k])  # every k was missing

        frame_at = time.monotonic()  # when a new tick last came in
        recorded = None  # token: every frame is in, the plant may close (its last frames were in flight)
        while not stop.is_set():
            wake.wait(FLUSH_PERIOD_S)  # the event is the synchronization; the timeout writes frames meanwhile
            wake.clear()  # before looking: a wake-up from now on is a next round
            before = int(writer.seen.sum())
            drain()
            if int(writer.seen.sum()) > before:
                frame_at = time.monotonic()
            missing = writer.ticks_missing()
            plant_here = presence.has(("plant", None))
            newest = int(np.flatnonzero(writer.seen)[-1]) if writer.seen.any() else -1
            # in-order delivery: a tick below the newest frame is lost; one the plant's progress passed
            # long ago (a second of progress reports) should be in by now, and once the plant reports
            # the last tick K (it repeats that until this recorder has every frame) all of 0..K are out
            passed = scenario.swarm.ticks + 1 if sent[0] == scenario.swarm.ticks else sent[0] - 1
            complete = max(newest, passed if time.monotonic() - frame_at > 2.0 else -1)
            gaps = [k for k in missing if k < complete or (summary and sent[0] >= 0)]
            if gaps and plant_here:
                ask_again(gaps)
                missing = writer.ticks_missing()
            if recorded is None and not missing:
                recorded = session.liveliness().declare_token(keys.recorded())
            if summary and (not missing or (not plant_here and time.monotonic() - frame_at > DRAIN_TIMEOUT_S)):
                break
        drain()
        if summary:
            writer.write_summary(json.dumps(summary[-1]))
            for event in summary[-1].get("events", []):  # events from before the recorder subscribed
                writer.write_event(event)  # (launch, early joins) are in the summary
        missing = writer.ticks_missing()
        report = RecordingReport(missing=tuple(missing), path=spec.path, resent=tuple(sorted(resent)))
        if not deliver_report(session, keys=keys, report=report, ticks=scenario.swarm.ticks, seal=seal, taken=taken,
                              stop=stop) and not stop.is_set():
            log.warning("recorder: the orchestrator did not confirm this recorder's report")
        for handle in [alive, recorded, *subs, watcher]:
            if handle is not None:
                handle.undeclare()
        close_recording(rec, viewer_url=viewer_url)
    rejects.flush()
    if missing:
        log.warning("recorder: %d ticks never arrived (first: %s)", len(missing), missing[:5])
    else:
        log.info("recorder: all %d ticks recorded in %s (%d of them re-sent by the plant)", scenario.swarm.ticks + 1,
                 spec.path, len(report.resent))
    return 0 if not missing or stop.is_set() else 1
