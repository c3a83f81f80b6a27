"""Per-problem caches of what a solver builds once (NLP transcriptions, compiled iterations)."""
from __future__ import annotations

import weakref


def problem_cache(store: dict, problem, key) -> dict:
    """The dict `store` keeps for `problem`, emptied when `key` changes and dropped with the problem.

    Keyed by id(problem) with a weak reference, so a new problem that reuses a collected one's id
    never sees stale entries.
    """
    pid = id(problem)
    entry = store.get(pid)
    if entry is None or entry["ref"]() is not problem:
        entry = {"ref": weakref.ref(problem), "key": key, "data": {}}
        store[pid] = entry
        weakref.finalize(problem, store.pop, pid, None)
    elif entry["key"] != key:
        entry["key"] = key
        entry["data"] = {}
    return entry["data"]
