"""Keep numpy's BLAS on a fixed number of threads.

A query is a tiny matrix product (one row against a few thousand keys); handing that to a
second OpenBLAS thread costs more than it saves, badly so when the other core is busy serving
requests. Only numpy's OpenBLAS is limited: torch's own thread pools are left alone, so the
embedded backend can live inside a trainer.
"""

from __future__ import annotations

from threadpoolctl import ThreadpoolController

_controller: ThreadpoolController | None = None


def limit_blas_threads(threads: int) -> None:
    global _controller
    if _controller is None:
        _controller = ThreadpoolController()
    for lib in _controller.lib_controllers:
        if lib.user_api == "blas" and "numpy" in (lib.filepath or ""):
            lib.set_num_threads(threads)
