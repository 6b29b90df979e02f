"""The readers-writer lock under the buffer: readers overlap, a writer excludes everyone."""

from __future__ import annotations

import threading
import time

from scorecard.service.engine.rwlock import RWLock


def test_readers_overlap_and_writer_is_exclusive() -> None:
    lock = RWLock()
    inside = {"readers": 0, "writers": 0, "max_readers": 0}
    guard = threading.Lock()
    violations: list[str] = []

    def reader() -> None:
        for _ in range(50):
            with lock.read():
                with guard:
                    inside["readers"] += 1
                    inside["max_readers"] = max(inside["max_readers"], inside["readers"])
                    if inside["writers"]:
                        violations.append("reader beside a writer")
                time.sleep(0.0005)
                with guard:
                    inside["readers"] -= 1

    def writer() -> None:
        for _ in range(20):
            with lock.write():
                with guard:
                    inside["writers"] += 1
                    if inside["readers"] or inside["writers"] > 1:
                        violations.append("writer not alone")
                time.sleep(0.0005)
                with guard:
                    inside["writers"] -= 1

    threads = [threading.Thread(target=reader) for _ in range(4)] + [threading.Thread(target=writer) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert not violations, violations[:3]
    assert inside["max_readers"] > 1  # they did run side by side
