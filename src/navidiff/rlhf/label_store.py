"""`LabelStore`: segments, preference queries and labels in one SQLite file.

Tables::

    segments(id TEXT PRIMARY KEY, data BLOB, meta TEXT, created REAL)
    queries(id INTEGER PRIMARY KEY AUTOINCREMENT, left TEXT, right TEXT, created REAL, method TEXT)
    labels(id INTEGER PRIMARY KEY AUTOINCREMENT, query_id INTEGER NULL, left TEXT, right TEXT,
           pref REAL NULL, skipped INTEGER, teacher TEXT, created REAL)

``data`` is ``torch.save`` of the segment's flat ``{key: tensor}`` dict (loadable with
``weights_only=True``), ``meta`` a JSON object. Labels follow B-Pref: ``pref`` = 0.0 when the left
(first) segment is better, 1.0 when the right one is, 0.5 for equal; a skip has ``pref`` NULL and
``skipped`` = 1 (and answers its query).

Concurrency: WAL journal (readers never block the writer) and a ``busy_timeout`` so writers in
other processes wait for the lock instead of failing. Every write runs in one ``BEGIN IMMEDIATE``
transaction, so a writer killed mid-way leaves its whole batch or nothing. One connection per
instance, opened with ``check_same_thread=False`` and guarded by a lock, so the threads of a web
server can share one instance.
"""
from __future__ import annotations

import io
import json
import math
import sqlite3
import threading
import time
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Iterator, Mapping, Sequence

if TYPE_CHECKING:
    import torch
    from tensordict import TensorDict, TensorDictBase

# torch and tensordict are imported where tensors are (de)coded: processes that only read or
# write labels (a labelling server, a teacher worker) start without paying for them.
ABSORBING = "absorbing"  # = navidiff.rlhf.segments.ABSORBING (not imported, see above)
PREFS = (0.0, 0.5, 1.0)  # left better, equal, right better

_SCHEMA = """
CREATE TABLE IF NOT EXISTS segments(id TEXT PRIMARY KEY, data BLOB NOT NULL, meta TEXT, created REAL);
CREATE TABLE IF NOT EXISTS queries(id INTEGER PRIMARY KEY AUTOINCREMENT, left TEXT NOT NULL,
    right TEXT NOT NULL, created REAL, method TEXT);
CREATE TABLE IF NOT EXISTS labels(id INTEGER PRIMARY KEY AUTOINCREMENT, query_id INTEGER NULL,
    left TEXT NOT NULL, right TEXT NOT NULL, pref REAL NULL, skipped INTEGER NOT NULL, teacher TEXT,
    created REAL);
CREATE INDEX IF NOT EXISTS labels_query ON labels(query_id);
"""


def check_pref(pref: Any) -> float:
    """``pref`` as a float in `PREFS`; raises ValueError naming the value and the allowed ones."""
    try:
        value = float(pref)
    except (TypeError, ValueError):
        value = math.nan
    if value not in PREFS:
        raise ValueError(
            f"pref={pref!r}: allowed values are 0.0 (left better), 0.5 (equal), 1.0 (right better); "
            "store a skip with skipped=True"
        )
    return value


def _encode(td: TensorDictBase) -> bytes:
    import torch

    buf = io.BytesIO()
    # clone: a row of a (S, H) batch is a view, and torch.save writes a view's whole storage (all S segments:
    # 1.16 MB a row, a 465 MB store for the default 300 labels, until 2026-12-21)
    torch.save({k: v.detach().cpu().clone() for k, v in td.flatten_keys(".").items()}, buf)
    return buf.getvalue()


def _decode(blob: bytes) -> TensorDict:
    import torch
    from tensordict import TensorDict

    data = torch.load(io.BytesIO(blob), weights_only=True)
    h = next(iter(data.values())).shape[0]
    return TensorDict(data, batch_size=[h]).unflatten_keys(".")


class LabelStore:
    """Segments, queries and labels of the preference-learning stage in the SQLite file ``path``.

    Args:
        path: database file (created with its tables when missing).
        busy_timeout_ms: how long a write waits for another writer's lock before failing.
    """

    def __init__(self, path: str | Path, busy_timeout_ms: int = 30_000) -> None:
        self.path = Path(path)
        self._lock = threading.RLock()
        # Autocommit mode: transactions are opened explicitly (BEGIN IMMEDIATE) by `_write`.
        self._conn = sqlite3.connect(
            str(self.path), timeout=busy_timeout_ms / 1000, isolation_level=None, check_same_thread=False
        )
        self._conn.row_factory = sqlite3.Row
        self._conn.execute(f"PRAGMA busy_timeout={int(busy_timeout_ms)}")
        self._conn.execute("PRAGMA journal_mode=WAL")
        with self._write() as cur:
            for statement in _SCHEMA.split(";"):  # not executescript: it would commit mid-transaction
                if statement.strip():
                    cur.execute(statement)

    # --- plumbing ----------------------------------------------------------------------------------
    @contextmanager
    def _write(self) -> Iterator[sqlite3.Cursor]:
        """One write transaction: commit on success, roll back on any error."""
        with self._lock:
            cur = self._conn.cursor()
            cur.execute("BEGIN IMMEDIATE")
            try:
                yield cur
            except BaseException:
                cur.execute("ROLLBACK")
                raise
            cur.execute("COMMIT")

    def _read(self, sql: str, args: Sequence[Any] = ()) -> list[sqlite3.Row]:
        """Rows of one read statement, under the instance lock (also used by the label server)."""
        with self._lock:
            return self._conn.execute(sql, args).fetchall()

    def journal_mode(self) -> str:
        """The journal mode in force (``"wal"``)."""
        return str(self._read("PRAGMA journal_mode")[0][0])

    def close(self) -> None:
        with self._lock:
            self._conn.close()

    def __enter__(self) -> "LabelStore":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- segments ----------------------------------------------------------------------------------
    def add_segments(
        self,
        td: TensorDictBase,
        ids: Sequence[str] | None = None,
        meta: Mapping[str, Any] | Sequence[Mapping[str, Any]] | None = None,
    ) -> list[str]:
        """Store the S segments of ``td`` (S, H), one row each, in one transaction.

        ``meta``: one JSON-able dict for all rows or one per row; ``length`` (H), ``absorbing`` (count)
        and ``env_return`` (sum of ``reward``, when present) are added. Returns the ids (uuid4 hex
        when ``ids`` is None).
        """
        if td.batch_dims != 2:
            raise ValueError(f"add_segments: expected a (S, H) TensorDict, got batch {tuple(td.batch_size)}")
        s, h = td.batch_size
        ids = [uuid.uuid4().hex for _ in range(s)] if ids is None else [str(i) for i in ids]
        if len(ids) != s:
            raise ValueError(f"add_segments: {len(ids)} ids for {s} segments")
        metas = [dict(meta or {})] * s if meta is None or isinstance(meta, Mapping) else [dict(m) for m in meta]
        if len(metas) != s:
            raise ValueError(f"add_segments: {len(metas)} meta dicts for {s} segments")
        absorbing = td.get(ABSORBING).sum(-1).tolist() if ABSORBING in td.keys() else [0] * s
        ret = td.get("reward").reshape(s, h).sum(-1).tolist() if "reward" in td.keys() else [None] * s
        now = time.time()
        rows = []
        for i in range(s):
            info = {"length": h, "absorbing": int(absorbing[i]), "env_return": ret[i], **metas[i]}
            rows.append((ids[i], _encode(td[i]), json.dumps(info), now))
        with self._write() as cur:
            cur.executemany("INSERT INTO segments(id, data, meta, created) VALUES (?, ?, ?, ?)", rows)
        return ids

    def segment(self, segment_id: str) -> TensorDict:
        """The segment ``segment_id`` as a (H,) TensorDict; KeyError naming the id if missing."""
        rows = self._read("SELECT data FROM segments WHERE id = ?", (segment_id,))
        if not rows:
            raise KeyError(f"segment {segment_id!r} not in {self.path}")
        return _decode(rows[0]["data"])

    def segments(self, ids: Sequence[str]) -> TensorDict:
        """The segments ``ids`` stacked in that order, (S, H) (they must share H and keys)."""
        import torch

        return torch.stack([self.segment(i) for i in ids], dim=0)

    def segment_meta(self, segment_id: str) -> dict[str, Any]:
        rows = self._read("SELECT meta FROM segments WHERE id = ?", (segment_id,))
        if not rows:
            raise KeyError(f"segment {segment_id!r} not in {self.path}")
        return json.loads(rows[0]["meta"] or "{}")

    def segment_ids(self) -> list[str]:
        """All segment ids, oldest first."""
        return [r["id"] for r in self._read("SELECT id FROM segments ORDER BY created, rowid")]

    # --- queries -----------------------------------------------------------------------------------
    def add_query(self, left: str, right: str, method: str = "uniform") -> int:
        """Ask to compare segments ``left`` and ``right``; returns the query id."""
        with self._write() as cur:
            cur.execute(
                "INSERT INTO queries(left, right, created, method) VALUES (?, ?, ?, ?)",
                (str(left), str(right), time.time(), method),
            )
            return int(cur.lastrowid)

    def next_query(self, annotator: str | None = None) -> dict[str, Any] | None:
        """The oldest query without a label (without a label by ``annotator`` if given), or None."""
        if annotator is None:
            cond, args = "", ()
        else:
            cond, args = " AND l.teacher = ?", (annotator,)
        rows = self._read(
            "SELECT * FROM queries q WHERE NOT EXISTS "
            f"(SELECT 1 FROM labels l WHERE l.query_id = q.id{cond}) ORDER BY q.id LIMIT 1",
            args,
        )
        return dict(rows[0]) if rows else None

    # --- labels ------------------------------------------------------------------------------------
    def _label_row(self, row: Mapping[str, Any]) -> tuple:
        skipped = bool(row.get("skipped", False))
        pref = None if skipped else check_pref(row.get("pref"))
        return (row.get("query_id"), str(row["left"]), str(row["right"]), pref, int(skipped),
                str(row["teacher"]), time.time())

    def add_labels(self, rows: Iterable[Mapping[str, Any]]) -> list[int]:
        """Store many labels (dicts with the `add_label` arguments) in one transaction: all or none."""
        ids = []
        with self._write() as cur:
            for row in rows:
                cur.execute(
                    "INSERT INTO labels(query_id, left, right, pref, skipped, teacher, created) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?)",
                    self._label_row(row),
                )
                ids.append(int(cur.lastrowid))
        return ids

    def add_label(
        self,
        left: str,
        right: str,
        pref: float | None,
        teacher: str,
        query_id: int | None = None,
        skipped: bool = False,
    ) -> int:
        """Store one label; ``pref`` in {0, 0.5, 1} (ignored and stored NULL when ``skipped``)."""
        row = dict(left=left, right=right, pref=pref, teacher=teacher, query_id=query_id, skipped=skipped)
        return self.add_labels([row])[0]

    def labels(self, include_skipped: bool = False) -> list[dict[str, Any]]:
        """Label rows as dicts (``skipped`` as bool), oldest first."""
        where = "" if include_skipped else " WHERE skipped = 0"
        rows = self._read(f"SELECT * FROM labels{where} ORDER BY id")
        return [{**dict(r), "skipped": bool(r["skipped"])} for r in rows]

    def pairs(self) -> tuple[list[str], list[str], torch.Tensor]:
        """Non-skipped labels as (left ids, right ids, prefs (P,) float32)."""
        import torch

        rows = self._read("SELECT left, right, pref FROM labels WHERE skipped = 0 ORDER BY id")
        prefs = torch.tensor([r["pref"] for r in rows], dtype=torch.float32)
        return [r["left"] for r in rows], [r["right"] for r in rows], prefs

    def counts(self) -> dict[str, int]:
        """Row counts: segments, queries, labels (non-skipped), skipped, unanswered queries."""
        row = self._read(
            "SELECT (SELECT COUNT(*) FROM segments) AS segments, (SELECT COUNT(*) FROM queries) AS queries, "
            "(SELECT COUNT(*) FROM labels WHERE skipped = 0) AS labels, "
            "(SELECT COUNT(*) FROM labels WHERE skipped = 1) AS skipped, "
            "(SELECT COUNT(*) FROM queries q WHERE NOT EXISTS "
            "(SELECT 1 FROM labels l WHERE l.query_id = q.id)) AS unanswered"
        )[0]
        return {k: int(row[k]) for k in row.keys()}
