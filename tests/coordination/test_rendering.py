"""The render thread: every render of its owner on one thread, which `close` stops."""

import threading
from concurrent.futures import ThreadPoolExecutor

import pytest

from robomorph.shared.coordination.rendering import RenderThread


def _thread() -> int:
    return threading.get_ident()


def test_renders_from_many_threads_run_on_one_thread():
    with RenderThread() as render, ThreadPoolExecutor(4) as callers:
        idents = set(callers.map(lambda _: render.run(_thread), range(16)))
        assert len(idents) == 1 and threading.get_ident() not in idents
        name = render.run(lambda: threading.current_thread().name)
        assert name.startswith("render")


def test_a_render_passes_arguments_and_raises_its_error():
    with RenderThread() as render:
        assert render.run(lambda a, b=0: a + b, 2, b=3) == 5
        with pytest.raises(ZeroDivisionError):
            render.run(lambda: 1 / 0)


def test_a_closed_render_thread_starts_again_on_next_use():
    render = RenderThread()
    first = render.run(threading.current_thread)
    render.close()
    assert not first.is_alive()
    render.close()  # closing twice is harmless
    try:
        second = render.run(threading.current_thread)
        assert second is not first and second.is_alive()
    finally:
        render.close()
