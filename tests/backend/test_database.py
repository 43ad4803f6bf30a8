"""The lab's records on SQLite (the default) and on a real PostgreSQL, with the same assertions; and two web
replicas sharing one PostgreSQL: a student who joined on one is known on the other, their notebook too."""

from __future__ import annotations

import time
from collections.abc import Iterator

import httpx
import numpy as np
import pytest

from backend.lab.bookings import Bookings, OverlapError
from backend.lab.people import People
from backend.store.db import Database, translate
from backend.store.recordings import Storage
from backend.store.runs import RunStore
from tests.conftest import INSTRUCTOR, new_database, running_server, warm


@pytest.fixture(params=["sqlite", "postgresql"])
def db(request, tmp_path) -> Iterator[Database]:
    d = Database(tmp_path / "g.sqlite3") if request.param == "sqlite" else \
        Database(new_database(request.getfixturevalue("postgres")))
    yield d
    d.close()  # its pool closed here: one left to the collector can be collected on its own worker thread, whose
    #            __del__ then cannot join itself (an unraisable error blamed on whichever test is running)


def test_sqlite_statements_become_postgresql_ones():
    assert translate("SELECT * FROM t WHERE a = ? AND b LIKE '5%'") == "SELECT * FROM t WHERE a = %s AND b LIKE '5%%'"
    assert translate("CREATE TABLE t (id TEXT PRIMARY KEY, t_s REAL, raw BLOB)") == \
        "CREATE TABLE t (id TEXT PRIMARY KEY, t_s DOUBLE PRECISION, raw BYTEA)"
    assert translate("INSERT OR REPLACE INTO runs (id, a, b) VALUES (?, ?, ?)") == \
        "INSERT INTO runs (id, a, b) VALUES (%s, %s, %s) ON CONFLICT (id) DO UPDATE SET a = EXCLUDED.a, b = EXCLUDED.b"
    assert translate("INSERT OR IGNORE INTO r (id) VALUES (?)") == "INSERT INTO r (id) VALUES (%s) ON CONFLICT DO NOTHING"


def test_people_and_bookings(db):
    people = People(db, "the-owners-own-key-123")
    assert people.principal("Bearer the-owners-own-key-123").kind == "instructor"  # type: ignore[union-attr]
    code = people.new_class()
    token, sid = people.join(code, "Ada")  # type: ignore[misc]
    who = people.principal(f"Bearer {token}")
    assert who is not None and (who.kind, who.id, who.name) == ("student", sid, "Ada")
    assert people.name_of(f"student:{sid}") == "Ada" and people.join("NOPE", "x") is None
    assert People(db, "the-owners-own-key-123").classes() == [code]  # kept: a second People on the same records
    book = Bookings(db)
    b = book.add("board", who, 1000.0, 2000.0)
    with pytest.raises(OverlapError):
        book.add("board", who, 1999.0, 2500.0)
    book.add("board", who, 2000.0, 2500.0)  # touching is not overlapping
    assert [x.start for x in book.list("board", since=0.0)] == [1000.0, 2000.0] and book.list(since=0.0)[0].id == b.id
    assert book.get(b.id).start == 1000.0  # type: ignore[union-attr]


def test_runs_notebooks_and_calibrations(db):
    store = RunStore(db)
    nb = store.create_notebook("nb1", "Part (iii)", owner="student:s1")
    assert store.notebook("nb1")["owner"] == "student:s1" and nb["title"] == "Part (iii)"
    assert nb["discussion"] == {} and nb["failed_runs"] == "appendix"  # the report's details, defaults first
    store.update_notebook("nb1", {"section": "Tue 2 pm", "discussion": {"i": "ω_p fits"}})
    store.update_notebook("nb1", {"discussion": {"iii": "settles"}, "partners": [{"id": "s2", "name": "Bo"}]})
    got_nb = store.notebook("nb1")
    assert got_nb["section"] == "Tue 2 pm" and got_nb["discussion"] == {"i": "ω_p fits", "iii": "settles"}
    assert got_nb["partners"] == [{"id": "s2", "name": "Bo"}] and store.update_notebook("nope", {"section": ""}) is None
    run = {"id": "r1", "session_id": "s", "notebook_id": "nb1", "plan": "tap", "params": {"K": [1.0, 2.5]},
           "state": "running", "progress": 0.25, "t_start_s": 1.234567891, "t_stimulus_s": None, "t_end_s": None,
           "prediction": None, "result": None, "recording_id": None, "reason": None, "created_at": 1.5,
           "backend": "sim", "rig_params": None}
    store.save(run)
    store.save({**run, "state": "done", "progress": 1.0, "result": {"settling_s": 1.03}})  # the same run, again
    got = store.run("r1")
    assert got["state"] == "done" and got["result"] == {"settling_s": 1.03} and got["params"]["K"] == [1.0, 2.5]
    assert got["t_start_s"] == 1.234567891  # 8-byte floats on both
    store.save({**run, "id": "r2"})
    assert store.interrupt_unfinished("server stopped") == 1
    store.save_calibration("q2_usb:0", {"B_eq": 5.1})
    assert store.calibration("q2_usb:0")["fitted"] == {"B_eq": 5.1}  # type: ignore[index]


def test_settle_waits_for_what_was_handed_to_the_writer_before_it_not_for_an_empty_queue(db):
    # a recording that has just stopped is read whole once settle() returns, on a server that keeps recording
    import threading

    st = Storage(db, flush_s=0.05)
    go, real_write = threading.Event(), st._write
    st._write = lambda *a: go.wait(10) and real_write(*a)  # type: ignore[method-assign]  # the writer held
    stop = threading.Event()

    def another_session_records() -> None:  # the queue is never empty
        t = 0.0
        while not stop.is_set():
            st.put_samples("s2", np.array([[t, 0.0, 0.0, 0.0]]))
            t += 0.001
            time.sleep(0.002)

    busy = threading.Thread(target=another_session_records, daemon=True)
    try:
        st.start_recording("s1", {"id": "rec1", "label": "tap", "backend": "sim", "sample_rate_hz": 1000.0,
                                  "t_start_s": 0.0, "controller": {"type": "regulate"}})
        rows = np.column_stack([np.arange(2000) / 1000.0, np.zeros(2000), np.zeros(2000), np.ones(2000)])
        st.put_samples("s1", rows)
        st.stop_recording("rec1", 2.0)
        busy.start()
        assert st.settle(0.3) is False  # nothing written yet: settle says so when its time is up
        assert st.recording("rec1") is None
        go.set()
        assert st.settle(30.0) is True  # at once on a quiet machine; beside two CPU hogs PostgreSQL took over 5 s
        rec = st.recording("rec1")
        assert rec is not None and rec["complete"]
        assert st.recording_samples(rec).shape == (2000, 4)
        # a database that refuses the writer: settle returns at once, not after its time (the read then says 503)
        st._write = lambda *a: time.sleep(0.05) or False  # type: ignore[method-assign]
        st.put_samples("s1", rows)
        t0 = time.monotonic()
        assert st.settle(30.0) is False and time.monotonic() - t0 < 10.0
    finally:
        stop.set()
        go.set()
        busy.join(5)
        st.close()


def test_recordings_samples_and_gaps(db):
    st = Storage(db, flush_s=0.05)
    try:
        st.start_recording("s1", {"id": "rec1", "label": "tap", "backend": "sim", "sample_rate_hz": 1000.0,
                                  "t_start_s": 1.0, "controller": {"type": "regulate"}})
        rows = np.column_stack([1.0 + np.arange(100) / 1000.0, np.linspace(0, 0.1, 100), np.sin(np.arange(100)),
                                np.full(100, 0.5)])
        st.put_samples("s1", rows)
        st.mark_gap("s1", 1.05, 1.06)
        st.stop_recording("rec1", 1.1)
        assert st.settle(5.0)
        rec = st.recording("rec1")
        assert rec is not None and rec["complete"] and rec["controller"] == {"type": "regulate"}
        assert rec["gaps"] == [[pytest.approx(0.05, abs=1e-12), pytest.approx(0.06, abs=1e-12)]]
        got = st.recording_samples(rec)
        assert got.shape == (100, 4)
        np.testing.assert_array_equal(got[:, 1:], rows[:, 1:])  # the very floats, not rounded
        np.testing.assert_allclose(got[:, 0], rows[:, 0] - 1.0, atol=1e-12)
        assert [r["id"] for r in st.recordings("s1")] == ["rec1"]
    finally:
        st.close()


def test_two_replicas_on_one_postgresql_know_the_same_students_and_notebooks(postgres, tmp_path):
    url = new_database(postgres)
    with running_server(tmp_path / "a", database=url) as a, running_server(tmp_path / "b", database=url) as b:
        code = httpx.post(a + "/api/classes", headers=INSTRUCTOR).json()["code"]
        joined = httpx.post(b + "/api/auth/join", json={"code": code, "name": "Ada"})  # the class made on A
        assert joined.status_code in (200, 201), joined.text
        ada = {"Authorization": f"Bearer {joined.json()['token']}"}
        me = httpx.get(a + "/api/auth/me", headers=ada).json()  # the token made on B
        assert me["kind"] == "student" and me["name"] == "Ada"
        nb = httpx.post(b + "/api/notebooks", json={"title": "Ada's lab"}, headers=ada)
        assert nb.status_code == 201, nb.text
        nid = nb.json()["id"]
        assert httpx.get(a + f"/api/notebooks/{nid}", headers=ada).status_code == 200
        assert nid in [n["id"] for n in httpx.get(a + "/api/notebooks", headers=INSTRUCTOR).json()]
        # PostgreSQL refuses a NUL character in text (SQLite keeps it): a clear 422 before any store sees one
        # (schemathesis found GET /api/bookings?rig_id=%00 a 500 on PostgreSQL)
        for url, where in ((f"{a}/api/bookings?rig_id=%C2%90%00", ["query", "rig_id"]),
                           (f"{a}/api/notebooks/x%00y", ["path"]), (f"{b}/api/runs/%00", ["path"])):
            r = httpx.get(url, headers=ada)
            assert r.status_code == 422 and r.json()["detail"][0]["loc"] == where, (url, r.text)
        r = httpx.post(a + "/api/auth/join", json={"code": code, "name": "Bo\u0000b"})
        assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "name"], r.text
        assert "NUL" in r.json()["detail"][0]["msg"]
        bob = httpx.post(a + "/api/auth/join", json={"code": code, "name": "Bob"}).json()["token"]
        assert httpx.get(a + f"/api/notebooks/{nid}", headers={"Authorization": f"Bearer {bob}"}).status_code == 403


def test_two_replicas_starting_at_once_on_one_postgresql_make_one_instructor_key(postgres):
    import threading

    url = new_database(postgres)
    start, made = threading.Barrier(3), []
    dbs = [Database(url) for _ in range(4)]  # each replica's, and one to check with: closed after (see db above)

    def replica_starts(d: Database) -> None:
        start.wait()
        made.append(People(d).new_key)

    threads = [threading.Thread(target=replica_starts, args=(d,)) for d in dbs[:3]]
    try:
        for t in threads:
            t.start()
        for t in threads:
            t.join(30)
        keys = [k for k in made if k is not None]
        assert len(made) == 3 and len(keys) == 1, made  # one key made, printed once, by one replica
        assert People(dbs[3]).is_instructor(keys[0])
    finally:
        for d in dbs:
            d.close()


@pytest.mark.realtime
@pytest.mark.slow
def test_postgresql_stopped_20_s_mid_recording_then_started(tmp_path):
    """PostgreSQL stopped (``pg_ctl stop -m fast``) for 20 s while a 30 s recording is made and a run ends, then
    started: the recording keeps what its buffer held (4 s here) and marks the gap it had to drop; the run's
    last write is retried and its session takes the next run; during the outage a student's GET /api/auth/me
    is a 503 with Retry-After within 1 s, and what needs no database (health, the twin, its stream) goes on;
    afterwards a new recording on each replica is stored."""
    from tests.backend.lab_procs import Postgres, until
    from tests.backend.streams import Stream

    pg = Postgres()
    try:
        with running_server(tmp_path / "a", database=pg.url, storage_buffer_chunks=100) as a, \
                running_server(tmp_path / "b", database=pg.url) as b:
            warm(a, timeout_s=300)  # (on a loaded machine the kernels' first compile takes minutes)
            code = httpx.post(a + "/api/classes", headers=INSTRUCTOR, timeout=30).json()["code"]
            ada = {"Authorization": "Bearer " + httpx.post(a + "/api/auth/join", json={"code": code, "name": "Ada"},
                                                           timeout=30).json()["token"]}

            def twin(base: str) -> tuple[str, dict[str, str]]:
                s = httpx.post(base + "/api/sessions", json={"backend": "sim"}, timeout=90).json()
                return s["id"], {"Authorization": f"Bearer {s['operator_token']}"}

            def record(base: str, sid: str, op: dict[str, str], duration_s: float) -> str:
                r = httpx.post(base + f"/api/sessions/{sid}/commands", json={"type": "record", "duration_s": duration_s},
                               headers=op, timeout=10)
                assert r.status_code == 200, r.text
                return str(r.json()["session"]["recording"]["id"])

            sid, op = twin(a)
            watch = Stream(a, sid)
            run_sid, run_op = twin(a)
            try:
                until(lambda: len(watch.t) > 50, 10)
                rec = record(a, sid, op, 30.0)
                run = httpx.post(a + f"/api/sessions/{run_sid}/runs", headers=run_op, timeout=10,
                                 json={"plan": "free_swing", "alpha0_deg": 10, "duration_s": 6, "unattended": True})
                assert run.status_code == 202, run.text
                rid = run.json()["id"]
                time.sleep(2.0)
                pg.stop()
                stopped = time.monotonic()
                me_s, t_seen = [], watch.t[-1]
                while time.monotonic() - stopped < 20.0:
                    t0 = time.monotonic()
                    me = httpx.get(a + "/api/auth/me", headers=ada, timeout=10)
                    me_s.append(time.monotonic() - t0)
                    assert me.status_code == 503 and me.headers["retry-after"] == "1", me.text
                    assert httpx.get(a + "/api/health", timeout=5).status_code == 200
                    time.sleep(1.0)
                # every one within 1 s but for the slowest (on a machine at a load average of 30, one request
                # in twenty can wait 1.6 s for the CPU), and that one within 2 s
                assert sorted(me_s)[-2] < 1.0 and max(me_s) < 2.0, me_s
                assert watch.t[-1] > t_seen + 15.0  # the stream went on
                pg.start()
                outage_s = time.monotonic() - stopped
                # the recording ends 30 s after it began; its samples, and its gap, reach the database
                until(lambda: (httpx.get(a + f"/api/recordings/{rec}", headers=op, timeout=10).json()
                               .get("complete")), 30, step_s=0.5)
                time.sleep(1.0)
                got = httpx.get(a + f"/api/recordings/{rec}", headers=op, timeout=30).json()
                gap_s = sum(g1 - g0 for g0, g1 in got["gaps"])
                # what the 4 s buffer could not hold: the outage, less the buffer, plus at most the writer's
                # 2 s backoff and its reconnect
                assert 10.0 < gap_s < outage_s + 3.0, (got["gaps"], outage_s)
                kept_s = len(got["t_s"]) / got["sample_rate_hz"]
                assert abs(kept_s + gap_s - 30.0) < 1.5, (kept_s, gap_s)
                # the run that ended during the outage: stored after all, and its session free for the next
                until(lambda: httpx.get(a + f"/api/runs/{rid}", headers=run_op, timeout=10).json()["state"]
                      in ("done", "failed", "interrupted"), 30, step_s=0.5)
                nxt = httpx.post(a + f"/api/sessions/{run_sid}/runs", headers=run_op, timeout=10,
                                 json={"plan": "free_swing", "alpha0_deg": 10, "duration_s": 6, "unattended": True})
                assert nxt.status_code == 202, nxt.text
                # a new recording on each replica is stored
                for base, (s2, op2) in ((a, (sid, op)), (b, twin(b))):
                    new = record(base, s2, op2, 1.0)
                    until(lambda base=base, new=new, op2=op2: httpx.get(base + f"/api/recordings/{new}",
                                                                       headers=op2, timeout=10).json().get("complete"),
                          15, step_s=0.5)
                    samples = httpx.get(base + f"/api/recordings/{new}", headers=op2, timeout=10).json()["t_s"]
                    assert len(samples) > 500, len(samples)
            finally:
                watch.close()
    finally:
        pg.close()
