"""tools/lcm2mcap: converts an LCM log (lcm-logger's format; what tools/demo records) to an MCAP
file that Foxglove and the `mcap` tools open.

Every event of the log becomes one MCAP message on a channel of the same name. A message whose
type the build knows (found by its fingerprint, whatever the channel is called) is written as
JSON with the type's JSON Schema (made from lcmtypes/*.lcm at build time); one whose type is
unknown, or that does not decode, is kept as it was, raw, on a channel with message encoding
"lcm" and no schema, so that the MCAP file holds exactly the log's messages. Log time is the
log's time stamp, publish time the message's own `utime` where it has one.

Exit status: 0 converted, 1 the log could not be read (the MCAP file is not left behind),
64 bad command line.
"""
import argparse
import json
import os
import sys
import time

import lcm
from mcap.writer import CompressionType, Writer

import lcm_json

EX_USAGE = 64


class Parser(argparse.ArgumentParser):
    def error(self, message):
        self.print_usage(sys.stderr)
        print("lcm2mcap: " + message, file=sys.stderr)
        sys.exit(EX_USAGE)


def convert(log_path, out_path, attachments=(), metadata=None, progress=None):
    """Writes `out_path` (through a temporary file renamed into place) from the LCM log.
    @return the figures: messages, channels {name: count}, raw (kept undecoded), nonfinite."""
    schemas = lcm_json.load_schemas()
    log = lcm.EventLog(log_path, "r")
    size = max(1, log.size())
    tmp = out_path + ".tmp"
    fig = {"messages": 0, "channels": {}, "raw": 0, "nonfinite": 0}
    nonfinite = [0]
    schema_ids, channel_ids, seqs = {}, {}, {}
    try:
        with open(tmp, "wb") as fh:
            w = Writer(fh, compression=CompressionType.ZSTD)
            w.start(profile="", library="pendulum lcm2mcap")
            t_report = time.monotonic()
            while True:
                ev = log.read_next_event()
                if ev is None:
                    break
                cls, obj = lcm_json.decode(ev.data, nonfinite)
                key = (ev.channel, lcm_json.full_name(cls) if cls else None)
                if key not in channel_ids:
                    sid = 0
                    meta = {}
                    if cls is not None:
                        name = key[1]
                        if name not in schema_ids:
                            schema_ids[name] = w.register_schema(
                                name=name, encoding="jsonschema",
                                data=json.dumps(schemas[name]).encode())
                        sid = schema_ids[name]
                        meta = {"lcm_type": name,
                                "lcm_fingerprint": cls._get_packed_fingerprint().hex()}
                    channel_ids[key] = w.register_channel(
                        topic=ev.channel, message_encoding="json" if cls else "lcm",
                        schema_id=sid, metadata=meta)
                if cls is not None:
                    data = json.dumps(obj, separators=(",", ":")).encode()
                    utime = obj.get("utime")
                else:
                    data = bytes(ev.data)
                    utime = None
                    fig["raw"] += 1
                log_ns = int(ev.timestamp) * 1000
                pub_ns = int(utime) * 1000 if isinstance(utime, int) and utime > 0 else log_ns
                seq = seqs.get(key, 0)
                seqs[key] = seq + 1
                w.add_message(channel_id=channel_ids[key], log_time=log_ns, data=data,
                              publish_time=pub_ns, sequence=seq & 0xFFFFFFFF)
                fig["messages"] += 1
                fig["channels"][ev.channel] = fig["channels"].get(ev.channel, 0) + 1
                if progress and time.monotonic() - t_report >= 1.0:
                    t_report = time.monotonic()
                    progress(log.tell() / size, fig["messages"])
            if fig["messages"] == 0 and os.path.getsize(log_path) > 0:
                raise ValueError("no LCM event in it: not an LCM log")
            for path in attachments:
                with open(path, "rb") as a:
                    body = a.read()
                ns = int(os.stat(path).st_mtime * 1e9)
                w.add_attachment(log_time=ns, create_time=ns, name=os.path.basename(path),
                                 media_type="application/json" if path.endswith(".json")
                                 else "application/octet-stream", data=body)
            if metadata:
                w.add_metadata("pendulum", {k: str(v) for k, v in metadata.items()})
            w.finish()
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    finally:
        log.close()
    os.replace(tmp, out_path)
    fig["nonfinite"] = nonfinite[0]
    return fig


def main(argv):
    p = Parser(prog="tools/lcm2mcap", description=__doc__.split("\n\n")[0])
    p.add_argument("log", help="the LCM log (lcm-logger's format, tools/demo's run.lcmlog)")
    p.add_argument("-o", "--output", help="the MCAP file (default: the log's name with .mcap)")
    p.add_argument("--attach", action="append", default=[], metavar="FILE",
                   help="a file to attach to the MCAP file (repeatable; tools/demo attaches "
                        "summary.json)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress and no summary line")
    a = p.parse_args(argv)
    out = a.output or os.path.splitext(a.log)[0] + ".mcap"
    for f in [a.log] + a.attach:
        if not os.path.isfile(f):
            print(f"lcm2mcap: {f}: no such file", file=sys.stderr)
            return 1

    def progress(share, n):
        print(f"lcm2mcap: {100 * share:3.0f} % ({n} messages)", file=sys.stderr, flush=True)

    t0 = time.monotonic()
    try:
        fig = convert(a.log, out, a.attach, progress=None if a.quiet else progress)
    except (OSError, ValueError) as e:
        print(f"lcm2mcap: {a.log}: {e}", file=sys.stderr)
        return 1
    if not a.quiet:
        print(f"lcm2mcap: {a.log} -> {out}: {fig['messages']} messages on "
              f"{len(fig['channels'])} channels ({fig['raw']} kept raw: unknown type or not "
              f"decodable; {fig['nonfinite']} non-finite numbers written as null), "
              f"{os.path.getsize(out) / 1e6:.1f} MB in {time.monotonic() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
