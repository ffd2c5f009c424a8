"""`LabelStore`: round trips, WAL, concurrent and killed writers, label validation, query order."""
from __future__ import annotations

import io
import multiprocessing as mp
import sqlite3
from pathlib import Path
import pytest
import torch
from tensordict import TensorDict

from navidiff import keys
from navidiff.rlhf.label_store import LabelStore
from navidiff.rlhf.segments import ABSORBING

pytestmark = pytest.mark.usefixtures("one_thread")


def segments(s: int = 3, h: int = 4, n: int = 2) -> TensorDict:
    g = torch.Generator().manual_seed(0)
    return TensorDict(
        {
            keys.ROBOT_STATE: torch.randn(s, h, 9, generator=g),
            keys.AGENTS: torch.randn(s, h, n, 5, generator=g),
            keys.AGENT_MASK: torch.rand(s, h, n, generator=g) > 0.3,
            keys.AGENT_IS_STATIC: torch.zeros(s, h, n, dtype=torch.bool),
            keys.PREFERENCE: torch.rand(s, h, 3, generator=g),
            keys.ACTION: torch.randn(s, h, 2, generator=g),
            keys.REWARD: torch.randn(s, h, generator=g),
            keys.EVENT: torch.randint(4, (s, h), generator=g),
            ABSORBING: torch.arange(h).expand(s, h) >= h - 1,
        },
        batch_size=[s, h],
    )


def test_segment_round_trip(tmp_path: Path) -> None:
    td = segments()
    with LabelStore(tmp_path / "l.db") as store:
        ids = store.add_segments(td[:2], ids=["a", "b"], meta={"run": "r1"})
        ids += store.add_segments(td[2:])
        assert ids[:2] == ["a", "b"] and len(ids[2]) == 32
        assert (store.segment("b") == td[1]).all()
        back = store.segments(ids[::-1])
        assert back.batch_size == (3, 4) and (back == td.flip(0)).all()
        assert back[keys.EVENT].dtype == torch.int64 and back[ABSORBING].dtype == torch.bool
        meta = store.segment_meta("a")
        assert meta["run"] == "r1" and meta["length"] == 4 and meta["absorbing"] == 1
        assert meta["env_return"] == pytest.approx(float(td[0][keys.REWARD].sum()))
        assert store.segment_ids() == ids
        with pytest.raises(KeyError, match="nope"):
            store.segment("nope")
    blob = sqlite3.connect(tmp_path / "l.db").execute("SELECT data FROM segments WHERE id='a'").fetchone()[0]
    raw = torch.load(io.BytesIO(blob), weights_only=True)
    torch.testing.assert_close(raw[keys.AGENTS], td[0][keys.AGENTS])


def test_wal_mode_is_active(tmp_path: Path) -> None:
    with LabelStore(tmp_path / "l.db") as store:
        assert store.journal_mode() == "wal"
    # WAL is a property of the file: a plain connection sees it too.
    assert sqlite3.connect(tmp_path / "l.db").execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_label_round_trip_pairs_and_counts(tmp_path: Path) -> None:
    with LabelStore(tmp_path / "l.db") as store:
        q = store.add_query("a", "b")
        store.add_label("a", "b", 1.0, "oracle", query_id=q)
        store.add_label("c", "d", 0, "alice")
        store.add_label("e", "f", None, "alice", skipped=True)
        store.add_label("g", "h", 0.5, "bob")
        rows = store.labels()
        assert [(r["left"], r["right"], r["pref"], r["teacher"]) for r in rows] == [
            ("a", "b", 1.0, "oracle"), ("c", "d", 0.0, "alice"), ("g", "h", 0.5, "bob")
        ]
        assert rows[0]["query_id"] == q and rows[1]["query_id"] is None and not rows[0]["skipped"]
        everything = store.labels(include_skipped=True)
        assert len(everything) == 4 and everything[2]["skipped"] and everything[2]["pref"] is None
        left, right, prefs = store.pairs()
        assert left == ["a", "c", "g"] and right == ["b", "d", "h"]
        torch.testing.assert_close(prefs, torch.tensor([1.0, 0.0, 0.5]))
        assert store.counts() == dict(segments=0, queries=1, labels=3, skipped=1, unanswered=0)


@pytest.mark.parametrize("bad", [0.3, 2, -1.0, float("nan"), None, "left"])
def test_bad_pref_raises_naming_the_value(tmp_path: Path, bad: object) -> None:
    with LabelStore(tmp_path / "l.db") as store:
        with pytest.raises(ValueError, match=rf"pref={bad!r}.*allowed values are 0.0 .*0.5 .*1.0"):
            store.add_label("a", "b", bad, "alice")
        # a batch with one bad row writes nothing
        with pytest.raises(ValueError):
            store.add_labels([dict(left="a", right="b", pref=p, teacher="t") for p in (1.0, bad)])
        assert store.counts()["labels"] == 0


def test_next_query_is_the_oldest_unanswered(tmp_path: Path) -> None:
    with LabelStore(tmp_path / "l.db") as store:
        assert store.next_query() is None
        q1, q2, q3 = (store.add_query(f"l{i}", f"r{i}", method="uniform") for i in range(3))
        store.add_label("l1", "r1", 0.0, "alice", query_id=q2)
        nq = store.next_query()
        assert nq["id"] == q1 and nq["left"] == "l0" and nq["right"] == "r0" and nq["method"] == "uniform"
        store.add_label("l0", "r0", 1.0, "alice", query_id=q1)
        assert store.next_query()["id"] == q3
        assert store.next_query(annotator="bob")["id"] == q1  # bob has answered nothing yet
        store.add_label("l2", "r2", None, "alice", query_id=q3, skipped=True)  # a skip answers too
        assert store.next_query() is None and store.counts()["unanswered"] == 0


# --- other processes -----------------------------------------------------------------------------
# Spawned children run these snippets with ``exec``: they import only the store (no torch), so they
# start in a fraction of a second.
WRITE_LABELS = """
from navidiff.rlhf.label_store import LabelStore
with LabelStore(path) as store:
    go.wait(60)  # both writers start together, so their transactions contend
    for i in range(n):
        store.add_label(f"{tag}{i}", f"{tag}{i}r", float(i % 2), tag)
"""

WRITE_THEN_HANG = """
from navidiff.rlhf.label_store import LabelStore
store = LabelStore(path)
for i in range(committed):
    store.add_label(f"ok{i}", f"ok{i}r", 0.5, "writer")

def rows():
    for i in range(25):
        yield dict(left=f"lost{i}", right="x", pref=1.0, teacher="writer")
    started.set()  # 25 rows inserted but not committed: the parent kills us now
    time.sleep(600)
    yield dict(left="never", right="x", pref=1.0, teacher="writer")

store.add_labels(rows())
"""


def test_absorbing_key_matches_segments() -> None:
    from navidiff.rlhf import label_store, segments

    assert label_store.ABSORBING == segments.ABSORBING


def test_concurrent_writers_in_two_processes(tmp_path: Path) -> None:
    path = str(tmp_path / "l.db")
    LabelStore(path).close()
    ctx = mp.get_context("spawn")
    go = ctx.Event()
    procs = [
        ctx.Process(target=exec, args=(WRITE_LABELS, dict(path=path, tag=tag, n=50, go=go))) for tag in ("p", "q")
    ]
    for p in procs:
        p.start()
    go.set()
    for p in procs:
        p.join(60)
    assert [p.exitcode for p in procs] == [0, 0]
    with LabelStore(path) as store:
        rows = store.labels()
        assert len(rows) == 100 and len({r["id"] for r in rows}) == 100
        for tag in ("p", "q"):
            mine = [r for r in rows if r["teacher"] == tag]
            assert [r["left"] for r in mine] == [f"{tag}{i}" for i in range(50)]
            assert [r["pref"] for r in mine] == [float(i % 2) for i in range(50)]


def test_killed_writer_leaves_only_committed_rows(tmp_path: Path) -> None:
    path = str(tmp_path / "l.db")
    LabelStore(path).close()
    ctx = mp.get_context("spawn")
    started = ctx.Event()
    proc = ctx.Process(target=exec, args=(WRITE_THEN_HANG, dict(path=path, committed=10, started=started)))
    proc.start()
    assert started.wait(60), "the writer never reached its open transaction"
    proc.kill()  # SIGKILL while it holds the write lock with 25 uncommitted rows
    proc.join(10)
    assert proc.exitcode == -9
    with LabelStore(path, busy_timeout_ms=5_000) as store:
        assert store._read("PRAGMA integrity_check")[0][0] == "ok"
        rows = store.labels()
        assert [r["left"] for r in rows] == [f"ok{i}" for i in range(10)]
        assert all(r["pref"] == 0.5 and r["right"] == r["left"] + "r" and r["teacher"] == "writer" for r in rows)
        store.add_label("after", "kill", 0.0, "parent")  # the dead writer's lock is gone
        assert store.counts()["labels"] == 11


def test_a_stored_segment_holds_only_its_own_steps(tmp_path: Path) -> None:
    """Rows of a (S, H) batch are views; each blob must hold its own segment, not the batch's storage
    (it held all S until 2026-12-21: 1.16 MB a row for the default 200-segment rounds)."""
    many = segments(s=200, h=20, n=11)
    one = sum(v.numel() * v.element_size() for v in many[0].values(True, True))
    with LabelStore(tmp_path / "l.db") as store:
        store.add_segments(many)
    sizes = [len(b) for (b,) in sqlite3.connect(tmp_path / "l.db").execute("SELECT data FROM segments")]
    assert len(sizes) == 200 and max(sizes) < one + 8_000  # torch.save's zip framing: ~1 KB a key
