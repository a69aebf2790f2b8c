"""``flightsamp log recover``: rewrite an unfinished or damaged log as a complete MCAP file, marking what it lacks."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

from flightsamp.logs.mcap_reader import RECOVER_METADATA, LogContents, LogError, _records


def recover_log(path, out_path) -> dict:
    """Rewrite a (possibly unfinished or damaged) log as a complete MCAP file; returns counts and the input's integrity.

    Every message of every intact chunk is kept, in file order, with its channel, schema and the metadata; damaged
    chunks and regions are dropped (never rewritten with fresh CRCs). When the input was partial
    (:attr:`LogIntegrity.partial`: damaged, unfinished, or itself recovered from a partial log) the output carries a
    ``flightsamp_recover`` metadata record saying so — ``partial``, ``input``, ``messages_lost`` (a number or
    ``unknown``), ``summary``, ``damage`` (JSON) — and reading it reports it partial in turn.
    """
    from mcap.writer import Writer

    contents = LogContents()
    out_path = Path(out_path)
    if out_path.resolve() == Path(path).resolve():
        raise LogError(f"{out_path}: the output must differ from the input")
    n = 0
    t_last = None
    with open(out_path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library=contents.header_library or "flightsamp recover")
        schema_map: dict[int, int] = {}
        channel_map: dict[int, int] = {}
        written_meta: set[str] = {RECOVER_METADATA}     # written last, from this recovery (with the input's own merged)
        for msg in _records(path, contents):
            for name, md in contents.metadata.items():
                if name not in written_meta:
                    w.add_metadata(name, md)
                    written_meta.add(name)
            cid = channel_map.get(msg.channel_id)
            if cid is None:
                ch = contents.channels[msg.channel_id]
                sid = 0
                if ch.schema_id:
                    sid = schema_map.get(ch.schema_id)
                    if sid is None:
                        s = contents.schemas[ch.schema_id]
                        sid = schema_map[ch.schema_id] = w.register_schema(s.name, s.encoding, s.data)
                cid = channel_map[msg.channel_id] = w.register_channel(ch.topic, ch.message_encoding, sid, dict(ch.metadata))
            w.add_message(cid, msg.log_time, msg.data, msg.publish_time, msg.sequence)
            n += 1
            t_last = msg.log_time if t_last is None else max(t_last, msg.log_time)
        for name, md in contents.metadata.items():
            if name not in written_meta:
                w.add_metadata(name, md)
        integrity = contents.integrity()
        prior = integrity.recovered or {}
        own = replace(contents, metadata={k: v for k, v in contents.metadata.items() if k != RECOVER_METADATA}).integrity()
        if prior.get("partial") == "true" and not own.partial:    # an intact copy of a recovered partial log: its mark
            w.add_metadata(RECOVER_METADATA, prior)
        elif integrity.partial:
            lost = integrity.messages_lost                          # the prior mark's count included
            w.add_metadata(RECOVER_METADATA, {
                "partial": "true", "input": str(path), "input_complete": str(contents.complete).lower(),
                "messages_lost": "unknown" if lost is None else str(lost), "summary": integrity.summary(),
                "damage": json.dumps([d.to_dict() for d in integrity.damage]), "tail_cut_bytes": str(integrity.tail_cut_bytes)})
        w.finish()
    return {"input": str(path), "output": str(out_path), "messages": n, "input_complete": contents.complete,
            "stopped_at": contents.error or None, "bytes_readable": contents.bytes_read, "bytes": contents.file_size,
            "last_log_time_ns": t_last, "integrity": integrity.to_dict()}
