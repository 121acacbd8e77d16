"""Effects that happen once: the backend's side of the idempotency contract (docs/effects.md).

The host sends every keyed call with ``args["_effect"] = {"key", "fingerprint", "generation",
"effect_type", "store"}``. ``Store.keyed(fn)`` wraps a tool's entry point so that, per key:

1. *claim*: an exclusive lock on the key (a second caller of the same key waits for the first,
   then sees its result), then in one SQLite transaction: a row with another fingerprint is a
   conflict (``EffectConflict``), a generation older than the newest the key has seen is refused
   (``StaleGeneration``), a finished row is replayed: its stored result is returned and nothing
   runs. Otherwise the row records the intent (state ``running``).
2. *effect*: the tool runs. What it makes visible goes through ``publish`` / ``append``, which
   under a keyed call only *stage* the action: nothing the tool does is visible yet.
3. *receipt*: one transaction stores the result and the staged actions (state ``done``). This
   is the commit point.
4. *apply*: each staged action is carried out idempotently (a rename whose target exists is a
   no-op; an append whose line is already there is skipped), then marked applied. Whoever opens a
   ``done`` row whose actions are not marked applied finishes them first (roll forward).

So a kill before 3 leaves no visible effect and the retry runs the tool again; a kill after 3
is rolled forward; an exception is not cached (the row goes back to ``failed`` and a retry runs).
Outside a keyed call (no ``_effect``: a scratch ``tools call``) the actions apply at once.

``_effect.crash`` names a point at which the process kills itself (conformance tests only);
``_effect.probe`` asks for the stored result without running (``{"_effect": "absent"}`` if none).
"""

import contextlib
import fcntl
import json
import os
import shutil
import signal
import sqlite3
import threading
import time
from pathlib import Path

CRASH_POINTS = ("after_claim", "after_effect", "during_receipt", "after_receipt", "during_apply", "after_apply")
ABSENT = {"_effect": "absent"}


class EffectConflict(Exception):
    """The key was used before with other arguments (IETF: 422); nothing ran."""


class StaleGeneration(Exception):
    """A newer controller generation has used this key; the call is fenced off; nothing ran."""


_local = threading.local()  # the staged actions of the keyed call running on this thread


def publish(tmp, final):
    """Makes the staged file or folder ``tmp`` visible at ``final`` (rename; a no-op when
    ``final`` exists: content-addressed products)."""
    _stage({"op": "rename", "tmp": str(tmp), "final": str(final)})


def append(path, line):
    """Appends ``line`` (one line, no newline; it must name its key) to ``path``."""
    _stage({"op": "append", "path": str(path), "line": str(line)})


def _stage(action):
    staged = getattr(_local, "staged", None)
    if staged is None:
        _apply(action)
    else:
        staged.append(action)


def _apply(action):
    if action["op"] == "rename":
        tmp, final = Path(action["tmp"]), Path(action["final"])
        if final.exists():
            if tmp.is_dir():
                shutil.rmtree(tmp, ignore_errors=True)
            elif tmp.exists():
                tmp.unlink()
        elif tmp.exists():
            os.rename(tmp, final)
        else:
            raise FileNotFoundError(f"effects: neither the staged {tmp} nor its target {final} exists: the effect is lost")
        _sync_dir(final.parent)
    elif action["op"] == "append":
        path = Path(action["path"])
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists() and action["line"] in path.read_text().splitlines():
            return
        with open(path, "a") as f:
            f.write(action["line"] + "\n")
            f.flush()
            os.fsync(f.fileno())
    else:
        raise ValueError(f"effects: unknown staged action {action['op']!r}")


def _sync_dir(path):
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _crash(meta, point):
    if meta.get("crash") == point:
        os.kill(os.getpid(), signal.SIGKILL)


class Store:
    """The durable record of a backend's keyed effects: ``STORE/effects.sqlite`` and a lock file
    per key. Each step of the protocol is one method, so a backend (or a deliberately broken
    one in the conformance suite) can change one step and keep the rest."""

    def __init__(self, root):
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        (self.root / "locks").mkdir(exist_ok=True)
        self.db = sqlite3.connect(self.root / "effects.sqlite", timeout=60, isolation_level=None)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=FULL")
        self.db.execute(
            "CREATE TABLE IF NOT EXISTS effects (key TEXT PRIMARY KEY, fingerprint TEXT NOT NULL, effect_type TEXT NOT NULL,"
            " newest_generation INTEGER NOT NULL, state TEXT NOT NULL, result TEXT, error TEXT, actions TEXT,"
            " applied INTEGER NOT NULL DEFAULT 0, runs INTEGER NOT NULL DEFAULT 0, updated_us INTEGER NOT NULL)")
        # A kill during apply leaves a receipt whose effect is not yet visible; a key that is
        # never called again (an agent's one call) is finished by the next process to open the store.
        for (key,) in self.db.execute("SELECT key FROM effects WHERE state='done' AND applied=0").fetchall():
            with self.lock(key):
                row = self.row(key)
                if row is not None:
                    self.roll_forward(row)

    # -- the steps --------------------------------------------------------------------------

    @contextlib.contextmanager
    def lock(self, key):
        """Holds the key's lock: concurrent callers of one key run one at a time."""
        with open(self.root / "locks" / key.replace(":", "-"), "w") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(f, fcntl.LOCK_UN)

    def check_fingerprint(self, row, meta):
        if row["fingerprint"] != meta["fingerprint"]:
            raise EffectConflict(f"idempotency key {meta['key']} was used with other arguments "
                                 f"(fingerprint {row['fingerprint']}, now {meta['fingerprint']}); nothing ran")

    def check_generation(self, row, meta):
        if int(meta["generation"]) < row["newest_generation"]:
            raise StaleGeneration(f"idempotency key {meta['key']}: generation {meta['generation']} is older than "
                                  f"generation {row['newest_generation']}, which has used the key; nothing ran")

    def stage(self):
        """Where the tool's visible actions go until the receipt: a list (applied later)."""
        return []

    def on_error(self, meta, error):
        """An exception is not cached: the row is marked failed and the next call runs again."""
        self.db.execute("UPDATE effects SET state='failed', error=?, updated_us=? WHERE key=?", (f"{type(error).__name__}: {error}", _now_us(), meta["key"]))

    def replay(self, row):
        """The stored outcome of a finished row, marked as a replay (``_effect: "replayed"``)."""
        result = json.loads(row["result"])
        return dict(result, _effect="replayed") if isinstance(result, dict) else result

    # -- the protocol -----------------------------------------------------------------------

    def row(self, key):
        cur = self.db.execute("SELECT * FROM effects WHERE key=?", (key,))
        names = [c[0] for c in cur.description]
        found = cur.fetchone()
        return dict(zip(names, found)) if found else None

    def call(self, fn, args, meta):
        with self.lock(meta["key"]):
            self.db.execute("BEGIN IMMEDIATE")
            try:
                row = self.row(meta["key"])
                if row is not None:
                    self.check_fingerprint(row, meta)
                    self.check_generation(row, meta)
                    newest = max(row["newest_generation"], int(meta["generation"]))
                    self.db.execute("UPDATE effects SET newest_generation=? WHERE key=?", (newest, meta["key"]))
                if row is not None and row["state"] == "done":
                    self.db.execute("COMMIT")
                    self.roll_forward(row)
                    return self.replay(row)
                if meta.get("probe"):
                    self.db.execute("COMMIT")
                    return ABSENT
                self.db.execute(
                    "INSERT INTO effects (key, fingerprint, effect_type, newest_generation, state, runs, updated_us) VALUES (?,?,?,?,'running',1,?)"
                    " ON CONFLICT(key) DO UPDATE SET state='running', runs=runs+1, updated_us=excluded.updated_us",
                    (meta["key"], meta["fingerprint"], meta["effect_type"], int(meta["generation"]), _now_us()))
                self.db.execute("COMMIT")
            except BaseException:
                if self.db.in_transaction:
                    self.db.execute("ROLLBACK")
                raise
            _crash(meta, "after_claim")
            _local.staged = self.stage()
            try:
                result = fn(args)
            except Exception as e:
                self.on_error(meta, e)
                raise
            finally:
                staged, _local.staged = _local.staged, None
            _crash(meta, "after_effect")
            try:
                self.db.execute("BEGIN IMMEDIATE")
                self.db.execute("UPDATE effects SET state='done', result=?, actions=?, applied=0, updated_us=? WHERE key=?",
                                (json.dumps(result), json.dumps(staged or []), _now_us(), meta["key"]))
                _crash(meta, "during_receipt")
                self.db.execute("COMMIT")
            except Exception as e:
                # No receipt (a result that is not JSON, a full disk): nothing became visible.
                if self.db.in_transaction:
                    self.db.execute("ROLLBACK")
                self.on_error(meta, e)
                raise
            _crash(meta, "after_receipt")
            self.roll_forward(self.row(meta["key"]), meta)
            return result

    def roll_forward(self, row, meta=None):
        """Carries out a finished row's staged actions, once, and marks them applied."""
        if row["applied"]:
            return
        for action in json.loads(row["actions"] or "[]"):
            _apply(action)
            if meta is not None:
                _crash(meta, "during_apply")
        if meta is not None:
            _crash(meta, "after_apply")
        self.db.execute("UPDATE effects SET applied=1 WHERE key=?", (row["key"],))

    @classmethod
    def keyed(cls, fn, where=None):
        """``fn`` under the contract when its arguments (or ``args[where]``, for a split call's
        merge) carry ``_effect``; unchanged otherwise."""

        def run(args):
            inner = args.get(where, {}) if where else args
            meta = inner.pop("_effect", None) if isinstance(inner, dict) else None
            if meta is None:
                return fn(args)
            return _open(cls, meta["store"]).call(fn, args, meta)

        run.__name__, run.__doc__ = fn.__name__, fn.__doc__
        return run


_stores = {}


def _open(cls, root):
    """One connection per (store class, folder, process, thread): a worker serves many calls."""
    k = (cls, str(Path(root).resolve()), os.getpid(), threading.get_ident())
    if k not in _stores:
        _stores[k] = cls(root)
    return _stores[k]


def _now_us():
    return int(time.time() * 1e6)


keyed = Store.keyed


def keyed_merge(fn):
    """``keyed`` for a split call's merge, whose ``args`` field carries the call's ``_effect``."""
    return Store.keyed(fn, where="args")
