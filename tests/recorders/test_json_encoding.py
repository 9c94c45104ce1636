"""The JSON channels' encoding: its fast first try (arrays not checked for finiteness) gives the
checked message's bytes, byte for byte, with and without non-finite values; and the file the
MCAP recorder writes holds those bytes, read back by the mcap reader."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import orjson
import pytest
from _records import make_context, make_records
from mcap.reader import make_reader

from mjspace.recorders import McapRecorder
from mjspace.recorders.channels import json_channels


def _checked(jc, rec) -> bytes:
    """The message with every number checked (JsonChannel.message), as orjson writes it."""
    return orjson.dumps(jc.message(rec), option=orjson.OPT_SERIALIZE_NUMPY)


def _variants(recs):
    """Records as the loop makes them, and ones with non-finite numbers and awkward strings."""
    r = recs[3]
    nan_arr = r.thetadot.copy()
    nan_arr[2] = np.nan
    yield r
    yield dataclasses.replace(r, thetadot=nan_arr)  # an array with a NaN: left out whole
    yield dataclasses.replace(r, base_twist_pred=np.full(6, np.inf))  # on /mjspace/momentum
    yield dataclasses.replace(r, track_err_rot=float("nan"), mw=float("-inf"))  # scalars
    yield dataclasses.replace(r, extra={**r.extra, "sigma_min": float("nan")})  # inside an object
    yield dataclasses.replace(r, solver_status="null")  # the text null, no non-finite number
    yield dataclasses.replace(r, manip_matrix=np.asfortranarray(r.manip_matrix))  # not published
    yield dataclasses.replace(r, command=r.command[::-1])  # a strided array
    yield dataclasses.replace(r, command=np.arange(len(r.command)))  # integers in a number array


def test_fast_encoding_equals_the_checked_message_byte_for_byte():
    recs = make_records(6)
    channels = json_channels(recs[0])
    n_nonfinite = 0
    for rec in _variants(recs):
        for jc in channels:
            data = jc.encode(rec)
            assert data == _checked(jc, rec), jc.topic
            n_nonfinite += bool(json.loads(data)["nonfinite"])
    assert n_nonfinite == 4  # each variant with a non-finite number names it in one message


def test_mcap_file_holds_the_checked_messages(tmp_path):
    recs = make_records(12)
    recs[5] = dataclasses.replace(recs[5], thetadot=np.full_like(recs[5].thetadot, np.nan))
    recorder = McapRecorder()
    recorder.open(make_context(tmp_path))
    for r in recs:
        recorder.record(r)
    channels = {jc.topic: jc for jc, _ch in recorder._json}  # with the recorder's derived numbers
    recorder.close({"ended": "completed"})
    seen = 0
    with open(tmp_path / "run.mcap", "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages():
            jc = channels.get(channel.topic)
            if jc is not None:
                assert message.data == _checked(jc, recs[message.sequence - 1]), channel.topic
                seen += 1
    assert seen == 4 * len(recs)
    bad = json.loads(_checked(channels["/mjspace/state"], recs[5]))["nonfinite"]
    assert bad == ["thetadot"]


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_derived_max_abs_follows_numpy(bad):
    from mjspace.recorders.mcap_recorder import _max_abs

    rng = np.random.default_rng(7)
    for a in [np.zeros(0), -np.zeros(3), *rng.standard_normal((200, 14)), np.array([1.0, bad, -2.0])]:
        want = np.max(np.abs(a), initial=0.0)
        got = _max_abs(a)
        assert np.float64(got).tobytes() == np.float64(want).tobytes() or (np.isnan(want) and np.isnan(got))
