# SPDX-FileCopyrightText: 2026 MVC Cage Deform developers
#
# SPDX-License-Identifier: GPL-3.0-or-later

"""The update threads: large numpy products and copies split into column blocks."""

from concurrent.futures import ThreadPoolExecutor

import numpy as np

# Threads for the full product: it is memory-bound, and two threads beat one on this machine.
UPDATE_THREADS = 2

# The update threads, started on first use: a process resource naming no data (not session
# state), kept across loads and undo and stopped when the add-on is disabled (shutdown_pool).
_pool: ThreadPoolExecutor | None = None


def _update_pool() -> ThreadPoolExecutor:
    global _pool
    if _pool is None:
        _pool = ThreadPoolExecutor(max_workers=UPDATE_THREADS, thread_name_prefix="mvc-update")
    return _pool


def in_column_blocks(n: int, work) -> None:
    """work(a, b) for UPDATE_THREADS consecutive blocks a:b of range(n), on the update threads."""
    bounds = np.linspace(0, n, UPDATE_THREADS + 1).astype(int)
    list(_update_pool().map(work, bounds[:-1], bounds[1:]))


def shutdown_pool() -> None:
    """Stop the update threads (started again on next use)."""
    global _pool
    if _pool is not None:
        _pool.shutdown(wait=True)
        _pool = None


def pool_running() -> bool:
    return _pool is not None
