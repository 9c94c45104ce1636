"""Edit a run folder's logs the way a careless script (or a tamperer) would, with the real readers and writers."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer


def edit_npz(path: Path, edit: Callable[[dict], None]) -> None:
    """Load timeseries.npz, let `edit` change its arrays in place, write it back."""
    with np.load(path, allow_pickle=False) as z:
        rows = {k: z[k].copy() for k in z.files}
    edit(rows)
    np.savez_compressed(path, **rows)


def edit_mcap(path: Path, topic: str, edit: Callable[[dict], None]) -> None:
    """Rewrite an MCAP file with every JSON message on `topic` passed through `edit` (in place);
    schemas, channels, other messages, attachments and metadata are copied unchanged."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        header = reader.get_header()
        messages = [(s, c, m) for s, c, m in reader.iter_messages(log_time_order=False)]
        attachments = list(reader.iter_attachments())
        metadata = list(reader.iter_metadata())
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile=header.profile, library=header.library)
        schema_ids = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        channel_ids = {cid: w.register_channel(c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0),
                                               dict(c.metadata)) for cid, c in summary.channels.items()}
        for _s, c, m in messages:
            data = m.data
            if c.topic == topic:
                d = json.loads(data)
                edit(d)
                data = json.dumps(d).encode()
            w.add_message(channel_ids[c.id], log_time=m.log_time, data=data, publish_time=m.publish_time,
                          sequence=m.sequence)
        for a in attachments:
            w.add_attachment(create_time=a.create_time, log_time=a.log_time, name=a.name, media_type=a.media_type,
                             data=a.data)
        for md in metadata:
            w.add_metadata(md.name, dict(md.metadata))
        w.finish()


def truncate(path: Path, keep: float = 0.5) -> None:
    """Cut a file to `keep` of its length (a copy interrupted midway)."""
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
