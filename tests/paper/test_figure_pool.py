"""The report's figures drawn in two processes: the same files and the same answers as one
process, and nothing lost when the child dies or cannot be forked."""

from __future__ import annotations

import os
import threading
import time

import claim_cases
import pytest

from mjspace.paper import figure_pool
from mjspace.paper.figures import FIGURES, draw_figures


@pytest.fixture(autouse=True)
def _forkable():
    if not figure_pool.can_fork():  # at run time: a thread an earlier test left would forbid the fork
        names = [t.name for t in threading.enumerate()]
        pytest.skip(f"needs fork and no other thread running (running: {names})")


def _draw(path, processes):
    summaries = claim_cases.paper_like()  # synthetic summaries, no traces: every figure drawn, some with notes
    return draw_figures(path, summaries, {}, {}, None, processes=processes)


def test_two_processes_draw_the_same_bytes_as_one(tmp_path):
    one = _draw(tmp_path / "one", 1)
    two = _draw(tmp_path / "two", 2)
    assert list(one[0]) == list(two[0]) and one[1] == two[1]  # the same figures, in FIGURES' order
    assert set(one[0]) | set(one[1]) == set(FIGURES)
    for name in one[0]:
        fname = FIGURES[name][0]
        a = (tmp_path / "one" / fname).read_bytes()
        b = (tmp_path / "two" / fname).read_bytes()
        assert len(a) > 1000 and a == b, name


def _jobs(tmp_path, parent: int, kill_child_at: str | None = None):
    """Jobs that write which process drew them; one raises; `kill_child_at` ends the child there."""

    def job(name):
        def run(path):
            if name == kill_child_at and os.getpid() != parent:
                os._exit(3)  # the child dies without a word, its pipe closes
            if name == "bad":
                raise ValueError("no data")
            path.write_text(str(os.getpid()))

        return run

    names = ["a", "b", "bad", "c", "d"]
    return {n: job(n) for n in names}, {n: tmp_path / f"{n}.txt" for n in names}


def test_the_child_draws_every_other_figure_and_errors_are_reported(tmp_path):
    parent = os.getpid()
    jobs, paths = _jobs(tmp_path, parent)
    made, errors = figure_pool.draw_all(jobs, paths, 2)
    assert list(made) == ["a", "b", "c", "d"] and errors == {"bad": "ValueError: no data"}
    drew = {n: int(paths[n].read_text()) for n in made}
    assert drew["b"] == drew["c"] == parent  # this process: every other job from the second
    assert drew["a"] == drew["d"] != parent  # the child: the others ("bad" among them)


def test_a_child_that_dies_leaves_its_figures_to_this_process(tmp_path):
    parent = os.getpid()
    jobs, paths = _jobs(tmp_path, parent, kill_child_at="d")
    made, errors = figure_pool.draw_all(jobs, paths, 2)
    assert list(made) == ["a", "b", "c", "d"] and errors == {"bad": "ValueError: no data"}
    # the child drew "a" and died at "d" without reporting: its whole share is drawn here again
    assert int(paths["a"].read_text()) == int(paths["d"].read_text()) == parent


def test_a_child_that_hangs_is_stopped_and_its_figures_drawn_here(tmp_path):
    parent = os.getpid()
    jobs, paths = _jobs(tmp_path, parent)
    slow = jobs["a"]

    def hang(path):
        if os.getpid() != parent:
            time.sleep(60)  # a child stuck (as on a lock held at the fork)
        slow(path)

    jobs["a"] = hang
    t0 = time.perf_counter()
    made, errors = figure_pool.draw_all(jobs, paths, 2, timeout=0.5)
    assert time.perf_counter() - t0 < 30  # stopped, not waited for
    assert list(made) == ["a", "b", "c", "d"] and errors == {"bad": "ValueError: no data"}
    assert all(int(paths[n].read_text()) == parent for n in made)


def test_with_another_thread_running_this_process_draws_alone(tmp_path):
    parent = os.getpid()
    jobs, paths = _jobs(tmp_path, parent)
    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        assert not figure_pool.can_fork()
        made, _ = figure_pool.draw_all(jobs, paths, 2)
    finally:
        stop.set()
        t.join()
    assert all(int(paths[n].read_text()) == parent for n in made)


def test_a_figure_is_the_bytes_savefig_wrote_after_a_layout_only_draw(tmp_path, monkeypatch):
    """figures._save drops the layout engine tight_layout leaves behind, so savefig skips its
    layout-only draw (about 15 % of the figures' time): the PNG files are byte for byte what they
    were with that draw."""
    from mjspace.paper import figures

    new = _draw(tmp_path / "new", 1)
    monkeypatch.setattr(figures, "_save", _save_with_layout_draw)
    old = _draw(tmp_path / "old", 1)
    assert list(new[0]) == list(old[0]) and len(new[0]) >= 8
    for name in new[0]:
        fname = FIGURES[name][0]
        assert (tmp_path / "new" / fname).read_bytes() == (tmp_path / "old" / fname).read_bytes(), name


def _save_with_layout_draw(plt, fig, path):
    """figures._save as it was: savefig with tight_layout's placeholder engine still set."""
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
