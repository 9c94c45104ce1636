"""The bench's side-by-side timing: every callable sees every item in order, the callables take
turns in blocks with the order rotated, and `before` runs before every call (timed or not).
No timing is asserted (speed goals live in `mjspace bench`)."""

from mjspace.bench.side_by_side import interleaved


def test_interleaved_takes_turns_in_rotated_blocks():
    calls: list[tuple[str, int]] = []
    before: list[int] = []

    def fn(name):
        return lambda item: calls.append((name, item))

    items = list(range(7))
    out = interleaved({"a": fn("a"), "b": fn("b"), "c": fn("c")}, items, repeats=2, block=3,
                      before=lambda: before.append(len(calls)), warm=2)  # fmt: skip
    warm, timed = calls[:6], calls[6:]
    assert warm == [("a", 0), ("a", 1), ("b", 0), ("b", 1), ("c", 0), ("c", 1)]
    # each callable: every item in order, twice (its own warm-started sequence is kept)
    for name in "abc":
        assert [i for n, i in timed if n == name] == items * 2
        assert len(out[name]) == 2 * len(items) and all(t >= 0 for t in out[name])
    # blocks of 3 items (3, 3, 1 per pass); who starts a block rotates a, b, c, a, ...
    starts = [timed[0][0]]
    for (n0, _), (n1, _) in zip(timed, timed[1:]):
        if n1 != n0:
            starts.append(n1)
    firsts = starts[::3]
    assert firsts == ["a", "b", "c", "a", "b", "c"]
    assert len(before) == len(calls)  # once before every call, the warm ones too
